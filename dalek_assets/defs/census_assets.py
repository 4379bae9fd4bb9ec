"""The census and its limit (paper, "Unimodal Aerial Census").

* ``trajectory_census`` (camera 1-7 x local month): every trajectory of the month's
  ``tracks``, filtered (>= 4 points, treeline points removed), spline-smoothed, with its outlier
  metric (sinuosity by default): :func:`dalek_assets.census.census.census_trajectories`.
* ``census_density`` / ``census_bands`` / ``flagged_trajectories`` (archive-wide): the density
  models of log(metric) compared on a held-out split (tab:log_likelihood_comparison,
  fig:histogram), the paper's three bands, and the trajectories above the threshold (the review
  queue).
* ``review`` (external): the manual labels, written by ``dalek review import``, not by a run.
* ``outlier_limit`` (archive-wide): the counting experiment and its 95 % CL upper limit.

Why a month: the metric of a trajectory is local to it, so any partition works; the consumers
are archive-wide. A month keeps a five-month backfill at 7 x 5 cheap runs (a spline per
trajectory) instead of 1,491 camera-days of a second each, follows the paper's monthly reporting,
and a late day re-runs one camera-month. The camera dimension lists the hemispherical cameras
only: camera 8 (the zenith camera) is excluded from the census, as in the paper.
"""

from datetime import date

import dagster as dg
import numpy as np
import pandas as pd

from dalek_assets.census.census import census_trajectories
from dalek_assets.census.counts import census_values, flagged, review_progress, warehouse_inputs
from dalek_assets.census.density import compare_models
from dalek_assets.census.density_plots import histogram_png
from dalek_assets.census.limits import compute_limits
from dalek_assets.census.threshold import band_counts, band_labels, census_threshold
from dalek_assets.defs.adsb_assets import _inputs_digest
from dalek_assets.defs.automation import SINGLE_RUN
from dalek_assets.defs.checks import RunChecks, partition_check_specs
from dalek_assets.defs.metadata import PartitionWrites, lineage
from dalek_assets.defs.partitions import camera_month_partitions, days_of, split_camera_month
from dalek_assets.defs.resources import CensusResource, LimitResource, WarehouseResource
from dalek_assets.reconstruction.detection_plots import markdown_image
from dalek_assets.textfmt import format_table
from dalek_assets.warehouse.census_validation import (
    census_bands_problems,
    census_density_problems,
    flagged_trajectories_problems,
    outlier_limit_problems,
    trajectory_census_problems,
)

__all__ = ["census_models", "outlier_limit", "review", "trajectory_census"]

#: Same camera, the local days inside the month.
MONTH_OF_DAYS = days_of("month")


def _month_days(wh, camera: int, month: date) -> list[date]:
    """The camera's materialized ``tracks`` days inside the month."""
    days = []
    for p in wh.partitions("tracks"):
        day = p["day"] if isinstance(p["day"], date) else date.fromisoformat(str(p["day"]))
        if int(p["camera"]) == camera and (day.year, day.month) == (month.year, month.month):
            days.append(day)
    return sorted(days)


@dg.asset(
    deps=[dg.AssetDep("tracks", partition_mapping=MONTH_OF_DAYS)],
    partitions_def=camera_month_partitions,
    group_name="census",
    kinds={"parquet"},
    check_specs=partition_check_specs("trajectory_census"),
    backfill_policy=SINGLE_RUN,
)
def trajectory_census(context: dg.AssetExecutionContext, warehouse: WarehouseResource,
                      census: CensusResource):
    """A row per trajectory of the camera-month: points and sky points, whether the census
    keeps it (>= 4 sky points) and why not, path length and start-to-end distance raw and
    spline-smoothed, and the outlier metric (sinuosity) of the smoothed path."""
    wh, lin, config = warehouse.get(), lineage(context), census.config()
    writes = PartitionWrites(context, "trajectory_census", lin.code_version)
    checks = RunChecks("trajectory_census")
    for key in context.partition_keys:
        camera, month = split_camera_month(key)
        frames, inputs = [], {}
        for day in _month_days(wh, camera, month):
            p = {"camera": camera, "day": day}
            rows = census_trajectories(wh.read_partition("tracks", p), config)
            rows["day"] = day
            rows["source"] = wh.source_of("tracks", p)
            frames.append(rows)
            inputs[f"tracks/{day}"] = (wh.partition_info("tracks", p) or {}).get("data_version")
        month_rows = (pd.concat(frames, ignore_index=True) if frames
                      else census_trajectories(pd.DataFrame(), config).assign(
                          day=pd.Series(dtype=object), source=pd.Series(dtype=object)))
        partition = {"camera": camera, "month": month}
        kept = int(month_rows["included"].sum()) if len(month_rows) else 0
        writes.add(key, wh.write_partition("trajectory_census", month_rows, partition, lin,
                                           inputs=inputs), days=len(frames), included=kept)
        checks.add(wh, key, partition, trajectory_census_problems, camera, month)
    return writes.result(checks.results())


_MODEL_SPECS = {
    "census_density": "Held-out log-likelihood of KDE (Silverman, Scott, 0.1) and Gaussian "
                      "models of log(metric) (tab:log_likelihood_comparison, fig:histogram).",
    "census_bands": "Included trajectories in the paper's sinuosity bands [1.0, 1.2], "
                    "(1.2, 3.0], > 3.0.",
    "flagged_trajectories": "Trajectories above the census threshold (75th percentile or a "
                            "fixed value): the review queue.",
}
_MODEL_PROBLEMS = {
    "census_density": census_density_problems,
    "census_bands": census_bands_problems,
    "flagged_trajectories": flagged_trajectories_problems,
}


@dg.multi_asset(
    specs=[dg.AssetSpec(name, description=text, kinds={"parquet"}, group_name="census",
                        deps=[dg.AssetDep("trajectory_census")])
           for name, text in _MODEL_SPECS.items()],
    check_specs=partition_check_specs(*_MODEL_SPECS),
)
def census_models(context: dg.AssetExecutionContext, warehouse: WarehouseResource,
                  census: CensusResource):
    """Over every materialized camera-month: the density-model comparison, the threshold, the
    bands and the flagged trajectories."""
    wh, lin = warehouse.get(), lineage(context)
    rows = census_values(wh)
    if rows.empty:
        raise dg.Failure("trajectory_census holds no included trajectory: materialize it first")
    values = rows["value"].to_numpy(np.float64)
    try:
        table, fits = compare_models(np.log(values), seed=census.seed,
                                     test_fraction=census.test_fraction,
                                     fixed_bandwidth=census.fixed_bandwidth)
    except ValueError as exc:  # < 4 values, or all equal (e.g. every track straight)
        raise dg.Failure(f"no density-model comparison on {len(values)} included "
                         f"trajectories: {exc}") from exc
    threshold = census_threshold(values, percentile=census.threshold_percentile,
                                 fixed=census.threshold_value or None)
    above = rows[values > threshold]
    flagged = pd.DataFrame({
        "camera": above["camera"].astype(np.int16), "day": above["day"],
        "trajectory_id": above["trajectory_id"], "metric": above["metric"],
        "value": above["value"], "threshold": threshold,
        "band": band_labels(above["value"].to_numpy(np.float64)),
    }).sort_values(["camera", "day", "trajectory_id"]).reset_index(drop=True)
    tables = {"census_density": table, "census_bands": band_counts(values),
              "flagged_trajectories": flagged}
    inputs = _inputs_digest(wh, ("trajectory_census",))
    rule = (f"fixed {census.threshold_value:g}" if census.threshold_value
            else f"{census.threshold_percentile:g}th percentile")
    headline = {"threshold": round(float(threshold), 4), "threshold_rule": rule,
                "n_obs": len(rows), "n_flag": len(flagged),
                "flagged_fraction": round(len(flagged) / len(rows), 4)}
    for name, df in tables.items():
        writes = PartitionWrites(context, name, lin.code_version)
        writes.add(name, wh.write_partition(name, df, {}, lin, inputs=inputs))
        checks = RunChecks(name)
        if name == "flagged_trajectories":
            checks.add(wh, name, {}, _MODEL_PROBLEMS[name], threshold)
        else:
            checks.add(wh, name, {}, _MODEL_PROBLEMS[name])
        extra = dict(headline)
        if name == "census_density":
            shown = table[["model", "bandwidth", "log_likelihood", "n_train", "n_test"]]
            extra |= {"models": dg.MetadataValue.md(
                          "```\n" + format_table(list(shown.columns),
                                                 shown.round(4).values.tolist()) + "\n```"),
                      "fig_histogram": dg.MetadataValue.md(
                          markdown_image(histogram_png(np.log(values), fits), "fig:histogram"))}
        yield writes.result(checks.results(), **extra)


#: The manual labels: an external asset (``dalek review import`` writes the table and records a
#: materialization in the project's instance), so the lineage shows the limit downstream of it.
review = dg.AssetsDefinition(specs=[dg.AssetSpec(
    "review", deps=["flagged_trajectories"], group_name="census", kinds={"parquet"},
    description="Manual review labels of flagged trajectories (leaf, moon, clouds, airplane, "
                "birds, flocks, rotorcraft, ambiguous), with who and when; append-only history. "
                "Written by `dalek review import`, never by a run.")])


@dg.asset(
    deps=["trajectory_census", "flagged_trajectories", review],
    group_name="census",
    kinds={"parquet"},
    check_specs=partition_check_specs("outlier_limit"),
)
def outlier_limit(context: dg.AssetExecutionContext, warehouse: WarehouseResource,
                  limits: LimitResource):
    """The counting experiment over the warehouse (N^obs, N_flag, N_s^obs from the review),
    its propagated uncertainties, the unfolded N_b and N_s, and the upper limits on N_s
    (hepstats, asymptotic, CLs+b and CLs) with fig:brazil."""
    from dalek_assets.census.brazil import brazil_png

    wh, lin = warehouse.get(), lineage(context)
    try:
        inputs = warehouse_inputs(wh, limits)
    except (ValueError, FileNotFoundError) as exc:  # nothing flagged, or no queue yet
        raise dg.Failure(f"no counting experiment: {exc}") from exc
    result = compute_limits(inputs, cl=limits.cl, model=limits.model)
    progress = review_progress(wh, flagged(wh)["trajectory_id"])
    unlabelled = progress["unlabelled"]
    if unlabelled > 0:
        context.log.warning(
            f"{unlabelled} of {progress['flagged']} flagged trajectories have no label yet "
            "(neither a person's nor an ADS-B airplane): they count as not ambiguous, so "
            "N_s^obs and the limit are lower bounds until the review is done")
    rows = result.rows()
    writes = PartitionWrites(context, "outlier_limit", lin.code_version)
    digest = _inputs_digest(wh, ("trajectory_census", "flagged_trajectories", "review"))
    writes.add("outlier_limit", wh.write_partition("outlier_limit", rows, {}, lin, inputs=digest))
    checks = RunChecks("outlier_limit")
    checks.add(wh, "outlier_limit", {}, outlier_limit_problems)
    named = rows.set_index("name")
    shown = {n: round(float(named.loc[n, "value"]), 3) for n in named.index
             if n.startswith("observed limit")}
    return writes.result(
        checks.results(), **shown, review=dg.MetadataValue.json(progress),
        table=dg.MetadataValue.md("```\n" + format_table(
            list(rows.columns), rows.round(4).values.tolist()) + "\n```"),
        fig_brazil=dg.MetadataValue.md(markdown_image(brazil_png(result), "fig:brazil")))


def _stale_result(stale: list, checked: int, what: str) -> dg.AssetCheckResult:
    return dg.AssetCheckResult(
        passed=not stale, severity=dg.AssetCheckSeverity.WARN,
        description=f"{len(stale)} {what}" if stale else None,
        metadata={"partitions_checked": checked, "stale_count": len(stale),
                  "stale_partitions": dg.MetadataValue.json(stale[:200])})


@dg.asset_check(asset="trajectory_census", name="inputs_unchanged", blocking=False,
                description="Every camera-month was built from the tracks its month holds now: "
                            "no day changed, arrived late or went away (else: re-materialize "
                            "the camera-months listed).")
def trajectory_census_inputs_unchanged(warehouse: WarehouseResource) -> dg.AssetCheckResult:
    wh = warehouse.get()
    stale, parts = [], wh.partitions("trajectory_census")
    for p in parts:
        camera, month = int(p["camera"]), p["month"]
        month = month if isinstance(month, date) else date.fromisoformat(str(month))
        recorded = (wh.partition_info("trajectory_census", {"camera": camera, "month": month})
                    or {}).get("inputs") or {}
        now = {f"tracks/{d}": (wh.partition_info("tracks", {"camera": camera, "day": d})
                               or {}).get("data_version")
               for d in _month_days(wh, camera, month)}
        if now != recorded:
            changed = sorted(k.split("/", 1)[1] for k in set(now) | set(recorded)
                             if now.get(k) != recorded.get(k))
            stale.append({"camera": camera, "month": str(month), "days": changed[:31]})
    return _stale_result(stale, len(parts), "camera-month(s) whose tracks changed since")


def _digest_check(asset: str, upstream: tuple[str, ...]) -> dg.AssetChecksDefinition:
    @dg.asset_check(asset=asset, name="inputs_unchanged", blocking=False,
                    description=f"Built from the {', '.join(upstream)} the warehouse holds now "
                                "(else: re-materialize it).")
    def check(warehouse: WarehouseResource) -> dg.AssetCheckResult:
        wh = warehouse.get()
        info = wh.partition_info(asset, {}) or {}
        if not info:
            return _stale_result([], 0, "")
        now = _inputs_digest(wh, upstream)
        stale = [t for t in upstream if (info.get("inputs") or {}).get(t) != now[t]]
        return _stale_result(stale, 1, f"input table(s) changed since: {', '.join(stale)}")

    return check


CENSUS_CHECKS = [
    trajectory_census_inputs_unchanged,
    *(_digest_check(name, ("trajectory_census",)) for name in _MODEL_SPECS),
    _digest_check("outlier_limit", ("trajectory_census", "flagged_trajectories", "review")),
]
