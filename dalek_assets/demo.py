"""``dalek demo``: simulate a small archive and materialize every asset for it.

The runs go into the project's own Dagster instance (``dagster.yaml`` in the repository root), so
a ``dagster dev`` started afterwards in the same folder shows the materialized partitions, and
into the default warehouse, so ``dalek sql`` can query them at once.
"""

from __future__ import annotations

import os
import shlex
import sys
import time
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import dagster as dg

from dalek_assets.defs.partitions import (
    camera_day_key,
    camera_day_partitions,
    camera_month_key,
    camera_month_partitions,
    camera_week_key,
    camera_week_partitions,
    census_camera_partitions,
    day_partitions,
)
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.instance import project_instance
from dalek_assets.paths import default_warehouse, project_root
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.textfmt import format_table
from dalek_assets.warehouse.store import Warehouse

# Bad files are reported in the tables printed below; keep Dagster's console to errors.
QUIET = {"loggers": {"console": {"config": {"log_level": "ERROR"}}}}


def _command(name: str, base: Path | None = None) -> str:
    """How to call one of this environment's commands from a fresh shell: the venv's own path
    when that venv is not on the PATH (a fresh shell has not activated it)."""
    exe = Path(sys.executable).parent / name
    on_path = os.environ.get("PATH", "").split(os.pathsep)
    if not exe.exists() or str(exe.parent) in on_path:
        return name
    try:
        return str(exe.relative_to(base or Path.cwd()))
    except ValueError:
        return str(exe)


def materialize_archive(defs: dg.Definitions, cameras, days, instance: dg.DagsterInstance,
                        **kwargs) -> Iterator[tuple[str, dg.ExecuteInProcessResult, float]]:
    """Materialize every asset of ``defs`` for ``cameras`` x ``days``, one run per partition,
    in dependency order: each day's site-wide assets (the camera-days' ADS-B projections read
    them), then every camera-day, each camera-week's extrinsic refit, each camera-month's census,
    then the archive-wide ones (ADS-B acceptance, census models, outlier limit). Yields (what,
    result, seconds); ``kwargs`` go to ``dg.materialize`` (run_config, tags, raise_on_error ...).
    """
    assets = [*defs.assets, *defs.asset_checks]

    def of(partitions_def):
        return dg.AssetSelection.assets(
            *[a for a in defs.assets if a.is_executable  # not the external `review`
              and a.partitions_def == partitions_def])

    runs = [(f"day {d} (ADS-B, weather)", of(day_partitions), d.isoformat()) for d in days]
    runs += [(f"camera-day {camera_day_key(c, d)}", of(camera_day_partitions),
              str(camera_day_key(c, d))) for c in cameras for d in days]
    weeks = sorted({d - timedelta(days=d.weekday()) for d in days})
    runs += [(f"camera-week {camera_week_key(c, w)} (extrinsic refit)", of(camera_week_partitions),
              str(camera_week_key(c, w))) for c in cameras for w in weeks]
    months = sorted({d.replace(day=1) for d in days})
    census_cameras = [c for c in cameras
                      if str(c) in census_camera_partitions.get_partition_keys()]
    runs += [(f"camera-month {camera_month_key(c, m)} (census)", of(camera_month_partitions),
              str(camera_month_key(c, m))) for c in census_cameras for m in months]
    runs.append(("the archive-wide ADS-B acceptance, census models and outlier limit", of(None),
                 None))
    for label, selection, key in runs:
        t = time.monotonic()
        result = dg.materialize(assets, selection=selection, partition_key=key,
                                instance=instance, resources=defs.resources, **kwargs)
        yield label, result, time.monotonic() - t


def run_demo(seed: int, archive: Path, warehouse: Path) -> int:
    from dalek_assets.definitions import build_definitions

    t0 = time.monotonic()
    archive = archive.resolve()
    remote = not Warehouse(warehouse).is_local  # an s3:// warehouse: no folder to resolve
    warehouse = Warehouse(warehouse).root if remote else warehouse.resolve()
    manifest = simulate_archive(archive, "demo", seed=seed, overwrite=True)
    print(manifest.summary())
    print(f"simulated in {time.monotonic() - t0:.1f} s\n")

    resources = {**default_resources(), "archive": ArchiveResource(root=str(archive)),
                 "warehouse": WarehouseResource(root=str(warehouse))}
    defs = build_definitions(resources)
    with project_instance() as instance:
        for label, result, seconds in materialize_archive(
                defs, manifest.cameras, manifest.days, instance, run_config=QUIET,
                tags={"dalek/source": "demo"}):
            print(f"materialized {label}: run {result.run_id[:8]} ({seconds:.1f} s)")

    wh = Warehouse(warehouse)
    print()
    for sql in (
        "select status, count(*) as segments from video_segments group by status order by status",
        "select camera, day, segments_ok, segments_bad, round(recorded_s) as recorded_s, "
        "round(expected_s) as expected_s, round(efficiency, 4) as efficiency "
        "from recording_efficiency order by camera, day",
        "select camera, day, count(*) filter (where not masked) as detections, "
        "count(*) filter (where masked) as masked, round(avg(score), 3) as mean_score "
        "from detections group by all order by all",
        "select camera, day, count(*) as trajectories, round(avg(points), 1) as mean_points, "
        "round(avg(mean_speed_deg_s), 3) as mean_speed_deg_s from trajectories "
        "group by all order by all",
        "select quantity, k, n, round(value, 3) as value, round(cp_lo, 3) as cp68_lo, "
        "round(cp_hi, 3) as cp68_hi from acceptance_efficiency order by all",
        "select camera, week, status, n_aircraft, n_points, round(yaw_deg, 3) as yaw_deg, "
        "round(yaw_err_deg, 3) as yaw_err_deg, alarm from extrinsic_refit order by all",
        "select lo as km_from, hi as km_to, in_range, viewable, recorded, detected, "
        "round(acceptance, 3) as acceptance, round(efficiency, 3) as efficiency "
        "from acceptance_binned where variable = 'slant_range_km' and in_range > 0 "
        "order by lo",
        "select camera, month, count(*) as trajectories, count(*) filter (where included) "
        "as included, round(median(value) filter (where included), 3) as median_sinuosity, "
        "round(max(value) filter (where included), 3) as max_sinuosity "
        "from trajectory_census group by all order by all",
        "select model, round(bandwidth, 4) as bandwidth, round(log_likelihood, 2) as "
        "log_likelihood_test, n_train, n_test, best from census_density "
        "order by log_likelihood desc",
        "select band, trajectories, round(fraction, 3) as fraction from census_bands order by lo",
        "select count(*) as flagged, round(any_value(threshold), 4) as threshold "
        "from flagged_trajectories",
        "select name, round(value, 3) as value, round(uncertainty, 3) as uncertainty "
        "from outlier_limit where name in ('N^obs', 'N_flag', 'N_s^obs', 'N_b', 'N_s', "
        "'observed limit CLs+b', 'expected limit CLs+b', 'observed limit CLs')",
    ):
        print(sql)
        print(format_table(*wh.query(sql)))
        print()
    print(f"The demo samples {manifest.params['segments_per_hour']} x "
          f"{manifest.params['segment_seconds']} s per sampled hour, so its recording "
          "efficiencies and its ADS-B acceptance are small by design; a real archive records "
          "whole schedule windows. Aircraft are counted once per day (icao24, day).\n")
    from dalek_assets.census.review import export_review

    review_dir = (archive if remote else warehouse).parent / "review"
    exported = export_review(wh, review_dir)
    print(f"review queue: {exported.rows} flagged trajectories ({exported.prefilled} pre-filled "
          f"as airplanes from ADS-B matches) -> {exported.csv_path} and "
          f"{len(exported.images)} daily summary images in {review_dir}\n")
    catalogue = "views per query, no catalogue file" if remote else \
        f"DuckDB catalogue {wh.db_path.name}"
    print(f"archive:   {archive}\nwarehouse: {warehouse} ({catalogue})")
    print(f"done in {time.monotonic() - t0:.1f} s\n")
    dalek, dagster = _command("dalek"), _command("dagster", project_root())
    where = "" if not remote and warehouse == default_warehouse().resolve() \
        else f" --warehouse {shlex.quote(str(warehouse))}"
    print("Next (copy as printed; or `source .venv/bin/activate` first to use the bare names):")
    print(f"  {dalek} sql \"select * from video_segments where status <> 'ok'\"{where}")
    print(f"  {dalek} report adsb --out adsb-report{where}   # fig:adsb_eff ... as PNG + CSV")
    print(f"  {dalek} review import {shlex.quote(str(review_dir / 'review.csv'))} --reviewer NAME"
          f"{where}   # after filling in categories")
    print(f"  {dalek} limits{where}   # the outlier limit; `{dalek} limits --paper` for the "
          "paper's")
    if not remote:
        print(f"  any DuckDB client, read-only: {wh.db_path}")
    print(f"  cd {shlex.quote(str(project_root()))} && {dagster} dev    # then open "
          "http://localhost:3000 and backfill from Assets > Materialize")
    return 0
