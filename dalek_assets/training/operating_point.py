"""The default detector's operating point: the confidence threshold chosen on a validation set.

YOLOv5's detect.py keeps boxes above 0.25 whatever the model; a small network trained on 1-6 px
objects scores its true positives lower than a COCO model does (its objectness target is the IoU
of a 2-px box, rarely near 1), so this project picks the threshold per model: the best F1 at the
paper's IoU 0.01 on a validation archive (the labeled preset's first day on three cameras, with
the training seed + 1, never the benchmark's test seed), written into the ONNX metadata as
``conf_threshold``, which :class:`~dalek_assets.reconstruction.detector.OnnxDetector` uses when
it is not given one. No torch here: the choice is made on the exported model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.reconstruction.detection_metrics import (
    PAPER_IOU,
    DetectionScores,
    detection_metrics,
    read_pairs,
)

__all__ = ["CONF_GRID", "VALIDATION_CAMERAS", "best_conf_threshold", "choose_conf_threshold",
           "set_model_metadata", "validation_set"]

VALIDATION_CAMERAS = (3, 5, 8)
CONF_GRID = tuple(round(0.05 * k, 2) for k in range(2, 19))  # 0.10 .. 0.90


def best_conf_threshold(gt: pd.DataFrame, det: pd.DataFrame, grid=CONF_GRID,
                        iou: float = PAPER_IOU) -> tuple[float, DetectionScores]:
    """The threshold of ``grid`` whose detections (``conf > t``) score the best F1 (ties: the
    lowest threshold), and its scores."""
    scores = {t: detection_metrics(gt, det[det["conf"] > t], iou=iou) for t in grid}
    best = max(grid, key=lambda t: (np.nan_to_num(scores[t].f1), -t))
    return best, scores[best]


def set_model_metadata(model: Path, **values: str) -> Path:
    """Add or replace ONNX metadata entries of ``model`` in place (atomically)."""
    import onnx

    m = onnx.load(str(model))
    props = {p.key: p.value for p in m.metadata_props}
    props.update({k: str(v) for k, v in values.items()})
    del m.metadata_props[:]
    for k, v in props.items():
        entry = m.metadata_props.add()
        entry.key, entry.value = k, v
    tmp = model.with_name(f".{model.name}.partial")
    onnx.save(m, str(tmp))
    tmp.replace(model)
    return model


def validation_set(out: Path, seed: int) -> Path:
    """The validation archive (module doc), simulated with ``seed`` and labeled."""
    from dalek_assets.synthetic.archive import simulate_archive
    from dalek_assets.synthetic.labeling import label_archive

    simulate_archive(out, "labeled", seed=seed, cameras=VALIDATION_CAMERAS, days=1,
                     pipeline_inputs=False, overwrite=True)
    label_archive(out)
    return out


def choose_conf_threshold(model: Path, val: Path, work: Path) -> dict:
    """Detect on the validation archive ``val`` (detections under ``work``), pick the best
    threshold, write it into ``model``'s metadata; returns the validation figures at it."""
    from dalek_assets.reconstruction.detect_segment import _detect_archive
    from dalek_assets.reconstruction.detector import OnnxDetector

    det_dir = work / "val_detections"
    _detect_archive(val, OnnxDetector(model, conf_threshold=min(CONF_GRID)), det_dir)
    gt, det, videos = read_pairs(val / "truth", det_dir)
    best, s = best_conf_threshold(gt, det)
    set_model_metadata(model, conf_threshold=f"{best:g}")
    return {"conf_threshold": best, "videos": videos, "tp": s.tp, "fp": s.fp, "fn": s.fn,
            "precision": round(s.precision, 4), "recall": round(s.recall, 4),
            "f1": round(s.f1, 4)}
