"""The default detector's operating point: the confidence threshold chosen on a validation set.

YOLOv5's detect.py keeps boxes above 0.25 whatever the model; a small network trained on 1-6 px
objects scores its true positives lower than a COCO model does (its objectness target is the IoU
of a 2-px box, rarely near 1), so this project picks the threshold per model on a validation
archive (the labeled preset with the training seed + 1, never the benchmark's test seed),
written into the ONNX metadata as
``conf_threshold``, which :class:`~dalek_assets.reconstruction.detector.OnnxDetector` uses when
it is not given one. No torch here: the choice is made on the exported model.

The criterion is the best **macro F1** (the mean of the per-video F1s at the paper's IoU 0.01,
over the videos that hold labels), not the pooled F1: every validation set simulated so far is
dominated by one dense flock of 2-px birds (791 of 914 labels on the first 3-camera set; 4,839 of
7,237 on all 8 cameras x 2 days), so pooled counts would tune the threshold to that one segment.
``python -m dalek_assets.training.operating_point --cameras 1-8 --days 2`` prints both, and
the F1 of every threshold of the grid; ``--write`` stores the best one in the model.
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


def validation_set(out: Path, seed: int, cameras=VALIDATION_CAMERAS, days: int = 1,
                   skip_days: int = 0) -> Path:
    """The validation archive (module doc), simulated with ``seed`` and labeled: ``days``
    days of the labeled preset from its first day + ``skip_days``."""
    from datetime import timedelta

    from dalek_assets.synthetic.archive import simulate_archive
    from dalek_assets.synthetic.labeling import label_archive
    from dalek_assets.synthetic.presets import get_preset

    first = get_preset("labeled").first_day + timedelta(days=skip_days)
    simulate_archive(out, "labeled", seed=seed, cameras=tuple(cameras), days=days,
                     first_day=first, pipeline_inputs=False, overwrite=True)
    label_archive(out)
    return out


def _validation_pairs(model: Path, val: Path, work: Path):
    """(gt, det, videos) of the validation archive ``val``, detected at the grid's lowest
    threshold (detections under ``work``; reused when they are already there)."""
    from dalek_assets.reconstruction.detect_segment import _detect_archive
    from dalek_assets.reconstruction.detector import OnnxDetector

    det_dir = work / "val_detections"
    if not (work / ".complete").is_file():
        _detect_archive(val, OnnxDetector(model, conf_threshold=min(CONF_GRID)), det_dir)
        (work / ".complete").write_text(str(model) + "\n")
    return read_pairs(val / "truth", det_dir)


VIDEO_FRAMES = 10**7  # read_pairs keeps videos this many frames apart


def macro_f1_by_threshold(gt: pd.DataFrame, det: pd.DataFrame, grid=CONF_GRID,
                          iou: float = PAPER_IOU) -> dict[float, float]:
    """Mean over the videos that hold labels of each video's F1, per threshold.

    Why: pooled counts let one video dominate — the validation set's densest flock holds 67 %
    of its labels, so a pooled F1 mostly scores that flock. Averaging per-video F1s gives every
    labeled video the same say, which is what "no single flock dominates" asks for.
    """
    gv, dv = gt["frame"] // VIDEO_FRAMES, det["frame"] // VIDEO_FRAMES
    videos = sorted(set(gv[gt["conf"] > 0]))
    out = {}
    for t in grid:
        keep = det["conf"] > t
        f1s = [np.nan_to_num(detection_metrics(gt[gv == v], det[keep & (dv == v)], iou=iou).f1)
               for v in videos]
        out[t] = round(float(np.mean(f1s)), 4) if f1s else float("nan")
    return out


def _pick(model: Path, gt: pd.DataFrame, det: pd.DataFrame, videos: int, write: bool) -> dict:
    """The threshold of best macro F1 (per-video mean; ties: the lowest), with the pooled
    figures beside it."""
    macro = macro_f1_by_threshold(gt, det)
    best = max(CONF_GRID, key=lambda t: (np.nan_to_num(macro[t]), -t))
    pooled_best, _ = best_conf_threshold(gt, det)
    s = detection_metrics(gt, det[det["conf"] > best])
    f1 = {t: round(float(np.nan_to_num(detection_metrics(gt, det[det["conf"] > t]).f1)), 4)
          for t in CONF_GRID}
    labels_per_video = (gt.loc[gt["conf"] > 0, "frame"] // VIDEO_FRAMES).value_counts()
    if write:
        set_model_metadata(model, conf_threshold=f"{best:g}")
    return {"conf_threshold": best, "criterion": "macro F1 (mean of per-video F1)",
            "videos": videos, "tp": s.tp, "fp": s.fp, "fn": s.fn,
            "precision": round(s.precision, 4), "recall": round(s.recall, 4),
            "f1": round(s.f1, 4), "labels": int((gt["conf"] > 0).sum()),
            "largest_video_label_share": round(float(labels_per_video.max()
                                                     / labels_per_video.sum()), 3)
            if len(labels_per_video) else None,
            "macro_f1_by_threshold": macro, "pooled_best_threshold": pooled_best,
            "f1_by_threshold": f1}


def choose_conf_threshold(model: Path, val: Path, work: Path, write: bool = True) -> dict:
    """Detect on the validation archive ``val`` (detections under ``work``), pick the best
    threshold, write it into ``model``'s metadata (unless ``write=False``); returns the
    validation figures at it, and the F1 of every threshold (``f1_by_threshold``)."""
    return _pick(model, *_validation_pairs(model, val, work), write=write)


def _cameras(text: str) -> tuple[int, ...]:
    if "-" in text:
        a, b = (int(x) for x in text.split("-"))
        return tuple(range(a, b + 1))
    return tuple(int(x) for x in text.split(","))


def main(argv=None) -> None:
    """Re-pick the operating point on a (larger) validation set, one archive per day (cached
    under --out); prints JSON, with each day's own best threshold beside the pooled one."""
    import argparse
    import json

    from dalek_assets.reconstruction.detect_segment import default_model_path
    from dalek_assets.reconstruction.detector import OnnxDetector

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=20240102, help="training seed + 1")
    ap.add_argument("--cameras", default="3,5,8", help="e.g. 3,5,8 or 1-8")
    ap.add_argument("--days", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    ap.add_argument("--write", action="store_true", help="store the best threshold in the model")
    args = ap.parse_args(argv)
    model = args.model or default_model_path()
    cams = _cameras(args.cameras)
    before = OnnxDetector(model).conf_threshold
    gts, dets, videos, per_day = [], [], 0, {}
    for k in range(args.days):
        val = args.out / f"validation_{args.seed}_c{''.join(map(str, cams))}_d{k + 1}"
        if not (val / "truth" / "labeling.json").exists():
            validation_set(val, args.seed, cams, days=1, skip_days=k)
        gt, det, n = _validation_pairs(model, val, val.with_name(val.name + "_work"))
        per_day[k + 1] = _pick(model, gt, det, n, write=False)["conf_threshold"]
        gt["frame"] += k * 1_000_000_000  # days apart, videos stay 10^7 frames apart
        det["frame"] += k * 1_000_000_000
        gts.append(gt)
        dets.append(det)
        videos += n
    res = _pick(model, pd.concat(gts, ignore_index=True), pd.concat(dets, ignore_index=True),
                videos, write=args.write)
    res.update(model_threshold_before=before, changed=res["conf_threshold"] != before,
               best_by_day=per_day, cameras=list(cams), days=args.days, seed=args.seed)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
