"""The paper's ADS-B performance figures as PNG bytes, and the report writer.

Paper, "Performance Evaluations Using ADS-B-Equipped Aircraft": ``fig:adsb_eff`` (average daily
counts, efficiency and acceptance vs distance; both vs apparent size with the record histogram),
``fig:adsb_size`` (vs real length), ``fig:adsb_weather`` (the paper's ``fig:adsb_cloud`` and
``fig:adsb_temp``: precipitation, visibility, relative humidity, temperature), ``fig:adsb_pos``
(camera, image x, image y) and ``fig:adsb_mosaic`` (detected / in range per camera, 80 x 64 px
bins, white = no aircraft in range or the bin wholly inside the treeline mask). Error bars: the
paper's Poisson propagation; the Clopper-Pearson interval is drawn behind them (wide, pale),
since the sets are nested (k out of n).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .acceptance import SETS, AcceptanceResult

__all__ = ["FIGURES", "figures", "write_report"]

FIGURES = ("adsb_eff", "adsb_size", "adsb_weather", "adsb_pos", "adsb_mosaic")
_LABELS = {
    "slant_range_km": "distance (slant range, km)", "apparent_size_px": "apparent size (px)",
    "length_m": "aircraft length (m)", "precipitation_mm": "precipitation (mm/h)",
    "visibility_km": "visibility (km)", "relative_humidity_pct": "relative humidity (%)",
    "temperature_c": "temperature (°C)", "camera": "camera", "x_px": "image x (px, 0 = left)",
    "y_px": "image y (px, 0 = top)",
}
_SET_LABELS = {"in_range": "in range (1)", "viewable": "viewable (1-3)",
               "recorded": "recorded (1-4)", "detected": "detected (1-5)"}


def _pyplot():
    """matplotlib.pyplot on the Agg backend, imported on first use: it costs ~0.5 s, which the
    code location would otherwise pay in every run worker, also in runs that draw nothing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return buf.getvalue()


def _rows(result: AcceptanceResult, var: str):
    b = result.binned[result.binned["variable"] == var]
    return b[b["in_range"] > 0] if len(b) else b


def _x(b):
    """Plot positions: bin centres, open-ended last bins drawn one unit past their edge."""
    x = b["center"].to_numpy(dtype=float)
    lo = b["lo"].to_numpy(dtype=float)
    hi = b["hi"].to_numpy(dtype=float)
    return np.where(np.isfinite(hi), x, lo + 0.5)


def _ratio(ax, b, name: str, label: str, color: str, offset: float = 0.0):
    keep = b[name].notna().to_numpy()
    if not keep.any():
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
        return
    bb = b[keep]
    x = _x(bb) + offset
    cp = np.vstack([bb[name] - bb[f"{name}_cp_lo"], bb[f"{name}_cp_hi"] - bb[name]])
    ax.errorbar(x, bb[name], yerr=cp, fmt="none", ecolor=color, alpha=0.25, elinewidth=6)
    ax.errorbar(x, bb[name], yerr=bb[f"{name}_sigma"].fillna(0.0), fmt="o", ms=4, color=color,
                capsize=2, label=label)
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)


def fig_eff(result: AcceptanceResult) -> bytes:
    fig = _pyplot().figure(figsize=(12, 9))
    gs = fig.add_gridspec(3, 2, width_ratios=[2, 1.2])
    b = _rows(result, "slant_range_km")
    ax = fig.add_subplot(gs[0, 0])
    d = result.daily
    for s in SETS:
        ds = d[(d["set"] == s)]
        ds = ds[ds["bin"].isin(b["bin"])]
        ax.step((ds["lo_km"] + ds["hi_km"]) / 2, ds["per_day"], where="mid", label=_SET_LABELS[s])
    ax.set_ylabel("aircraft per day")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(gs[1, 0])
    _ratio(ax, b, "efficiency", "efficiency", "C3")
    ax.set_ylabel("efficiency")
    ax = fig.add_subplot(gs[2, 0])
    _ratio(ax, b, "acceptance", "acceptance", "C0")
    ax.set_ylabel("acceptance")
    ax.set_xlabel(_LABELS["slant_range_km"])
    s = _rows(result, "apparent_size_px")
    ax = fig.add_subplot(gs[0:2, 1])
    _ratio(ax, s, "acceptance", "acceptance", "C0", -0.08)
    _ratio(ax, s, "efficiency", "efficiency", "C3", 0.08)
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[2, 1])
    ax.bar(_x(s), s["records_recorded"], width=0.8, color="0.6")
    ax.set_ylabel("recorded ADS-B records")
    ax.set_xlabel(_LABELS["apparent_size_px"])
    return _png(fig)


def _panels(result: AcceptanceResult, variables, title: str) -> bytes:
    fig, axes = _pyplot().subplots(1, len(variables), figsize=(4.5 * len(variables), 3.8),
                             squeeze=False)
    for ax, var in zip(axes[0], variables, strict=True):
        b = _rows(result, var)
        _ratio(ax, b, "acceptance", "acceptance", "C0", -0.02 * _step(b))
        _ratio(ax, b, "efficiency", "efficiency", "C3", 0.02 * _step(b))
        ax.set_xlabel(_LABELS[var])
        if var == "camera":
            ax.set_xticks(b["lo"].to_numpy())
    axes[0][0].set_ylabel("fraction")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    return _png(fig)


def _step(b) -> float:
    x = _x(b)
    return float(np.median(np.diff(x))) if x.size > 1 else 1.0


def fig_mosaic(result: AcceptanceResult) -> bytes:
    m = result.mosaic
    cams = sorted(m["camera"].unique()) if len(m) else []
    ncol = 4
    nrow = max(1, -(-len(cams) // ncol))
    fig, axes = _pyplot().subplots(nrow, ncol, figsize=(4 * ncol, 3.4 * nrow), squeeze=False)
    im = None
    for ax in axes.ravel():
        ax.axis("off")
    for ax, cam in zip(axes.ravel(), cams, strict=False):
        c = m[m["camera"] == cam]
        nx, ny = int(c["bin_x"].max()) + 1, int(c["bin_y"].max()) + 1
        grid = np.full((ny, nx), np.nan)
        frac = c["fraction"].to_numpy(dtype=float)
        frac = np.where(c["mask_fraction"].to_numpy(dtype=float) >= 1.0, np.nan, frac)
        grid[c["bin_y"].to_numpy(), c["bin_x"].to_numpy()] = frac  # NaN = white
        x1, y1 = float(c["x_hi"].max()), float(c["y_hi"].max())
        im = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", extent=(-0.5, x1, y1, -0.5))
        ax.axis("on")
        ax.set_title(f"camera {cam}")
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), label="detected / in range", shrink=0.8)
    return _png(fig)


def figures(result: AcceptanceResult) -> dict[str, bytes]:
    """{figure name: PNG bytes} for the Dagster metadata and the report."""
    return {
        "adsb_eff": fig_eff(result),
        "adsb_size": _panels(result, ["length_m"], "vs real length"),
        "adsb_weather": _panels(result, ["precipitation_mm", "visibility_km",
                                         "relative_humidity_pct", "temperature_c"], "vs weather"),
        "adsb_pos": _panels(result, ["camera", "x_px", "y_px"], "vs camera and image position"),
        "adsb_mosaic": fig_mosaic(result),
    }


def write_report(result: AcceptanceResult, out_dir) -> list[Path]:
    """Write every figure as PNG and every table as CSV under ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, png in figures(result).items():
        p = out / f"{name}.png"
        p.write_bytes(png)
        paths.append(p)
    for name in ("summary", "binned", "daily", "mosaic"):
        p = out / f"{name}.csv"
        getattr(result, name).to_csv(p, index=False)
        paths.append(p)
    return paths


def fig_size_distribution(dist) -> bytes:
    """fig:adsb_size, middle and right: real length vs local hour, vs apparent size."""
    fig, axes = _pyplot().subplots(1, 2, figsize=(10, 3.8))
    for ax, (name, xlabel) in zip(axes, (("hour_length", "local hour of day"),
                                         ("apparent_length", "apparent size (px)")),
                                  strict=True):
        d = dist[dist["histogram"] == name]
        xe = np.unique(np.r_[d["x_lo"], d["x_hi"]])
        ye = np.unique(np.r_[d["y_lo"], d["y_hi"]])
        xe, ye = np.where(np.isfinite(xe), xe, xe[np.isfinite(xe)].max() + 1), \
            np.where(np.isfinite(ye), ye, ye[np.isfinite(ye)].max() + 10)
        grid = np.zeros((ye.size - 1, xe.size - 1))
        for r in d.itertuples():
            i = np.searchsorted(ye, r.y_lo if np.isfinite(r.y_lo) else ye[-2])
            j = np.searchsorted(xe, r.x_lo if np.isfinite(r.x_lo) else xe[-2])
            grid[min(i, grid.shape[0] - 1), min(j, grid.shape[1] - 1)] += r.aircraft
        mesh = ax.pcolormesh(xe, ye, np.where(grid > 0, grid, np.nan), cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="aircraft-days")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("real length (m)")
    fig.tight_layout()
    return _png(fig)
