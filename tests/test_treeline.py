"""Treeline masks (paper, "The Dalek Infrared Camera Array"): the packaged masks are the ones the
horizon profile renders through each camera model, trees at the bottom, sky at the top."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dalek_assets.calibration import (
    DEFAULT_TREELINE_SEED,
    horizon_profile,
    render_mask,
    site_cameras,
    write_masks,
)
from dalek_assets.site import DEFAULT_SITE_FILE, load_site

SITE = load_site(DEFAULT_SITE_FILE)
CAMS = site_cameras(SITE)
HEMI = [1, 2, 3, 4, 5, 6, 7]
PROFILE = horizon_profile(DEFAULT_TREELINE_SEED)


def test_profile_is_a_deterministic_smooth_forest_horizon():
    az = np.arange(0.0, 360.0, 0.01)
    e = PROFILE(az)
    assert e.min() > 10.9 and e.max() < 21.0 and e.max() - e.min() > 5.0
    assert np.abs(np.diff(e)).max() < 0.1  # no steps at 0.01 deg: smooth
    assert PROFILE(0.0) == pytest.approx(PROFILE(360.0))  # periodic
    assert (PROFILE.crowns(az) > 0.5).mean() > 0.02  # some individual taller crowns
    np.testing.assert_array_equal(horizon_profile(DEFAULT_TREELINE_SEED)(az), e)
    assert np.abs(horizon_profile(1)(az) - e).max() > 1.0


@pytest.mark.parametrize("cam_id", sorted(CAMS))
def test_packaged_mask_is_the_rendered_profile(cam_id):
    cam = CAMS[cam_id]
    png = cv2.imread(str(SITE.camera(cam_id).mask_path), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == (cam.height, cam.width)
    assert set(np.unique(png)) <= {0, 255}
    rendered = render_mask(cam, PROFILE)
    assert (rendered != png).mean() < 1e-4  # equal up to libm rounding on the tree tops
    np.testing.assert_array_equal(cam.mask, png > 127)


@pytest.mark.parametrize("cam_id", HEMI)
def test_trees_at_the_bottom_sky_at_the_top(cam_id):
    mask = CAMS[cam_id].mask
    assert mask[-1].all()  # bottom row ~9-10 deg elevation: below every tree top
    assert mask[-5:].mean() == 1.0
    assert not mask[: mask.shape[0] // 2].any()  # upper half >= 30 deg: all sky
    assert 0.02 < mask.mean() < 0.4


def test_zenith_camera_sees_at_most_corner_trees():
    assert CAMS[8].mask.mean() < 0.01


@pytest.mark.parametrize("cam_id", [1, 4, 6])
def test_above_treeline_agrees_with_the_profile(cam_id):
    cam = CAMS[cam_id]
    rng = np.random.default_rng(cam_id)
    u = rng.uniform(-0.5, cam.width - 0.5, 50_000)
    v = rng.uniform(cam.height * 0.5, cam.height - 0.5, 50_000)  # the band holding the trees
    above = cam.above_treeline(u, v)
    # Exact at the nearest pixel centre, which is what the mask samples ...
    az_c, el_c = cam.pixel_to_azel(np.floor(u + 0.5), np.floor(v + 0.5))
    np.testing.assert_array_equal(above, el_c >= PROFILE(az_c))
    # ... and right at the true position except within a pixel of the tree tops.
    az, el = cam.pixel_to_azel(u, v)
    margin = el - PROFILE(az)
    far = np.abs(margin) > 0.2  # deg; 1 px ~ 0.08 deg
    np.testing.assert_array_equal(above[far], margin[far] >= 0)
    assert far.mean() > 0.9
    # An ADS-B-style direction: well above the tree tops is above the treeline, below is not.
    az0 = SITE.camera(cam_id).azimuth_deg
    top = float(PROFILE(az0))
    for el0, expected in ((top + 1.0, True), (top - 1.0, False)):
        uu, vv, _ = cam.azel_to_pixel(az0, el0)
        assert bool(cam.above_treeline(uu, vv)) is expected


def test_mask_follows_the_camera_orientation():
    """A camera tilted 1 deg up sees fewer trees: why masks must follow orientation changes
    (paper, "Monitoring Camera Orientation Changes")."""
    cam = CAMS[3]
    az, el, roll = cam.orientation
    nominal = render_mask(cam, PROFILE)
    tilted = render_mask(cam.with_orientation(az, el + 1.0, roll), PROFILE)
    assert (tilted > 0).mean() < (nominal > 0).mean() - 0.01


def test_write_masks_writes_small_8bit_pngs(tmp_path):
    written = write_masks(SITE, tmp_path, seed=DEFAULT_TREELINE_SEED)
    assert sorted(written) == sorted(CAMS)
    for cam_id, path in written.items():
        assert path.name == SITE.camera(cam_id).mask_path.name
        assert path.stat().st_size < 20_000
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert img.ndim == 2 and img.dtype == np.uint8
        np.testing.assert_array_equal(img, render_mask(CAMS[cam_id], PROFILE))
