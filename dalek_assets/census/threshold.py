"""The census threshold and the paper's three sinuosity bands (paper, "Toy Outlier Search" >
"Toy Outlier Criteria Based on Sinuosity").

The paper "arbitrarily" thresholds at the 75th percentile and says that this is sinuosity 3.0,
and also that ≈ 16 % (81,873 of 502,015) lie above 3.0. Both cannot hold: by definition a 25 %
of the values lie above the 75th percentile, so if 16 % lie above 3.0 the 75th percentile is
below 3.0 (it is the 84th percentile that would be 3.0). Here the threshold is either the
percentile (``percentile``, 75 by default) of the values given or a fixed metric value
(``fixed``, e.g. 3.0 for the paper's count), and a trajectory is flagged when its value is
strictly above it, as the paper's "greater than 3.0".

Bands (the paper's Figure ``fig:straigth``): [1.0, 1.2] straight (planes, birds), (1.2, 3.0]
curvilinear (birds, clouds), > 3.0 high (mostly clouds). The paper writes [1.0; 1.2] and
[1.2; 3.0] with 1.2 in both; here 1.2 belongs to the first and 3.0 to the second, so 3.0 itself
is not "greater than 3.0".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

BAND_COLUMNS = ["band", "lo", "hi", "trajectories", "fraction"]


@dataclass(frozen=True)
class Band:
    """A sinuosity interval; ``lo_closed``: whether ``lo`` itself belongs (``hi`` always does)."""

    label: str
    name: str
    lo: float
    hi: float
    lo_closed: bool

    def contains(self, v: np.ndarray) -> np.ndarray:
        above = v >= self.lo if self.lo_closed else v > self.lo
        return above & (v <= self.hi)


BANDS: tuple[Band, ...] = (
    Band("[1.0, 1.2]", "straight", 1.0, 1.2, True),
    Band("(1.2, 3.0]", "curvilinear", 1.2, 3.0, False),
    Band("> 3.0", "high", 3.0, np.inf, False),
)


def census_threshold(values, percentile: float = 75.0, fixed: float | None = None) -> float:
    """The flag threshold: ``fixed`` when given, else the ``percentile`` of the finite
    ``values`` (numpy's linear interpolation)."""
    if fixed is not None:
        return float(fixed)
    if not 0 <= percentile <= 100:
        raise ValueError("percentile must be in [0, 100]")
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if not len(v):
        raise ValueError("no finite values to take a percentile of")
    return float(np.percentile(v, percentile))


def band_labels(values) -> np.ndarray:
    """The band label of each value; "" for a value in no band (below 1.0, or NaN)."""
    v = np.asarray(values, np.float64)
    out = np.full(v.shape, "", dtype=object)
    for b in BANDS:
        out[b.contains(v)] = b.label
    return out


def band_counts(values) -> pd.DataFrame:
    """Trajectories per band (CENSUS_BANDS columns); ``fraction`` is of the finite values."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    n = len(v)
    rows = [(b.label, b.lo, b.hi, int(b.contains(v).sum())) for b in BANDS]
    out = pd.DataFrame(rows, columns=BAND_COLUMNS[:4])
    out["trajectories"] = out["trajectories"].astype(np.int64)
    out["fraction"] = out["trajectories"] / n if n else np.nan
    return out
