"""``fig:euler_orientation``: the weekly refit's orientation angles with error bars (PNG bytes).

Paper, "Monitoring Camera Orientation Changes", Figure ``fig:euler_orientation``: the Euler angles
of a camera's rotation per week, error bars from the inverse Hessian, the values in use as dashed
lines. Here one panel per camera-frame angle (pitch, yaw, roll; ``notes/i11/shared.md``), one
colour per camera. Departures from the paper, and why: the angles are the camera-frame change
``R @ R_base.T`` (Rodrigues vector) from each camera's first reference in the rows rather than
(az, el, roll), so the zenith camera (gimbal lock) is plotted like the others and the alarm's
threshold is a band of the same quantity; the dashed line is the calibration in force each week
(it steps where a refit was adopted), the shaded band that line +- the alarm threshold. Default
error bars: the per-aircraft cluster-robust errors (:mod:`.extrinsic` says why), ``errors=
"hessian"`` for the paper's inverse-Hessian ones. Weeks without a fit (status "not enough
aircraft", ...) are marked at the reference with an x.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd

from .extrinsic import ANGLE_NAMES, camera_frame_angles

__all__ = ["euler_orientation_figure", "orientation_series"]


def _pyplot():
    """matplotlib.pyplot on the Agg backend, imported on first use: it costs ~0.5 s, which the
    code location would otherwise pay in every run worker, also in runs that draw nothing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _matrix(v) -> np.ndarray | None:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return None
    a = np.asarray(v, dtype=float)
    return a.reshape(3, 3) if a.size == 9 and np.all(np.isfinite(a)) else None


def orientation_series(rows: pd.DataFrame, errors: str = "cluster") -> pd.DataFrame:
    """Plot values per row: camera, week, status, ``{angle}`` and ``{angle}_ref`` (deg, from the
    camera's first reference ``rotation_ref``), ``{angle}_err``. Without ``rotation`` and
    ``rotation_ref`` (flattened 3x3; or ``R``, ``R_ref``) the stored changes are used and the
    reference is 0."""
    if errors not in ("cluster", "hessian"):
        raise ValueError(f"errors must be 'cluster' or 'hessian', not {errors!r}")
    df = rows.copy()
    if "camera" not in df:
        df["camera"] = 0
    df["week"] = pd.to_datetime(df["week"].astype(str))
    df = df.sort_values(["camera", "week"], kind="stable").reset_index(drop=True)
    out = df[["camera", "week", "status"]].copy()
    for new, old in (("rotation", "R"), ("rotation_ref", "R_ref")):
        if new not in df and old in df:
            df[new] = df[old]
    has_R = "rotation" in df and "rotation_ref" in df
    vals = np.full((len(df), 3), np.nan)
    refs = np.zeros((len(df), 3))
    base: dict = {}
    for i, r in enumerate(df.itertuples(index=False)):
        ok = r.status == "ok"
        if has_R and _matrix(r.rotation_ref) is not None:
            Rref = _matrix(r.rotation_ref)
            b = base.setdefault(r.camera, Rref)
            refs[i] = camera_frame_angles(Rref, b)
            if ok and _matrix(r.rotation) is not None:
                vals[i] = camera_frame_angles(_matrix(r.rotation), b)
        elif ok:
            vals[i] = [getattr(r, f"{n}_deg") for n in ANGLE_NAMES]
    for k, n in enumerate(ANGLE_NAMES):
        out[n] = vals[:, k]
        out[f"{n}_ref"] = refs[:, k]
        err = df[f"{n}_err_deg"].to_numpy(dtype=float)
        col = f"{n}_err_cluster_deg"
        if errors == "cluster" and col in df:
            cl = df[col].to_numpy(dtype=float)
            err = np.where(np.isfinite(cl), cl, err)
        out[f"{n}_err"] = err
    return out


def euler_orientation_figure(rows: pd.DataFrame, *, threshold_deg: float = 1.0,
                             errors: str = "cluster", title: str | None = None) -> bytes:
    """PNG of ``fig:euler_orientation`` from ``extrinsic_refit`` rows (``RefitResult.to_row()``
    plus ``camera`` and ``week``, the partition's Monday), one camera or several."""
    s = orientation_series(rows, errors)
    cams = list(dict.fromkeys(s["camera"].tolist()))
    plt = _pyplot()
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    shift = pd.Timedelta(hours=6)
    marked: set = set()
    for ci, cam in enumerate(cams):
        c = colors[ci % len(colors)]
        g = s[s["camera"] == cam]
        x = g["week"] + (ci - (len(cams) - 1) / 2) * shift
        ok = (g["status"] == "ok").to_numpy()
        for ax, n in zip(axes, ANGLE_NAMES, strict=True):
            ref = g[f"{n}_ref"].to_numpy(dtype=float)
            ax.fill_between(g["week"], ref - threshold_deg, ref + threshold_deg, step="mid",
                            color=c, alpha=0.08, lw=0)
            ax.plot(g["week"], ref, ls="--", color=c, lw=1, drawstyle="steps-mid")
            ax.errorbar(x[ok], g.loc[ok, n], yerr=g.loc[ok, f"{n}_err"].fillna(0.0), fmt="o",
                        ms=4, capsize=3, color=c, label=f"camera {cam}" if n == "pitch" else None)
            for status in sorted(set(g.loc[~ok, "status"])):
                sel = (~ok) & (g["status"] == status).to_numpy()
                label = status if (n == "pitch" and status not in marked) else None
                if label:
                    marked.add(status)
                ax.plot(x[sel], ref[sel], "x", ms=8, mew=2, color="0.45", label=label)
    for ax, n in zip(axes, ANGLE_NAMES, strict=True):
        ax.set_ylabel(f"{n} (deg)")
        ax.grid(alpha=0.3)
    axes[0].plot([], [], ls="--", color="0.3", lw=1, label="calibration in force")
    axes[0].fill_between([], [], [], color="0.3", alpha=0.15,
                         label=f"alarm threshold ±{threshold_deg:g}°")
    axes[0].legend(fontsize=8, ncol=3, loc="best")
    axes[-1].set_xlabel("week (Monday, site time)")
    bars = "per-aircraft cluster-robust" if errors == "cluster" else "inverse Hessian"
    fig.suptitle(title or f"Camera-frame orientation per week (error bars: {bars})")
    fig.autofmt_xdate()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()
