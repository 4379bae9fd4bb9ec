"""Ingest assets (camera x day): the segment catalogue and the recording efficiency."""


import dagster as dg

from dalek_assets.defs.metadata import lineage, materialize_result
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.ingest.catalog import catalog_segments
from dalek_assets.ingest.efficiency import recording_efficiency as efficiency_of


@dg.asset(
    partitions_def=camera_day_partitions,
    group_name="ingest",
    code_version="1",
    kinds={"parquet", "duckdb"},
)
def video_segments(
    context: dg.AssetExecutionContext,
    site: SiteResource,
    archive: ArchiveResource,
    warehouse: WarehouseResource,
) -> dg.MaterializeResult:
    """One row per segment file of a camera-day: checksum, times, frames, codec and a status.

    A bad file (empty, truncated, corrupt, wrong resolution, badly named) is a row with a
    non-ok status and a reason; it never fails the partition.
    """
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    results, statuses = [], {}
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        df = catalog_segments(cfg, archive.path, camera, day)
        for status, n in df["status"].value_counts().items():
            statuses[status] = statuses.get(status, 0) + int(n)
        bad = df[df["status"] != "ok"]
        for row in bad.itertuples():
            context.log.warning(f"camera {camera} {day}: {row.file_name}: {row.status}: "
                                f"{row.reason}")
        partition = {"camera": camera, "day": day}
        results.append(wh.write_partition("video_segments", df, partition, lin))
    return materialize_result(
        results, lin.code_version, segments_by_status=dg.MetadataValue.json(statuses)
    )


@dg.asset(
    partitions_def=camera_day_partitions,
    deps=[video_segments],
    group_name="ingest",
    code_version="1",
    kinds={"parquet", "duckdb"},
)
def recording_efficiency(
    context: dg.AssetExecutionContext, site: SiteResource, warehouse: WarehouseResource
) -> dg.MaterializeResult:
    """Recorded duration / duration expected from the sunshade schedule (fig:dalek_filecount)."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    results, efficiencies = [], []
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        segments = wh.read_partition("video_segments", partition)
        source = str(wh.partition_path("video_segments", partition))
        df = efficiency_of(segments, cfg, camera, day, source=source)
        efficiencies.append(float(df["efficiency"].iloc[0]))
        results.append(wh.write_partition("recording_efficiency", df, partition, lin))
    return materialize_result(
        results, lin.code_version, efficiency=efficiencies[0] if len(efficiencies) == 1 else None
    )
