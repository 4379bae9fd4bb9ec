"""Drawing point-like warm objects into a frame: the rendering primitive of the simulator.

An aircraft a few kilometres away covers 1-6 px on a Boson 640 (paper, "Reconstruction of Aerial
Objects Using YOLOv5 and SORT"), so it is drawn as a 2D Gaussian of the projected size, splatted
into a small patch around its centre — never over the whole frame — so the cost is per object,
not per pixel, and hundreds of objects per frame stay cheap.
"""

from __future__ import annotations

import numpy as np

#: Patch half-width in units of sigma: beyond 3 sigma a Gaussian adds < 1 % of its peak.
_CUTOFF_SIGMA = 3.0


def sigma_for_size(size_px: np.ndarray | float) -> np.ndarray:
    """Gaussian sigma whose full width at half maximum equals the apparent size (>= 0.5 px)."""
    return np.maximum(np.asarray(size_px, dtype=np.float64), 1.0) / 2.3548


def draw_blobs(
    frame: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    sigma_px: np.ndarray,
    amplitude: np.ndarray,
) -> None:
    """Add Gaussians of peak ``amplitude`` (DN, may be negative) centred at (u, v), in place.

    ``frame`` is a float32 HxW image; centres use OpenCV's pixel-centre convention, so a blob at
    (10.0, 20.0) peaks on pixel column 10, row 20. Blobs partly outside the frame are clipped.
    """
    h, w = frame.shape
    u = np.atleast_1d(np.asarray(u, dtype=np.float64))
    v = np.atleast_1d(np.asarray(v, dtype=np.float64))
    sigma = np.broadcast_to(np.asarray(sigma_px, dtype=np.float64), u.shape)
    amp = np.broadcast_to(np.asarray(amplitude, dtype=np.float64), u.shape)
    for ui, vi, si, ai in zip(u, v, sigma, amp, strict=True):
        r = int(np.ceil(_CUTOFF_SIGMA * si))
        x0, x1 = max(int(np.floor(ui)) - r, 0), min(int(np.floor(ui)) + r + 2, w)
        y0, y1 = max(int(np.floor(vi)) - r, 0), min(int(np.floor(vi)) + r + 2, h)
        if x0 >= x1 or y0 >= y1:
            continue
        gx = np.exp(-0.5 * ((np.arange(x0, x1) - ui) / si) ** 2)
        gy = np.exp(-0.5 * ((np.arange(y0, y1) - vi) / si) ** 2)
        frame[y0:y1, x0:x1] += (ai * np.outer(gy, gx)).astype(np.float32)
