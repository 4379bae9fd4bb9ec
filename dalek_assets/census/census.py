"""The trajectory census: one row per trajectory of a camera-day with its outlier metric (paper,
"Unimodal Aerial Census" > "Toy Outlier Search" > "Dataset: Reconstructed Trajectories").

The paper's order, kept here:

1. trajectories with fewer than ``min_points`` (4) points are dropped ("fewer than 4 points");
2. the points inside the treeline mask (``masked``) are removed;
3. each remaining trajectory is smoothed with a cubic spline and its metric computed on the
   smoothed path (``smoothing.py``, ``metrics.py``).

Step 2 can leave fewer than 4 points, and a cubic spline cannot be fit to fewer than 4 (m > k),
so such a trajectory is excluded too ("fewer than 4 sky points"); the paper does not say what it
did with them. Excluded trajectories keep their row (``included`` false, ``reason`` in plain
words) so the census accounts for every track.

Positions are box centres ((x1 + x2) / 2, (y1 + y2) / 2), px; the spline's clock is the
camera-day ``frame``. ``raw_*`` lengths are over the sky points as detected (NaN with no sky
point), the others over the smoothed path; ``start_utc``/``end_utc`` span all the track's points.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
import pandas as pd

from dalek_assets.census.metrics import METRICS, chord_length, path_length
from dalek_assets.census.smoothing import MIN_SPLINE_POINTS, smooth_path

CENSUS_COLUMNS = [
    "trajectory_id", "points", "sky_points", "start_utc", "end_utc", "included", "reason",
    "raw_path_length_px", "raw_start_end_px", "path_length_px", "start_end_px", "metric", "value",
]
_NEEDED = ["track_id", "frame", "timestamp", "x1", "y1", "x2", "y2", "masked"]


@dataclass(frozen=True)
class CensusConfig:
    """Census settings. ``metric`` names a ``METRICS`` entry and ``metric_params`` its keyword
    arguments as (name, value) pairs (e.g. ``(("chord_floor_px", 2.0),)``; empty: the metric's
    defaults, 1 px for the sinuosity's chord floor). ``smoothing`` is "spline" (the paper) or
    "none" (the raw points; for comparisons). ``sigma_px``: box-centre noise that sets the
    spline's smoothing; ``step_px``/``max_samples``: how densely the spline is sampled."""

    min_points: int = 4
    metric: str = "sinuosity"
    metric_params: tuple[tuple[str, float], ...] = ()
    smoothing: str = "spline"
    sigma_px: float = 1.0
    step_px: float = 1.0
    max_samples: int = 100_000

    def __post_init__(self):
        if self.metric not in METRICS:
            raise ValueError(f"unknown metric {self.metric!r}; known: {sorted(METRICS)}")
        accepted = inspect.signature(METRICS[self.metric]).parameters
        for name, _ in self.metric_params:
            if name not in accepted:
                raise ValueError(f"metric {self.metric!r} takes no parameter {name!r}")
        if self.smoothing not in ("spline", "none"):
            raise ValueError("smoothing must be 'spline' or 'none'")
        if self.min_points < 2:
            raise ValueError("min_points must be >= 2 (a path needs two points)")
        if self.smoothing == "spline" and self.min_points < MIN_SPLINE_POINTS:
            raise ValueError(f"a cubic spline needs min_points >= {MIN_SPLINE_POINTS}")


def _empty() -> pd.DataFrame:
    out = pd.DataFrame({c: pd.Series(dtype=np.float64) for c in CENSUS_COLUMNS})
    out["trajectory_id"] = out["trajectory_id"].astype(np.int64)
    out[["points", "sky_points"]] = out[["points", "sky_points"]].astype(np.int32)
    out["included"] = out["included"].astype(bool)
    out[["reason", "metric"]] = out[["reason", "metric"]].astype(object)
    for c in ("start_utc", "end_utc"):
        out[c] = pd.Series(dtype="datetime64[us, UTC]")
    return out


def census_trajectories(points: pd.DataFrame, config: CensusConfig | None = None) -> pd.DataFrame:
    """One census row per ``track_id`` of ``points`` (the ``tracks`` rows of one camera-day),
    columns ``CENSUS_COLUMNS`` (module docstring for the filters and their order)."""
    config = config or CensusConfig()
    if points.empty:  # no rows (a bare ``pd.DataFrame()`` too): the census's empty frame
        return _empty()
    missing = [c for c in _NEEDED if c not in points.columns]
    if missing:
        raise ValueError(f"track points lack columns {missing}")
    p = points.sort_values(["track_id", "frame"], kind="stable")
    track = p["track_id"].to_numpy(np.int64)
    frame = p["frame"].to_numpy(np.float64)
    cx = ((p["x1"].to_numpy(np.float64) + p["x2"].to_numpy(np.float64)) / 2)
    cy = ((p["y1"].to_numpy(np.float64) + p["y2"].to_numpy(np.float64)) / 2)
    sky = ~p["masked"].to_numpy(bool)
    ts = p["timestamp"]
    ids, first, counts = np.unique(track, return_index=True, return_counts=True)
    n_sky = np.add.reduceat(sky.astype(np.int64), first)
    metric = METRICS[config.metric]
    params = dict(config.metric_params)
    need_sky = max(config.min_points, MIN_SPLINE_POINTS if config.smoothing == "spline" else 2)

    k = len(ids)
    raw_len = np.full(k, np.nan)
    raw_se = np.full(k, np.nan)
    length = np.full(k, np.nan)
    se = np.full(k, np.nan)
    value = np.full(k, np.nan)
    included = np.zeros(k, bool)
    reason = np.empty(k, object)
    for i, (a, n) in enumerate(zip(first, counts, strict=True)):
        sel = slice(a, a + n)
        s = sky[sel]
        t_i, x_i, y_i = frame[sel][s], cx[sel][s], cy[sel][s]
        if len(t_i):
            # one point per frame (SORT gives one; a duplicate frame would break the spline)
            keep = np.r_[True, np.diff(t_i) > 0]
            t_i, x_i, y_i = t_i[keep], x_i[keep], y_i[keep]
            raw_len[i] = path_length(x_i, y_i)
            raw_se[i] = chord_length(x_i, y_i)
        if n < config.min_points:
            reason[i] = f"fewer than {config.min_points} points"
            continue
        if len(t_i) < need_sky:
            reason[i] = f"fewer than {need_sky} sky points"
            continue
        if config.smoothing == "spline":
            t_s, x_s, y_s = smooth_path(t_i, x_i, y_i, sigma_px=config.sigma_px,
                                        step_px=config.step_px, max_samples=config.max_samples)
        else:
            t_s, x_s, y_s = t_i, x_i, y_i
        length[i] = path_length(x_s, y_s)
        se[i] = chord_length(x_s, y_s)
        v = float(metric(x_s, y_s, t_s, **params))
        if not np.isfinite(v):
            reason[i] = f"{config.metric} is not finite"
            continue
        value[i] = v
        included[i] = True
        reason[i] = ""
    g = pd.Series(ts.to_numpy(), index=track).groupby(level=0)
    return pd.DataFrame({
        "trajectory_id": ids,
        "points": counts.astype(np.int32),
        "sky_points": n_sky.astype(np.int32),
        "start_utc": g.min().to_numpy(),
        "end_utc": g.max().to_numpy(),
        "included": included,
        "reason": reason,
        "raw_path_length_px": raw_len,
        "raw_start_end_px": raw_se,
        "path_length_px": length,
        "start_end_px": se,
        "metric": config.metric,
        "value": value,
    })[CENSUS_COLUMNS]
