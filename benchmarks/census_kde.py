"""Census density comparison at the paper's scale, and the census smoothing speed and bias.

1. 500,000 synthetic sinuosities (seeded; a skewed mixture shaped like the paper's: half
   straight, 1-1.2; a third curvilinear, 1.2-3; ≈ 16 % past 3): the full four-model comparison of
   ``tab:log_likelihood_comparison`` (80/20 held-out split), timed end to end; target < 30 s.
2. The exact O(n·m) KDE (``scipy.stats.gaussian_kde``, the naive reference) timed on a
   subsample and extrapolated to the full n_train × n_test, for the three KDEs.
3. ``census_trajectories`` throughput (trajectories/s) on synthetic track points: straight,
   curved and wandering tracks of 4-300 points with 1 px box-centre noise.
4. Smoothing bias: median sinuosity, raw vs spline-smoothed (σ = 1 px), of straight tracks,
   semicircles and a sawtooth with σ = 1 px box-centre noise (100 tracks each; the px/frame of
   the sawtooth is its mean speed along x); and scipy's GCV smoothing spline, the alternative,
   on two of those rows: accuracy and tracks/s.

    nice python benchmarks/census_kde.py [--n 500000] [--png out.png]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
from scipy.stats import gaussian_kde

from dalek_assets.census.census import CensusConfig, census_trajectories
from dalek_assets.census.density import MODELS, compare_models, split
from dalek_assets.census.density_plots import histogram_png
from dalek_assets.census.metrics import sinuosity
from dalek_assets.census.smoothing import smooth_path
from dalek_assets.census.threshold import band_counts, census_threshold


def _track(shape: str, m: int, v: float):
    """A noiseless straight line or semicircle of ``m`` points at ``v`` px/frame."""
    t = np.arange(m, dtype=float)
    if shape == "straight":
        return t, v * t * 0.8, v * t * 0.6
    r = v * (m - 1) / np.pi
    return t, r * np.cos(np.pi * t / (m - 1)), r * np.sin(np.pi * t / (m - 1))


def synthetic_sinuosities(n: int, seed: int = 0) -> np.ndarray:
    """Sinuosity ≥ 1: log s from a three-part mixture (straight / curvilinear / cloud-like)."""
    rng = np.random.default_rng(seed)
    part = rng.choice(3, n, p=[0.50, 0.34, 0.16])
    log_s = np.select(
        [part == 0, part == 1],
        [np.abs(rng.normal(0.0, 0.07, n)), np.abs(rng.normal(0.45, 0.25, n))],
        np.log(3.0) + np.abs(rng.normal(0.0, 0.9, n)))
    return np.exp(log_s)


def track_points(n_tracks: int, seed: int = 1, sigma: float = 1.0) -> pd.DataFrame:
    """Synthetic ``tracks`` rows: box centres on straight, curved and wandering paths + noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n_tracks):
        n = int(np.clip(rng.lognormal(np.log(40), 0.9), 4, 300))
        t = np.cumsum(rng.choice([1, 1, 1, 2, 3], n))  # some missed frames
        kind = k % 3
        v = rng.uniform(0.5, 8)
        if kind == 0:
            a = rng.uniform(0, 2 * np.pi)
            x, y = v * t * np.cos(a), v * t * np.sin(a)
        elif kind == 1:
            r = v * t[-1] / rng.uniform(1, 6)
            a = v * t / r
            x, y = r * np.cos(a), r * np.sin(a)
        else:
            x, y = np.cumsum(rng.normal(0, v, n)), np.cumsum(rng.normal(0, v, n))
        cx, cy = 320 + x + rng.normal(0, sigma, n), 256 + y + rng.normal(0, sigma, n)
        rows.append(pd.DataFrame({"track_id": k, "frame": t, "x1": cx - 3, "x2": cx + 3,
                                  "y1": cy - 2, "y2": cy + 2, "masked": False}))
    df = pd.concat(rows, ignore_index=True)
    df["timestamp"] = pd.Timestamp("2024-01-10", tz="UTC") + pd.to_timedelta(df["frame"] / 10,
                                                                               unit="s")
    return df


def smoothing_bias(seed: int = 2, n_tracks: int = 100, sigma: float = 1.0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for shape in ("straight", "semicircle"):
        for m in (10, 30, 100):
            for v in (0.5, 2.0, 10.0):
                t, x0, y0 = _track(shape, m, v)
                raw, smooth = [], []
                for _ in range(n_tracks):
                    x, y = x0 + rng.normal(0, sigma, m), y0 + rng.normal(0, sigma, m)
                    raw.append(sinuosity(x, y))
                    smooth.append(sinuosity(*smooth_path(t, x, y, sigma_px=sigma)[1:]))
                rows.append((shape, m, v, sinuosity(x0, y0), np.median(raw), np.median(smooth),
                             np.percentile(smooth, 90)))
    # a real zigzag: 10 teeth 4 px wide and 8 px high, 10 frames per segment (sqrt(5) = 2.236)
    xs = np.linspace(0, 40, 101)
    ys = np.interp(xs, 4.0 * np.arange(11), np.where(np.arange(11) % 2, 8.0, 0.0))
    t = np.arange(101.0)
    for noise in (0.0, sigma):
        raw, smooth = [], []
        for _ in range(n_tracks if noise else 1):
            x, y = xs + rng.normal(0, noise, 101), ys + rng.normal(0, noise, 101)
            raw.append(sinuosity(x, y))
            smooth.append(sinuosity(*smooth_path(t, x, y, sigma_px=sigma)[1:]))
        rows.append((f"sawtooth{'' if noise else ' (no noise)'}", 101, 0.9, np.sqrt(5),
                     np.median(raw), np.median(smooth), np.percentile(smooth, 90)))
    return pd.DataFrame(rows, columns=["shape", "points", "px_per_frame", "true",
                                       "raw_median", "smoothed_median", "smoothed_p90"])


def gcv_comparison(seed: int = 3, n_tracks: int = 50) -> None:
    """The alternative smoother: scipy's GCV smoothing spline of x(t) and y(t) separately
    (``make_smoothing_spline``, lam chosen per track), accuracy and speed against ours."""
    from scipy.interpolate import make_smoothing_spline

    rng = np.random.default_rng(seed)
    for shape, m, v in (("straight", 30, 2.0), ("semicircle", 100, 2.0)):
        t, x0, y0 = _track(shape, m, v)
        ours, gcv, t_ours, t_gcv = [], [], 0.0, 0.0
        for _ in range(n_tracks):
            x, y = x0 + rng.normal(0, 1, m), y0 + rng.normal(0, 1, m)
            t0 = time.perf_counter()
            ours.append(sinuosity(*smooth_path(t, x, y)[1:]))
            t1 = time.perf_counter()
            dense = np.arange(t[0], t[-1] + 1)
            gcv.append(sinuosity(make_smoothing_spline(t, x)(dense),
                                 make_smoothing_spline(t, y)(dense)))
            t2 = time.perf_counter()
            t_ours, t_gcv = t_ours + t1 - t0, t_gcv + t2 - t1
        print(f"{shape}, {m} points, {v} px/frame, true {sinuosity(x0, y0):.3f}: splprep "
              f"median {np.median(ours):.3f} at {n_tracks / t_ours:,.0f} tracks/s; GCV "
              f"make_smoothing_spline median {np.median(gcv):.3f} at {n_tracks / t_gcv:,.1f} "
              f"tracks/s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=500_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--exact-train", type=int, default=20_000)
    ap.add_argument("--exact-test", type=int, default=5_000)
    ap.add_argument("--tracks", type=int, default=3_000)
    ap.add_argument("--png", help="write fig:histogram here")
    args = ap.parse_args()

    s = synthetic_sinuosities(args.n, args.seed)
    t0 = time.perf_counter()
    log_s = np.log(s)
    table, fits = compare_models(log_s, seed=args.seed)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    png = histogram_png(log_s, fits)
    t_png = time.perf_counter() - t0
    print(f"n = {args.n:,} synthetic sinuosities (seed {args.seed}); n_train = "
          f"{fits.n_train:,}, n_test = {fits.n_test:,}")
    print(f"four-model comparison: {t_fit:.2f} s (target < 30 s); fig:histogram PNG "
          f"{t_png:.2f} s, {len(png):,} bytes")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    thr = census_threshold(s)
    print(f"75th percentile: {thr:.3f}; above 3.0: {(s > 3).mean():.1%}")
    print(band_counts(s).to_string(index=False))
    if args.png:
        with open(args.png, "wb") as fh:
            fh.write(png)

    # The exact KDE, O(n_train · n_test): timed on a subsample, extrapolated.
    tr, te = split(args.n, args.seed, 0.2)
    sub_tr, sub_te = log_s[tr[: args.exact_train]], log_s[te[: args.exact_test]]
    total = 0.0
    for name, bw in zip(MODELS[:3], table["bandwidth"][:3], strict=True):
        kde = gaussian_kde(sub_tr, bw_method=bw / np.std(sub_tr, ddof=1))
        t0 = time.perf_counter()
        kde.logpdf(sub_te)
        dt = time.perf_counter() - t0
        full = dt * (len(tr) * len(te)) / (len(sub_tr) * len(sub_te))
        total += full
        print(f"exact scipy gaussian_kde {name}: {dt:.2f} s for {len(sub_tr):,} x "
              f"{len(sub_te):,} -> {full:,.0f} s extrapolated to {len(tr):,} x {len(te):,}")
    print(f"exact, three KDEs, extrapolated: {total:,.0f} s = {total / 3600:.1f} h "
          f"({total / t_fit:,.0f} x the FFT comparison)")

    pts = track_points(args.tracks)
    t0 = time.perf_counter()
    census = census_trajectories(pts, CensusConfig())
    dt = time.perf_counter() - t0
    print(f"census_trajectories: {len(census):,} trajectories ({len(pts):,} points, median "
          f"{int(pts.groupby('track_id').size().median())} per track) in {dt:.2f} s = "
          f"{len(census) / dt:,.0f} trajectories/s; 100,000 a month: "
          f"{1e5 * dt / len(census):.0f} s")
    print("smoothing bias, σ = 1 px box-centre noise, 100 tracks per row:")
    print(smoothing_bias().to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    print("the GCV alternative, 50 tracks each (σ = 1 px noise):")
    gcv_comparison()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
