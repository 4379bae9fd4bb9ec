"""Synthetic chessboard views (paper, "Intrinsic Calibration"): the rendered boards are what
the truth says, and the pipeline's calibration (:mod:`dalek_assets.calibration.intrinsic`)
recovers the true camera from them in memory (tests/test_intrinsic.py: from files)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.calibration.intrinsic import board_object_points, calibrate_views
from dalek_assets.site import load_site
from dalek_assets.synthetic.chessboard import render_chessboard_views, write_chessboard_set

SITE = load_site()


@pytest.fixture(scope="module")
def camera3() -> CameraModel:
    return CameraModel.from_config(SITE.camera(3), SITE)


@pytest.fixture(scope="module")
def views(camera3):
    return render_chessboard_views(camera3, 15, seed=11)


def test_views_shape_and_truth_inside_image(views, camera3):
    assert len(views) == 15
    objp = board_object_points()
    for img, obj, truth in views:
        assert img.shape == (512, 640) and img.dtype == np.uint8
        np.testing.assert_array_equal(obj, objp)
        assert truth.shape == (54, 2)
        assert camera3.in_fov(truth[:, 0], truth[:, 1]).all()
        assert img.max() - img.min() > 120  # warm plate vs cold squares
    # The boards cover different parts of the field of view.
    centres = np.array([t.mean(axis=0) for _, _, t in views])
    assert np.ptp(centres[:, 0]) > 200 and np.ptp(centres[:, 1]) > 150


def test_opencv_calibration_recovers_the_truth(views, camera3):
    res = calibrate_views([v[0] for v in views])
    assert res.n_views >= 14 and len(res.rejected) == 15 - res.n_views
    K, truth = res.K, camera3.K
    assert abs(K[0, 0] / truth[0, 0] - 1) < 0.005
    assert abs(K[1, 1] / truth[1, 1] - 1) < 0.005
    assert abs(K[0, 2] - truth[0, 2]) < 1.0
    assert abs(K[1, 2] - truth[1, 2]) < 1.0
    assert abs(res.dist[0] - camera3.dist[0]) < 0.01
    assert res.rms_px < 0.3
    # Detected corners of the views used sit on the true projections (either corner order).
    used = set(res.used)
    for k, ((_, _, true_pts), found) in enumerate(zip(views, res.corners, strict=True)):
        if f"view_{k:03d}" not in used:
            continue
        err = min(np.abs(found - true_pts).max(), np.abs(found[::-1] - true_pts).max())
        assert err < 0.5


def test_write_chessboard_set(tmp_path):
    doc = write_chessboard_set(tmp_path / "cam8", 8, n_views=2, seed=3, site=SITE)
    truth = json.loads((tmp_path / "cam8" / "truth.json").read_text())
    assert truth == json.loads(json.dumps(doc))
    cam = SITE.camera(8)
    np.testing.assert_array_equal(truth["K"], cam.K)
    np.testing.assert_array_equal(truth["distortion"], cam.distortion)
    assert truth["pattern"] == [9, 6] and len(truth["views"]) == 2
    model = CameraModel.from_config(cam, SITE)
    rendered = render_chessboard_views(model, 2, seed=3)
    objp = board_object_points().astype(float)
    for view, (img, _, pts) in zip(truth["views"], rendered, strict=True):
        png = cv2.imread(str(tmp_path / "cam8" / view["file"]), cv2.IMREAD_GRAYSCALE)
        np.testing.assert_array_equal(png, img)
        # The stored pose reprojects onto the stored corners through the true model.
        R, _ = cv2.Rodrigues(np.array(view["rvec"]))
        proj = model.ray_to_pixel(objp @ R.T + np.array(view["tvec"]))
        np.testing.assert_allclose(proj, view["image_points"], atol=1e-4)
        np.testing.assert_allclose(pts, view["image_points"], atol=1e-4)
