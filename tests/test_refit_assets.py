"""The weekly ``extrinsic_refit`` asset in a real Dagster instance over a real warehouse: the
orientation alarm fails for the stepped camera and names it, adoption is an explicit recorded
step after which the refit and the projections use the adopted calibration.

The week's ``adsb_states`` and ``detections`` partitions come from the simulator's truth-drawn
detections (``synthetic/refit_detections.py``: the refit's stated noise model, no video); every
other part is the pipeline's own.
"""

from __future__ import annotations

from datetime import date, timedelta

import dagster as dg
import numpy as np
import pytest

from dalek_assets import cli
from dalek_assets.calibration.registry import CalibrationRegistry
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.definitions import build_definitions
from dalek_assets.defs.partitions import camera_week_key
from dalek_assets.defs.resources import RefitResource, WarehouseResource
from dalek_assets.site import load_site
from dalek_assets.synthetic.refit_detections import simulate_month
from dalek_assets.warehouse.store import Lineage, Warehouse
from dalek_assets.warehouse.tables import DETECTIONS

WEEK = date(2024, 1, 8)  # the month preset steps camera 3 by 1.5 deg on Wednesday 2024-01-10
DAYS = [WEEK + timedelta(days=i) for i in range(7)]
SELECTION = dg.AssetSelection.assets("extrinsic_refit", "extrinsic_refit_pairs")


@pytest.fixture(scope="module")
def month():
    return simulate_month("month", seed=0, cameras=(2, 3), days=DAYS, continuous=True)


@pytest.fixture
def world(month, tmp_path):
    """A warehouse holding the week's site-wide ADS-B and two cameras' detections."""
    wh = Warehouse(tmp_path / "warehouse")
    lin = Lineage(run_id="simulated", code_version="refit_detections")
    for day in DAYS:
        wh.write_partition("adsb_states", month.states[day], {"day": day}, lin)
        for camera in (2, 3):
            det = month.detections[(camera, day)][list(DETECTIONS.names)]
            wh.write_partition("detections", det, {"camera": camera, "day": day}, lin)
    defs = build_definitions({"warehouse": WarehouseResource(root=str(wh.root))})
    with dg.instance_for_test() as instance:
        yield wh, defs, instance


def _refit(defs, instance, camera, resources=None):
    return dg.materialize([*defs.assets, *defs.asset_checks], selection=SELECTION,
                          partition_key=str(camera_week_key(camera, WEEK)), instance=instance,
                          resources={**defs.resources, **(resources or {})},
                          raise_on_error=False)


def _alarm(result) -> dg.AssetCheckEvaluation:
    (ev,) = [e for e in result.get_asset_check_evaluations()
             if e.check_name == "orientation_alarm"]
    return ev


def test_alarm_fires_for_the_stepped_camera_only_then_adoption(world, month, capsys):
    wh, defs, instance = world
    stepped = _refit(defs, instance, 3)
    assert stepped.success  # a failed alarm is an ERROR check, not a failed run
    ev = _alarm(stepped)
    assert not ev.passed and ev.severity == dg.AssetCheckSeverity.ERROR
    assert "camera 3 week 2024-01-08" in ev.description and "yaw" in ev.description
    row = wh.read_partition("extrinsic_refit", {"camera": 3, "week": WEEK}).iloc[0]
    assert row["status"] == "ok" and row["alarm"] and row["n_aircraft"] >= 20
    assert row["calibration"].startswith("cam3:i0+e0@")
    pairs = wh.read_partition("extrinsic_refit_pairs", {"camera": 3, "week": WEEK})
    assert len(pairs) == row["n_points"] and pairs["detection_id"].is_unique
    meta = stepped.asset_materializations_for_node("extrinsic_refit")[0].metadata
    assert "data:image/png;base64" in meta["fig_euler_orientation"].value

    steady = _refit(defs, instance, 2)
    assert _alarm(steady).passed

    # adoption: explicit, recorded, and what the week's refit and the projections then use
    rc = cli.main(["calibration", "adopt", "3", WEEK.isoformat(), "--warehouse", str(wh.root),
                   "--note", "dome opened"])
    # the refit found the day the camera moved: the adoption is valid from then
    assert row["change_day"] == "2024-01-10"
    assert rc == 0 and "extrinsic v1 valid from 2024-01-10" in capsys.readouterr().out
    registry = CalibrationRegistry(wh, load_site())
    adopted = registry.in_force(3, "extrinsic", DAYS[2])
    assert adopted.version == 1 and adopted.note == "dome opened"
    assert adopted.provenance["refit"]["week"] == WEEK.isoformat()
    assert adopted.provenance["refit"]["orientation"] == "post-change split fit"
    assert registry.in_force(3, "extrinsic", DAYS[1]).version == 0
    model, label = registry.camera_model(3, DAYS[-1])
    assert "+e1@" in label
    assert rotation_angle_deg(model.R, month.truth[(3, DAYS[-1])]) < 0.1

    # the stored refit started from e0, e1 is in force now: adopting it again is refused
    from dalek_assets.calibration.registry_cli import adopt

    with pytest.raises(ValueError, match="re-materialize"):
        adopt(registry, 3, WEEK)

    again = _refit(defs, instance, 3)
    assert _alarm(again).passed
    assert _alarm(again).partition == str(camera_week_key(3, WEEK))

    row2 = wh.read_partition("extrinsic_refit", {"camera": 3, "week": WEEK}).iloc[0]
    assert "+e1@" in row2["calibration"] and row2["reference_version"] == 1
    assert max(abs(row2[f"post_change_{a}_deg"]) for a in ("pitch", "yaw", "roll")) < 0.1


def test_too_few_aircraft_is_recorded_not_fitted(world):
    wh, defs, instance = world
    result = _refit(defs, instance, 2, {"refit": RefitResource(min_aircraft=10_000)})
    assert result.success and _alarm(result).passed
    row = wh.read_partition("extrinsic_refit", {"camera": 2, "week": WEEK}).iloc[0]
    assert row["status"] == "not enough aircraft" and not row["alarm"]
    assert np.isnan(row["yaw_deg"]) and "aircraft" in row["message"]
    with pytest.raises(ValueError, match="no orientation"):
        from dalek_assets.calibration.registry_cli import adopt

        adopt(CalibrationRegistry(wh, load_site()), 2, WEEK)


def test_missing_days_are_named_and_the_week_still_runs(month, tmp_path):
    wh = Warehouse(tmp_path / "warehouse")
    lin = Lineage(run_id="simulated", code_version="refit_detections")
    day = DAYS[0]
    wh.write_partition("adsb_states", month.states[day], {"day": day}, lin)
    wh.write_partition("detections", month.detections[(2, day)][list(DETECTIONS.names)],
                       {"camera": 2, "day": day}, lin)
    defs = build_definitions({"warehouse": WarehouseResource(root=str(wh.root))})
    with dg.instance_for_test() as instance:
        result = _refit(defs, instance, 2)
    assert result.success
    row = wh.read_partition("extrinsic_refit", {"camera": 2, "week": WEEK}).iloc[0]
    assert row["days"] == '["2024-01-08"]'
    assert row["status"] in ("ok", "not enough aircraft")


def test_adopting_a_refit_of_the_days_after_a_change(world, month):
    """At 10 km the days after the step have their own refit: adopt takes its rotation."""
    wh, defs, instance = world
    result = _refit(defs, instance, 3, {"refit": RefitResource(max_range_m=10_000.0)})
    assert not _alarm(result).passed
    row = wh.read_partition("extrinsic_refit", {"camera": 3, "week": WEEK}).iloc[0]
    assert row["change_day"] == "2024-01-10" and row["n_aircraft"] >= 20
    assert np.isnan(row["post_change_yaw_deg"])  # the result IS the post-change refit
    from dalek_assets.calibration.registry_cli import adopt

    saved = adopt(CalibrationRegistry(wh, load_site()), 3, WEEK)
    assert saved.valid_from == date(2024, 1, 10)
    assert saved.provenance["refit"]["orientation"] == "post-change refit"
    assert np.allclose(saved.R, np.reshape(row["rotation"], (3, 3)))
    assert rotation_angle_deg(saved.R, month.truth[(3, DAYS[-1])]) < 0.05
