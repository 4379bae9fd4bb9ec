"""The detector's training frames (no torch needed): decoded from mp4, labelled by the labeled
set's own rule, boxes in YOLO's pixel-edge convention."""

import numpy as np

from dalek_assets.synthetic.labeling import MIN_CONTRAST_DN, decoded_contrast
from dalek_assets.training.data import SEQ_FRAMES, make_training_set


def test_labels_are_what_the_labeler_would_box():
    frames, boxes = make_training_set(2 * SEQ_FRAMES, seed=7)
    assert frames.shape == (16, 512, 640) and frames.dtype == np.uint8
    assert len(boxes) == 16 and sum(len(b) for b in boxes) > 100
    again = make_training_set(2 * SEQ_FRAMES, seed=7)
    assert np.array_equal(frames, again[0])  # seeded
    for f, b in zip(frames, boxes, strict=True):
        assert set(np.unique(b[:, 0])) <= {0.0, 1.0}
        w, h = b[:, 3] - b[:, 1], b[:, 4] - b[:, 2]
        assert np.allclose(w, h) and (w >= 2.0).all()
        # Pixel edges: the centre minus 0.5 is the pixel-centre position the labeler measured.
        cx, cy = (b[:, 1] + b[:, 3]) / 2 - 0.5, (b[:, 2] + b[:, 4]) / 2 - 0.5
        c = decoded_contrast(f, cx, cy, w / 2)
        assert (c >= MIN_CONTRAST_DN).all()
