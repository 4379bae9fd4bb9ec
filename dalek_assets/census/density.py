"""Density models of log(metric) compared by held-out log-likelihood (paper, "Toy Outlier Search"
> "Toy Outlier Criteria Based on Sinuosity", ``tab:log_likelihood_comparison``).

Four models of the log-transformed metric, each fit on a seeded random train split and scored by
the summed log density of the held-out test split (the paper's "Log-Likelihood on Test Data";
higher is better): Gaussian KDEs at Silverman's, Scott's and a fixed bandwidth, and a Gaussian.

Bandwidths, in log(metric) units, by ``scipy.stats.gaussian_kde``'s conventions (the kernel's
standard deviation = the train sample's standard deviation σ (ddof = 1) × a factor):
Scott h = σ·n^(-1/5), Silverman h = σ·(3n/4)^(-1/5) (1-D), n = train size. The paper's "fixed
bandwidth of 0.1" is ambiguous — scipy's ``bw_method=0.1`` is a factor (h = 0.1σ), sklearn's
``KernelDensity(bandwidth=0.1)`` is absolute — and here it is **absolute**: h = 0.1 in log units
(``fixed_bandwidth``).

Scale: an exact KDE costs O(n·m) (n train, m test: 400,000 × 100,000 for the paper's 502,015
trajectories). Here each KDE is KDEpy's ``FFTKDE`` — linear binning on an equidistant grid and an
FFT convolution, O(n + G log G) — evaluated on a grid that covers train ∪ test with a margin and
at most h/``GRID_PER_BW`` apart, and linearly interpolated at the test points. The kernel is the
Gaussian truncated at ±``KERNEL_SUPPORT`` h (KDEpy's own Gaussian stops where it falls under 1e-4,
about 4-5 h, which would give a density of 0 to a test point that far out in the tail). Test
points where the FFT density is under ``TAIL_REL`` × its peak (round-off territory) get the exact
sum instead, over the train points near them. ``tests/test_census_density.py`` checks densities
and log-likelihoods against ``scipy.stats.gaussian_kde``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np
import pandas as pd

DENSITY_COLUMNS = ["model", "bandwidth", "log_likelihood", "n_train", "n_test", "seed", "best"]
MODELS = ["KDE (bw = Silverman)", "KDE (bw = Scott)", "KDE (bw = 0.1)", "Gaussian"]
#: Grid points per bandwidth (interpolation and binning errors scale as 1/GRID_PER_BW²).
GRID_PER_BW = 100
#: The kernel is cut at ± this many bandwidths (the Gaussian there is e^-72 ≈ 5e-32 of its peak).
KERNEL_SUPPORT = 12.0
#: Below this fraction of the peak density the FFT value is replaced by the exact sum.
TAIL_REL = 1e-9
MAX_GRID = 2**22
PLOT_POINTS = 1000


@cache
def _kernel():
    """KDEpy's own Gaussian (its normalisation goes with KDEpy's unit-ball volume), given a finite
    support so FFTKDE does not cut it at its default "practical support". Built on first use:
    KDEpy (with scipy.stats) is ~0.5 s of every run worker's start."""
    from KDEpy.kernel_funcs import Kernel, gaussian

    return Kernel(gaussian.function, var=1, support=KERNEL_SUPPORT)


def scott_bandwidth(values: np.ndarray) -> float:
    """scipy ``gaussian_kde(bw_method='scott')``'s kernel σ in 1-D: σ·n^(-1/5)."""
    v = np.asarray(values, np.float64)
    return float(np.std(v, ddof=1) * len(v) ** (-1 / 5))


def silverman_bandwidth(values: np.ndarray) -> float:
    """scipy ``gaussian_kde(bw_method='silverman')``'s kernel σ in 1-D: σ·(3n/4)^(-1/5)."""
    v = np.asarray(values, np.float64)
    return float(np.std(v, ddof=1) * (len(v) * 3 / 4) ** (-1 / 5))


def _exact_log_density(train_sorted: np.ndarray, h: float, x: np.ndarray) -> np.ndarray:
    """Exact log KDE at a few points ``x``: logsumexp over the train points within (distance to
    the nearest + 10 h) — the rest add under e^-50 each."""
    n = len(train_sorted)
    out = np.empty(len(x))
    for j, xj in enumerate(x):
        i = np.searchsorted(train_sorted, xj)
        near = min(abs(train_sorted[max(i - 1, 0)] - xj), abs(train_sorted[min(i, n - 1)] - xj))
        lo = np.searchsorted(train_sorted, xj - near - 10 * h, side="left")
        hi = np.searchsorted(train_sorted, xj + near + 10 * h, side="right")
        z = (train_sorted[lo:hi] - xj) / h
        from scipy.special import logsumexp  # lazily (start-up cost)
        out[j] = logsumexp(-0.5 * z * z) - np.log(n * h * np.sqrt(2 * np.pi))
    return out


@dataclass
class KdeFit:
    """One FFT KDE fit on ``train``: its density on a grid, and the log density at any points
    inside that grid (``log_pdf``)."""

    bandwidth: float
    grid: np.ndarray
    density: np.ndarray
    train_sorted: np.ndarray = field(repr=False)

    @classmethod
    def fit(cls, train: np.ndarray, bandwidth: float, lo: float, hi: float) -> KdeFit:
        if not bandwidth > 0:
            raise ValueError(f"bandwidth must be > 0, got {bandwidth}")
        lo, hi = lo - bandwidth, hi + bandwidth  # margin: data strictly inside the grid
        g = int(np.ceil((hi - lo) / (bandwidth / GRID_PER_BW))) + 1
        if g > MAX_GRID:
            raise ValueError(f"KDE grid of {g} points (range {hi - lo:.3g}, bw {bandwidth:.3g})")
        grid = np.linspace(lo, hi, max(g, 16))
        from KDEpy import FFTKDE

        density = FFTKDE(kernel=_kernel(), bw=bandwidth).fit(train).evaluate(grid)
        return cls(bandwidth, grid, np.asarray(density, np.float64), np.sort(train))

    def log_pdf(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        if x.size and (x.min() < self.grid[0] or x.max() > self.grid[-1]):
            raise ValueError("points outside the KDE grid")
        peak = self.density.max()
        with np.errstate(divide="ignore", invalid="ignore"):
            log_grid = np.log(np.maximum(self.density, TAIL_REL * peak))
        # linear in log f: exact for a Gaussian's log-quadratic tails up to dx²/(8h²)
        out = np.interp(x, self.grid, log_grid)
        tail = out < np.log(TAIL_REL * peak) + 1e-9
        tail |= np.interp(x, self.grid, self.density) < 2 * TAIL_REL * peak
        if tail.any():
            out[tail] = _exact_log_density(self.train_sorted, self.bandwidth, x[tail])
        return out


@dataclass
class DensityFits:
    """What ``compare_models`` fit, for the figure: each model's density on a common grid."""

    x: np.ndarray
    pdf: dict[str, np.ndarray]
    bandwidth: dict[str, float]
    log_likelihood: dict[str, float]
    gaussian_mean: float
    gaussian_sigma: float
    n_train: int
    n_test: int
    seed: int


def split(n: int, seed: int, test_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Seeded random train/test index split; the test part has round(n·test_fraction) ≥ 1."""
    if not 0 < test_fraction < 1:
        raise ValueError("test_fraction must be in (0, 1)")
    n_test = min(max(int(round(n * test_fraction)), 1), n - 2)
    perm = np.random.default_rng(seed).permutation(n)
    return perm[n_test:], perm[:n_test]


def compare_models(log_values, seed: int, test_fraction: float = 0.2,
                   fixed_bandwidth: float = 0.1) -> tuple[pd.DataFrame, DensityFits]:
    """Fit the four models to a seeded train split of ``log_values`` (finite values only) and
    score each on the test split: a CENSUS_DENSITY table (``best`` marks the highest
    log-likelihood) and the fits for ``histogram_png``."""
    v = np.asarray(log_values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) < 4:
        raise ValueError(f"need at least 4 finite values, got {len(v)}")
    tr, te = split(len(v), seed, test_fraction)
    train, test = v[tr], v[te]
    if np.std(train) == 0:
        raise ValueError("the train values are all equal: no density to estimate")
    lo, hi = float(v.min()), float(v.max())
    bws = {MODELS[0]: silverman_bandwidth(train), MODELS[1]: scott_bandwidth(train),
           MODELS[2]: float(fixed_bandwidth)}
    plot_x = np.linspace(lo - 3 * max(bws.values()), hi + 3 * max(bws.values()), PLOT_POINTS)
    ll: dict[str, float] = {}
    pdf: dict[str, np.ndarray] = {}
    for name, h in bws.items():
        kde = KdeFit.fit(train, h, float(plot_x[0]), float(plot_x[-1]))
        ll[name] = float(kde.log_pdf(test).sum())
        pdf[name] = np.exp(kde.log_pdf(plot_x))
    mu, sd = float(train.mean()), float(train.std())  # the Gaussian's maximum-likelihood fit
    ll[MODELS[3]] = float((-0.5 * ((test - mu) / sd) ** 2 - np.log(sd * np.sqrt(2 * np.pi))).sum())
    pdf[MODELS[3]] = np.exp(-0.5 * ((plot_x - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi))
    best = max(ll, key=ll.get)
    table = pd.DataFrame({
        "model": MODELS,
        "bandwidth": [bws.get(m, np.nan) for m in MODELS],
        "log_likelihood": [ll[m] for m in MODELS],
        "n_train": len(train), "n_test": len(test), "seed": int(seed),
        "best": [m == best for m in MODELS],
    })[DENSITY_COLUMNS]
    table[["n_train", "n_test", "seed"]] = table[["n_train", "n_test", "seed"]].astype(np.int64)
    fits = DensityFits(plot_x, pdf, {**bws, MODELS[3]: float("nan")}, ll, mu, sd,
                       len(train), len(test), int(seed))
    return table, fits
