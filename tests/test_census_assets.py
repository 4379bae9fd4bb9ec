"""The census assets end to end on a real (tiny) simulated archive materialized by the pipeline:
camera-month census rows agree with the day's trajectories, a re-run replaces rows, the density
table / threshold / flagged queue / limit are written with their checks, and a review label of
"ambiguous" moves N_s^obs in the next limit."""

import csv
from datetime import date

import dagster as dg
import numpy as np
import pandas as pd
import pytest

from dalek_assets.census.review import export_review, import_review
from dalek_assets.defs.partitions import (
    camera_month_key,
    camera_month_partitions,
    census_camera_partitions,
)
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.demo import QUIET, materialize_archive
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.synthetic.presets import FaultRates
from dalek_assets.warehouse.store import Warehouse

DAY = date(2024, 1, 15)
MONTH = date(2024, 1, 1)
NO_FAULTS = FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0)
ARCHIVE_WIDE = ("census_density", "census_bands", "flagged_trajectories", "outlier_limit")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from dalek_assets.definitions import build_definitions

    root = tmp_path_factory.mktemp("census-assets")
    manifest = simulate_archive(root / "archive", "demo", seed=7, cameras=[1, 8], days=1,
                                hours=(12,), segments_per_hour=2, segment_seconds=20,
                                faults=NO_FAULTS)
    resources = {**default_resources(), "archive": ArchiveResource(root=str(root / "archive")),
                 "warehouse": WarehouseResource(root=str(root / "wh"))}
    defs = build_definitions(resources)
    instance = dg.instance_for_test()
    inst = instance.__enter__()
    runs = list(materialize_archive(defs, manifest.cameras, manifest.days, inst,
                                    run_config=QUIET, raise_on_error=False))
    yield defs, inst, Warehouse(root / "wh"), runs, root
    instance.__exit__(None, None, None)


def _run(defs, instance, names, partition_key=None):
    return dg.materialize([*defs.assets, *defs.asset_checks],
                          selection=dg.AssetSelection.assets(*names), partition_key=partition_key,
                          instance=instance, resources=defs.resources, run_config=QUIET)


def test_every_run_succeeds_and_the_zenith_camera_is_not_censused(built):
    _, _, wh, runs, _ = built
    assert all(result.success for _, result, _ in runs), [label for label, r, _ in runs
                                                           if not r.success]
    assert "8" not in census_camera_partitions.get_partition_keys()
    assert [p["camera"] for p in wh.partitions("trajectory_census")] == [1]
    assert any(p["camera"] == 8 for p in wh.partitions("trajectories"))


def test_census_rows_follow_the_trajectories_and_rerun_replaces(built):
    defs, instance, wh, _, _ = built
    part = {"camera": 1, "month": MONTH}
    census = wh.read_partition("trajectory_census", part)
    traj = wh.read_partition("trajectories", {"camera": 1, "day": DAY})
    assert len(traj) > 4
    assert sorted(census["trajectory_id"]) == sorted(traj["track_id"])
    merged = census.merge(traj, left_on="trajectory_id", right_on="track_id")
    assert (merged["points_x"] == merged["points_y"]).all()
    assert (merged["included"] == (merged["sky_points_y"] >= 4)).all()
    inc = census[census["included"]]
    assert (inc["value"] >= 1.0).all() and (inc["metric"] == "sinuosity").all()
    # the raw chord/length are the trajectories' sky figures (same points, same definition)
    m = merged[merged["included"]]
    np.testing.assert_allclose(m["raw_path_length_px"], m["sky_path_length_px"], rtol=1e-5)
    np.testing.assert_allclose(m["raw_start_end_px"], m["sky_start_end_px"], rtol=1e-5)
    before = wh.partition_info("trajectory_census", part)["data_version"]
    assert _run(defs, instance, ["trajectory_census"], str(camera_month_key(1, MONTH))).success
    assert wh.partition_info("trajectory_census", part)["data_version"] == before
    _, rows = wh.query("select count(*) from trajectory_census")
    assert rows[0][0] == len(census)


def test_models_threshold_and_flagged_queue(built):
    _, instance, wh, _, _ = built
    census = wh.read_partition("trajectory_census", {"camera": 1, "month": MONTH})
    values = census.loc[census["included"], "value"].to_numpy()
    density = wh.read_partition("census_density", {})
    assert sorted(density["model"]) == sorted(["KDE (bw = Silverman)", "KDE (bw = Scott)",
                                               "KDE (bw = 0.1)", "Gaussian"])
    assert density["best"].sum() == 1
    assert (density["n_train"] + density["n_test"] == len(values)).all()
    flagged = wh.read_partition("flagged_trajectories", {})
    threshold = float(np.percentile(values, 75.0))
    assert set(flagged["trajectory_id"]) == set(
        census.loc[census["included"] & (census["value"] > threshold), "trajectory_id"])
    assert np.allclose(flagged["threshold"], threshold)
    bands = wh.read_partition("census_bands", {})
    assert bands["trajectories"].sum() == len(values)
    meta = instance.get_latest_materialization_event(
        dg.AssetKey("census_density")).asset_materialization.metadata
    assert meta["fig_histogram"].value.startswith("![fig:histogram](data:image/png;base64,")
    assert meta["n_flag"].value == len(flagged)


def test_limit_counts_the_reviewed_ambiguous(built, tmp_path, monkeypatch):
    defs, instance, wh, _, _ = built
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    limit = wh.read_partition("outlier_limit", {}).set_index("name")
    flagged = wh.read_partition("flagged_trajectories", {})
    census = wh.read_partition("trajectory_census", {"camera": 1, "month": MONTH})
    assert limit.loc["N^obs", "value"] == census["included"].sum()
    assert limit.loc["N_flag", "value"] == len(flagged)
    assert limit.loc["N_s^obs", "value"] == 0
    ul0 = limit.loc["observed limit CLs+b", "value"]
    assert np.isfinite(ul0) and ul0 > 0
    # a person labels the first flagged trajectory "ambiguous"
    out = export_review(wh, tmp_path / "review", images=False)
    with open(out.csv_path) as fh:
        rows = list(csv.DictReader(fh))
    rows[0].update(category="ambiguous", automatic="false", reviewer="tester")
    with open(out.csv_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    import_review(wh, out.csv_path, reviewer="tester")
    assert _run(defs, instance, ["outlier_limit"]).success
    limit = wh.read_partition("outlier_limit", {}).set_index("name")
    assert limit.loc["N_s^obs", "value"] == 1
    assert limit.loc["observed limit CLs+b", "value"] > ul0
    meta = instance.get_latest_materialization_event(
        dg.AssetKey("outlier_limit")).asset_materialization.metadata
    assert meta["review"].value["ambiguous"] == 1
    assert meta["fig_brazil"].value.startswith("![fig:brazil](data:image/png;base64,")


def test_month_partitions_map_onto_the_days_of_the_month():
    import warnings

    from dalek_assets.defs.census_assets import MONTH_OF_DAYS
    from dalek_assets.defs.partitions import camera_day_partitions

    sub = camera_month_partitions.subset_with_partition_keys([camera_month_key(3, "2024-02-01")])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        up = MONTH_OF_DAYS.get_upstream_mapped_partitions_result_for_partitions(
            sub, camera_month_partitions, camera_day_partitions)
    keys = sorted(up.partitions_subset.get_partition_keys())
    assert len(keys) == 29 and keys[0] == "3|2024-02-01" and keys[-1] == "3|2024-02-29"


def test_freshness_checks_notice_a_late_day_and_a_new_label(built):
    """Last in the module: it adds a day to the warehouse."""
    from dalek_assets.warehouse.store import Lineage

    defs, instance, wh, _, _ = built
    census_check = dg.AssetCheckKey(dg.AssetKey("trajectory_census"), "inputs_unchanged")
    limit_check = dg.AssetCheckKey(dg.AssetKey("outlier_limit"), "inputs_unchanged")

    def evaluate():
        result = dg.materialize([*defs.assets, *defs.asset_checks],
                                selection=dg.AssetSelection.checks(census_check, limit_check),
                                instance=instance, resources=defs.resources, run_config=QUIET)
        return {e.asset_key.to_user_string(): e for e in result.get_asset_check_evaluations()}

    assert _run(defs, instance, ["outlier_limit"]).success  # current with the labels so far
    fresh = evaluate()
    assert fresh["trajectory_census"].passed and fresh["outlier_limit"].passed
    late = date(2024, 1, 20)
    points = wh.read_partition("tracks", {"camera": 1, "day": DAY}).iloc[:0]
    wh.write_partition("tracks", points.drop(columns=["camera", "day", "dagster_run_id",
                                                      "code_version", "materialized_at"]),
                       {"camera": 1, "day": late}, Lineage("test", "test"))
    stale = evaluate()
    assert not stale["trajectory_census"].passed
    assert stale["trajectory_census"].metadata["stale_partitions"].value == [
        {"camera": 1, "month": MONTH.isoformat(), "days": [late.isoformat()]}]
    assert stale["outlier_limit"].passed  # the census table itself has not changed yet
    # a new label makes the limit stale
    out = export_review(wh, wh.root.parent / "review-late", images=False)
    with open(out.csv_path) as fh:
        rows = list(csv.DictReader(fh))
    rows[-1].update(category="birds", automatic="false", reviewer="tester")
    with open(out.csv_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    import_review(wh, out.csv_path, reviewer="tester")
    assert not evaluate()["outlier_limit"].passed


def test_empty_month_and_no_density_give_clear_results(tmp_path):
    """A camera-month without tracks is an empty census partition (not a crash); a census whose
    metric values are all equal, or that flags nothing, fails with a plain dg.Failure."""
    from dalek_assets.census.census import census_trajectories
    from dalek_assets.definitions import build_definitions
    from dalek_assets.warehouse.store import Lineage

    wh = Warehouse(tmp_path / "wh")
    defs = build_definitions({**default_resources(),
                              "warehouse": WarehouseResource(root=str(wh.root))})
    with dg.instance_for_test() as instance:
        assert _run(defs, instance, ["trajectory_census"],
                    str(camera_month_key(3, "2024-03-01"))).success
        assert wh.read_partition("trajectory_census", {"camera": 3, "month": date(2024, 3, 1)}
                                 ).empty
        rows = census_trajectories(pd.DataFrame()).reindex(range(6))
        rows = rows.assign(trajectory_id=[1202401150000001 + i for i in range(6)], points=9,
                           sky_points=9, included=True, reason="", metric="sinuosity",
                           value=1.0, day=DAY, source="test",
                           start_utc=pd.Timestamp("2024-01-15 12:00", tz="UTC"),
                           end_utc=pd.Timestamp("2024-01-15 12:01", tz="UTC"))
        wh.write_partition("trajectory_census", rows, {"camera": 1, "month": MONTH},
                           Lineage("test", "test"))
        for names, text in ((["census_density", "census_bands", "flagged_trajectories"],
                             "no density-model comparison on 6 included trajectories"),
                            (["outlier_limit"], "no counting experiment")):
            result = dg.materialize([*defs.assets, *defs.asset_checks],
                                    selection=dg.AssetSelection.assets(*names),
                                    instance=instance, resources=defs.resources,
                                    run_config=QUIET, raise_on_error=False)
            assert not result.success
            failures = [e for e in result.all_events if e.is_step_failure]
            assert failures and all(
                e.step_failure_data.user_failure_data is not None for e in failures)
            assert text in failures[0].step_failure_data.error.message
