"""Sinuosity of known shapes, the start = end rule, spline smoothing against noise, and the
census filters (paper, "Toy Outlier Search")."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from dalek_assets.census.census import CENSUS_COLUMNS, CensusConfig, census_trajectories
from dalek_assets.census.metrics import METRICS, sinuosity
from dalek_assets.census.smoothing import smooth_path
from dalek_assets.warehouse.tables import TRAJECTORY_CENSUS


def test_straight_line_is_one():
    t = np.arange(20.0)
    assert sinuosity(3 * t, -2 * t) == pytest.approx(1.0, abs=1e-12)
    assert sinuosity(*smooth_path(t, 3 * t, -2 * t)[1:]) == pytest.approx(1.0, abs=1e-9)


def test_semicircle_is_half_pi():
    a = np.linspace(0, np.pi, 4001)
    assert sinuosity(50 * np.cos(a), 50 * np.sin(a)) == pytest.approx(np.pi / 2, rel=1e-6)
    # 40 noiseless points along the frame clock: a spline told the noise is 0.01 px follows
    # the arc (not the chords); told 1 px, it may wander up to ~1 px off it, which costs +3.5 %
    t = np.arange(40.0)
    a = np.pi * t / 39
    x, y = 60 * np.cos(a), 60 * np.sin(a)
    assert sinuosity(x, y) < np.pi / 2 * (1 - 1e-4)
    assert sinuosity(*smooth_path(t, x, y, sigma_px=0.01)[1:]) == pytest.approx(np.pi / 2,
                                                                               rel=2e-3)
    assert 1.0 < sinuosity(*smooth_path(t, x, y, sigma_px=1.0)[1:]) / (np.pi / 2) < 1.04


def test_sawtooth_is_its_analytic_value():
    # 10 teeth of width w rising by h and falling back: every segment is sqrt(w² + h²), the
    # chord is 10 w, so the sinuosity is sqrt(1 + (h / w)²): sqrt(5) for h = 2w.
    w, h = 4.0, 8.0
    x = w * np.arange(11)
    y = np.where(np.arange(11) % 2, h, 0.0)
    assert sinuosity(x, y) == pytest.approx(np.sqrt(5.0), rel=1e-12)
    # sampled densely (10 frames per segment), the spline rounds the corners: the smaller the
    # noise it is told, the closer to sqrt(5); at σ = 1 px these 8 px teeth lose ~36 %
    xs = np.linspace(0, 10 * w, 101)
    ys = np.interp(xs, x, y)
    t = np.arange(101.0)
    ratio = [sinuosity(*smooth_path(t, xs, ys, sigma_px=sig)[1:]) / np.sqrt(5)
             for sig in (0.01, 0.1, 1.0)]
    assert 0.995 < ratio[0] <= 1 + 1e-9
    assert ratio[0] > ratio[1] > ratio[2]
    assert 0.6 < ratio[2] < 0.7


def test_start_equals_end():
    a = np.linspace(0, 2 * np.pi, 1001)
    x, y = 20 * np.cos(a), 20 * np.sin(a)  # closed loop: chord 0, length 40π
    s = sinuosity(x, y)
    assert np.isfinite(s) and s == pytest.approx(40 * np.pi, rel=1e-5)  # L / 1 px floor
    assert sinuosity(x, y, chord_floor_px=4.0) == pytest.approx(10 * np.pi, rel=1e-5)
    assert sinuosity(np.full(10, 5.0), np.full(10, 7.0)) == 1.0  # stationary: nothing moved
    # wandering inside the floor: finite, >= 1, log >= 0
    rng = np.random.default_rng(0)
    jit = sinuosity(rng.normal(0, 0.05, 30), rng.normal(0, 0.05, 30))
    assert jit >= 1.0 and np.log(jit) >= 0
    # a chord above the floor is untouched
    assert sinuosity(np.array([0, 3, 6.0]), np.array([0, 4, 0.0])) == pytest.approx(10 / 6)
    with pytest.raises(ValueError):
        sinuosity(x, y, chord_floor_px=0.0)


def _noisy_medians(shape: str, m: int, v: float, seed: int, n: int = 100):
    rng = np.random.default_rng(seed)
    t = np.arange(m, dtype=float)
    if shape == "line":
        x0, y0 = 0.8 * v * t, 0.6 * v * t
    else:
        r = v * (m - 1) / np.pi
        x0, y0 = r * np.cos(np.pi * t / (m - 1)), r * np.sin(np.pi * t / (m - 1))
    raw, smooth = [], []
    for _ in range(n):
        x, y = x0 + rng.normal(0, 1, m), y0 + rng.normal(0, 1, m)
        raw.append(sinuosity(x, y))
        smooth.append(sinuosity(*smooth_path(t, x, y, sigma_px=1.0)[1:]))
    return np.median(raw), np.median(smooth)


def test_smoothing_removes_the_noise_bias_of_a_straight_track():
    # 30 points at 2 px/frame with 1 px box-centre noise: raw ≈ 1.26, smoothed ≈ 1.001
    raw, smooth = _noisy_medians("line", 30, 2.0, seed=3)
    assert raw > 1.15
    assert smooth < 1.01
    raw, smooth = _noisy_medians("line", 100, 0.5, seed=4)  # slow: noise dominates raw
    assert raw > 3.0 and smooth < 1.02


def test_smoothing_keeps_real_curvature():
    raw, smooth = _noisy_medians("semi", 100, 2.0, seed=5)
    assert raw > 1.2 * np.pi / 2
    assert smooth == pytest.approx(np.pi / 2, rel=0.03)


def test_spline_needs_four_points():
    with pytest.raises(ValueError, match="at least 4"):
        smooth_path(np.arange(3.0), np.arange(3.0), np.arange(3.0))
    ts, xs, ys = smooth_path(np.array([0, 1, 5, 6.0]), np.arange(4.0), np.zeros(4))
    assert ts[0] == 0 and ts[-1] == 6 and np.all(np.diff(ts) <= 1)  # every frame, gap included


def _points(tracks: dict[int, list[tuple[int, float, float, bool]]]) -> pd.DataFrame:
    """tracks rows from {id: [(frame, cx, cy, masked), ...]} with asymmetric boxes around the
    centres (x1 = cx - 2, x2 = cx + 2, y1 = cy - 5, y2 = cy + 5)."""
    rows = [(tid, f, cx - 2, cy - 5, cx + 2, cy + 5, m)
            for tid, pts in tracks.items() for f, cx, cy, m in pts]
    df = pd.DataFrame(rows, columns=["track_id", "frame", "x1", "y1", "x2", "y2", "masked"])
    df["timestamp"] = (pd.Timestamp("2024-01-10 06:00", tz="UTC")
                       + pd.to_timedelta(df["frame"] / 10, unit="s"))
    return df.sample(frac=1.0, random_state=0)  # order must not matter


def test_census_filters_and_reasons():
    line = [(f, 100 + 5 * f, 200 + 2 * f, False) for f in range(10)]
    # 10 points of a line, the 3rd and 4th detoured 80 px (masked): removing them leaves a line
    detour = [(f, x, y + (80 if f in (3, 4) else 0), f in (3, 4)) for f, x, y, _ in line]
    pts = _points({
        1: line[:3],                                     # 3 points
        2: [(f, x, y, f < 2) for f, x, y, _ in line[:5]],   # 5 points, 3 sky points
        3: [(f, x, y, True) for f, x, y, _ in line[:4]],    # 4 points, all masked
        4: detour,
        5: line[:4],                                     # exactly 4 points: kept
        6: line[:6] + [line[5]],                         # frame 5 twice: one kept
    })
    c = census_trajectories(pts, CensusConfig()).set_index("trajectory_id")
    assert list(c.reset_index().columns) == CENSUS_COLUMNS
    assert c.loc[1, "reason"] == "fewer than 4 points" and not c.loc[1, "included"]
    assert c.loc[2, "reason"] == "fewer than 4 sky points" and c.loc[2, "sky_points"] == 3
    assert c.loc[2, "points"] == 5
    assert c.loc[3, "reason"] == "fewer than 4 sky points" and c.loc[3, "sky_points"] == 0
    assert np.isnan(c.loc[3, "raw_path_length_px"]) and np.isnan(c.loc[1, "value"])
    assert c.loc[4, "included"] and c.loc[4, "reason"] == ""
    assert c.loc[4, "points"] == 10 and c.loc[4, "sky_points"] == 8
    # masked points removed: the detour is gone, the raw sky path is the straight line
    assert c.loc[4, "raw_path_length_px"] == pytest.approx(9 * np.hypot(5, 2))
    assert c.loc[4, "raw_start_end_px"] == pytest.approx(9 * np.hypot(5, 2))
    assert c.loc[4, "value"] == pytest.approx(1.0, abs=1e-6)
    assert c.loc[5, "included"] and c.loc[5, "value"] == pytest.approx(1.0, abs=1e-6)
    # box centres: the census's start-to-end equals the centres' distance
    assert c.loc[5, "raw_start_end_px"] == pytest.approx(3 * np.hypot(5, 2))
    assert c.loc[4, "start_utc"] == pd.Timestamp("2024-01-10 06:00", tz="UTC")
    assert c.loc[4, "end_utc"] == pd.Timestamp("2024-01-10 06:00:00.9", tz="UTC")
    assert c.loc[6, "included"] and c.loc[6, "points"] == 7
    assert c.loc[6, "raw_path_length_px"] == pytest.approx(5 * np.hypot(5, 2))
    assert (c["metric"] == "sinuosity").all()


def test_census_fits_the_warehouse_schema():
    pts = _points({7: [(f, 10.0 * f, 3.0 * f * f / 10, False) for f in range(12)],
                   8: [(0, 1.0, 1.0, False)]})
    c = census_trajectories(pts, CensusConfig())
    fields = [f for f in TRAJECTORY_CENSUS if f.name not in ("day", "source")]
    table = pa.Table.from_pandas(c, schema=pa.schema(fields), preserve_index=False)
    assert table.num_rows == 2
    empty = census_trajectories(pts.iloc[:0], CensusConfig())
    assert list(empty.columns) == CENSUS_COLUMNS and empty.empty
    pa.Table.from_pandas(empty, schema=pa.schema(fields), preserve_index=False)
    assert list(census_trajectories(pd.DataFrame()).columns) == CENSUS_COLUMNS
    with pytest.raises(ValueError, match="lack columns"):
        census_trajectories(pts.drop(columns="masked"))


def test_metric_is_pluggable_and_configured():
    loop = [(f, 50 + 20 * np.cos(2 * np.pi * f / 40), 50 + 20 * np.sin(2 * np.pi * f / 40),
             False) for f in range(41)]  # a closed loop: start = end
    line = [(f, 3.0 * f, 4.0 * f, False) for f in range(20)]  # 5 px/frame = 50 px/s
    pts = _points({1: loop, 2: line})
    # noiseless points: a spline told 0.05 px closes the loop (told 1 px, its free ends move
    # ~3 px each)
    c = census_trajectories(pts, CensusConfig(sigma_px=0.05)).set_index("trajectory_id")
    c4 = census_trajectories(pts, CensusConfig(sigma_px=0.05,
                                               metric_params=(("chord_floor_px", 4.0),)))
    c4 = c4.set_index("trajectory_id")
    length = c.loc[1, "path_length_px"]
    assert c.loc[1, "start_end_px"] < 1.0
    assert c.loc[1, "value"] == pytest.approx(length / 1.0)  # the 1 px floor
    assert c4.loc[1, "value"] == pytest.approx(length / 4.0)
    speed = census_trajectories(pts, CensusConfig(metric="mean_speed_px_s"))
    speed = speed.set_index("trajectory_id")
    assert (speed["metric"] == "mean_speed_px_s").all()
    assert speed.loc[2, "value"] == pytest.approx(50.0, rel=1e-6)
    assert set(METRICS) >= {"sinuosity", "mean_speed_px_s"}
    with pytest.raises(ValueError, match="unknown metric"):
        CensusConfig(metric="wiggliness")
    with pytest.raises(ValueError, match="no parameter"):
        CensusConfig(metric_params=(("floor", 1.0),))
    with pytest.raises(ValueError, match="min_points"):
        CensusConfig(min_points=3)


def test_raw_census_is_biased_where_the_spline_is_not():
    rng = np.random.default_rng(11)
    tracks = {k: [(f, 2.0 * f + rng.normal(0, 1), 1.0 * f + rng.normal(0, 1), False)
                  for f in range(40)] for k in range(30)}
    pts = _points(tracks)
    smooth = census_trajectories(pts, CensusConfig())["value"]
    raw = census_trajectories(pts, CensusConfig(smoothing="none"))["value"]
    assert smooth.median() < 1.01 < 1.1 < raw.median()
