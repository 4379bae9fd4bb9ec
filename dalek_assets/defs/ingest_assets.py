"""Ingest assets (camera x day): the segment catalogue and the recording efficiency."""

import dagster as dg

from dalek_assets.defs.automation import CHUNKED, FOLLOW_UPSTREAM
from dalek_assets.defs.checks import RunChecks, partition_check_specs
from dalek_assets.defs.metadata import PartitionWrites, input_versions, lineage
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.ingest.catalog import catalog_segments, day_status
from dalek_assets.ingest.efficiency import recording_efficiency as efficiency_of
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.warehouse.validation import (
    recording_efficiency_problems,
    video_segments_problems,
)


@dg.asset(
    partitions_def=camera_day_partitions,
    group_name="ingest",
    kinds={"parquet", "duckdb"},
    check_specs=partition_check_specs("video_segments"),
    backfill_policy=CHUNKED,
)
def video_segments(
    context: dg.AssetExecutionContext,
    site: SiteResource,
    archive: ArchiveResource,
    warehouse: WarehouseResource,
):
    """One row per segment file of a camera-day: checksum, times, frames, codec and a status.

    A bad file (empty, truncated, corrupt, wrong resolution, badly named) is a row with a
    non-ok status and a reason; it never fails the partition. A camera-day without a folder is
    an empty partition whose metadata and log say so (``day_status``).
    """
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    writes = PartitionWrites(context, "video_segments", lin.code_version)
    checks = RunChecks("video_segments")
    statuses, days = {}, {}
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        df = catalog_segments(cfg, archive.location, camera, day)
        status, reason = day_status(cfg, archive.location, camera, day, df)
        days[key] = status
        if status != "recorded":
            context.log.warning(f"camera {camera} {day}: {status}: {reason}")
        for s, n in df["status"].value_counts().items():
            statuses[s] = statuses.get(s, 0) + int(n)
        for row in df[df["status"] != "ok"].itertuples():
            context.log.warning(f"camera {camera} {day}: {row.file_name}: {row.status}: "
                                f"{row.reason}")
        partition = {"camera": camera, "day": day}
        result = wh.write_partition("video_segments", df, partition, lin)
        writes.add(key, result, day_status=status, day_status_reason=reason)
        cam = cfg.camera(camera)
        checks.add(wh, key, partition, video_segments_problems, cam.width, cam.height,
                   *local_day_bounds(day, cfg.tz))
    extra = {"segments_by_status": dg.MetadataValue.json(statuses)}
    if len(days) == 1:
        extra["day_status"] = next(iter(days.values()))
    else:
        extra["days_by_status"] = dg.MetadataValue.json(
            {s: sum(v == s for v in days.values()) for s in sorted(set(days.values()))})
    return writes.result(checks.results(), **extra)


@dg.asset(
    partitions_def=camera_day_partitions,
    deps=[video_segments],
    group_name="ingest",
    kinds={"parquet", "duckdb"},
    check_specs=partition_check_specs("recording_efficiency"),
    backfill_policy=CHUNKED,
    automation_condition=FOLLOW_UPSTREAM,
)
def recording_efficiency(
    context: dg.AssetExecutionContext, site: SiteResource, archive: ArchiveResource,
    warehouse: WarehouseResource,
):
    """Recorded duration / duration expected from the sunshade schedule (fig:dalek_filecount),
    with the day's status: a camera down all day reads 0 and says why."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    writes = PartitionWrites(context, "recording_efficiency", lin.code_version)
    checks = RunChecks("recording_efficiency")
    efficiencies = []
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        segments = wh.read_partition("video_segments", partition)
        status = day_status(cfg, archive.location, camera, day, segments)
        df = efficiency_of(segments, cfg, camera, day,
                           source=wh.source_of("video_segments", partition), status=status)
        efficiencies.append(float(df["efficiency"].iloc[0]))
        result = wh.write_partition("recording_efficiency", df, partition, lin,
                                    inputs=input_versions(wh, partition, "recording_efficiency"))
        writes.add(key, result, efficiency=efficiencies[-1], day_status=status[0])
        checks.add(wh, key, partition, recording_efficiency_problems)
    extra = {"efficiency": efficiencies[0]} if len(efficiencies) == 1 else {}
    return writes.result(checks.results(), **extra)

