"""The synthetic video dataset (paper, "Synthetic Video Dataset"): trajectory laws, exact boxes,
determinism and the rendered video."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from dalek_assets.mot import read_mot
from dalek_assets.synthetic.video_dataset import (
    FPS,
    N_FRAMES,
    TRAJECTORY_TYPES,
    circle_through,
    clip_gt,
    generate_video_dataset,
    plan_clip,
    resolve_camera,
)

SEED = 7
CLIPS = 3


@pytest.fixture(scope="module")
def camera():
    return resolve_camera(3)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("videos")
    return generate_video_dataset(out, CLIPS, SEED)


@pytest.fixture(scope="module")
def plans(camera):
    """Many clip plans (no pixels: cheap) for the distribution tests."""
    return {t: [plan_clip(SEED, t, i, camera) for i in range(120)] for t in TRAJECTORY_TYPES}


def test_layout_and_index(dataset):
    root = dataset.root
    idx = pd.read_csv(root / "index.csv")
    assert len(idx) == dataset.n_trajectories
    assert sorted(idx["type"].unique()) == sorted(TRAJECTORY_TYPES)
    assert idx.groupby("type")["clip"].nunique().tolist() == [CLIPS] * 3
    for t in TRAJECTORY_TYPES:
        for i in range(CLIPS):
            clip = root / t / f"clip_{i:04d}"
            assert (clip / "video.mp4").stat().st_size > 0
            assert (clip / "gt" / "gt.txt").is_file() and (clip / "seqinfo.ini").is_file()
    assert (idx["n_objects"] >= 1).all() and (idx["n_objects"] <= 5).all()
    counts = idx.groupby("clip").size()
    assert (counts == idx.groupby("clip")["n_objects"].first()).all()
    assert (idx["boxes"] >= 1).all()  # every object starts inside the image
    assert (idx[idx["type"] == "curved"]["radius_m"].between(0, 50)).all()
    assert idx[idx["type"] != "curved"]["radius_m"].isna().all()
    assert idx[idx["type"] == "piecewise"]["inflections"].between(1, 5).all()
    assert "synthetic video dataset" in dataset.summary()


def test_speed_uniform_in_0_100(plans):
    speeds = np.array([o.speed_ms for ps in plans.values() for p in ps for o in p.objects])
    assert speeds.size > 900  # ~1080 trajectories: the paper's ~1600 order of magnitude
    assert speeds.min() >= 0 and speeds.max() <= 100
    assert stats.kstest(speeds, stats.uniform(0, 100).cdf).pvalue > 1e-3


def test_curved_radius_uniform_in_0_50_and_on_circle(plans):
    objs = [o for p in plans["curved"] for o in p.objects]
    radii = np.array([o.radius_m for o in objs])
    assert radii.min() >= 0 and radii.max() <= 50
    assert stats.kstest(radii, stats.uniform(0, 50).cdf).pvalue > 1e-3
    for o in objs:
        assert o.chord_m <= 2 * o.radius_m + 1e-9
        step = np.linalg.norm(np.diff(o.positions, axis=0), axis=1)
        ds = o.speed_ms / FPS  # arc length per frame; chord = 2 r sin(ds / 2r)
        chord = 2 * o.radius_m * abs(math.sin(ds / (2 * o.radius_m))) if o.radius_m else 0.0
        np.testing.assert_allclose(step, chord, atol=1e-6)


def test_straight_and_piecewise_constant_speed(plans):
    for o in (o for p in plans["straight"] for o in p.objects):
        step = np.linalg.norm(np.diff(o.positions, axis=0), axis=1)
        np.testing.assert_allclose(step, o.speed_ms / FPS, atol=1e-6)
    ks = []
    for o in (o for p in plans["piecewise"] for o in p.objects):
        ks.append(o.inflections)
        step = np.linalg.norm(np.diff(o.positions, axis=0), axis=1)
        ds = o.speed_ms / FPS
        assert np.all(step <= ds + 1e-6)
        # Only the steps that straddle an inflection cut a corner.
        assert np.sum(step < ds - 1e-6) <= o.inflections
    assert set(ks) == {1, 2, 3, 4, 5}


def test_circle_through_falls_back_to_semicircle():
    p1, p2 = np.array([0.0, 0.0, 0.0]), np.array([10.0, 0.0, 0.0])
    c, e1, e2, r, arc = circle_through(p1, p2, 2.0, 0.3)  # 2 m cannot join points 10 m apart
    assert r == pytest.approx(5.0) and arc == pytest.approx(math.pi)
    c, e1, e2, r, arc = circle_through(p1, p2, 20.0, 1.1)
    assert r == 20.0
    assert np.linalg.norm(p1 - c) == pytest.approx(20.0)
    assert np.linalg.norm(p2 - c) == pytest.approx(20.0)
    np.testing.assert_allclose(c + r * (math.cos(arc) * e1 + math.sin(arc) * e2), p2, atol=1e-9)
    assert arc == pytest.approx(2 * math.asin(5.0 / 20.0))


def test_gt_boxes_are_exact_projections(dataset, camera):
    for t in TRAJECTORY_TYPES:
        for i in range(CLIPS):
            plan = plan_clip(SEED, t, i, camera)
            gt = read_mot(dataset.root / t / f"clip_{i:04d}" / "gt" / "gt.txt")
            assert (gt["w"] >= 2).all() and (gt["w"] == gt["h"]).all()
            pos = {o.id: o.positions for o in plan.objects}
            p = np.stack([pos[i][f - 1] for i, f in zip(gt["id"], gt["frame"], strict=True)])
            u, v, front = camera.enu_to_pixel(p)
            assert front.all() and camera.in_fov(u, v).all()
            np.testing.assert_allclose(gt["x"] + gt["w"] / 2, u, atol=0.01)
            np.testing.assert_allclose(gt["y"] + gt["h"] / 2, v, atol=0.01)
            exact = clip_gt(plan, camera)  # before the file's 3-decimal rounding
            np.testing.assert_allclose(exact["u"], u, atol=1e-9)
            np.testing.assert_allclose(exact["x"] + exact["w"] / 2, u, atol=1e-9)
            np.testing.assert_allclose(exact["x"], gt["x"], atol=5e-4)
            # No box was dropped while the object was in the image.
            uu, vv, ff = camera.enu_to_pixel(np.stack([o.positions for o in plan.objects]))
            assert (ff & camera.in_fov(uu, vv)).sum() == len(gt)
            # Hidden by the treeline <=> visibility 0 and MOT's ignore flag.
            hidden = ~camera.above_treeline(u, v)
            assert (gt["visibility"] == np.where(hidden, 0.0, 1.0)).all()
            assert (gt["conf"] == gt["visibility"]).all()
            assert set(gt["class"]) <= {1, 2, 7}
            # The 3D truth on disk matches the plan.
            positions = pd.read_csv(dataset.root / t / f"clip_{i:04d}" / "gt" / "positions.csv")
            for oid, arr in pos.items():
                got = positions[positions["id"] == oid][["e_m", "n_m", "u_m"]].to_numpy()
                np.testing.assert_allclose(got, arr, atol=1e-4)


def test_without_treeline_every_box_visible(tmp_path, camera):
    ds = generate_video_dataset(tmp_path / "open", 1, SEED, types=("straight",), treeline=False)
    gt = read_mot(ds.root / "straight" / "clip_0000" / "gt" / "gt.txt")
    assert len(gt) and (gt["visibility"] == 1).all() and (gt["conf"] == 1).all()
    plan = plan_clip(SEED, "straight", 0, camera, treeline=False)
    assert len(clip_gt(plan, camera, treeline=False)) == len(gt)


def test_same_seed_identical_different_seed_differs(dataset, tmp_path):
    again = generate_video_dataset(tmp_path / "again", CLIPS, SEED)
    for rel in ["index.csv", "dataset.json"] + [
        f"{t}/clip_{i:04d}/gt/{f}"
        for t in TRAJECTORY_TYPES
        for i in range(CLIPS)
        for f in ("gt.txt", "positions.csv")
    ]:
        assert (again.root / rel).read_bytes() == (dataset.root / rel).read_bytes(), rel
    other = generate_video_dataset(tmp_path / "other", 1, SEED + 1)
    assert (other.root / "straight/clip_0000/gt/gt.txt").read_bytes() != (
        dataset.root / "straight/clip_0000/gt/gt.txt"
    ).read_bytes()
    assert (other.root / "index.csv").read_bytes() != (dataset.root / "index.csv").read_bytes()


def _decode(path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame[..., 0] if frame.ndim == 3 else frame)
    cap.release()
    return np.stack(frames)


def test_video_has_100_frames_and_bright_objects(dataset, camera):
    checked = 0
    for t in TRAJECTORY_TYPES:
        clip = dataset.root / t / "clip_0000"
        frames = _decode(clip / "video.mp4")
        assert frames.shape == (N_FRAMES, camera.height, camera.width)
        gt = read_mot(clip / "gt" / "gt.txt")
        sky = ~camera.mask
        for r in gt[gt["visibility"] > 0].itertuples():
            f = frames[r.frame - 1].astype(float)
            cx, cy = r.x + r.w / 2, r.y + r.h / 2
            half = max(r.w / 2, 1.0)
            x0, x1 = int(round(cx - half)), int(round(cx + half)) + 1
            y0, y1 = int(round(cy - half)), int(round(cy + half)) + 1
            box = f[max(y0, 0) : y1, max(x0, 0) : x1]
            ring = f[max(y0 - 12, 0) : y1 + 12, max(x0 - 12, 0) : x1 + 12]
            ring_sky = sky[max(y0 - 12, 0) : y1 + 12, max(x0 - 12, 0) : x1 + 12]
            background = np.median(ring[ring_sky]) if ring_sky.any() else np.median(f[sky])
            assert box.max() > background + 15, (t, r)
            checked += 1
    assert checked > 50
