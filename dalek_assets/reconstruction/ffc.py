"""Flat-field-correction (FFC) frames, recognised from the image itself.

Paper, "The Dalek Infrared Camera Array": the automatic flat-field calibration "interrupts the
recordings, overlaying a green square in the top right of the frame while the FFC is performed";
"Basic Checks on Recorded Dataset": that square "can be detected by YOLO and shows up as an
unusually high bin" in the spatial histogram of detections. So the detector stage must know which
frames show the square, from the pixels alone (the recorder leaves no FFC flag).

The square is an axis-aligned, near-uniform block near the top-right corner whose level differs
strongly from the sky around it (brighter or darker: the 8-bit grey rendering of the green).
Recognition, in the top-right search region (a quarter of the frame each way by default):

1. screen, vectorised over the batch: strong horizontal steps stacked in one column and strong
   vertical steps stacked in one row, each at least ``min_size`` px long (a square's left/right
   and top/bottom edges). Sky (noise, soft cloud edges, the few-pixel Moon or an aircraft)
   almost never passes;
2. verify each screened frame: every pair of left/right and of top/bottom edge positions (the
   image's top and right borders included, for a square flush with them) that makes a square
   (aspect <= max_aspect, ``min_size``..``max_size`` px) is a candidate box, strongest edges
   first, and a candidate is the square if its interior (2 px inset, away from compression ringing)
   uniform (>= ``min_uniform_fraction`` of the pixels within ``uniform_tol`` DN of the median,
   which also rejects a round bright disk: its bounding box's corners are sky) and every side
   of the ring just outside it that lies in the image (two at least) differs from the interior
   by ``min_contrast`` DN.

Colour videos (paper: the square is *green*): when the frames are BGR and the search region
holds colour (``min_size`` pixels whose channels spread by more than ``chroma_tol`` DN), the
square is found by colour instead: the pixels where green dominates, G - max(B, R) >=
``min_green`` DN, whose rows and columns of at least ``min_size`` such pixels span a square
(``min_size``..``max_size`` px, aspect <= ``max_aspect``) filled to ``min_uniform_fraction``.
In grey, the paper's green renders to ~150 DN, no more than ~30 DN from a bright sky, which
is why the grey rule alone is not enough there. Grey frames, and BGR frames without colour in
the region (a grey video decoded as BGR), keep the grey rule above, on the grey levels of
``cv2.COLOR_BGR2GRAY`` (what the detector sees), so grey videos give the same answer as before.

:func:`drop_ffc_detections` removes the detections overlapping the square of an FFC frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["FFCDetector", "detect_ffc", "drop_ffc_detections", "ffc_box", "is_ffc"]


@dataclass(frozen=True)
class FFCDetector:
    """Thresholds of the FFC recogniser (DN are 8-bit grey levels, sizes in pixels).

    ``region``: (fraction of the height, fraction of the width) of the top-right search region.
    """

    region: tuple[float, float] = (0.25, 0.25)
    min_size: int = 12
    max_size: int = 120
    min_contrast: float = 30.0
    edge_threshold: float = 12.0
    uniform_tol: float = 6.0
    min_uniform_fraction: float = 0.95
    max_aspect: float = 1.3
    ring: int = 3
    max_candidates: int = 32
    min_green: float = 40.0
    chroma_tol: float = 12.0

    def _crop_bounds(self, h: int, w: int) -> tuple[int, int]:
        rh = max(int(round(h * self.region[0])), self.min_size + 2)
        rw = max(int(round(w * self.region[1])), self.min_size + 2)
        return min(rh, h), min(rw, w)

    def screen(self, crops: np.ndarray) -> np.ndarray:
        """bool (B,): frames whose search region has a long vertical and a long horizontal
        edge (the cheap, vectorised first stage)."""
        c = crops.astype(np.int16)
        t = self.edge_threshold
        gx = np.abs(np.diff(c, axis=2)) >= t  # (B, h, w-1): a step between columns x and x+1
        gy = np.abs(np.diff(c, axis=1)) >= t  # (B, h-1, w)
        col = gx.sum(axis=1, dtype=np.int32).max(axis=1)
        row = gy.sum(axis=2, dtype=np.int32).max(axis=1)
        return (col >= self.min_size) & (row >= self.min_size)

    def verify(self, crop: np.ndarray) -> tuple[float, float, float, float] | None:
        """The square's box (x1, y1, x2, y2) in crop pixels (edge convention) or None.

        Every pair of left/right edge columns and of top/bottom edge rows (the strongest
        position of each group of adjacent edge positions) that makes a square of the allowed
        size is tried, strongest edges first, so clutter beside the square (a treeline in the
        corner) does not hide it.
        """
        c = crop.astype(np.int16)
        t = self.edge_threshold
        cx = (np.abs(np.diff(c, axis=1)) >= t).sum(axis=0)
        cy = (np.abs(np.diff(c, axis=0)) >= t).sum(axis=1)
        cw = c.shape[1]
        # The crop's right and top borders are the image's: a square flush with them has no
        # step there, so they are candidate edges too.
        xs = _edges(cx, self.min_size) + [cw]
        ys = [0] + _edges(cy, self.min_size)
        lo, hi, asp = self.min_size, self.max_size, self.max_aspect
        xp = [(a, b) for i, a in enumerate(xs) for b in xs[i + 1 :] if lo <= b - a <= hi]
        yp = [(a, b) for i, a in enumerate(ys) for b in ys[i + 1 :] if lo <= b - a <= hi]
        if not xp or not yp:
            return None
        cx, cy = np.r_[0, cx, 0], np.r_[0, cy, 0]  # boundary b's steps at b; borders: none
        cands = [
            (cx[x0] + cx[x1] + cy[y0] + cy[y1], x0, y0, x1, y1)
            for x0, x1 in xp
            for y0, y1 in yp
            if max(x1 - x0, y1 - y0) <= asp * min(x1 - x0, y1 - y0)
        ]
        cands.sort(reverse=True)
        for _, x0, y0, x1, y1 in cands[: self.max_candidates]:
            if self._is_square(c, x0, y0, x1, y1):
                return float(x0), float(y0), float(x1), float(y1)
        return None

    def _is_square(self, c: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> bool:
        """Uniform interior, and every side of the surrounding ring inside the crop differs
        from it by ``min_contrast`` (two sides at least: a square flush with the image's top and
        right borders has no ring there)."""
        inner = c[y0 + 2 : y1 - 2, x0 + 2 : x1 - 2]
        if inner.size < 4:
            return False
        level = float(np.median(inner))
        if np.mean(np.abs(inner - level) <= self.uniform_tol) < self.min_uniform_fraction:
            return False
        ch, cw = c.shape
        g, r = 2, self.ring  # ring: r px wide, g px away from the edge (past blur/ringing)
        sides = []
        if x0 - g - r >= 0:
            sides.append(c[y0:y1, x0 - g - r : x0 - g])
        if x1 + g + r <= cw:
            sides.append(c[y0:y1, x1 + g : x1 + g + r])
        if y0 - g - r >= 0:
            sides.append(c[y0 - g - r : y0 - g, x0:x1])
        if y1 + g + r <= ch:
            sides.append(c[y1 + g : y1 + g + r, x0:x1])
        if len(sides) < 2:
            return False
        return all(abs(float(np.median(s)) - level) >= self.min_contrast for s in sides)

    def verify_colour(self, crop_bgr: np.ndarray) -> tuple[float, float, float, float] | None:
        """The green square's box (x1, y1, x2, y2) in crop pixels (edge convention) or None:
        the longest runs of rows and of columns holding ``min_size`` green-dominant pixels."""
        c = crop_bgr.astype(np.int16)
        green = (c[..., 1] - np.maximum(c[..., 0], c[..., 2])) >= self.min_green
        cols = _longest_run(green.sum(axis=0) >= self.min_size)
        rows = _longest_run(green.sum(axis=1) >= self.min_size)
        if cols is None or rows is None:
            return None
        (x0, x1), (y0, y1) = cols, rows
        bw, bh = x1 - x0, y1 - y0
        if not (self.min_size <= min(bw, bh) and max(bw, bh) <= self.max_size):
            return None
        if max(bw, bh) > self.max_aspect * min(bw, bh):
            return None
        inner = green[y0 + 2 : y1 - 2, x0 + 2 : x1 - 2]
        if inner.size < 4 or inner.mean() < self.min_uniform_fraction:
            return None
        return float(x0), float(y0), float(x1), float(y1)

    def has_colour(self, crops_bgr: np.ndarray) -> np.ndarray:
        """bool (B,): the region of each BGR crop holds colour (not a grey frame as BGR)."""
        c = crops_bgr
        spread = c.max(axis=3).astype(np.int16) - c.min(axis=3)
        # Half a smallest square: the codec's chroma ghost after a pause (~40 px) is not colour.
        return (spread > self.chroma_tol).sum(axis=(1, 2)) >= self.min_size * self.min_size // 2

    def detect(
        self, frames: Sequence[np.ndarray] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(is_ffc bool (B,), boxes float (B, 4))`` for frames of one size, grey (B, H, W) or
        BGR (B, H, W, 3); a box is (x1, y1, x2, y2) in frame pixels (edge convention: column c
        spans [c, c+1)), NaN when the frame is not an FFC frame."""
        n = len(frames)
        if n == 0:
            return np.zeros(0, dtype=bool), np.full((0, 4), np.nan)
        h, w = np.asarray(frames[0]).shape[:2]
        rh, rw = self._crop_bounds(h, w)
        if isinstance(frames, np.ndarray):
            crops = frames[:, :rh, w - rw :]
        else:
            crops = np.stack([np.asarray(f)[:rh, w - rw :] for f in frames])
        return self.detect_region(crops, w)

    def detect_region(self, crops: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`detect` on the top-right search regions alone, grey (B, rh, rw) or BGR
        (B, rh, rw, 3), cut from frames ``width`` px wide (what a streaming caller keeps)."""
        n = len(crops)
        flags = np.zeros(n, dtype=bool)
        boxes = np.full((n, 4), np.nan)
        if n == 0:
            return flags, boxes
        rw = crops.shape[2]
        if crops.ndim == 4:  # BGR: colour frames by colour, the others by grey level
            colour = self.has_colour(crops)
            grey = np.stack([cv2.cvtColor(np.ascontiguousarray(c), cv2.COLOR_BGR2GRAY)
                             for c in crops])
        else:
            colour, grey = np.zeros(n, dtype=bool), crops
        for i in np.flatnonzero(colour):
            box = self.verify_colour(crops[i])
            if box is not None:
                flags[i] = True
                boxes[i] = (box[0] + width - rw, box[1], box[2] + width - rw, box[3])
        screened = self.screen(grey) & ~colour
        for i in np.flatnonzero(screened):
            box = self.verify(grey[i])
            if box is not None:
                flags[i] = True
                boxes[i] = (box[0] + width - rw, box[1], box[2] + width - rw, box[3])
        return flags, boxes


def _longest_run(ok: np.ndarray) -> tuple[int, int] | None:
    """(start, end) of the longest run of True (end exclusive), or None."""
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return None
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    best = max(runs, key=len)
    return int(best[0]), int(best[-1]) + 1


def _edges(counts: np.ndarray, min_len: int) -> list[int]:
    """Pixel boundaries of the step groups: adjacent step positions with >= ``min_len`` steps
    form a group (compression spreads an edge over 1-2 positions), located at its strongest
    position; boundary b lies between pixels b-1 and b."""
    strong = np.flatnonzero(counts >= min_len)
    if strong.size == 0:
        return []
    groups = np.split(strong, np.flatnonzero(np.diff(strong) > 1) + 1)
    return [int(g[np.argmax(counts[g])]) + 1 for g in groups]


_DEFAULT = FFCDetector()


def detect_ffc(
    frames: Sequence[np.ndarray] | np.ndarray, detector: FFCDetector | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised over a batch: ``(is_ffc (B,), boxes (B, 4))``; see :meth:`FFCDetector.detect`."""
    return (detector or _DEFAULT).detect(frames)


def is_ffc(frame: np.ndarray, detector: FFCDetector | None = None) -> bool:
    """True when ``frame`` shows the FFC square (from the image alone)."""
    return bool(detect_ffc(np.asarray(frame)[None], detector)[0][0])


def ffc_box(frame: np.ndarray, detector: FFCDetector | None = None) -> tuple | None:
    """The FFC square's (x1, y1, x2, y2) in ``frame``, or None when it is not an FFC frame."""
    flags, boxes = detect_ffc(np.asarray(frame)[None], detector)
    return tuple(float(v) for v in boxes[0]) if flags[0] else None


def drop_ffc_detections(
    detections: np.ndarray, box: Sequence[float] | np.ndarray | None, pad: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """``(kept detections, dropped mask)``: detections (x1, y1, x2, y2, ...) that overlap the
    FFC ``box`` grown by ``pad`` px (compression blurs its edges) with positive area are dropped;
    ``box=None`` (not an FFC frame) keeps everything."""
    det = np.asarray(detections)
    if box is None or not len(det) or np.isnan(np.asarray(box, dtype=float)).any():
        return det, np.zeros(len(det), dtype=bool)
    x1, y1, x2, y2 = (float(v) for v in box)
    ow = np.minimum(det[:, 2], x2 + pad) - np.maximum(det[:, 0], x1 - pad)
    oh = np.minimum(det[:, 3], y2 + pad) - np.maximum(det[:, 1], y1 - pad)
    dropped = (ow > 0) & (oh > 0)
    return det[~dropped], dropped
