"""Tracking assets (camera x day): SORT track points over the day's detections, and one row per
reconstructed trajectory."""

import dagster as dg

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.defs.metadata import lineage, materialize_result
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day
from dalek_assets.defs.resources import SiteResource, WarehouseResource
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.reconstruction.sort import SortParams
from dalek_assets.reconstruction.tracking import track_camera_day
from dalek_assets.reconstruction.trajectories import summarize_tracks


class TrackerResource(dg.ConfigurableResource):
    """SORT parameters; defaults are the paper's (max_age 100, min_hits 3, IoU 0.3, scale 4)."""

    max_age: int = 100
    min_hits: int = 3
    iou_threshold: float = 0.3
    scale_factor: float = 4.0

    def params(self) -> SortParams:
        return SortParams(self.max_age, self.min_hits, self.iou_threshold, self.scale_factor)


@dg.asset(
    deps=[dg.AssetKey("detections"), dg.AssetKey("video_segments")],
    partitions_def=camera_day_partitions,
    group_name="reconstruction",
    code_version="1",
    kinds={"parquet"},
)
def tracks(context: dg.AssetExecutionContext, site: SiteResource, warehouse: WarehouseResource,
           tracker: TrackerResource) -> dg.MaterializeResult:
    """A row per track point: track id (unique in the warehouse), frame on the camera-day clock,
    time, box and the detection it came from. Treeline-masked detections are not tracked."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    results = []
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        segs = wh.read_partition("video_segments", partition)
        segs = segs[segs["status"] == "ok"]
        det = wh.read_partition("detections", partition)
        det = det[~det["masked"]]
        points = track_camera_day(det, segs, camera, day, local_day_bounds(day, cfg.tz)[0],
                                  cfg.archive.fps, tracker.params())
        points["source"] = str(wh.partition_path("detections", partition))
        results.append(wh.write_partition("tracks", points, partition, lin))
    return materialize_result(results, lin.code_version)


@dg.asset(
    deps=[tracks],
    partitions_def=camera_day_partitions,
    group_name="reconstruction",
    code_version="1",
    kinds={"parquet"},
)
def trajectories(context: dg.AssetExecutionContext, site: SiteResource,
                 warehouse: WarehouseResource) -> dg.MaterializeResult:
    """A row per track: points, start/end, duration, path length, start-to-end distance, mean
    apparent speed (px/s and deg/s through the camera model), mean box area (px^2 and deg^2)."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    models = site_cameras(cfg)
    results = []
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        summary = summarize_tracks(wh.read_partition("tracks", partition), models[camera])
        summary["source"] = str(wh.partition_path("tracks", partition))
        results.append(wh.write_partition("trajectories", summary, partition, lin))
    return materialize_result(results, lin.code_version)



