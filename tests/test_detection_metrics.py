"""The detector benchmark (paper, "YOLOv5 Benchmark on Manually Labeled Dataset") against
hand-computed examples, a brute-force reference, and the paper's own table."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import linear_sum_assignment

from dalek_assets.mot import write_mot
from dalek_assets.reconstruction.detection_metrics import (
    area_sweep,
    detection_metrics,
    eval_detection_main,
    plot_area_sweep,
)
from dalek_assets.reconstruction.sort import iou_matrix


def gt_df(rows) -> pd.DataFrame:
    """(frame, x1, y1, x2, y2[, conf]) -> MOTChallenge gt rows."""
    rows = [tuple(r) + (1,) * (6 - len(r)) for r in rows]
    a = np.array(rows, float).reshape(-1, 6)
    return pd.DataFrame({"frame": a[:, 0].astype(int), "id": np.arange(len(a)) + 1,
                         "x": a[:, 1], "y": a[:, 2], "w": a[:, 3] - a[:, 1],
                         "h": a[:, 4] - a[:, 2], "conf": a[:, 5]})


def det_df(rows) -> pd.DataFrame:
    df = gt_df([tuple(r[:5]) for r in rows])
    df["id"] = -1
    return df


def test_hand_counts_and_rates():
    gt = gt_df([(1, 0, 0, 10, 10), (2, 50, 50, 60, 60)])
    det = det_df([(1, 5, 5, 10, 10), (1, 100, 100, 110, 110), (3, 0, 0, 4, 4)])
    s = detection_metrics(gt, det)
    assert (s.tp, s.fp, s.fn, s.tn) == (1, 2, 1, 0)
    assert s.precision == pytest.approx(1 / 3) and s.recall == pytest.approx(1 / 2)
    assert s.accuracy == pytest.approx(1 / 4)  # (TP + TN) / (TP + FP + TN + FN), TN = 0
    assert s.f1 == pytest.approx(2 * (1 / 3) * (1 / 2) / (1 / 3 + 1 / 2))
    assert (s.n_gt, s.n_det) == (2, 3)
    # The literal TN: frames without truth and without detections, given the frame count.
    s10 = detection_metrics(gt, det, n_frames=10)
    assert s10.tn == 7 and s10.accuracy == pytest.approx(8 / 11)


def test_iou_threshold_boundary():
    gt = gt_df([(1, 0, 0, 10, 10)])
    at = det_df([(1, 9, 9, 10, 10)])  # a 1-px box inside: IoU = 1 / 100 = 0.01 exactly
    below = det_df([(1, 9.05, 9, 10, 10)])  # IoU 0.0095
    s = detection_metrics(gt, at)
    assert (s.tp, s.fp, s.fn) == (1, 0, 0)
    s = detection_metrics(gt, below)
    assert (s.tp, s.fp, s.fn) == (0, 1, 1)
    s = detection_metrics(gt, at, iou=0.5)
    assert (s.tp, s.fp, s.fn) == (0, 1, 1)
    touching = det_df([(1, 10, 0, 20, 10)])  # shares an edge only: IoU 0
    assert detection_metrics(gt, touching, iou=0.0).tp == 1  # >= 0 with iou=0
    assert detection_metrics(gt, touching).tp == 0


def test_min_area_filters_truth_and_detections():
    gt = gt_df([(1, 0, 0, 10, 5), (2, 0, 0, 20, 10)])  # areas 50 and 200
    det = det_df([(1, 0, 0, 10, 6), (2, 0, 0, 20, 10)])  # areas 60 and 200
    assert detection_metrics(gt, det).tp == 2
    s = detection_metrics(gt, det, min_area=55)  # small truth gone, its detection stays: FP
    assert (s.tp, s.fp, s.fn, s.n_gt, s.n_det) == (1, 1, 0, 1, 2)
    s = detection_metrics(gt, det, min_area=60)  # area >= min_area is kept
    assert (s.tp, s.fp, s.fn) == (1, 1, 0)
    s = detection_metrics(gt, det, min_area=70)
    assert (s.tp, s.fp, s.fn, s.n_gt, s.n_det) == (1, 0, 0, 1, 1)


def test_ignored_truth_is_not_scored():
    gt = gt_df([(1, 0, 0, 10, 10, 0), (1, 30, 30, 40, 40), (2, 0, 0, 10, 10, 0)])
    det = det_df([(1, 2, 2, 8, 8), (1, 31, 31, 40, 40), (3, 0, 0, 5, 5)])
    s = detection_metrics(gt, det)
    # det on the ignored box: neither TP nor FP; the ignored box of frame 2: not a FN.
    assert (s.tp, s.fp, s.fn, s.ignored, s.n_gt) == (1, 1, 0, 1, 1)
    # A detection overlapping a scored and an ignored box counts for the scored one.
    gt2 = gt_df([(1, 0, 0, 10, 10, 0), (1, 5, 0, 15, 10)])
    s = detection_metrics(gt2, det_df([(1, 4, 0, 12, 10)]))
    assert (s.tp, s.fp, s.fn, s.ignored) == (1, 0, 0, 0)
    # Ignored boxes stay whatever min_area removes.
    s = detection_metrics(gt_df([(1, 0, 0, 4, 4, 0)]), det_df([(1, 0, 0, 10, 10)]), min_area=50)
    assert (s.fp, s.ignored) == (0, 1)


def test_hungarian_beats_greedy():
    # det1 overlaps g1 by 0.667 and g2 by 0.111, det2 overlaps g1 by 0.6: greedy (best IoU
    # first) gives 1 TP; the one-to-one matching of maximum total IoU (0.711) gives 2.
    gt = gt_df([(1, 0, 0, 10, 10), (1, 10, 0, 20, 10)])
    det = det_df([(1, 2, 0, 12, 10), (1, 0, 0, 6, 10)])
    s = detection_metrics(gt, det)
    assert (s.tp, s.fp, s.fn) == (2, 0, 0)


def brute(gt, det, iou, min_area):
    tp = fp = fn = 0
    frames = sorted(set(gt["frame"]) | set(det["frame"]))
    for f in frames:
        g = gt[(gt["frame"] == f) & (gt["w"] * gt["h"] >= min_area)]
        d = det[(det["frame"] == f) & (det["w"] * det["h"] >= min_area)]
        gb = np.stack([g.x, g.y, g.x + g.w, g.y + g.h], 1) if len(g) else np.zeros((0, 4))
        db = np.stack([d.x, d.y, d.x + d.w, d.y + d.h], 1) if len(d) else np.zeros((0, 4))
        m = 0
        if len(g) and len(d):
            w = iou_matrix(db, gb)
            w = np.where(w >= iou, w, 0.0)
            r, c = linear_sum_assignment(w, maximize=True)
            m = int((w[r, c] > 0).sum())
        tp, fp, fn = tp + m, fp + len(d) - m, fn + len(g) - m
    return tp, fp, fn


def random_boxes(rng, n, frames):
    f = rng.integers(1, frames + 1, n)
    xy = rng.uniform(0, 60, (n, 2))
    wh = rng.uniform(1, 14, (n, 2))
    return pd.DataFrame({"frame": f, "id": -1, "x": xy[:, 0], "y": xy[:, 1],
                         "w": wh[:, 0], "h": wh[:, 1], "conf": 1.0})


@pytest.mark.parametrize("seed", range(4))
def test_matches_brute_force_reference(seed):
    rng = np.random.default_rng(seed)
    gt, det = random_boxes(rng, 150, 40), random_boxes(rng, 180, 40)
    for iou, area in [(0.01, 0), (0.3, 0), (0.01, 40)]:
        s = detection_metrics(gt, det, iou=iou, min_area=area)
        assert (s.tp, s.fp, s.fn) == brute(gt, det, iou, area), (iou, area)


def test_reproduces_the_paper_table():
    """tab:model_comparison, synthetic-only model: TP 24,465, FP 8728, FN 14,535 ->
    precision 73.7 %, recall 62.7 %, accuracy 51.3 %, F1 67.8 %."""
    tp, fp, fn = 24465, 8728, 14535
    n = tp + fp + fn
    frames = np.arange(1, n + 1)
    box = {"x": 0.0, "y": 0.0, "w": 10.0, "h": 10.0, "id": -1, "conf": 1.0}
    gt = pd.DataFrame({"frame": np.r_[frames[:tp], frames[tp + fp :]], **box})
    det = pd.DataFrame({"frame": frames[: tp + fp], **box})
    s = detection_metrics(gt, det)
    assert (s.tp, s.fp, s.fn) == (tp, fp, fn)
    assert (round(s.precision, 3), round(s.recall, 3)) == (0.737, 0.627)
    assert (round(s.accuracy, 3), round(s.f1, 3)) == (0.513, 0.678)


def test_area_sweep_and_plot(tmp_path):
    rng = np.random.default_rng(7)
    gt, det = random_boxes(rng, 200, 50), random_boxes(rng, 220, 50)
    sw = area_sweep(gt, det)
    assert sw["min_area"].tolist() == list(range(0, 101, 10))
    assert {"tp", "fp", "fn", "tn", "precision", "recall", "accuracy", "f1"} <= set(sw.columns)
    for _, row in sw.iloc[[0, 4, 10]].iterrows():
        s = detection_metrics(gt, det, min_area=row.min_area)
        assert (row.tp, row.fp, row.fn) == (s.tp, s.fp, s.fn)
    assert sw["n_gt"].is_monotonic_decreasing and sw["n_det"].is_monotonic_decreasing
    png = plot_area_sweep({"synthetic": sw, "mixed": area_sweep(gt, det.iloc[::2])},
                          tmp_path / "fig" / "sweep.png", title="fig:synth_vs_mix")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_empty_inputs():
    empty = det_df([])
    s = detection_metrics(gt_df([(1, 0, 0, 10, 10)]), empty)
    assert (s.tp, s.fp, s.fn) == (0, 0, 1) and np.isnan(s.precision) and s.recall == 0.0
    assert s.to_dict()["precision"] is None
    s = detection_metrics(gt_df([]), det_df([(1, 0, 0, 10, 10)]))
    assert (s.tp, s.fp, s.fn) == (0, 1, 0)


def test_eval_detection_main(tmp_path):
    gt = gt_df([(1, 0, 0, 10, 10), (2, 50, 50, 60, 60), (3, 0, 0, 10, 10, 0)])
    gt["class"], gt["visibility"] = 1, 1.0
    write_mot(tmp_path / "gt.txt", gt, kind="gt")
    write_mot(tmp_path / "det.txt", det_df([(1, 1, 1, 10, 10), (3, 1, 1, 9, 9)]), kind="det")
    out = json.loads(eval_detection_main(tmp_path / "gt.txt", tmp_path / "det.txt", 0.01, 0.0,
                                         True))
    assert (out["tp"], out["fp"], out["fn"], out["ignored"]) == (1, 0, 1, 1)
    assert out["precision"] == 1.0 and out["recall"] == 0.5
    text = eval_detection_main(tmp_path / "gt.txt", tmp_path / "det.txt", 0.01, 90.0, False)
    assert "min area 90" in text and "recall" in text


def test_unlabeled_classes_are_not_targets():
    # A detection on a cloud: a false positive against a labeler's truth (clouds are not
    # labeled), unless the caller scores every class.
    gt = gt_df([(1, 0, 0, 10, 10), (1, 50, 50, 90, 80)])
    gt["class"] = [1, 4]  # airplane, cloud
    det = det_df([(1, 1, 1, 10, 10), (1, 55, 55, 85, 75)])
    s = detection_metrics(gt, det)
    assert (s.tp, s.fp, s.fn, s.n_gt) == (1, 1, 0, 1)
    s = detection_metrics(gt, det, unlabeled_classes=())
    assert (s.tp, s.fp, s.fn, s.n_gt) == (2, 0, 0, 2)


def test_eval_detection_main_sweep_table_and_plot(tmp_path):
    gt = gt_df([(1, 0, 0, 10, 10), (2, 50, 50, 52, 52)])
    gt["class"], gt["visibility"] = 1, 1.0
    write_mot(tmp_path / "gt.txt", gt, kind="gt")
    write_mot(tmp_path / "det.txt", det_df([(1, 1, 1, 10, 10)]), kind="det")
    out = json.loads(eval_detection_main(tmp_path / "gt.txt", tmp_path / "det.txt", 0.01, 0.0,
                                         True, sweep=tmp_path / "sweep.png"))
    assert [r["min_area"] for r in out["area_sweep"]] == list(range(0, 101, 10))
    assert out["area_sweep"][0]["recall"] == 0.5 and out["area_sweep"][1]["recall"] == 1.0
    assert (tmp_path / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    text = eval_detection_main(tmp_path / "gt.txt", tmp_path / "det.txt", 0.01, 0.0, False,
                               sweep=tmp_path / "s2.png")
    assert "minimum-area sweep" in text and text.count("\n") > 20
