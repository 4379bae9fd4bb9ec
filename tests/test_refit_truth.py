"""The weekly extrinsic refit against the simulator's truth on a simulated month (issue 11,
Must show; paper, "Monitoring Camera Orientation Changes").

The ``month`` preset (8 cameras, 2024-01-01 + 31 days, the default slow drift, camera 3 turned
by 1.5 deg in azimuth from Wednesday 2024-01-10) without rendering video: ADS-B from the
simulator's traffic through the pipeline's cleaning, detections drawn from the truth through the
noise model of :mod:`dalek_assets.synthetic.refit_detections` (1 px, 90 %, 0.05 false positives a
frame). Every camera x ISO week goes through the pipeline's ``refit_orientation``, the operator
adopting a refit whenever the alarm fires.

Choices, stated (the README's refit paragraph gives the numbers behind them):

* every slot of the recording schedule is recorded (``continuous=True``), as the array does;
  the preset's 2-of-12 slots an hour are a rendering economy, and leave camera 3's step week
  with 10 aircraft at 2 km and 18 at 10 km (no camera-week reaches 20 at 2 km, 12 at 10 km);
* one frame a second (``frame_step=10``): the noise is independent per frame, so the 10 fps
  points add only pixel noise already averaged, at 10x the refit's cost;
* ``max_range_m`` = 10 km (:data:`RANGE_M`, the whole 10 km ADS-B square): the paper's 2 km
  leaves 13 of the 40 camera-weeks with 20 aircraft (too few for a pull distribution);
* the truth of a camera-week is the mean of the true daily rotations weighted by the fit's
  pairs per day; in the step week (camera 3, week of 2024-01-08: two orientations) the refit's
  change detection keeps only the days after the step, so its truth is theirs.
"""

from __future__ import annotations

import fcntl
import os
import pickle
from dataclasses import dataclass
from datetime import UTC, date, datetime

import numpy as np
import pandas as pd
import pytest

from dalek_assets.adsb.states import clean_states
from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.refit import RefitConfig
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.ingest.schedule import local_day_bounds, sunshade_closed_windows
from dalek_assets.reconstruction.detect_segment import TreelineMask
from dalek_assets.site import load_site
from dalek_assets.synthetic.adsb import adsb_state_vectors
from dalek_assets.synthetic.archive import flights_of_day, plan_archive
from dalek_assets.synthetic.orientation import segment_time_error, true_camera_model
from dalek_assets.synthetic.refit_detections import (
    DETECTION_COLUMNS,
    DetectionNoise,
    day_states,
    iso_weeks,
    mean_rotation,
    pull_summary,
    simulate_month,
    weekly_refits,
)

pytestmark = pytest.mark.slow

SEED = 0
RANGE_M = 10_000.0
NOISE = DetectionNoise(frame_step=10)
STEP_CAMERA, STEP_WEEK, STEP_DAY = 3, date(2024, 1, 8), date(2024, 1, 10)
TOLERANCE_DEG = 0.1
NOISE_CAMERA, NOISE_DAY = 5, date(2024, 1, 15)  # camera 5 records while its shade is closed


@dataclass
class Month:
    """What the tests read of the simulated month: small enough to pickle between workers."""

    preset: object
    site: object
    truth: dict
    detections: pd.DataFrame  # camera NOISE_CAMERA on NOISE_DAY, with the truth columns
    table: pd.DataFrame


def _simulate() -> Month:
    month = simulate_month("month", SEED, noise=NOISE, continuous=True)
    table = weekly_refits(month, RefitConfig(max_range_m=RANGE_M))
    return Month(month.preset, month.site, month.truth,
                 month.detections[(NOISE_CAMERA, NOISE_DAY)], table)


@pytest.fixture(scope="module")
def month(tmp_path_factory) -> Month:
    """Simulated and refitted once per run: under pytest-xdist the first worker to get here
    computes it (~2 min), the other waits on a lock and reads its pickle."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return _simulate()
    shared = tmp_path_factory.getbasetemp().parent  # this run's folder, shared by the workers
    path = shared / "refit_truth_month.pkl"
    with open(shared / "refit_truth_month.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.exists():
            return pickle.loads(path.read_bytes())
        result = _simulate()
        path.write_bytes(pickle.dumps(result))
        return result


@pytest.fixture(scope="module")
def table(month):
    t = month.table
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(t[["camera", "week", "status", "n_aircraft", "n_points", "yaw_deg",
                 "truth_yaw_deg", "error_deg", "alarm", "points_per_day"]].round(3).to_string())
    return t


def _step(table: pd.DataFrame) -> pd.Series:
    return (table["camera"] == STEP_CAMERA) & (table["week"] == STEP_WEEK)


def test_states_are_the_pipelines_rows():
    """Generating only the flights near the square, and their rows near it, changes nothing."""
    site, day = load_site(), date(2024, 1, 10)
    full, _ = clean_states(adsb_state_vectors(flights_of_day(site, day, SEED), SEED), site,
                           source="simulated")
    a, b = local_day_bounds(day, site.tz)
    full = full[(full["time"] >= pd.Timestamp(a)) & (full["time"] < pd.Timestamp(b))]
    fast = day_states(site, day, SEED)
    assert len(fast) > 1000 and set(fast["altitude_source"]) >= {"geo", "baro"}
    pd.testing.assert_frame_equal(fast, full.reset_index(drop=True))


def test_detections_follow_the_noise_model(month):
    """One camera-day: table layout, centre noise, detection rate, false positives, flags."""
    cam, day = NOISE_CAMERA, NOISE_DAY
    det = month.detections
    assert list(det.columns[: len(DETECTION_COLUMNS)]) == list(DETECTION_COLUMNS)
    assert det["detection_id"].is_unique and det["timestamp"].dt.tz is not None
    true = det[det["truth_icao24"].notna()]
    false = det[det["truth_icao24"].isna()]
    assert len(true) > 200 and len(false) > 500
    # false positives: Poisson per recorded (non-blank) frame, uniform over the sky
    rec = [r for r in plan_archive(month.preset, SEED, month.site).records
           if r.camera == cam and r.day == day and r.fault is None]
    frames = sum(len(range(0, r.frames, NOISE.frame_step)) for r in rec)
    rate = len(false) / frames
    assert 0.5 * NOISE.false_per_frame < rate < NOISE.false_per_frame
    # box centres: the true pixel at the frame's sky time (nominal + the segment's clock
    # error) through the true camera, plus N(0, sigma) per axis (boxes clipped at the edge
    # excluded: their centre moves inward, as a detector's does)
    t_nom = (true["timestamp"] - pd.Timestamp(0, tz="UTC")).dt.total_seconds().to_numpy()
    start = t_nom - true["frame_index"].to_numpy() / month.site.archive.fps
    err = np.array([segment_time_error(SEED, cam, datetime.fromtimestamp(round(t0), UTC),
                                       month.preset) for t0 in start])
    model = true_camera_model(month.site, cam, day, SEED, month.preset)
    flights = {f.icao24: f for f in flights_of_day(month.site, day, SEED)}
    live = ~true["ffc"].to_numpy()
    u, v = np.full(len(true), np.nan), np.full(len(true), np.nan)
    for a in true["truth_icao24"].unique():
        sel = (true["truth_icao24"] == a).to_numpy() & live
        u[sel], v[sel], _ = model.geodetic_to_pixel(*flights[a].positions_at((t_nom + err)[sel]))
    inner = live & (true["x1"] > -0.5).to_numpy() & (true["x2"] < model.width - 0.5).to_numpy()
    inner &= (true["y1"] > -0.5).to_numpy() & (true["y2"] < model.height - 0.5).to_numpy()
    d = np.concatenate([true["cx"].to_numpy()[inner] - u[inner],
                        true["cy"].to_numpy()[inner] - v[inner]])
    assert abs(d.mean()) < 0.15 and abs(d.std() / NOISE.sigma_px - 1) < 0.1, (d.mean(), d.std())
    # no frame shows the sky while the sunshade is closed (and some were recorded then)
    t_all = (det["timestamp"] - pd.Timestamp(0, tz="UTC")).dt.total_seconds().to_numpy()
    closed = sunshade_closed_windows(month.site, cam, day)
    assert any(r.start_utc < b and r.end_utc > a for r in rec for a, b in closed)
    for a, b in closed:
        assert not ((t_all > a.timestamp() + 3) & (t_all < b.timestamp() - 3)).any()
    # the pipeline's masked flag, from the site file's mask
    boxes = det[["x1", "y1", "x2", "y2"]].to_numpy(dtype=float) + 0.5
    nominal = site_cameras(month.site)[cam]
    np.testing.assert_array_equal(det["masked"], TreelineMask(nominal.mask).overlaps(boxes))
    # the true aircraft are above the TRUE model's (moved) treeline, to within edge pixels
    assert model.above_treeline(true["cx"], true["cy"]).mean() > 0.99
    assert det["ffc"].any() and not det.loc[det["ffc"], "truth_icao24"].isna().all()


def test_every_week_recovers_the_true_orientation(table):
    """Camera-weeks with >= 20 aircraft (status ok) are within 0.1 deg of the truth (the step
    week included: see the next test)."""
    ok = table[table["status"] == "ok"]
    assert len(ok) >= 20, table[["camera", "week", "status", "n_aircraft"]]
    assert (ok["n_aircraft"] >= 20).all()
    bad = ok[~(ok["error_deg"] < TOLERANCE_DEG)]
    assert bad.empty, bad[["camera", "week", "n_aircraft", "error_deg"]]
    short = table[table["status"] != "ok"]
    assert (short["status"] == "not enough aircraft").all() and (short["n_aircraft"] < 20).all()


def test_step_week_is_the_orientation_after_the_step(month, table):
    """The step week mixes the old (Mon-Tue) and the new (Wed-Sun) orientation. The refit's
    within-week change detection splits it and reports the orientation AFTER the step: its
    pairs are all of days on or after the true step day, and it is within 0.1 deg of their
    pair-weighted truth (the same definition as every other week)."""
    row = table[_step(table)].iloc[0]
    assert row["status"] == "ok" and row["n_aircraft"] >= 20, row
    assert row["change_day"] == STEP_DAY, row["change_day"]  # the true day
    days = iso_weeks(month.preset.days)[1][1]
    counts = dict(zip(days, (int(c) for c in row["points_per_day"].split(",")), strict=True))
    assert sum(counts.values()) > 0 and all(counts[d] == 0 for d in days if d < STEP_DAY)
    assert row["error_deg"] < TOLERANCE_DEG, row
    r_old = mean_rotation([month.truth[(STEP_CAMERA, d)] for d in days if d < STEP_DAY],
                          [1.0] * (STEP_DAY - days[0]).days)
    assert rotation_angle_deg(np.asarray(row["R"]), r_old) > 1.3  # not the old orientation


def test_alarm_fires_in_the_week_of_the_step_only(table):
    """Must show: the alarm for the stepped camera in the week of the step, and for no other
    camera-week (the operator adopted the step week's refit: later weeks compare with it)."""
    fired = [tuple(x) for x in table.loc[table["alarm"], ["camera", "week"]].to_numpy()]
    assert fired == [(STEP_CAMERA, STEP_WEEK)], table.loc[
        table["camera"] == STEP_CAMERA, ["week", "change_day", "yaw_deg", "roll_deg"]]


def test_error_bars_cover_the_truth(table):
    """Cluster-robust pulls (fit - truth) / error over the camera-weeks and three angles: about
    68 % inside +-1 and a mean near 0 (loose bounds; the README reports the measured
    distribution, and that of the inverse-Hessian errors, which is too wide)."""
    for errors in ("err", "err_cluster"):
        print(errors, pull_summary(table, errors))
    s = pull_summary(table, "err_cluster")
    assert s["camera_weeks"] >= 20
    assert 0.45 <= s["coverage_1sigma"] <= 0.9, s
    assert abs(s["mean"]) < 0.5, s


def test_no_change_day_where_nothing_moved(table):
    """At 10 km the within-week change detection flags no camera-week but the stepped one."""
    flagged = table[table["change_day"].notna()]
    assert [(int(r.camera), r.week) for r in flagged.itertuples()] == [(STEP_CAMERA, STEP_WEEK)]
