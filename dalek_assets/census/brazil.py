"""fig:brazil (paper, "Likelihood Analysis"): p-value against N_s, observed and expected.

One panel per method (CLs+b, as the paper quotes, and CLs): the observed p-value, the expected
(background-only Asimov) median with its +-1 sigma (green) and +-2 sigma (yellow) bands, the
significance level alpha = 1 - CL as a red line and the observed limit marked. Matplotlib's
object API (``Figure``) with the Agg canvas, so no global backend is touched.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.figure import Figure

from dalek_assets.census.limits import LimitResult

__all__ = ["brazil_png"]


def brazil_png(result: LimitResult, dpi: int = 100) -> bytes:
    """The Brazil-band figure of ``result`` as PNG bytes."""
    s, alpha = result.scan, 1.0 - result.cl
    x = np.asarray(s["N_s"], dtype=float)
    methods = list(result.limits)
    fig = Figure(figsize=(6.0 * len(methods), 4.6))
    axes = np.atleast_1d(fig.subplots(1, len(methods)))
    for ax, method in zip(axes, methods, strict=True):
        lim = result.limits[method]
        ax.fill_between(x, s[f"expected_m2 {method}"], s[f"expected_p2 {method}"],
                        color="#ffdd00", label="expected ±2σ", lw=0)
        ax.fill_between(x, s[f"expected_m1 {method}"], s[f"expected_p1 {method}"],
                        color="#00cc00", label="expected ±1σ", lw=0)
        ax.plot(x, s[f"expected {method}"], "k--", lw=1.2, label="expected (median)")
        ax.plot(x, s[f"observed {method}"], "k-", lw=1.6, marker=".", ms=4, label="observed")
        ax.axhline(alpha, color="red", lw=1.2, label=f"α = {alpha:.2g}")
        if math.isfinite(lim["observed"]):
            ax.axvline(lim["observed"], color="0.3", lw=0.8, ls=":")
            ax.annotate(f"observed limit {lim['observed']:,.0f}", (lim["observed"], alpha),
                        xytext=(6, 10), textcoords="offset points", fontsize=9)
        exp = lim["expected"]
        exp_txt = f"{exp:,.0f}" if math.isfinite(exp) else "n/a"
        ax.set(xlabel="N_s (outlier trajectories)", ylabel=f"p-value ({method})",
               title=f"{method}: observed {lim['observed']:,.0f}, expected {exp_txt} "
               f"({result.cl:.0%} CL)", xlim=(x[0], x[-1]), ylim=(0.0, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    p = result.propagation
    fig.suptitle(f"{result.model} model: N_b = {p.n_b:,.0f} ± {p.delta_n_b:,.0f}, "
                 f"N_s = {p.n_s:,.0f} ± {p.delta_n_s:,.0f} ({result.inputs.source})", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()
