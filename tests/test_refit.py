"""The weekly refit (paper, "Monitoring Camera Orientation Changes") on a small synthetic week:
straight aircraft tracks in site ENU through the packaged site's real camera models, ADS-B rows
every 1-5 s as OpenSky's would be, detections from the TRUE orientation with a 2 s clock offset,
0.7 px of noise and 5 % clutter boxes; seeded."""

from __future__ import annotations

import io
import json
from datetime import date

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration import extrinsic as ex
from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.plots import euler_orientation_figure, orientation_series
from dalek_assets.calibration.refit import (
    RefitConfig,
    orientation_alarm,
    refit_orientation,
)
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.site import load_site


def synthetic_week(model, R_true, *, n_aircraft=30, seed=0, clock_s=2.0, noise_px=0.7, fps=5.0,
                   clutter=0.05, baro_aircraft=0, baro_error_m=8.0, altitude_error_m=0.0,
                   start="2024-01-08T12:00:00Z", spacing_s=90.0, prefix="a", first_id=0):
    """(states, detections) of one camera-week. Aircraft i passes at start + i * spacing_s at
    0.9-1.7 km, straight and nearly level at 55-85 m/s, seen from the camera at the site origin;
    icao24 ``prefix`` + i, detection ids from ``first_id``.
    The ``baro_aircraft`` last ones report only a barometric altitude ``baro_error_m`` off; every
    aircraft's reported height is off by its own N(0, ``altitude_error_m``) (shared errors)."""
    rng = np.random.default_rng(seed)
    true = model.with_rotation(R_true)
    C = model.center_enu
    base = pd.Timestamp(start).value / 1e9
    rows, dets = [], []
    for i in range(n_aircraft + baro_aircraft):
        px = rng.uniform([60, 60], [580, 450])
        P0 = C + rng.uniform(900, 1700) * true.pixel_to_enu_ray(px[0], px[1])
        hd = rng.uniform(0, 2 * np.pi)
        vel = np.array([np.sin(hd), np.cos(hd), 0.0]) * rng.uniform(55, 85)
        vel[2] = rng.uniform(-4, 4)
        t0 = base + spacing_s * i
        baro = i >= n_aircraft
        dz = rng.normal(0.0, altitude_error_m) if altitude_error_m else 0.0
        t = t0 - 40.0
        while t <= t0 + 40.0:  # ADS-B records, 1-5 s apart
            P = P0 + vel * (t - t0)
            rows.append((t, f"{prefix}{i:05x}", P[0], P[1],
                         P[2] + dz + (baro_error_m if baro else 0.0), "baro" if baro else "geo",
                         np.hypot(vel[0], vel[1]), np.degrees(hd) % 360.0, vel[2]))
            t += rng.choice([1.0, 1.0, 1.0, 2.0, 3.0, 5.0])
        for T in np.arange(np.ceil((t0 - 38) * fps), np.floor((t0 + 38) * fps)) / fps:
            P = P0 + vel * (T - clock_s - t0)  # the camera clock runs clock_s ahead
            if np.linalg.norm(P - C) > 2000:
                continue
            u, v, _ = true.enu_to_pixel(P)
            if not true.in_fov(u, v):
                continue
            seg = int(T // 300)
            key = (f"s{seg}", int(round((T - seg * 300) * fps)), T)
            dets.append((*key, u + rng.normal(0, noise_px), v + rng.normal(0, noise_px)))
            if rng.random() < clutter:
                dets.append((*key, rng.uniform(0, 639), rng.uniform(0, 511)))
    st = pd.DataFrame(rows, columns=["t", "icao24", "east_m", "north_m", "up_m",
                                     "altitude_source", "velocity_ms", "heading_deg",
                                     "vertrate_ms"])
    st["time"] = pd.to_datetime(st.pop("t"), unit="s", utc=True)
    st["slant_range_m"] = np.linalg.norm(st[["east_m", "north_m", "up_m"]].to_numpy() - C, axis=1)
    de = pd.DataFrame(dets, columns=["segment", "frame_index", "T", "cx", "cy"])
    de.insert(0, "detection_id", np.arange(first_id, first_id + len(de), dtype=np.int64))
    de["timestamp"] = pd.to_datetime(de.pop("T"), unit="s", utc=True)
    de["masked"] = False
    de["ffc"] = False
    return st, de


@pytest.fixture(scope="module")
def cams():
    return site_cameras(load_site())


@pytest.fixture(scope="module")
def stepped(cams):
    """Camera 3 moved by 1.5 deg in azimuth: (pitch 0, yaw -1.30, roll +0.75) deg."""
    m = cams[3]
    az, el, roll = m.orientation
    R_true = m.with_orientation(az + 1.5, el, roll).R
    st, de = synthetic_week(m, R_true, seed=1)
    return m, R_true, st, de, refit_orientation(st, de, m)


def test_refit_recovers_a_step_and_the_alarm_names_the_angle(stepped):
    m, R_true, _, _, r = stepped
    truth = ex.camera_frame_angles(R_true, m.R)
    assert r.status == "ok" and r.converged, r.message
    assert r.n_aircraft == 30 and r.iterations <= 6
    assert np.all(np.abs(r.angles_deg - truth) < 0.01), r.angles_deg - truth
    assert np.all(np.abs(r.angles_deg - truth) < 5 * r.errors_cluster_deg)
    assert np.all(r.errors_deg < 0.01) and np.all(r.errors_cluster_deg < 0.02)
    assert rotation_angle_deg(r.R, R_true) < 0.01
    np.testing.assert_allclose([r.az_deg, r.el_deg], [m.orientation[0] + 1.5, 30.0], atol=0.01)
    alarm = orientation_alarm(r)
    assert [name for name, _ in alarm] == ["yaw"]
    assert alarm[0][1] == pytest.approx(-1.299, abs=0.01)
    assert orientation_alarm(r.to_row()) == alarm  # the stored row raises the same alarm
    assert orientation_alarm(r, threshold_deg=0.5) == [alarm[0], ("roll", r.angles_deg[2])]
    # the 2 s clock offset is absorbed by the +-5 s track: the matched times sit ~2 s early
    assert r.pairs["match_dt_s"].median() == pytest.approx(-2.0, abs=0.1)
    # clutter boxes rarely land within 20 px of a track; those that do are outliers
    assert r.pairs["inlier"].mean() > 0.98
    assert r.residual_rms_px < 2.0


@pytest.mark.parametrize("pitch", [3.0, 5.0])
def test_a_pitch_knock_beyond_the_gate_is_found_with_a_wide_first_gate(cams, stepped, pitch):
    """3 and 5 deg of pitch move the tracks 38 and 63 px across (f = 725 px), out of the 20 px
    gate for most aircraft: the paper's first pass is short of aircraft and only the wide retry
    (10 x 20 px, RANSAC-Kabsch start) raises the alarm."""
    m = cams[3]
    R_true = ex.rotation_from_camera_angles([pitch, 0.0, 0.0], m.R)
    st, de = synthetic_week(m, R_true, seed=1)
    plain = refit_orientation(st, de, m, RefitConfig(wide_gate_factor=0))
    assert plain.status == "not enough aircraft" and plain.n_aircraft < 12, plain.message
    assert refit_orientation(st, de, m, RefitConfig(wide_gate_factor=1)).status == plain.status
    r = refit_orientation(st, de, m)
    assert r.status == "ok" and r.converged and r.n_aircraft == 30, r.message
    assert "found with a 200 px wide first gate" in r.message
    assert f"the 20 px gate matched {plain.n_aircraft} aircraft" in r.message
    np.testing.assert_allclose(r.angles_deg, [pitch, 0.0, 0.0], atol=0.05)
    assert rotation_angle_deg(r.R, R_true) < 0.05
    assert [n for n, _ in orientation_alarm(r)] == ["pitch"]
    assert orientation_alarm(r)[0][1] == pytest.approx(pitch, abs=0.05)
    assert set(r.to_row()) == set(stepped[4].to_row())  # the same table columns
    # the final passes use the paper's gate: every pair within 20 px of the refitted track
    assert (r.pairs["residual_px"] <= 20.0).all()


def test_a_week_whose_first_pass_has_enough_aircraft_is_not_retried(stepped):
    m, _, st, de, r = stepped
    off = refit_orientation(st, de, m, RefitConfig(wide_gate_factor=0))
    assert off.message == r.message and "wide" not in r.message
    np.testing.assert_array_equal(off.angles_deg, r.angles_deg)
    np.testing.assert_array_equal(off.errors_cluster_deg, r.errors_cluster_deg)
    assert off.iterations == r.iterations and off.n_points == r.n_points


def test_to_row_is_flat(stepped):
    r = stepped[4]
    row = r.to_row()
    assert row["status"] == "ok" and len(row["rotation"]) == 9 and len(row["rotation_ref"]) == 9
    np.testing.assert_allclose(np.reshape(row["rotation"], (3, 3)), r.R)
    # the pairs' predicted pixels are the world points through the fitted model
    p = r.pairs
    m = stepped[0].with_rotation(r.R)
    u, v, _ = m.enu_to_pixel(p[["east_m", "north_m", "up_m"]].to_numpy(float))
    np.testing.assert_allclose(np.c_[p["x_pred"], p["y_pred"]], np.c_[u, v], atol=1e-6)
    assert (p["residual_px"] <= 20.0).all()
    assert row["yaw_deg"] == pytest.approx(r.angles_deg[1])
    assert row["yaw_err_cluster_deg"] == pytest.approx(r.errors_cluster_deg[1])
    assert row["n_points"] == len(r.pairs) and row["n_aircraft"] == 30
    for k, v in row.items():
        assert v is None or isinstance(v, (str, bool, int, float, list)), k


def test_no_change_no_alarm_and_the_zenith_camera(cams):
    m = cams[8]
    R_true = ex.rotation_from_camera_angles([0.3, -0.4, 0.6], m.R)
    st, de = synthetic_week(m, R_true, seed=2, n_aircraft=22)
    r = refit_orientation(st, de, m)
    assert r.status == "ok", r.message
    np.testing.assert_allclose(r.angles_deg, [0.3, -0.4, 0.6], atol=0.01)
    assert orientation_alarm(r) == []
    assert orientation_alarm(r, threshold_deg=0.5) == [("roll", pytest.approx(0.6, abs=0.01))]
    assert np.isnan(r.abs_errors_deg[0]) and np.isnan(r.abs_errors_deg[2])  # gimbal lock


def test_not_enough_aircraft(cams):
    m = cams[3]
    st, de = synthetic_week(m, m.R, seed=3, n_aircraft=15)
    r = refit_orientation(st, de, m)
    assert r.status == "not enough aircraft"
    assert r.n_aircraft == 15 and r.R is None and "15 aircraft (< 20)" in r.message
    # the wide retry finds no more aircraft than there are: still short, and the message says so
    assert "200 px wide first gate (the 20 px gate matched 15 aircraft): not enough" in r.message
    assert orientation_alarm(r) == [] and orientation_alarm(r.to_row()) == []
    row = r.to_row()
    assert np.isnan(row["pitch_deg"]) and row["rotation"] is None and row["n_points"] > 500
    ok = refit_orientation(st, de, m, RefitConfig(min_aircraft=15))
    assert ok.status == "ok" and np.all(np.abs(ok.angles_deg) < 0.02)


def test_barometric_records_masked_and_ffc_boxes_take_no_part(cams):
    m = cams[3]
    st, de = synthetic_week(m, m.R, seed=4, n_aircraft=22, baro_aircraft=8)
    baro = st["altitude_source"] == "baro"
    assert baro.sum() > 100
    r = refit_orientation(st, de, m)
    r_geo = refit_orientation(st[~baro], de, m)
    assert r.counts["n_baro_dropped"] == int(baro.sum()) and r.n_aircraft == 22
    np.testing.assert_array_equal(r.angles_deg, r_geo.angles_deg)
    # with them, their 8 m altitude error (5 mrad at 1.5 km) is fitted too
    r_all = refit_orientation(st, de, m, RefitConfig(geo_only=False))
    assert r_all.n_aircraft == 30
    assert np.max(np.abs(r_all.angles_deg - r.angles_deg)) > 5 * np.max(r.errors_cluster_deg)
    # masked and FFC boxes: 10 px off the true ones, flagged -> ignored
    extra = de.sample(300, random_state=0).assign(cx=lambda d: d["cx"] + 10.0)
    extra["detection_id"] = np.arange(len(de), len(de) + len(extra))
    extra["masked"] = np.arange(len(extra)) % 2 == 0
    extra["ffc"] = ~extra["masked"]
    r_flag = refit_orientation(st, pd.concat([de, extra], ignore_index=True), m)
    np.testing.assert_array_equal(r_flag.angles_deg, r.angles_deg)
    # only barometric records: nothing to fit, and the message says why
    only = refit_orientation(st.assign(altitude_source="baro"), de, m)
    assert only.status == "no adsb" and "barometric" in only.message


def test_no_detections(cams):
    m = cams[3]
    st, de = synthetic_week(m, m.R, seed=5, n_aircraft=2)
    r = refit_orientation(st, de.iloc[:0], m)
    assert r.status == "no detections" and orientation_alarm(r) == []


def test_euler_orientation_figure(stepped, cams):
    m, _, st, de, r = stepped
    rows = [dict(r.to_row(), camera=3, week="2024-01-08")]
    before = refit_orientation(st, de, m.with_rotation(r.R))  # a week after adopting the refit
    rows.append(dict(before.to_row(), camera=3, week="2024-01-15"))
    short = refit_orientation(st, de, m, RefitConfig(min_aircraft=40))
    rows.append(dict(short.to_row(), camera=3, week="2024-01-22"))
    df = pd.DataFrame(rows)
    s = orientation_series(df)
    # the adopted refit becomes the reference: the dashed line steps to the first week's value
    np.testing.assert_allclose(s.loc[1, ["pitch_ref", "yaw_ref", "roll_ref"]].to_numpy(float),
                               r.angles_deg, atol=1e-9)
    np.testing.assert_allclose(s.loc[1, ["pitch", "yaw", "roll"]].to_numpy(float),
                               r.angles_deg, atol=0.01)
    assert np.isnan(s.loc[2, "yaw"]) and s.loc[0, "yaw_err"] == r.errors_cluster_deg[1]
    png = euler_orientation_figure(df)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")
    assert img.shape[0] > 400 and img.shape[1] > 600
    two = pd.concat([df, df.assign(camera=5)], ignore_index=True)
    assert euler_orientation_figure(two, errors="hessian")[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="errors"):
        euler_orientation_figure(df, errors="x")


# ------------------------------------------------------------------ within-week change detection

NY = "America/New_York"


def _pieces(m, batches, fps=2.0):
    """One week from (start, n_aircraft, R_true) batches, each its own icao24s and ids."""
    parts = [synthetic_week(m, R, n_aircraft=n, seed=10 + k, start=start, fps=fps,
                            prefix="abcdef"[k], first_id=100_000 * k)
             for k, (start, n, R) in enumerate(batches)]
    return (pd.concat([p[0] for p in parts], ignore_index=True),
            pd.concat([p[1] for p in parts], ignore_index=True))


@pytest.fixture(scope="module")
def step_week(cams):
    """Camera 3 pointing as calibrated Mon-Tue (New York local days), moved by 1.5 deg in
    azimuth from Tuesday 22:00 local = Wednesday 03:00 UTC: local step day 2024-01-09, UTC 01-10.
    """
    m = cams[3]
    az, el, roll = m.orientation
    R1 = m.with_orientation(az + 1.5, el, roll).R
    batches = [("2024-01-08T17:00:00Z", 6, m.R), ("2024-01-09T03:00:00Z", 6, m.R),
               ("2024-01-10T03:00:00Z", 8, R1), ("2024-01-11T17:00:00Z", 8, R1),
               ("2024-01-12T17:00:00Z", 8, R1)]
    st, de = _pieces(m, batches)
    return m, R1, st, de, refit_orientation(st, de, m, timezone=NY)


def test_a_step_within_the_week_is_found_and_the_days_after_it_refitted(step_week):
    m, R1, st, de, r = step_week
    assert r.status == "ok", r.message
    assert r.change_day == date(2024, 1, 9) and "stepped on 2024-01-09" in r.message
    assert r.change_sigma > 20 and r.change_jump_deg == pytest.approx(1.5, abs=0.05)
    # the result is where the camera points now, refitted (re-matched) on the days from the step
    assert rotation_angle_deg(r.R, R1) < 0.02 and r.n_aircraft == 24
    np.testing.assert_allclose(r.pre_change_angles_deg, 0.0, atol=0.03)
    assert [n for n, _ in orientation_alarm(r)] == ["yaw"]
    # the whole-week fit is a mixture: 24 of 36 aircraft after the step
    assert -1.25 < r.week_angles_deg[1] < -0.5
    row = r.to_row()
    assert row["change_day"] == "2024-01-09" and row["yaw_deg"] == pytest.approx(r.angles_deg[1])
    assert row["pre_change_yaw_deg"] == pytest.approx(r.pre_change_angles_deg[1])
    daily = json.loads(row["daily"])
    assert [d["day"] for d in daily] == [f"2024-01-{d:02d}" for d in (8, 9, 11, 12)]
    assert daily[1]["split_sigma"] == pytest.approx(r.change_sigma)
    # in UTC days the 03:00 UTC batches fall on the next day: the step is on 2024-01-10
    r_utc = refit_orientation(st, de, m)
    assert r_utc.change_day == date(2024, 1, 10)
    assert rotation_angle_deg(r_utc.R, R1) < 0.02


def test_too_few_aircraft_after_the_step_keep_the_week_fit_and_still_raise_the_alarm(step_week):
    m, R1, st, de, _ = step_week
    r = refit_orientation(st, de, m, RefitConfig(min_aircraft=25, timezone=NY))
    assert r.status == "ok" and r.change_day == date(2024, 1, 9)
    assert "WEEK fit kept" in r.message and "not enough aircraft" in r.message
    np.testing.assert_array_equal(r.angles_deg, r.week_angles_deg)
    truth = ex.camera_frame_angles(R1, m.R)
    np.testing.assert_allclose(r.post_change_angles_deg, truth, atol=0.03)
    assert [n for n, _ in orientation_alarm(r)] == ["yaw"]
    assert orientation_alarm(r.to_row()) == orientation_alarm(r)


def test_a_pitch_knock_mid_week_is_refitted_with_a_wide_first_gate(cams):
    """16 aircraft before a 5 deg pitch knock (UTC Wednesday), 24 after: the week fit matches
    the days before it (and the few tracks the knock slid along themselves), the step model
    finds a ~1 deg jump; the days from it are short at 20 px and found with the wide gate."""
    m = cams[3]
    R1 = ex.rotation_from_camera_angles([5.0, 0.0, 0.0], m.R)
    batches = [("2024-01-08T17:00:00Z", 8, m.R), ("2024-01-09T17:00:00Z", 8, m.R),
               ("2024-01-10T17:00:00Z", 8, R1), ("2024-01-11T17:00:00Z", 8, R1),
               ("2024-01-12T17:00:00Z", 8, R1)]
    st, de = _pieces(m, batches)
    plain = refit_orientation(st, de, m, RefitConfig(wide_gate_factor=0))
    assert plain.change_day == date(2024, 1, 10) and orientation_alarm(plain) == []
    r = refit_orientation(st, de, m)
    assert r.status == "ok" and r.change_day == date(2024, 1, 10), r.message
    assert "fit of the days from it" in r.message and "wide first gate" in r.message
    assert r.n_aircraft == 24 and rotation_angle_deg(r.R, R1) < 0.05
    assert [n for n, _ in orientation_alarm(r)] == ["pitch"]
    np.testing.assert_allclose(r.pre_change_angles_deg, 0.0, atol=0.05)


def test_a_week_without_a_step_has_no_change_day(cams):
    m = cams[3]
    R = ex.rotation_from_camera_angles([0.05, -0.1, 0.08], m.R)
    batches = [(f"2024-01-{d:02d}T17:00:00Z", 7, R) for d in (8, 9, 10, 12, 13)]
    st, de = _pieces(m, batches)
    r = refit_orientation(st, de, m, timezone=NY)
    assert r.status == "ok" and r.change_day is None, r.message
    assert np.isfinite(r.change_sigma) and r.change_sigma < 5 and "no within-week step" in r.message
    np.testing.assert_allclose(r.angles_deg, [0.05, -0.1, 0.08], atol=0.02)
    assert r.to_row()["change_day"] == "" and np.isnan(r.to_row()["pre_change_yaw_deg"])
    assert int(r.daily["fitted"].sum()) == 5 and orientation_alarm(r) == []


def test_hermite_path_follows_a_turning_aircraft():
    """ADS-B records of a 3 km-radius turn at 70 m/s every 5 s: the straight chord between two
    records is L^2 / 8R = 4 m off the path at the middle, the cubic Hermite with the reported
    velocities < 0.05 m."""
    from dalek_assets.calibration.refit import _Tracks

    Rt, v = 3000.0, 70.0
    t = np.arange(0.0, 60.0, 5.0)
    ang = v * t / Rt
    st = pd.DataFrame({"icao24": "abc123", "east_m": Rt * np.sin(ang),
                       "north_m": Rt * (1 - np.cos(ang)), "up_m": 1000.0,
                       "velocity_ms": v, "heading_deg": np.degrees(np.pi / 2 - ang),
                       "vertrate_ms": 0.0})
    st["_t"] = (t * 1e6).astype(np.int64)
    tq = np.arange(2.5, 50.0, 5.0)
    true = np.c_[Rt * np.sin(v * tq / Rt), Rt * (1 - np.cos(v * tq / Rt))]
    a = np.zeros(tq.size, dtype=np.int64)
    herm = _Tracks(st, 10.0).at(a, tq * 1e6)[:, :2]
    chord = _Tracks(st, 10.0, hermite=False).at(a, tq * 1e6)[:, :2]
    assert np.all(np.linalg.norm(chord - true, axis=1) > 3.5)
    assert np.all(np.linalg.norm(herm - true, axis=1) < 0.05)
