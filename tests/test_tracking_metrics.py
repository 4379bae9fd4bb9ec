"""Tracking metrics against small sequences worked out by hand."""

import numpy as np
import pandas as pd
import pytest

from dalek_assets.reconstruction.metrics import tracking_metrics


def boxes(rows):
    """rows of (frame, id, x, y[, w, h]) -> MOT DataFrame (10x10 boxes by default)."""
    full = [(*r, 10.0, 10.0) if len(r) == 4 else r for r in rows]
    return pd.DataFrame(full, columns=["frame", "id", "x", "y", "w", "h"])


def test_perfect_tracking():
    gt = boxes([(f, i, 10 * f + 100 * i, 0) for f in range(1, 6) for i in (1, 2)])
    m = tracking_metrics(gt, gt.copy())
    assert (m.tp, m.fp, m.fn, m.ids, m.fm) == (10, 0, 0, 0, 0)
    assert m.mota == 1.0 and m.motp == 0.0 and m.motp_overlap == 1.0
    assert (m.mt, m.pt, m.ml) == (2, 0, 0) and m.idf1 == 1.0


def test_identity_switch():
    # One object for 6 frames; the tracker calls it 1 for frames 1-3 and 2 for frames 4-6.
    gt = boxes([(f, 7, 0, 0) for f in range(1, 7)])
    hyp = boxes([(f, 1 if f <= 3 else 2, 0, 0) for f in range(1, 7)])
    m = tracking_metrics(gt, hyp)
    assert (m.tp, m.fp, m.fn, m.ids, m.fm) == (6, 0, 0, 1, 0)
    assert m.mota == pytest.approx(1 - 1 / 6)
    # Best one-to-one trajectory match covers 3 of 6 frames: IDTP 3, IDFP 3, IDFN 3.
    assert (m.idtp, m.idfp, m.idfn) == (3, 3, 3) and m.idf1 == pytest.approx(0.5)


def test_fragmentation_same_id():
    gt = boxes([(f, 1, 0, 0) for f in range(1, 11)])
    hyp = boxes([(f, 5, 0, 0) for f in (1, 2, 3, 6, 7, 8, 9, 10)])
    m = tracking_metrics(gt, hyp)
    assert (m.tp, m.fp, m.fn, m.ids, m.fm) == (8, 0, 2, 0, 1)
    assert m.mota == pytest.approx(0.8) and m.recall == pytest.approx(0.8)
    assert (m.mt, m.pt, m.ml) == (1, 0, 0)  # 80 % tracked is "mostly tracked"
    assert (m.idtp, m.idfn, m.idfp) == (8, 2, 0) and m.idp == 1.0 and m.idr == pytest.approx(0.8)


def test_fragmentation_with_a_new_id_and_a_loss_at_the_end():
    gt = boxes([(f, 1, 0, 0) for f in range(1, 13)])
    # id 1 for frames 1-3, lost 4-5, id 2 for 6-9, lost for good 10-12.
    hyp = boxes([(f, 1, 0, 0) for f in (1, 2, 3)] + [(f, 2, 0, 0) for f in (6, 7, 8, 9)])
    m = tracking_metrics(gt, hyp)
    assert (m.tp, m.fn, m.ids, m.fm) == (7, 5, 1, 1)  # the final loss is not a fragment
    assert (m.mt, m.pt, m.ml) == (0, 1, 0)
    assert m.mota == pytest.approx(1 - (5 + 0 + 1) / 12)


def test_false_positives_misses_and_mostly_lost():
    gt = boxes([(f, 1, 0, 0) for f in range(1, 6)] + [(f, 2, 200, 0) for f in range(1, 6)])
    hyp = boxes([(f, 1, 1, 0) for f in range(1, 6)] + [(2, 9, 400, 400)])
    m = tracking_metrics(gt, hyp)
    assert (m.tp, m.fp, m.fn, m.ids) == (5, 1, 5, 0)
    assert (m.mt, m.pt, m.ml) == (1, 0, 1)
    assert m.motp == pytest.approx(1 - 90 / 110)  # 1 px shift of a 10x10 box
    assert m.precision == pytest.approx(5 / 6) and m.recall == pytest.approx(0.5)


def test_iou_threshold_decides_a_match():
    gt = boxes([(1, 1, 0, 0)])
    hyp = boxes([(1, 1, 4, 0)])  # IoU = 60 / 140 = 0.43
    assert tracking_metrics(gt, hyp, iou=0.5).tp == 0
    assert tracking_metrics(gt, hyp, iou=0.4).tp == 1


def test_an_earlier_correspondence_wins_over_a_better_newcomer():
    # Frame 1: only hypothesis 1 (shifted 2 px). Frame 2: hypothesis 2 sits exactly on the
    # object, but the still-valid correspondence with 1 is kept: no switch, 2 is a FP.
    gt = boxes([(1, 1, 0, 0), (2, 1, 0, 0)])
    hyp = boxes([(1, 1, 2, 0), (2, 1, 2, 0), (2, 2, 0, 0)])
    m = tracking_metrics(gt, hyp)
    assert (m.tp, m.fp, m.ids) == (2, 1, 0)


def test_counts_and_the_mota_identity_on_random_sequences():
    rng = np.random.default_rng(11)
    for _ in range(20):
        gt = boxes([(f, i, 30 * i + f, 5 * i) for f in range(1, 30) for i in range(4)
                    if rng.random() > 0.2])
        hyp = gt.assign(
            x=gt["x"] + rng.normal(0, 2, len(gt)),
            id=np.where(rng.random(len(gt)) > 0.9, gt["id"] + 10, gt["id"]),
        ).sample(frac=0.85, random_state=int(rng.integers(1000)))
        m = tracking_metrics(gt, hyp)
        assert m.tp + m.fn == m.gt == len(gt) and m.tp + m.fp == m.hyp == len(hyp)
        assert m.mota == pytest.approx(1 - (m.fn + m.fp + m.ids) / m.gt)
        assert m.mt + m.pt + m.ml == m.gt_trajectories
