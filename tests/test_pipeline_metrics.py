"""The reconstruction counts of tab:yolo_sort_synthetic on a hand-made video."""

import pandas as pd
import pytest

from dalek_assets.reconstruction.metrics import pipeline_counts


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
    assert r["efficiency"] == 1.0 and r["purity"] == 0.5 and r["fragmentation"] == 2.0
    both = c + c
    assert both.videos == 2 and both.rates() == r
