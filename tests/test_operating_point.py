"""The detector's operating point: chosen on validation detections, carried in the ONNX
metadata, used by OnnxDetector unless the caller sets one."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dalek_assets.reconstruction.detector import OnnxDetector, parse_conf
from dalek_assets.training.operating_point import best_conf_threshold, set_model_metadata
from tests.test_detector_onnx import NAMES, constant_model


def _rows(frames, conf, x=10.0):
    return pd.DataFrame({"frame": frames, "id": -1, "x": x, "y": 10.0, "w": 4.0, "h": 4.0,
                         "conf": conf})


def test_best_threshold_trades_false_positives_for_recall():
    gt = _rows([1, 2, 3, 4], 1.0)
    # Hits score 0.6-0.9, noise 0.2-0.3 (elsewhere in the frame): 0.3 keeps every hit, no noise.
    det = pd.concat([_rows([1, 2, 3, 4], [0.9, 0.8, 0.7, 0.6]),
                     _rows([1, 2, 3], [0.3, 0.25, 0.2], x=200.0)], ignore_index=True)
    t, s = best_conf_threshold(gt, det, grid=(0.1, 0.2, 0.3, 0.5, 0.65, 0.75))
    assert t == 0.3 and (s.tp, s.fp, s.fn) == (4, 0, 0)
    t, s = best_conf_threshold(gt, det, grid=(0.65, 0.75))
    assert t == 0.65 and (s.tp, s.fn) == (3, 1)


def test_metadata_threshold_is_the_default(tmp_path):
    rows = np.array([[100, 100, 8, 8, 0.9, 0.45, 0.0],  # conf 0.405
                     [300, 300, 8, 8, 0.9, 0.9, 0.0]], np.float32)  # conf 0.81
    path = tmp_path / "m.onnx"
    path.write_bytes(constant_model(rows, input_shape=("batch", 3, 512, 640)))
    frame = np.zeros((512, 640), np.uint8)
    assert len(OnnxDetector(path).detect(frame)) == 2  # no metadata: YOLOv5's 0.25
    set_model_metadata(path, conf_threshold="0.5")
    det = OnnxDetector(path)
    assert det.conf_threshold == 0.5 and det.metadata["names"] == NAMES
    assert len(det.detect(frame)) == 1
    assert len(OnnxDetector(path, conf_threshold=0.3).detect(frame)) == 2  # caller wins
    assert parse_conf(None) == 0.25
    for bad in ("high", "1.5", "0"):
        with pytest.raises(ValueError, match="conf_threshold"):
            parse_conf(bad)


def test_macro_f1_gives_each_video_one_say():
    """One dense video (a flock: 20 labels, its hits scoring 0.35) and seven sparse ones (2
    labels each: one hit at 0.8, one miss, and a 0.35 false positive). Pooled counts follow the
    flock and pick 0.3; the mean of the per-video F1s picks 0.4, where the sparse videos have no
    false positive."""
    from dalek_assets.training.operating_point import VIDEO_FRAMES, macro_f1_by_threshold

    gt, det = [_rows(list(range(1, 21)), 1.0)], [_rows(list(range(1, 21)), 0.35)]
    for v in range(1, 8):
        gt.append(_rows([v * VIDEO_FRAMES + 1, v * VIDEO_FRAMES + 2], 1.0))
        det += [_rows([v * VIDEO_FRAMES + 1], 0.8), _rows([v * VIDEO_FRAMES + 2], 0.35, x=300.0)]
    gt, det = pd.concat(gt, ignore_index=True), pd.concat(det, ignore_index=True)
    grid = (0.3, 0.4)
    assert best_conf_threshold(gt, det, grid=grid)[0] == 0.3  # pooled F1 27/34 vs 14/41
    # 0.3: flock F1 1, each sparse video P 1/2 R 1/2; 0.4: flock 0, each sparse P 1 R 1/2.
    assert macro_f1_by_threshold(gt, det, grid=grid) == {
        0.3: round((1 + 7 * 0.5) / 8, 4), 0.4: round(7 * (2 / 3) / 8, 4)}
