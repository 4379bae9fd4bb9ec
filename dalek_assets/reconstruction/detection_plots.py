"""The paper's detection diagnostics as images for Dagster metadata: the spatial 2D histogram
(``fig:detection_space``), hourly counts and the width x height and area x aspect histograms
(``fig:detection_time``), one PNG, embedded as Markdown."""

from __future__ import annotations

import base64
import io

import numpy as np
import pandas as pd


def detection_figure(det: pd.DataFrame, tz: str, width: int = 640, height: int = 512,
                     title: str = "") -> bytes:
    """PNG bytes of the four panels for one camera-day (unmasked detections)."""
    d = det[~det["masked"].astype(bool)] if len(det) else det
    from matplotlib.figure import Figure  # lazily: 0.6 s of every run worker's start

    fig = Figure(figsize=(16, 3.6))
    axes = fig.subplots(1, 4)
    ax = axes[0]
    ax.hist2d(d["cx"], d["cy"], bins=[64, 51], range=[[0, width], [0, height]], cmin=1)
    ax.set(xlim=(0, width), ylim=(height, 0), title="detections per pixel bin", xlabel="x px",
           ylabel="y px")
    hours = pd.to_datetime(d["timestamp"], utc=True).dt.tz_convert(tz).dt.hour
    axes[1].bar(range(24), np.bincount(hours.astype(int), minlength=24)[:24])
    axes[1].set(title="detections per local hour", xlabel="hour")
    axes[2].hist2d(d["w"], d["h"], bins=40, range=[[0, 40], [0, 40]], cmin=1)
    axes[2].set(title="width x height", xlabel="w px", ylabel="h px")
    axes[3].hist2d(np.log10(np.maximum(d["area"], 0.1)), d["aspect"], bins=40,
                   range=[[-1, 3.5], [0, 4]], cmin=1)
    axes[3].set(title="area x aspect", xlabel="log10 area px^2", ylabel="w / h")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    return buf.getvalue()


def markdown_image(png: bytes, alt: str) -> str:
    return f"![{alt}](data:image/png;base64,{base64.b64encode(png).decode()})"
