"""What detection recall does to the census sinuosity: measured, not argued (paper, "Unimodal
Aerial Census" > "Likelihood Analysis").

The paper argues that a 63 % recall means "an uncertainty of at least ~37 %" on the sinuosity
(missing points at the start or end of a straight track shorten the start-to-end distance by up
to 37 %), that a sawtooth's length "may be off by as much as 50 %", and combines the two to 62 %,
lowering the census threshold 3.0 to 1.14. Here the change is measured on synthetic tracks.

Tracks (all at a constant speed v px/frame along the path, one point per frame, random
orientation; m = 10, 30, 100 points; v = 0.5, 2, 10 px/frame; box centres noiseless or with
σ = 1 px Gaussian noise per coordinate):

- straight (true sinuosity 1); arc: 60° of a circle (1.047); semicircle (π/2 = 1.571);
- loop: a straight eighth, one full circle (three quarters of the length), a straight eighth
  (4.0, the census's "high sinuosity" side of 3.0);
- sawtooth: a zigzag at ±63.4° to its axis, a vertex every 5 frames (√5 = 2.236);
- zigzag: the same with a vertex every frame (every point a corner): the paper's "sawtooth" worst
  case for the length, where a lost point cuts a corner.

Each track is measured with every point (the reference S0) and after losing points (S1), both
through ``census_trajectories`` with the census's default ``CensusConfig`` (cubic spline with
σ = 1 px, chord floor 1 px, and the rule that a track needs ≥ 4 points: a track the loss leaves
with < 4 points leaves the census, counted as "< 4 pts"). The loss is

- random: each point kept with probability = recall (0.63, the paper's; 0.87 and 0.5 for
  context), the frame clock kept (the spline bridges the gaps at the object's pace);
- a run at the ends (the paper's worst case): round(0.37 m) points from the start, from the end,
  or split between both.

The fractional change is S1 / S0 − 1 on the same track (same noise), so it isolates the point
loss from the smoothing bias (S0 vs the true value is in the tables too). "<-62%" is the share
of tracks that lose more than the paper's 62 % (what the threshold 1.14 = 3 x 0.38 is meant to
cover), ">+62%" those that gain more. "x3 dn/up" counts the
included tracks that land on the other side of 3.0 after the loss (down = S0 > 3 ≥ S1, a flag
lost; up = a spurious flag), likewise for the paper's lowered threshold 1.14. "thr95" is the
threshold that would still catch 95 % of the tracks with S0 > 3 after the loss (the 5th
percentile of their S1): the measured counterpart of the paper's 1.14. Not modelled: a missed
detection that breaks a SORT track in two (here a track only loses points).

    nice .venv/bin/python benchmarks/census_recall.py [--n 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from dalek_assets.census.census import CensusConfig, census_trajectories
from dalek_assets.census.metrics import sinuosity

SHAPES = ("straight", "arc", "semicircle", "loop", "sawtooth", "zigzag")
POINTS = (10, 30, 100)
SPEEDS = (0.5, 2.0, 10.0)
NOISES = (0.0, 1.0)
RECALLS = (0.87, 0.63, 0.5)
END_RUNS = ("start", "end", "both")
PAPER_RECALL = 0.63
PAPER_FRAC = 0.62
THRESHOLDS = (3.0, 1.14)
SAW_ANGLE = np.arctan(2.0)  # 1 / cos = √5
SAW_FRAMES = {"sawtooth": 5, "zigzag": 1}  # frames per straight segment


def _arc(s: np.ndarray, turn: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """A circular arc turning ``turn`` rad over ``length``, at arc lengths ``s``."""
    r = length / turn
    a = s / r
    return r * np.sin(a), r * (1 - np.cos(a))


def shape_xy(shape: str, m: int, v: float) -> tuple[np.ndarray, np.ndarray]:
    """The noiseless path of ``m`` points, one per frame, ``v`` px/frame along the path."""
    length = v * (m - 1)
    s = v * np.arange(m, dtype=float)
    if shape == "straight":
        return s, np.zeros(m)
    if shape == "arc":
        return _arc(s, np.pi / 3, length)
    if shape == "semicircle":
        return _arc(s, np.pi, length)
    if shape == "loop":
        a, c = length / 8, 3 * length / 4
        x, y = _arc(np.clip(s - a, 0, c), 2 * np.pi, c)
        return x + np.clip(s, None, a) + np.clip(s - a - c, 0, None), y
    if shape in SAW_FRAMES:
        seg = SAW_FRAMES[shape] * v
        phase = s % (2 * seg)
        d = np.where(phase < seg, phase, 2 * seg - phase)  # along the slope, 0..seg..0
        return s * np.cos(SAW_ANGLE), d * np.sin(SAW_ANGLE)
    raise ValueError(shape)


def variants(m: int, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Keep masks (n, m) by variant name: all points, random losses, runs lost at the ends."""
    out = {"all": np.ones((n, m), bool)}
    for r in RECALLS:
        out[f"random {r:.2f}"] = rng.random((n, m)) < r
    k = int(round((1 - PAPER_RECALL) * m))
    idx = np.arange(m)
    out["start"] = np.broadcast_to(idx >= k, (n, m))
    out["end"] = np.broadcast_to(idx < m - k, (n, m))
    out["both"] = np.broadcast_to((idx >= k // 2) & (idx < m - (k - k // 2)), (n, m))
    return out


def _points(x: np.ndarray, y: np.ndarray, masks: dict[str, np.ndarray]) -> pd.DataFrame:
    """``tracks`` rows of every variant: track_id = variant index × n + track."""
    n, m = x.shape
    frame = np.broadcast_to(np.arange(m, dtype=float), (n, m))
    parts = []
    for j, keep in enumerate(masks.values()):
        tid = np.broadcast_to((j * n + np.arange(n))[:, None], (n, m))
        parts.append((tid[keep], frame[keep], x[keep], y[keep]))
    tid, fr, cx, cy = (np.concatenate(c) for c in zip(*parts, strict=True))
    return pd.DataFrame({
        "track_id": tid, "frame": fr, "x1": cx - 3, "x2": cx + 3, "y1": cy - 2, "y2": cy + 2,
        "masked": False,
        "timestamp": pd.Timestamp("2024-01-10", tz="UTC") + pd.to_timedelta(fr / 10, unit="s"),
    })


def _census(pts: pd.DataFrame, config: CensusConfig, k: int) -> pd.DataFrame:
    """The census rows of track ids 0..k-1 in order; a track that lost every point (no row)
    reads as excluded."""
    c = census_trajectories(pts, config).set_index("trajectory_id")
    c = c.reindex(np.arange(k))
    c["included"] = c["included"].fillna(False).astype(bool)
    return c


def measure(n: int, seed: int) -> pd.DataFrame:
    """One row per (shape, m, v, noise, variant, track): S0, S1 (smoothed and raw)."""
    rng = np.random.default_rng(seed)
    smooth, raw = CensusConfig(), CensusConfig(smoothing="none")
    rows = []
    for shape in SHAPES:
        for m in POINTS:
            for v in SPEEDS:
                x0, y0 = shape_xy(shape, m, v)
                true = sinuosity(x0, y0)
                for noise in NOISES:
                    a = rng.uniform(0, 2 * np.pi, n)[:, None]
                    x = 320 + x0 * np.cos(a) - y0 * np.sin(a) + rng.normal(0, noise, (n, m))
                    y = 256 + x0 * np.sin(a) + y0 * np.cos(a) + rng.normal(0, noise, (n, m))
                    masks = variants(m, n, rng)
                    pts = _points(x, y, masks)
                    cs = _census(pts, smooth, len(masks) * n)
                    sub = {k: masks[k] for k in ("all", f"random {PAPER_RECALL:.2f}")}
                    cr = _census(_points(x, y, sub), raw, len(sub) * n)
                    for j, name in enumerate(masks):
                        s = cs.iloc[j * n:(j + 1) * n]
                        rec = {"shape": shape, "m": m, "v": v, "noise": noise, "true": true,
                               "variant": name, "S0": cs["value"].to_numpy()[:n],
                               "S1": s["value"].to_numpy(), "in1": s["included"].to_numpy()}
                        if name in sub:
                            r = cr.iloc[list(sub).index(name) * n:][:n]
                            rec["R0"] = cr["value"].to_numpy()[:n]
                            rec["R1"] = r["value"].to_numpy()
                        rows.append(pd.DataFrame(rec))
    return pd.concat(rows, ignore_index=True)


def summary(d: pd.DataFrame, s0: str = "S0", s1: str = "S1") -> pd.Series:
    """The distribution of the fractional change S1 / S0 − 1 of one group of tracks."""
    ok = d["in1"].to_numpy() & np.isfinite(d[s1].to_numpy())
    a, b = d[s0].to_numpy()[ok], d[s1].to_numpy()[ok]
    c = b / a - 1
    out = {"tracks": len(d), "<4 pts %": 100 * (1 - ok.mean()), "true": d["true"].median(),
           "S0 med": np.median(a), "med %": 100 * np.median(c),
           "p16 %": 100 * np.percentile(c, 16), "p84 %": 100 * np.percentile(c, 84),
           "p95|.| %": 100 * np.percentile(np.abs(c), 95),
           "<-62% %": 100 * np.mean(c < -PAPER_FRAC), ">+62% %": 100 * np.mean(c > PAPER_FRAC)}
    for thr in THRESHOLDS:
        dn, up = np.mean((a > thr) & (b <= thr)), np.mean((a <= thr) & (b > thr))
        out[f"x{thr:g} dn/up %"] = f"{100 * dn:.1f}/{100 * up:.1f}"
    hi = a > 3.0
    out["S0>3 %"] = 100 * hi.mean()
    out["thr95"] = np.percentile(b[hi], 5) if hi.sum() >= 20 else np.nan
    return pd.Series(out)


def _table(d: pd.DataFrame, by: list[str], **kw) -> pd.DataFrame:
    return d.groupby(by, sort=False).apply(lambda g: summary(g, **kw), include_groups=False)


def _print(title: str, t: pd.DataFrame) -> None:
    print(f"\n{title}")
    print(t.to_string(float_format=lambda x: f"{x:.3g}" if abs(x) < 10 else f"{x:.1f}"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=300, help="tracks per (shape, m, v, noise) cell")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    d = measure(args.n, args.seed)
    dt = time.perf_counter() - t0
    print(f"{args.n} tracks per (shape, points {POINTS}, px/frame {SPEEDS}, σ {NOISES}) cell, "
          f"seed {args.seed}; census_trajectories default CensusConfig; {dt:.0f} s")
    rnd = d[d["variant"].str.startswith("random")]
    _print("1. random loss (keep probability = recall), all m and v pooled; change = S1/S0 - 1",
           _table(rnd, ["variant", "shape", "noise"]))
    paper = d[d["variant"] == f"random {PAPER_RECALL:.2f}"]
    _print(f"2. random loss at recall {PAPER_RECALL}, σ = 1 px, per cell",
           _table(paper[paper["noise"] == 1.0], ["shape", "m", "v"]).drop(
               columns=["tracks", "x1.14 dn/up %"]))
    ends = d[d["variant"].isin(END_RUNS)]
    _print(f"3. a run of round({1 - PAPER_RECALL:.2f} m) points lost at the ends (the paper's "
           "worst case), all m and v pooled", _table(ends, ["variant", "shape", "noise"]))
    _print(f"4. raw (unsmoothed) sinuosity, random loss at recall {PAPER_RECALL}, all m and v "
           "pooled (S0/S1 here: raw, all points / after the loss)",
           _table(paper, ["shape", "noise"], s0="R0", s1="R1").drop(columns=["thr95"]))
    _print(f"5. pooled over every shape, m, v and σ (equal weight per cell), recall "
           f"{PAPER_RECALL}", _table(d[d["variant"].isin([f"random {PAPER_RECALL:.2f}",
                                                             *END_RUNS])], ["variant"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
