"""Cubic-spline smoothing of one trajectory before its metric (paper, "Toy Outlier Search":
"we fit each reconstructed trajectory with cubic splines to reduce noise and improve the accuracy
of calculated trajectory parameters").

The paper names no spline nor smoothing level. Here: a parametric cubic smoothing spline of
(x(t), y(t)) over the frame clock ``t`` (scipy's FITPACK ``splprep``, k = 3), with the smoothing
condition set by the box-centre noise σ (``sigma_px``, 1 px by default): weights 1/σ and
s = 2m (m points, two coordinates), i.e. the residuals are allowed to be as large as σ noise
would make them and no larger (scipy documents s ≈ m per coordinate when w = 1/σ). Then the
spline is sampled densely, at least every frame from first to last and at most ``step_px``
apart along the raw path, and the metric is computed on that polyline.

Why not the raw points: noise adds length. A straight track of 30 points at 2 px/frame with
σ = 1 px box-centre noise has raw sinuosity 1.26 (median of 100 tracks), smoothed 1.001; at
0.5 px/frame 3.68 vs 1.015 (``benchmarks/census_kde.py``; ``tests/test_sinuosity.py`` pins the
bounds). The price: the spline may wander up to ~σ off the path and cuts real corners — a
semicircle of 100 points at 2 px/frame reads 1.59 (π/2 = 1.571, raw 2.02), a noiseless sawtooth of
8 px teeth over 10 frames per segment reads 1.43 instead of √5 = 2.236.
Why ``splprep`` with a known σ and not a GCV-chosen smoothing spline
(``scipy.interpolate.make_smoothing_spline`` of x(t) and y(t)): on the same tracks GCV is as
accurate (straight 1.001 vs 1.001; semicircle 1.559 vs 1.599) but 90-170× slower (46 vs 4,200
tracks/s for 30 points, 15 vs 2,600 for 100; scipy 1.17 on this 2-core machine), too slow for
≈ 100,000 trajectories a month.

The frame clock is the spline parameter (not the arc length) so a gap — missed detections, or a
masked stretch removed by the census — is bridged by the spline at the object's own pace.
A cubic spline needs at least 4 points (m > k).
"""

from __future__ import annotations

import warnings

import numpy as np

#: Points a cubic (k = 3) spline needs: m > k.
MIN_SPLINE_POINTS = 4


def smooth_path(t: np.ndarray, x: np.ndarray, y: np.ndarray, *, sigma_px: float = 1.0,
                step_px: float = 1.0, max_samples: int = 100_000
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smoothed path (ts, xs, ys) of points at frames ``t`` (strictly increasing), sampled
    at least every frame and at most ``step_px`` apart (capped at ``max_samples`` samples)."""
    t = np.asarray(t, np.float64)
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    m = len(t)
    if m < MIN_SPLINE_POINTS:
        raise ValueError(f"a cubic spline needs at least {MIN_SPLINE_POINTS} points, got {m}")
    if not np.all(np.diff(t) > 0):
        raise ValueError("the frame clock t must be strictly increasing")
    if sigma_px <= 0 or step_px <= 0:
        raise ValueError("sigma_px and step_px must be > 0")
    with warnings.catch_warnings():
        # FITPACK warns (ier 1-3) when s is hard to meet exactly; the spline is still usable.
        warnings.simplefilter("ignore", RuntimeWarning)
        from scipy.interpolate import splev, splprep  # lazily (start-up cost)
        tck, _ = splprep([x, y], u=t, w=np.full(m, 1.0 / sigma_px), s=2.0 * m, k=3, quiet=1)
    raw_length = float(np.hypot(np.diff(x), np.diff(y)).sum())
    span = t[-1] - t[0]
    n = int(max(np.ceil(span) + 1, np.ceil(raw_length / step_px) + 1))
    n = min(max(n, 2), max_samples)
    ts = np.linspace(t[0], t[-1], n)
    xs, ys = splev(ts, tck)
    return ts, np.asarray(xs), np.asarray(ys)
