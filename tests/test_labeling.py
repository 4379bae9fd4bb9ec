"""The labeler's rule (which truth boxes a human would box) on real decoded mp4 video."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from dalek_assets.ingest.probe import iter_frames
from dalek_assets.mot import CLASS_IDS, read_mot
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.synthetic.blobs import draw_blobs, sigma_for_size
from dalek_assets.synthetic.labeling import (
    LABELED_CLASSES,
    MIN_CONTRAST_DN,
    decoded_contrast,
    label_archive,
    label_frames,
)
from dalek_assets.synthetic.writer import SegmentWriter

# (name, class, u, v, size px, amplitude DN, visibility in the gt row)
OBJECTS = [
    ("bright", "airplane", 200.0, 150.0, 3.0, 60.0, 1.0),
    ("faint", "airplane", 400.0, 300.0, 1.5, 6.0, 1.0),  # the codec leaves nothing of it
    ("cloud", "cloud", 100.0, 400.0, 3.0, 60.0, 1.0),  # bright, but no labeler boxes a cloud
    ("hidden", "bird", 500.0, 100.0, 4.0, 60.0, 0.25),  # mostly behind the trees
    ("cold", "bird", 300.0, 200.0, 4.0, -40.0, 1.0),  # colder than the sky: still seen
]


def _video(path, n=12, seed=0):
    rng = np.random.default_rng(seed)
    layer = np.zeros((512, 640), np.float32)
    for _, _, u, v, size, amp, _ in OBJECTS:
        draw_blobs(layer, np.array([u]), np.array([v]), sigma_for_size(np.array([size])),
                   np.array([amp]))
    with SegmentWriter(path, fsync=False) as w:
        for _ in range(n):
            f = 100.0 + rng.normal(0, 1.5, (512, 640)) + layer
            w.write(np.clip(np.rint(f), 0, 255).astype(np.uint8))
    rows = []
    for k, (_, cls, u, v, size, _, vis) in enumerate(OBJECTS):
        s = max(size, 2.0)
        for f in range(1, n + 1):
            rows.append((f, k + 1, u - s / 2, v - s / 2, s, s, 1, CLASS_IDS[cls], vis))
    return pd.DataFrame(rows, columns=["frame", "id", "x", "y", "w", "h", "conf", "class",
                                       "visibility"])


def test_the_labeler_boxes_what_a_person_would_see(tmp_path):
    path = tmp_path / "v.mp4"
    gt = _video(path)
    out = label_frames(iter_frames(path), gt)
    conf = out.groupby("id")["conf"].agg(["min", "max"])
    want = {"bright": 1, "faint": 0, "cloud": 0, "hidden": 0, "cold": 1}
    for k, (name, *_rest) in enumerate(OBJECTS):
        assert conf.loc[k + 1, "min"] == conf.loc[k + 1, "max"] == want[name], name
    c = out.groupby("id")["contrast"].median()
    assert c[1] > 20 and c[5] > 20  # warm and cold, after the codec
    assert c[2] < MIN_CONTRAST_DN
    assert np.isnan(c[3]) and np.isnan(c[4])  # never measured: not a labeled class / hidden
    assert 0 <= out.attrs["noise_dn"] < 1.5 and out.attrs["threshold_dn"] >= MIN_CONTRAST_DN


def test_decoded_contrast_of_a_known_step():
    frame = np.full((50, 60), 100, np.uint8)
    frame[20:23, 30:33] = 112  # a 3x3 warm square
    frame[40, 5] = 90  # a cold pixel at the edge region
    c = decoded_contrast(frame, np.array([31.0, 5.0, 100.0]), np.array([21.0, 40.0, 10.0]),
                         np.array([1.5, 1.0, 1.0]))
    assert c[0] == 12.0 and c[1] == 10.0 and np.isnan(c[2])


def test_label_archive_sets_conf_and_summary(tmp_path):
    out = tmp_path / "arch"
    simulate_archive(out, "labeled", seed=3, cameras=(5,), days=1, hours=(0,),
                     segment_seconds=60, pipeline_inputs=False)
    s = label_archive(out)
    assert s == json.loads((out / "truth" / "labeling.json").read_text())
    assert s["segments"] >= 1 and s["boxes"] > 0 and 0 <= s["labeled"] <= s["boxes"]
    labeled_ids = [CLASS_IDS[c] for c in LABELED_CLASSES]
    files = sorted((out / "truth").rglob("*.gt.txt"))
    before = {f: f.read_bytes() for f in files}
    for f in files:
        gt = read_mot(f, kind="gt")
        assert set(gt["conf"].unique()) <= {0.0, 1.0}
        yes = gt[gt["conf"] == 1]
        assert yes["class"].isin(labeled_ids).all() and (yes["visibility"] >= 0.5).all()
    assert sum(int((read_mot(f, kind="gt")["conf"] == 1).sum()) for f in files) == s["labeled"]
    assert label_archive(out) == s  # idempotent: the rule reads the video, not the old flags
    assert all(f.read_bytes() == before[f] for f in files)


@pytest.mark.parametrize("missing", [False, True])
def test_folder_evaluation_pairs_videos(tmp_path, missing):
    from dalek_assets.mot import write_mot
    from dalek_assets.reconstruction.detection_metrics import read_pairs

    row = {"frame": 1, "id": 1, "x": 10.0, "y": 10.0, "w": 4.0, "h": 4.0, "conf": 1,
           "class": 1, "visibility": 1.0}
    for name in ("a", "b"):
        write_mot(tmp_path / "gt" / "cam1" / f"{name}.gt.txt", [row], kind="gt")
    write_mot(tmp_path / "det" / "cam1" / "a.txt", [row], kind="det")
    if missing:
        with pytest.raises(ValueError, match="missing"):
            read_pairs(tmp_path / "gt", tmp_path / "det")
        return
    write_mot(tmp_path / "det" / "cam1" / "b.txt", [], kind="det")
    gt, det, n = read_pairs(tmp_path / "gt", tmp_path / "det")
    assert n == 2 and len(gt) == 2 and len(det) == 1 and gt["frame"].nunique() == 2
