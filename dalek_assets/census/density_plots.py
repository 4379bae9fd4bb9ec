"""The paper's ``fig:histogram`` ("Toy Outlier Search"): the normalised histogram of
log(sinuosity) with the three KDEs (solid) and the Gaussian fit (dashed), each labelled with its
held-out log-likelihood."""

from __future__ import annotations

import io

import numpy as np

from dalek_assets.census.density import MODELS, DensityFits


def histogram_png(log_values, fits: DensityFits, metric: str = "sinuosity",
                  bins: int | None = None) -> bytes:
    """PNG bytes of the histogram of ``log_values`` (all of them: train and test) and the
    densities that ``compare_models`` fit; ``bins`` default: √n, within 10-100."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazily: import cost
    from matplotlib.figure import Figure

    v = np.asarray(log_values, np.float64)
    v = v[np.isfinite(v)]
    bins = bins or int(np.clip(np.sqrt(len(v)), 10, 100))
    fig = Figure(figsize=(8, 5))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.hist(v, bins=bins, density=True, color="0.8", edgecolor="0.6", linewidth=0.3,
            label=f"{len(v):,} trajectories")
    colours = {MODELS[0]: "tab:blue", MODELS[1]: "tab:orange", MODELS[2]: "tab:green",
               MODELS[3]: "tab:red"}
    for name in MODELS:
        bw = fits.bandwidth[name]
        what = f"h = {bw:.3g}" if np.isfinite(bw) else (
            f"μ = {fits.gaussian_mean:.3g}, σ = {fits.gaussian_sigma:.3g}")
        ax.plot(fits.x, fits.pdf[name], color=colours[name],
                linestyle="--" if name == "Gaussian" else "-", linewidth=1.6,
                label=f"{name}, {what}: log L = {fits.log_likelihood[name]:,.1f}")
    # the far tail (under 0.1 % of the values) is off the right edge: the bulk stays readable
    ax.set_xlim(fits.x[0], min(fits.x[-1], float(np.quantile(v, 0.999)) + 0.5))
    ax.set_xlabel(f"log({metric})")
    ax.set_ylabel("probability density")
    ax.set_title(f"log({metric}) and four density models (log L on {fits.n_test:,} held-out "
                 f"of {fits.n_train + fits.n_test:,}, seed {fits.seed})", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()
