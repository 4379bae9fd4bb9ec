"""Detection assets (camera x day): YOLO-style detections of every readable segment, and a
per-segment summary (frames read, FFC frames, decode errors)."""

from pathlib import Path

import dagster as dg

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.defs.ingest_assets import video_segments
from dalek_assets.defs.metadata import lineage, materialize_result
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.reconstruction.camera_day_detections import detect_camera_day
from dalek_assets.reconstruction.detect_segment import default_model_path
from dalek_assets.reconstruction.detection_plots import detection_figure, markdown_image
from dalek_assets.reconstruction.detector import OnnxDetector


class DetectorResource(dg.ConfigurableResource):
    """The detector: any YOLOv5/YOLOv8-layout ONNX file (empty = the packaged model)."""

    model_path: str = ""
    conf_threshold: float | None = None  # None: the model's own (metadata), else YOLOv5's 0.25
    iou_threshold: float = 0.45
    batch_size: int = 4

    def path(self) -> Path:
        return Path(self.model_path) if self.model_path else default_model_path()

    def load(self) -> OnnxDetector:
        path = self.path()
        if not path.is_file():
            raise dg.Failure(f"no detector model at {path}: run `dalek train-detector` or set "
                             "the detector resource's model_path to a YOLOv5 ONNX export")
        return OnnxDetector(path, conf_threshold=self.conf_threshold,
                            iou_threshold=self.iou_threshold, batch_size=self.batch_size)


@dg.multi_asset(
    specs=[
        dg.AssetSpec("detections", deps=[video_segments], kinds={"parquet", "onnx"},
                     description="One row per detection: frame, time, box, score, class, "
                                 "treeline-masked and FFC flags."),
        dg.AssetSpec("detection_segments", deps=[video_segments], kinds={"parquet"},
                     description="Per segment: frames read, FFC frames, decode errors."),
    ],
    partitions_def=camera_day_partitions,
    group_name="reconstruction",
    code_version="1",
)
def detections(context: dg.AssetExecutionContext, site: SiteResource, archive: ArchiveResource,
               warehouse: WarehouseResource, detector: DetectorResource):
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    model = detector.load()
    cameras = site_cameras(cfg)
    det_results, seg_results, figures = [], [], []
    stats = {"frames_read": 0, "ffc_frames": 0, "decode_errors": 0}
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        segments = wh.read_partition("video_segments", partition)
        det, summary = detect_camera_day(segments, archive.path, model, cameras[camera].mask,
                                         camera, day, detector.path().name)
        for k in stats:
            stats[k] += int(summary[k].sum())
        for row in summary[summary["error"] != ""].itertuples():
            context.log.warning(f"camera {camera} {day}: {row.segment}: {row.error}")
        det_results.append(wh.write_partition("detections", det, partition, lin))
        seg_results.append(wh.write_partition("detection_segments", summary, partition, lin))
        figures.append(markdown_image(
            detection_figure(det, cfg.timezone, title=f"camera {camera}, {day}"),
            f"detections camera {camera} {day}"))
    det_mr = materialize_result(det_results, lin.code_version,
                                plots=dg.MetadataValue.md("\n\n".join(figures)), **stats)
    seg_mr = materialize_result(seg_results, lin.code_version, **stats)
    yield dg.MaterializeResult(asset_key="detections", metadata=det_mr.metadata,
                               data_version=det_mr.data_version)
    yield dg.MaterializeResult(asset_key="detection_segments", metadata=seg_mr.metadata,
                               data_version=seg_mr.data_version)
