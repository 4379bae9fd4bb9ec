"""Outlier metrics of one trajectory (paper, "Unimodal Aerial Census" > "Toy Outlier Search" >
"Toy Outlier Criteria Based on Sinuosity").

A metric is a plain function ``f(x, y, t, **params) -> float`` of a path: pixel coordinates
``x, y`` (the census passes the smoothed path sampled densely, see ``smoothing.py``) and its
clock ``t`` in frames (10 fps). ``METRICS`` maps a name to the function, so another outlier search
swaps the metric by name (``CensusConfig(metric=...)``) and keeps the rest of the chain.

Sinuosity (the paper): path length ÷ the straight-line distance from start to end. The paper
does not say what happens when start = end (a closed loop, or an object that barely moves: a
cloud), where the ratio is infinite or 0/0. Here the chord is floored at the position precision
``chord_floor_px`` (1 px by default: the box-centre precision), and the result clipped at 1::

    sinuosity = max(1, L / max(D, chord_floor_px))

so it is finite, ≥ 1 (its log ≥ 0) for every path, equals L / D whenever D ≥ the floor (every
path that moves more than a pixel from start to end), and is 1 for a path shorter than the floor
(nothing measurable moved). A closed loop of length L scores L / 1 px.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: Default chord floor: the position precision of a box centre, px.
CHORD_FLOOR_PX = 1.0


def path_length(x: np.ndarray, y: np.ndarray) -> float:
    """Sum of the straight steps between consecutive points, px."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    if len(x) < 2:
        return 0.0
    return float(np.hypot(np.diff(x), np.diff(y)).sum())


def chord_length(x: np.ndarray, y: np.ndarray) -> float:
    """Straight-line distance from the first point to the last, px."""
    if len(x) < 1:
        return 0.0
    return float(np.hypot(x[-1] - x[0], y[-1] - y[0]))


def sinuosity(x: np.ndarray, y: np.ndarray, t: np.ndarray | None = None, *,
              chord_floor_px: float = CHORD_FLOOR_PX) -> float:
    """Path length ÷ start-to-end distance, with the chord floored at ``chord_floor_px`` and the
    ratio clipped at 1 (module docstring): finite and ≥ 1 for every path, start = end included.
    ``t`` is unused (the metric is geometric)."""
    if chord_floor_px <= 0:
        raise ValueError("chord_floor_px must be > 0 (it keeps start = end finite)")
    length = path_length(x, y)
    chord = chord_length(x, y)
    return max(1.0, length / max(chord, chord_floor_px))


def mean_speed_px_s(x: np.ndarray, y: np.ndarray, t: np.ndarray, *, fps: float = 10.0) -> float:
    """Apparent mean speed, px/s: path length ÷ duration (``t`` in frames). Not a paper metric:
    it is here to show (and test) that the census takes any registered metric."""
    t = np.asarray(t, np.float64)
    duration = (t[-1] - t[0]) / fps if len(t) > 1 else 0.0
    return path_length(x, y) / duration if duration > 0 else float("nan")


#: Outlier metrics by name; ``CensusConfig.metric`` picks one.
METRICS: dict[str, Callable[..., float]] = {
    "sinuosity": sinuosity,
    "mean_speed_px_s": mean_speed_px_s,
}
