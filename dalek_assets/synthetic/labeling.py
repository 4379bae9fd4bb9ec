"""Which truth boxes a human labeler would have drawn: the "consider" flag of the labeled set.

Paper, "Manually Labeled Real-World Image Dataset": every frame of the sampled videos was labeled
by hand, with boxes on the *visually identified* aerial objects (airplanes, birds, leaves, ...).
The simulator's truth lists every object in view, including 2-px airliners that the sensor noise
and the mp4 codec leave invisible (the codec flattens a 1.5 px blob of 15 DN to nothing), so
scoring a detector against all of it would ask for what no labeler, and no detector, could see.

This module plays the labeler, deterministically, on the *decoded* video (what a labeler sees):
a truth box is labeled (gt ``conf = 1``) when

* its class is an aerial object a labeler boxes (:data:`LABELED_CLASSES`: airplanes, rotorcraft,
  birds, leaves; not clouds, the Moon, or a flock's hull, whose birds have their own boxes);
* at least half of it is over clear sky (``visibility >= 0.5``; 0 in FFC and sunshade frames);
* its decoded peak contrast, the largest |pixel - local sky| within the box (at least 3x3 px)
  against the median of a ring 2-5 px outside it, is at least ``max(MIN_CONTRAST_DN, ROSE_K x
  sigma)``, sigma the decoded temporal noise of the segment: Rose's criterion (k = 5) for a
  human observer, with a 3 DN floor because the codec leaves ~0.3-0.6 DN of noise.

Every other box gets ``conf = 0``: MOTChallenge's ignore flag, so a detection of a real object
that a labeler would have missed is neither rewarded nor punished.
:func:`~dalek_assets.reconstruction.detection_metrics.detection_metrics` removes the unlabeled
*classes* outright (``unlabeled_classes``), so a detection on a cloud or the Moon is a false
positive, as it would be against a human's labels.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.ingest.probe import iter_frames
from dalek_assets.mot import CLASS_IDS, read_mot, write_mot

__all__ = [
    "LABELED_CLASSES",
    "MIN_CONTRAST_DN",
    "contrast_threshold",
    "ROSE_K",
    "decoded_contrast",
    "decoded_noise",
    "label_archive",
    "label_frames",
]

LABELED_CLASSES = ("airplane", "rotorcraft", "bird", "leaf")
ROSE_K = 5.0
MIN_CONTRAST_DN = 3.0
MIN_VISIBILITY = 0.5
_RING_IN, _RING_OUT = 2, 5
_NOISE_FRAMES = 16
LABELING_FILE = "labeling.json"


def decoded_contrast(frame: np.ndarray, cx: np.ndarray, cy: np.ndarray,
                     half: np.ndarray) -> np.ndarray:
    """Peak |pixel - local sky| (DN) within each box of one decoded frame.

    (cx, cy): box centres in the pixel-centre convention; ``half``: half the box size (the box
    is widened to at least 3x3 px). The local sky is the median of the square ring 2-5 px
    outside the box; NaN where the box lies outside the image.
    """
    img = np.asarray(frame, dtype=np.float32)
    h, w = img.shape
    out = np.full(len(cx), np.nan)
    for i, (x, y, r) in enumerate(zip(np.rint(cx), np.rint(cy),
                                      np.maximum(np.ceil(half - 0.5), 1), strict=True)):
        if not (0 <= x < w and 0 <= y < h):
            continue
        x, y, r = int(x), int(y), int(min(r, 16))
        ro = r + _RING_OUT
        y0, y1, x0, x1 = max(y - ro, 0), min(y + ro + 1, h), max(x - ro, 0), min(x + ro + 1, w)
        win = img[y0:y1, x0:x1]
        yy, xx = np.ogrid[y0 - y:y1 - y, x0 - x:x1 - x]
        cheb = np.maximum(np.abs(yy), np.abs(xx))
        ring = win[cheb > r + _RING_IN - 1]
        if ring.size == 0:
            continue
        sky = float(np.median(ring))
        out[i] = float(np.abs(win[cheb <= r] - sky).max())
    return out


def contrast_threshold(sigma: float) -> float:
    """The labeler's contrast threshold (DN) for decoded noise ``sigma``: max(3 DN, 5 sigma);
    infinite (nothing labeled) when the noise could not be measured."""
    return max(MIN_CONTRAST_DN, ROSE_K * sigma) if np.isfinite(sigma) else np.inf


def decoded_noise(frames: list[np.ndarray]) -> float:
    """Temporal noise (DN RMS) of decoded frames: the clipped RMS of consecutive differences
    / sqrt 2 (clipping at 8 DN keeps moving objects and the FFC freeze out of it)."""
    if len(frames) < 2:
        return float("nan")
    d = np.diff(np.stack(frames).astype(np.int16), axis=0).ravel()
    d = d[np.abs(d) <= 8]
    return float(np.sqrt(np.mean(d.astype(np.float64) ** 2) / 2.0)) if d.size else 0.0


def label_frames(frames: Iterator[tuple[int, np.ndarray]], gt: pd.DataFrame) -> pd.DataFrame:
    """The gt of one video with ``conf`` set by the labeling rule (module doc) and a
    ``contrast`` column (decoded peak contrast, DN). ``frames``: (0-based index, grey frame)."""
    gt = gt.copy()
    contrast = np.full(len(gt), np.nan)
    labeled_cls = np.isin(gt["class"].to_numpy(), [CLASS_IDS[c] for c in LABELED_CLASSES])
    candidate = labeled_cls & (gt["visibility"].to_numpy() >= MIN_VISIBILITY)
    fr = gt["frame"].to_numpy()
    cx = (gt["x"] + gt["w"] / 2).to_numpy()
    cy = (gt["y"] + gt["h"] / 2).to_numpy()
    half = (np.maximum(gt["w"], gt["h"]) / 2).to_numpy()
    order = np.argsort(fr, kind="stable")
    starts = np.searchsorted(fr[order], np.arange(fr.max() + 2) if len(fr) else [0, 0])
    head: list[np.ndarray] = []
    for idx, frame in frames:
        if len(head) < _NOISE_FRAMES:
            head.append(frame.copy())
        f = idx + 1
        if f + 1 >= len(starts):
            continue
        rows = order[starts[f]:starts[f + 1]]
        rows = rows[candidate[rows]]
        if rows.size:
            contrast[rows] = decoded_contrast(frame, cx[rows], cy[rows], half[rows])
    sigma = decoded_noise(head)
    threshold = contrast_threshold(sigma)
    with np.errstate(invalid="ignore"):
        gt["conf"] = (candidate & (contrast >= threshold)).astype(float)
    gt["contrast"] = contrast
    gt.attrs["noise_dn"], gt.attrs["threshold_dn"] = sigma, threshold
    return gt


def label_archive(out: str | os.PathLike) -> dict:
    """Set the labeler's ``conf`` in every gt file of a simulated archive (in place, atomically)
    and write ``truth/labeling.json`` with the rule and the counts; returns that summary."""
    out = Path(out)
    segments = pd.read_csv(out / "truth" / "segments.csv", keep_default_na=False)
    summary = {"rule": {"classes": list(LABELED_CLASSES), "min_visibility": MIN_VISIBILITY,
                        "rose_k": ROSE_K, "min_contrast_dn": MIN_CONTRAST_DN},
               "segments": 0, "boxes": 0, "labeled": 0, "noise_dn": []}
    for seg in segments.itertuples():
        if not seg.gt:
            continue
        gt_path = out / seg.gt
        gt = read_mot(gt_path, kind="gt")
        if len(gt):
            labeled = label_frames(iter_frames(out / seg.path), gt)
            write_mot(gt_path, labeled[list(gt.columns)], kind="gt")
            summary["noise_dn"].append(round(labeled.attrs["noise_dn"], 3))
            summary["labeled"] += int(labeled["conf"].sum())
        summary["segments"] += 1
        summary["boxes"] += len(gt)
    noise = summary.pop("noise_dn")
    summary["noise_dn_median"] = float(np.median(noise)) if noise else None
    path = out / "truth" / LABELING_FILE
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    os.replace(tmp, path)
    return summary
