"""The weekly extrinsic refit (paper, "Monitoring Camera Orientation Changes").

``extrinsic_refit`` (camera x week, Monday to Sunday local): the week's detections of a camera
and the site's ADS-B states, matched and fitted by :func:`dalek_assets.calibration.refit.
refit_orientation` starting from the calibration in force on the week's Monday; one row per
camera-week (an orientation, or why there is none, e.g. "not enough aircraft") and the pairs it
used (``extrinsic_refit_pairs``, the refit's provenance). The asset check ``orientation_alarm``
fails when any camera-frame angle moved more than the threshold (1 deg, the paper's) from the
calibration in force, naming the camera, week and angle. Nothing is adopted here: adopting a
refit is ``dalek calibration adopt CAMERA WEEK``, a recorded row of ``calibrations``.

A camera-week reads its seven camera-days of ``detections`` (a ``MultiPartitionMapping``:
same camera, the days inside the week) and follows ``adsb_projections`` (the ADS-B records
through the calibration in force); the world positions come from the days' ``adsb_states``.
"""

import json
import warnings
from datetime import date, datetime, time, timedelta

import dagster as dg
import pandas as pd

from dalek_assets.calibration.plots import euler_orientation_figure
from dalek_assets.calibration.refit import orientation_alarm, refit_orientation
from dalek_assets.calibration.registry import CalibrationRegistry
from dalek_assets.defs.checks import RunChecks, partition_check_specs
from dalek_assets.defs.metadata import PartitionWrites, lineage
from dalek_assets.defs.partitions import camera_week_partitions, days_of, split_camera_week
from dalek_assets.defs.resources import RefitResource, SiteResource, WarehouseResource
from dalek_assets.reconstruction.detection_plots import markdown_image
from dalek_assets.warehouse.calibration_validation import (
    extrinsic_refit_pairs_problems,
    extrinsic_refit_problems,
)
from dalek_assets.warehouse.tables import EXTRINSIC_REFIT, EXTRINSIC_REFIT_PAIRS

__all__ = ["extrinsic_refit"]

#: Same camera, the seven local days of the week.
WEEK_OF_DAYS = days_of("week")

ALARM_CHECK = "orientation_alarm"
#: Partitioned (Dagster "preview"), so the UI keeps each camera-week's result: a failed week is
#: not overwritten by the next camera's passing run.
with warnings.catch_warnings():
    warnings.simplefilter("ignore", dg.PreviewWarning)
    ALARM_SPEC = dg.AssetCheckSpec(
        ALARM_CHECK, asset="extrinsic_refit", blocking=False,
        partitions_def=camera_week_partitions,
        description="No camera-frame angle (pitch, yaw, roll) of the refit moved more than the "
                    "threshold (1 deg) from the calibration in force.")


def week_days(week: date) -> list[date]:
    return [week + timedelta(days=i) for i in range(7)]


def _read_days(wh, table: str, partitions: list[dict]) -> tuple[pd.DataFrame, list[dict]]:
    """The partitions that exist, concatenated, and the ones that do not."""
    frames, missing = [], []
    for p in partitions:
        try:
            frames.append(wh.read_partition(table, p))
        except FileNotFoundError:
            missing.append(p)
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()), missing


def _week_bounds(cfg, week: date) -> tuple[datetime, datetime]:
    start = datetime.combine(week, time(0), tzinfo=cfg.tz)
    return start, datetime.combine(week + timedelta(days=7), time(0), tzinfo=cfg.tz)


def _inputs(wh, camera: int, days: list[date]) -> dict[str, str]:
    out = {}
    for d in days:
        for table, part in (("detections", {"camera": camera, "day": d}),
                            ("adsb_states", {"day": d})):
            info = wh.partition_info(table, part)
            if info:
                out[f"{table}/{d.isoformat()}"] = info["data_version"]
    return out


def refit_history(wh) -> pd.DataFrame:
    """Every stored refit (all cameras, all weeks), for the figure."""
    rows = [wh.read_partition("extrinsic_refit", p) for p in wh.partitions("extrinsic_refit")]
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()


@dg.multi_asset(
    specs=[
        dg.AssetSpec("extrinsic_refit", kinds={"parquet"}, group_name="calibration",
                     deps=[dg.AssetDep("detections", partition_mapping=WEEK_OF_DAYS),
                           dg.AssetDep("adsb_projections", partition_mapping=WEEK_OF_DAYS)],
                     description="The week's camera orientation from ADS-B aircraft: camera-"
                                 "frame angles of the change from the calibration in force, "
                                 "inverse-Hessian errors, aircraft and point counts, residual "
                                 "RMS (fig:euler_orientation in the metadata)."),
        dg.AssetSpec("extrinsic_refit_pairs", kinds={"parquet"}, group_name="calibration",
                     deps=[dg.AssetDep("detections", partition_mapping=WEEK_OF_DAYS)],
                     description="The (detection, ADS-B position) pairs each refit used."),
    ],
    check_specs=[*partition_check_specs("extrinsic_refit", "extrinsic_refit_pairs"),
                 ALARM_SPEC],
    partitions_def=camera_week_partitions,
)
def extrinsic_refit(context: dg.AssetExecutionContext, site: SiteResource,
                    warehouse: WarehouseResource, refit: RefitResource):
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    registry = CalibrationRegistry(wh, cfg)
    config = refit.config()
    fit_writes = PartitionWrites(context, "extrinsic_refit", lin.code_version)
    pair_writes = PartitionWrites(context, "extrinsic_refit_pairs", lin.code_version)
    fit_checks, pair_checks = RunChecks("extrinsic_refit"), RunChecks("extrinsic_refit_pairs")
    alarms, statuses = [], {}
    for key in context.partition_keys:
        camera, week = split_camera_week(key)
        partition = {"camera": camera, "week": week}
        days = week_days(week)
        det, no_det = _read_days(wh, "detections", [{"camera": camera, "day": d} for d in days])
        states, no_states = _read_days(wh, "adsb_states", [{"day": d} for d in days])
        for what, missing in (("detections", no_det), ("adsb_states", no_states)):
            if missing:
                context.log.warning(f"camera {camera} week {week}: no {what} for "
                                    f"{', '.join(str(p['day']) for p in missing)}")
        # the reference is the calibration in force at the end of the week: what the next
        # projections use, and after an adoption from a change day inside the week, that one
        model, label = registry.camera_model(camera, days[-1])
        reference = registry.in_force(camera, "extrinsic", days[-1])
        result = refit_orientation(states, det, model, config, timezone=cfg.timezone)
        moved = orientation_alarm(result, refit.alarm_threshold_deg)
        row = {**result.to_row(),
               "days": json.dumps([d.isoformat() for d in days
                                   if {"camera": camera, "day": d} not in no_det]),
               "calibration": label, "reference_version": reference.version,
               "alarm": bool(moved),
               "alarm_angles": ", ".join(f"{a} {v:+.2f} deg" for a, v in moved),
               "threshold_deg": refit.alarm_threshold_deg,
               "source": wh.source_of("extrinsic_refit_pairs", partition)}
        statuses[str(key)] = row["status"]
        if moved:
            alarms.append({"camera": camera, "week": week.isoformat(),
                           "angles": row["alarm_angles"], "calibration": label})
        context.log.info(f"camera {camera} week {week}: {row['status']}"
                         + (f" ({result.message})" if result.message else ""))
        inputs = {**_inputs(wh, camera, days), "calibration": label}
        fit = pd.DataFrame([row])[list(EXTRINSIC_REFIT.names)]
        fit_writes.add(key, wh.write_partition("extrinsic_refit", fit, partition, lin,
                                               inputs=inputs),
                       status=row["status"], n_aircraft=int(row["n_aircraft"]))
        pairs = result.pairs[list(EXTRINSIC_REFIT_PAIRS.names)]
        pair_writes.add(key, wh.write_partition("extrinsic_refit_pairs", pairs, partition, lin,
                                                inputs=inputs))
        fit_checks.add(wh, key, partition, extrinsic_refit_problems, refit.alarm_threshold_deg)
        cam = cfg.camera(camera)
        pair_checks.add(wh, key, partition, extrinsic_refit_pairs_problems,
                        det["detection_id"] if len(det) else [], *_week_bounds(cfg, week),
                        cam.width, cam.height, config.dist_px, config.max_range_m)
    alarm = dg.AssetCheckResult(
        asset_key="extrinsic_refit", check_name=ALARM_CHECK, passed=not alarms,
        severity=dg.AssetCheckSeverity.ERROR,
        description=("; ".join(f"camera {a['camera']} week {a['week']}: {a['angles']}"
                               for a in alarms) + f" (threshold {refit.alarm_threshold_deg:g} "
                     "deg; adopt with `dalek calibration adopt CAMERA WEEK`)") if alarms
        else None,
        metadata={"alarms": dg.MetadataValue.json(alarms),
                  "threshold_deg": refit.alarm_threshold_deg,
                  "partitions_checked": len(context.partition_keys)},
    )
    history = refit_history(wh)
    figure = euler_orientation_figure(history) if len(history) else None
    plots = {"fig_euler_orientation": dg.MetadataValue.md(markdown_image(
        figure, "fig:euler_orientation"))} if figure else {}
    counts = pd.Series(list(statuses.values())).value_counts().to_dict()
    yield fit_writes.result([*fit_checks.results(), alarm],
                            statuses=dg.MetadataValue.json(counts), **plots)
    yield pair_writes.result(pair_checks.results())
