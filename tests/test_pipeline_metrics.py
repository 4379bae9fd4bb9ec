"""The reconstruction counts of tab:yolo_sort_synthetic on hand-made videos."""

import pandas as pd
import pytest

from dalek_assets.reconstruction.metrics import pipeline_counts
from dalek_assets.reconstruction.sort import SortParams


def df(rows, cols=("frame", "id", "x", "y", "w", "h")):
    return pd.DataFrame(rows, columns=list(cols))


def test_counts_by_hand():
    # True trajectory 1 (frames 1-6) and 2 (frames 1-2, only 2x2 px: too small to count).
    gt = df([(f, 1, 10.0 * f, 50, 8, 8) for f in range(1, 7)] + [(1, 2, 300, 300, 2, 2),
                                                                  (2, 2, 302, 300, 2, 2)])
    # Detections: trajectory 1 in frames 1-5 (row 0-4), a false positive (row 5), and a
    # detection of trajectory 1 in frame 6 that no track used (row 6).
    dets = df([(f, -1, 10.0 * f + 0.5, 50, 8, 8) for f in range(1, 6)]
              + [(3, -1, 500, 400, 6, 6), (6, -1, 60.0, 50, 8, 8)])
    # Track 7 followed trajectory 1 in frames 1-4 (from detection rows 0-3); track 8 is the
    # false positive alone.
    tracks = pd.DataFrame({"frame": [1, 2, 3, 4, 3], "id": [7, 7, 7, 7, 8],
                           "x": [10, 20, 30, 40, 500], "y": [50] * 4 + [400], "w": [8] * 4 + [6],
                           "h": [8] * 4 + [6], "det_row": [0, 1, 2, 3, 5]})
    c = pipeline_counts(gt, dets, tracks)
    assert (c.true_boxes, c.detections) == (6, 7)
    assert (c.matched_true_boxes, c.matched_detections) == (6, 6)
    assert c.matched_detections_untracked == 2  # rows 4 and 6
    assert (c.true_trajectories, c.true_with_match, c.true_with_match_untracked) == (1, 1, 0)
    assert (c.true_reconstructed, c.reconstructed, c.reconstructed_matched) == (1, 2, 1)
    r = c.rates()
    assert r["detection_precision"] == pytest.approx(6 / 7)
    assert r["efficiency"] == 1.0
    assert r["purity_all_tracks"] == 0.5 and r["fragmentation_all_tracks"] == 2.0
    # Track 8 has one box: it can never match (a match needs 3), so without it purity is 1.
    assert c.reconstructed_short == c.reconstructed_warmup == 1  # in SORT's first 3 frames
    assert c.warmup_on_too_fast == 0  # a false positive, on no true object
    assert r["purity_matchable_tracks"] == 1.0 and r["fragmentation_matchable_tracks"] == 1.0
    both = c + c
    assert both.videos == 2 and both.rates() == r


def test_one_size_filter_warmup_fragments_restarts_and_too_fast_objects():
    # A (id 1): 8x8 px, 2 px/frame, frames 1-20, not detected in frames 11-12.
    # B (id 2): 8x8 px, 40 px/frame, frames 1-10: its box scaled by 4 (32 px) does not overlap
    # the next frame's, so a new SORT track (predicting it at rest) never gets a second hit.
    a = [(f, 1, 10.0 + 2 * f, 50, 8, 8) for f in range(1, 21)]
    b = [(f, 2, 40.0 * f, 300, 8, 8) for f in range(1, 11)]
    gt = df(a + b)
    # Detection rows: A 0-17 (frames 1-10, 13-20), B 18-27, then a 2x2 px speck 28-32.
    dets = df([r for r in a if r[0] not in (11, 12)] + b
              + [(f, -1, 400, 450, 2, 2) for f in range(5, 10)])
    a_row = {f: i for i, f in enumerate([f for f in range(1, 21) if f not in (11, 12)])}
    box = {r[0]: r[2:] for r in a}
    pts = []  # (id, frame, box, det_row)
    pts += [(1, f, box[f], a_row[f]) for f in range(1, 11)]    # A, frames 1-10
    pts += [(7, f, box[f], a_row[f]) for f in (14, 15)]        # 2 boxes, lost again: short
    pts += [(2, f, box[f], a_row[f]) for f in range(16, 21)]   # A again: a restart
    pts += [(3 + k, k + 1, b[k][2:], 18 + k) for k in range(3)]  # B: warm-up, 1 box each
    pts += [(6, f, (400, 450, 2, 2), 28 + f - 5) for f in range(5, 10)]  # the speck: 2x2 px
    tracks = pd.DataFrame([(f, i, *bx, row) for i, f, bx, row in pts],
                          columns=["frame", "id", "x", "y", "w", "h", "det_row"])
    c = pipeline_counts(gt, dets, tracks, sort=SortParams())
    # The speck's track is cut by the same > 3x3 px filter as its detections: not counted.
    assert c.detections == 28 and c.reconstructed == 6  # tracks 1, 2, 3, 4, 5, 7
    assert (c.reconstructed_short, c.reconstructed_warmup, c.warmup_on_too_fast) == (4, 3, 3)
    assert c.reconstructed_matched == 2 and c.true_reconstructed == 1
    r = c.rates()
    assert r["purity_all_tracks"] == pytest.approx(2 / 6)
    assert r["purity_matchable_tracks"] == 1.0
    assert r["fragmentation_all_tracks"] == 3.0 and r["fragmentation_matchable_tracks"] == 1.0
    assert r["matching_tracks_per_reconstructed_true"] == 2.0
    d = c.diagnosis()
    assert d["short_tracks_after_warmup"] == 1  # track 7
    assert (d["restarts"], d["restarts_after_a_detection_gap"]) == (1, 1)  # frames 11-12
    assert (d["true_too_fast"], d["true_missed"], d["missed_too_fast"]) == (1, 1, 1)  # B
    assert c.matched_detections_untracked == 1 + 7  # A's frame 13, B's frames 4-10
