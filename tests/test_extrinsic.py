"""The extrinsic solver (paper, "Extrinsic Calibration with ADS-B-Equipped Airplanes"): synthetic
(world direction, pixel) pairs from a known rotation through the packaged site's real camera
models, with pixel noise and mismatches, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from dalek_assets.calibration import extrinsic as ex
from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.site import load_site


@pytest.fixture(scope="module")
def cams():
    return site_cameras(load_site())


def pairs(model, seed, n=1000, noise_px=0.5, outliers=0.0, outlier_px=60.0, rot_sd_deg=1.0,
          clusters=0, cluster_px=0.0):
    """World directions, observed pixels, truth angles, cluster labels."""
    rng = np.random.default_rng(seed)
    truth = rng.normal(0.0, rot_sd_deg, 3)
    R_true = ex.rotation_from_camera_angles(truth, model.R)
    u = rng.uniform(0, model.width - 1, n)
    v = rng.uniform(0, model.height - 1, n)
    w = model.pixel_to_ray(u, v) @ R_true
    d = np.c_[u, v] + rng.normal(0.0, noise_px, (n, 2))
    lab = rng.integers(0, max(clusters, 1), n)
    if clusters:
        d += rng.normal(0.0, cluster_px, (clusters, 2))[lab]
    bad = rng.random(n) < outliers
    d[bad] += rng.uniform(-outlier_px, outlier_px, (int(bad.sum()), 2))
    return w, d, truth, R_true, lab


def test_camera_frame_angles_of_an_azimuth_step(cams):
    m = cams[3]
    az, el, roll = m.orientation
    R = m.with_orientation(az + 1.5, el, roll).R
    np.testing.assert_allclose(ex.camera_frame_angles(R, m.R), [0.0, -1.299038, 0.75], atol=1e-6)
    np.testing.assert_allclose(ex.rotation_from_camera_angles([0, -1.299038106, 0.75], m.R), R,
                               atol=1e-9)


@pytest.mark.parametrize("cam", [3, 8])
def test_recovers_the_rotation_despite_noise_and_mismatches(cams, cam):
    m = cams[cam]
    w, d, truth, R_true, lab = pairs(m, seed=cam, n=1500, outliers=0.1)
    fit = ex.solve_rotation(w, d, m, clusters=lab, seed=1)
    assert rotation_angle_deg(fit.R, R_true) < 0.01
    assert np.all(fit.errors_deg < 0.004)
    assert np.all(np.abs(fit.angles_deg - truth) < 5 * fit.errors_deg)
    assert fit.used.sum() < 1500 - 100  # the gross mismatches were dropped
    # 0.5 px per axis: the median |r| of a Rayleigh distribution is 0.59 px
    assert 0.5 < np.median(fit.residual_norm_px[fit.used]) < 0.7
    # a plain least squares on the same data is pulled off by the mismatches
    lsq = ex.refine_rotation(w, d, m, fit.R, R_ref=m.R, loss="linear")
    assert rotation_angle_deg(lsq.R, R_true) > 3 * rotation_angle_deg(fit.R, R_true)


def _pulls(m, seeds, **kw):
    p, pc = [], []
    for s in seeds:
        w, d, truth, _, lab = pairs(m, seed=s, n=300, **kw)
        fit = ex.solve_rotation(w, d, m, clusters=lab, seed=s, drop_outliers=False)
        p.append((fit.angles_deg - truth) / fit.errors_deg)
        pc.append((fit.angles_deg - truth) / fit.errors_cluster_deg)
    return np.array(p), np.array(pc)


def test_pulls_have_unit_width(cams):
    """Over 40 seeds the inverse-Hessian errors cover the truth at the stated rate (pull width
    ~1; 120 pulls pooled: +-0.2 is 3 sigma), and with independent points the per-aircraft
    sandwich agrees. 5 % mismatches up to 15 px off stay in the fit (the robust loss)."""
    p, pc = _pulls(cams[3], range(100, 140), noise_px=0.7, outliers=0.05, outlier_px=15.0,
                   clusters=30)
    assert abs(p.std() - 1.0) < 0.2, p.std(axis=0)
    assert np.all(np.abs(p.std(axis=0) - 1.0) < 0.4), p.std(axis=0)
    assert abs(p.mean()) < 0.3, p.mean(axis=0)
    assert abs(pc.std() - 1.0) < 0.25, pc.std(axis=0)


def test_cluster_errors_cover_errors_shared_by_an_aircraft(cams):
    """A pixel offset common to each of 30 'aircraft' (0.7 px, on 0.5 px of independent noise)
    breaks the independence the inverse Hessian assumes: its pulls widen (~2.9 for pitch and
    yaw), the cluster sandwich's stay ~1."""
    p, pc = _pulls(cams[3], range(200, 230), noise_px=0.5, clusters=30, cluster_px=0.7)
    width, width_cl = p.std(axis=0), pc.std(axis=0)
    assert np.all(width[:2] > 1.8), width
    assert abs(pc.std() - 1.0) < 0.3, width_cl


def test_lbfgs_inverse_hessian_is_not_the_hessian(cams):
    """L-BFGS-B's hess_inv is a low-rank update, not the inverse Hessian we report."""
    m = cams[3]
    w, d, _, _, _ = pairs(m, seed=7, n=500)
    fit = ex.solve_rotation(w, d, m)
    assert np.all(np.isfinite(fit.errors_lbfgs_deg))
    H = fit.hessian
    np.testing.assert_allclose(H, H.T, rtol=1e-9)
    assert np.all(np.linalg.eigvalsh(H) > 0)
    # Gauss-Newton check of the finite-difference Hessian (quadratic loss, tiny residuals)
    lin = ex.refine_rotation(w, d, m, fit.R, R_ref=m.R, loss="linear")
    obj = ex._Objective(ex.unit_directions(w), d, m, m.R, "linear", 1.0)
    _, J = obj.residuals_jacobian(np.radians(lin.angles_deg))
    JtJ = np.einsum("nak,nal->kl", J, J)
    np.testing.assert_allclose(lin.hessian, JtJ, rtol=2e-3)


@pytest.mark.parametrize("cam", [3, 8])
def test_kabsch_and_pnp_agree(cams, cam):
    """Exact pairs: OpenCV's PnP (the paper's) and RANSAC-Kabsch give the same rotation; with
    noise PnP's free translation costs it precision but the two stay close."""
    m = cams[cam]
    rng = np.random.default_rng(cam)
    w, d, _, R_true, _ = pairs(m, seed=cam, n=600, noise_px=0.0)
    P = m.center_enu + w * rng.uniform(500, 2000, (len(w), 1))  # ENU points 0.5-2 km away
    R_k, inl = ex.ransac_kabsch(w, m.pixel_to_ray(d[:, 0], d[:, 1]), 1e-3)
    R_p, t_p = ex.pnp_rotation(P, d, m, points=True)
    assert inl.all()
    assert rotation_angle_deg(R_k, R_true) < 1e-6
    assert rotation_angle_deg(R_p, R_k) < 1e-5
    assert np.linalg.norm(t_p) < 1e-3
    d_noisy = d + rng.normal(0, 0.5, d.shape)
    fit = ex.solve_rotation(P, d_noisy, m, points=True)
    R_p, _ = ex.pnp_rotation(P, d_noisy, m, points=True, ransac=False)
    assert rotation_angle_deg(R_p, fit.R) < 0.05
    assert rotation_angle_deg(fit.R, R_true) < 0.01


def test_zenith_camera_absolute_angles_at_gimbal_lock(cams):
    m = cams[8]
    assert m.orientation[1] == pytest.approx(90.0)
    w, d, truth, R_true, lab = pairs(m, seed=3, n=800, rot_sd_deg=0.2, clusters=25)
    fit = ex.solve_rotation(w, d, m, clusters=lab)
    assert rotation_angle_deg(fit.R, R_true) < 0.01
    assert np.all(np.abs(fit.angles_deg - truth) < 5 * fit.errors_deg)
    assert np.all(np.isfinite(fit.errors_deg)) and np.all(np.isfinite(fit.errors_cluster_deg))
    assert 89.0 < fit.abs_deg[1] <= 90.0
    assert np.isnan(fit.abs_errors_deg[0]) and np.isnan(fit.abs_errors_deg[2])
    assert np.isfinite(fit.abs_errors_deg[1]) and fit.abs_errors_deg[1] > 0
    # away from the pole the absolute errors exist: elevation error = pitch error for a level
    # camera, az error = yaw error / cos(el)
    m3 = cams[3]
    w, d, _, _, _ = pairs(m3, seed=4, n=800, rot_sd_deg=0.0)
    f3 = ex.solve_rotation(w, d, m3)
    assert f3.abs_errors_deg[1] == pytest.approx(f3.errors_deg[0], rel=0.05)
    assert f3.abs_errors_deg[0] == pytest.approx(
        f3.errors_deg[1] / np.cos(np.radians(30.0)), rel=0.2)


def test_point_to_line_ignores_offsets_along_the_track(cams):
    """With normals, only the residual across them counts: large shifts along the tracks (an
    unknown time offset) leave the fit exact; the 2-D fit is pulled off by them."""
    m = cams[3]
    w, d, truth, R_true, _ = pairs(m, seed=5, n=600, noise_px=0.3)
    rng = np.random.default_rng(5)
    ang = rng.uniform(0, np.pi, len(w))
    along = np.c_[np.cos(ang), np.sin(ang)]
    normals = np.c_[-along[:, 1], along[:, 0]]
    shifted = d + along * rng.uniform(0, 12, (len(w), 1))
    fit = ex.solve_rotation(w, shifted, m, normals=normals, R0=m.R, drop_outliers=False)
    assert rotation_angle_deg(fit.R, R_true) < 0.01
    assert fit.residuals_px.shape == (len(w), 1)
    plain = ex.solve_rotation(w, shifted, m, R0=m.R, drop_outliers=False)
    assert rotation_angle_deg(plain.R, R_true) > 0.1


def test_too_few_pairs_and_bad_loss(cams):
    m = cams[3]
    w, d, *_ = pairs(m, seed=0, n=2)
    with pytest.raises(ValueError, match="at least 3"):
        ex.refine_rotation(w, d, m, m.R)
    w, d, *_ = pairs(m, seed=0, n=10)
    with pytest.raises(ValueError, match="loss"):
        ex.refine_rotation(w, d, m, m.R, loss="l2")
