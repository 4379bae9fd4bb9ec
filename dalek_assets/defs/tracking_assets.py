"""Tracking assets (camera x day): SORT track points over the day's detections, and one row per
reconstructed trajectory."""

import dagster as dg

from dalek_assets.calibration.registry import CalibrationRegistry
from dalek_assets.defs.automation import FOLLOW_UPSTREAM, PER_CAMERA_DAY
from dalek_assets.defs.checks import RunChecks, partition_check_specs
from dalek_assets.defs.metadata import PartitionWrites, input_versions, lineage
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day
from dalek_assets.defs.resources import SiteResource, TrackerResource, WarehouseResource
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.reconstruction.tracking import track_camera_day
from dalek_assets.reconstruction.trajectories import summarize_tracks
from dalek_assets.warehouse.validation import tracks_problems, trajectories_problems

__all__ = ["TrackerResource", "tracks", "trajectories"]


@dg.asset(
    deps=[dg.AssetKey("detections"), dg.AssetKey("video_segments")],
    partitions_def=camera_day_partitions,
    group_name="reconstruction",
    kinds={"parquet"},
    check_specs=partition_check_specs("tracks"),
    backfill_policy=PER_CAMERA_DAY,
    automation_condition=FOLLOW_UPSTREAM,
)
def tracks(context: dg.AssetExecutionContext, site: SiteResource, warehouse: WarehouseResource,
           tracker: TrackerResource):
    """A row per track point: track id (unique in the warehouse), frame on the camera-day clock,
    time, box and the detection it came from. Every detection is tracked, treeline-masked ones
    too (the point keeps `masked`; the paper masks after tracking); FFC-frame ones are not."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    writes = PartitionWrites(context, "tracks", lin.code_version)
    checks = RunChecks("tracks")
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        segs = wh.read_partition("video_segments", partition)
        segs = segs[segs["status"] == "ok"]
        det = wh.read_partition("detections", partition)
        all_ids = det["detection_id"]
        points = track_camera_day(det, segs, camera, day, local_day_bounds(day, cfg.tz)[0],
                                  cfg.archive.fps, tracker.params())
        points["source"] = wh.source_of("detections", partition)
        writes.add(key, wh.write_partition(
            "tracks", points, partition, lin,
            inputs=input_versions(wh, partition, "tracks")))
        cam = cfg.camera(camera)
        checks.add(wh, key, partition, tracks_problems, camera, day, cam.width, cam.height,
                   *local_day_bounds(day, cfg.tz), detection_ids=all_ids)
    return writes.result(checks.results())


@dg.asset(
    deps=[tracks],
    partitions_def=camera_day_partitions,
    group_name="reconstruction",
    kinds={"parquet"},
    check_specs=partition_check_specs("trajectories"),
    backfill_policy=PER_CAMERA_DAY,
    automation_condition=FOLLOW_UPSTREAM,
)
def trajectories(context: dg.AssetExecutionContext, site: SiteResource,
                 warehouse: WarehouseResource):
    """A row per track: points and sky points (outside the treeline mask), start/end,
    duration, path length and start-to-end distance over all points and over the sky points
    (px and deg), mean apparent speed (px/s and deg/s through the camera model), mean box area
    (px^2 and deg^2); degrees through the calibration in force that day (``calibration``)."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    registry = CalibrationRegistry(wh, cfg)
    writes = PartitionWrites(context, "trajectories", lin.code_version)
    checks = RunChecks("trajectories")
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        points = wh.read_partition("tracks", partition)
        model, calibration = registry.camera_model(camera, day)
        summary = summarize_tracks(points, model)
        summary["calibration"] = calibration
        summary["source"] = wh.source_of("tracks", partition)
        inputs = {**input_versions(wh, partition, "trajectories"), "calibration": calibration}
        writes.add(key, wh.write_partition("trajectories", summary, partition, lin,
                                           inputs=inputs), calibration=calibration)
        checks.add(wh, key, partition, trajectories_problems, points["track_id"].unique())
    return writes.result(checks.results())
