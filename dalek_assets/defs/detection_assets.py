"""Detection assets (camera x day): YOLO-style detections of every readable segment, and a
per-segment summary (frames read, FFC frames, decode errors, the model and its sha256)."""

import dagster as dg

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.defs.automation import DETECTOR_POOL, FOLLOW_UPSTREAM, PER_CAMERA_DAY
from dalek_assets.defs.checks import RunChecks, partition_check_specs
from dalek_assets.defs.ingest_assets import video_segments
from dalek_assets.defs.metadata import PartitionWrites, input_versions, lineage
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day
from dalek_assets.defs.resources import (
    ArchiveResource,
    DetectorResource,
    SiteResource,
    WarehouseResource,
)
from dalek_assets.defs.versions import file_sha256
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.reconstruction.camera_day_detections import detect_camera_day
from dalek_assets.reconstruction.detection_plots import detection_figure, markdown_image
from dalek_assets.warehouse.validation import detection_segments_problems, detections_problems

__all__ = ["DetectorResource", "detections"]


@dg.multi_asset(
    specs=[
        dg.AssetSpec("detections", deps=[video_segments], kinds={"parquet", "onnx"},
                     automation_condition=FOLLOW_UPSTREAM,
                     description="One row per detection: frame, time, box, score, class, "
                                 "treeline-masked and FFC flags."),
        dg.AssetSpec("detection_segments", deps=[video_segments], kinds={"parquet"},
                     automation_condition=FOLLOW_UPSTREAM,
                     description="Per segment: frames read, FFC frames, decode errors, the "
                                 "model file and its sha256."),
    ],
    check_specs=partition_check_specs("detections", "detection_segments"),
    partitions_def=camera_day_partitions,
    group_name="reconstruction",
    backfill_policy=PER_CAMERA_DAY,
    pool=DETECTOR_POOL,
)
def detections(context: dg.AssetExecutionContext, site: SiteResource, archive: ArchiveResource,
               warehouse: WarehouseResource, detector: DetectorResource):
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    det_writes = PartitionWrites(context, "detections", lin.code_version)
    seg_writes = PartitionWrites(context, "detection_segments", lin.code_version)
    model, model_path = detector.load(), detector.path()
    model_sha = file_sha256(model_path)
    cameras = site_cameras(cfg)
    det_checks, seg_checks = RunChecks("detections"), RunChecks("detection_segments")
    figures = []
    stats = {"frames_read": 0, "ffc_frames": 0, "decode_errors": 0}
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        segments = wh.read_partition("video_segments", partition)
        det, summary = detect_camera_day(segments, archive.location, model, cameras[camera].mask,
                                         camera, day, model_path.name, model_sha)
        for k in stats:
            stats[k] += int(summary[k].sum())
        for row in summary[summary["error"] != ""].itertuples():
            context.log.warning(f"camera {camera} {day}: {row.segment}: {row.error}")
        inputs = input_versions(wh, partition, "detections")
        det_writes.add(key, wh.write_partition("detections", det, partition, lin, inputs=inputs))
        seg_writes.add(key, wh.write_partition("detection_segments", summary, partition, lin,
                                               inputs=inputs))
        cam = cfg.camera(camera)
        ok = segments.loc[segments["status"] == "ok", "file_name"]
        det_checks.add(wh, key, partition, detections_problems, camera, day, cam.width,
                       cam.height, *local_day_bounds(day, cfg.tz), segments=ok)
        seg_checks.add(wh, key, partition, detection_segments_problems, model_sha)
        figures.append(markdown_image(
            detection_figure(det, cfg.timezone, title=f"camera {camera}, {day}"),
            f"detections camera {camera} {day}"))
    model_meta = {"model": model_path.name, "model_sha256": model_sha,
                  "providers": ", ".join(model.providers)}
    yield det_writes.result(det_checks.results(), **stats, **model_meta,
                            plots=dg.MetadataValue.md("\n\n".join(figures)))
    yield seg_writes.result(seg_checks.results(), **stats, **model_meta)
