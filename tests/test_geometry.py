"""Camera geometry (paper, "Calibration"): rotations, geodesy and the pixel <-> sky mapping of
every camera of the default site, checked against OpenCV, PROJ and hand-computed cases."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pyproj
import pytest

from dalek_assets.calibration import (
    CameraModel,
    azel_to_enu_unit,
    enu_to_azel,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_enu,
    orientation_delta_deg,
    orientation_from_rotation,
    rotation_angle_deg,
    rotation_from_rvec,
    rvec_from_rotation,
    site_cameras,
    site_frame,
    site_report,
    world_to_camera_rotation,
)
from dalek_assets.site import DEFAULT_SITE_FILE, load_site

SITE = load_site(DEFAULT_SITE_FILE)
CAMS = site_cameras(SITE)
IDS = sorted(CAMS)
HEMI = [i for i in IDS if SITE.camera(i).elevation_deg < 80]


def whole_image_grid(cam: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel centre plus the outer image edges (-0.5 and W-0.5): corners included."""
    u = np.linspace(-0.5, cam.width - 0.5, cam.width + 1)
    v = np.linspace(-0.5, cam.height - 0.5, cam.height + 1)
    return np.meshgrid(u, v)


def full_model_camera() -> CameraModel:
    """A camera using all 12 supported OpenCV coefficients (tangential, rational, prism)."""
    return CameraModel(
        K=np.array([[500.0, 0.0, 321.2], [0.0, 505.0, 250.7], [0.0, 0.0, 1.0]]),
        dist=np.array(
            [-0.2, 0.05, 1e-3, -2e-3, -0.01, 0.02, 0.005, 0.001, 1e-3, -5e-4, 8e-4, 2e-4]
        ),
        R=world_to_camera_rotation(123.0, 35.0, 4.0),
    )


# ------------------------------------------------------------------ pixel <-> sky round trips


@pytest.mark.parametrize("cam_id", IDS)
def test_pixel_azel_pixel_round_trip_over_whole_image(cam_id):
    cam = CAMS[cam_id]
    u, v = whole_image_grid(cam)
    az, el = cam.pixel_to_azel(u, v)
    assert np.isfinite(az).all() and np.isfinite(el).all()
    u2, v2, front = cam.azel_to_pixel(az, el)
    err = np.hypot(u2 - u, v2 - v)
    assert front.all()
    # Spec: 0.01 px. The Newton inversion is good to ~1e-12; 1e-6 catches a regression to
    # cv2.undistortPoints' default 5 iterations (several 0.01 px in the camera-8 corners).
    assert err.max() < 1e-6, f"camera {cam_id}: max round-trip error {err.max():.3g} px"


def test_round_trip_with_every_supported_distortion_term():
    cam = full_model_camera()
    u, v = whole_image_grid(cam)
    rays = cam.pixel_to_ray(u, v)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    uv = cam.ray_to_pixel(rays)
    assert np.hypot(uv[..., 0] - u, uv[..., 1] - v).max() < 1e-6


@pytest.mark.parametrize("cam_id", IDS)
def test_undistortion_agrees_with_converged_cv2(cam_id):
    cam = CAMS[cam_id]
    u, v = whole_image_grid(cam)
    src = np.stack([u.ravel(), v.ravel()], axis=-1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ref = cv2.undistortPoints(src, cam.K, cam.dist, criteria=crit).reshape(-1, 2)
    rays = cam.pixel_to_ray(u, v).reshape(-1, 3)
    ours = rays[:, :2] / rays[:, 2:]
    assert np.abs(ours - ref).max() < 1e-8


@pytest.mark.parametrize("cam_id", [*IDS, "full"])
def test_ray_to_pixel_equals_cv2_project_points(cam_id):
    cam = full_model_camera() if cam_id == "full" else CAMS[cam_id]
    rng = np.random.default_rng(7)
    n = 20_000  # up to ~53 deg off axis: inside the monotonic range of every model here
    z = rng.uniform(0.5, 3.0, n)
    pts = np.stack([rng.uniform(-1, 1, n) * z, rng.uniform(-0.9, 0.9, n) * z, z], axis=-1)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    ours = cam.ray_to_pixel(pts)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=0, atol=1e-9)


def test_enu_and_geodetic_projection_equal_cv2_with_extrinsics():
    cam = CAMS[3]
    rng = np.random.default_rng(3)
    enu = azel_to_enu_unit(rng.uniform(10, 50, 500), rng.uniform(12, 48, 500)) * rng.uniform(
        500, 9000, (500, 1)
    )
    ref, _ = cv2.projectPoints(enu, rvec_from_rotation(cam.R), cam.t, cam.K, cam.dist)
    u, v, front = cam.enu_to_pixel(enu)
    assert front.all()
    np.testing.assert_allclose(np.stack([u, v], -1), ref.reshape(-1, 2), atol=1e-8)
    lat, lon, h = site_frame(SITE).enu_to_geodetic(enu)
    ug, vg, _ = cam.geodetic_to_pixel(lat, lon, h)
    np.testing.assert_allclose(np.stack([ug, vg], -1), ref.reshape(-1, 2), atol=1e-5)


# ------------------------------------------------------------------ known directions, FOV


@pytest.mark.parametrize("distortion", ["zero", "configured"])
def test_camera3_axis_direction_hits_the_principal_point(distortion):
    cam = CAMS[3]
    if distortion == "zero":
        cam = CameraModel(K=cam.K, dist=np.zeros(5), R=cam.R, width=cam.width, height=cam.height)
    u, v, front = cam.azel_to_pixel(SITE.camera(3).azimuth_deg, 30.0)
    assert front
    assert abs(u - 319.5) < 1.0 and abs(v - 255.5) < 1.0
    assert abs(u - 319.5) < 1e-9 and abs(v - 255.5) < 1e-9  # exact: on-axis, no distortion


def test_direction_lands_only_in_cameras_whose_fov_holds_it():
    az3 = SITE.camera(3).azimuth_deg
    for cam_id, cam in CAMS.items():
        u, v, _ = cam.azel_to_pixel(az3, 30.0)
        daz = abs((SITE.camera(cam_id).azimuth_deg - az3 + 180) % 360 - 180)
        if cam_id == 3:
            assert cam.in_fov(u, v)
        elif cam_id in HEMI and daz > 60:
            assert not cam.in_fov(u, v), f"camera {cam_id} ({daz:.0f} deg away) sees it"
    for az in (0.0, 77.0, 200.0, 333.0):
        seen = {i for i, cam in CAMS.items() if cam.in_fov(*cam.azel_to_pixel(az, 89.0)[:2])}
        assert seen == {8}, f"az {az}, el 89 seen by {seen}"


def test_zenith_camera_image_down_points_to_its_azimuth():
    cam = CAMS[8]  # azimuth_deg = 0: image "down" = north
    u, v, _ = cam.azel_to_pixel(0.0, 60.0)
    assert abs(u - 319.5) < 1e-9 and v > 255.5 + 100
    u, v, _ = cam.azel_to_pixel(90.0, 60.0)  # east: R rows right = (1, 0, 0) at az 0
    assert u > 319.5 + 100 and abs(v - 255.5) < 1e-9


# Paper, "The Dalek Infrared Camera Array": 8.7 mm (hemispherical) and 4.9 mm (zenith) lenses on
# the Boson 640's 12 um pixels (FLIR's datasheet value; the paper does not state the pitch).
FOCAL_MM = {i: (4.9 if i == 8 else 8.7) for i in IDS}
PITCH_MM = 0.012


@pytest.mark.parametrize("cam_id", IDS)
def test_intrinsics_are_square_pixels_of_the_papers_lenses(cam_id):
    """fx = fy = focal length / pitch (725 px, 408.3 px), principal point at the image centre."""
    K = SITE.camera(cam_id).K
    assert K[0, 0] == K[1, 1]
    assert K[0, 0] == pytest.approx(FOCAL_MM[cam_id] / PITCH_MM, rel=1e-12)
    assert (K[0, 2], K[1, 2]) == (319.5, 255.5)
    # The radial polynomial increases for every radius (k2 > 9 k1^2 / 20): no fold anywhere.
    k1, k2 = SITE.camera(cam_id).distortion[:2]
    assert 20.0 * k2 > 9.0 * k1 * k1 and CAMS[cam_id]._r2_max == float("inf")


@pytest.mark.parametrize("cam_id", IDS)
def test_measured_fov_matches_nominal(cam_id):
    """Through its distortion each image spans the paper's horizontal FOV (50, zenith 95 deg)
    within 0.001 deg; the vertical FOV follows from square pixels: 40.13 (paper 40) and 72.19
    (paper 72) deg, so it is held to 0.25 deg of the paper's and 0.01 deg of those values."""
    cam = CAMS[cam_id]
    h, v = cam.measured_fov_deg()
    nominal = SITE.camera(cam_id).fov_deg
    assert abs(h - nominal[0]) < 1e-3, (h, nominal)
    assert abs(v - nominal[1]) < 0.25, (v, nominal)
    assert v == pytest.approx(72.187 if cam_id == 8 else 40.125, abs=0.01)
    # A pinhole of the same focal length would be narrower: 47.63 / 76.17 deg (the paper's
    # 50 / 95 deg need the barrel distortion).
    pinhole = 2 * np.degrees(np.arctan(320.0 / cam.K[0, 0]))
    assert pinhole == pytest.approx(76.170 if cam_id == 8 else 47.631, abs=1e-3)
    if cam_id in HEMI:
        _, el_bottom = cam.pixel_to_azel(319.5, cam.height - 0.5)
        assert abs(el_bottom - 10.0) < 0.1  # paper: image bottom = 10 deg above the horizon
    corners = cam.pixel_to_ray([-0.5, 639.5, -0.5, 639.5], [-0.5, 511.5, 511.5, -0.5])
    assert np.isfinite(corners).all()  # every corner pixel has a ray


# ------------------------------------------------------------------ behind the camera, bounds


@pytest.mark.parametrize("cam_id", IDS)
def test_points_behind_the_camera_are_never_in_fov(cam_id):
    cam = CAMS[cam_id]
    u, v = whole_image_grid(cam)
    rays = cam.pixel_to_ray(u, v)
    behind = cam.ray_to_pixel(-rays)  # the mirror image would land exactly on (u, v) in cv2
    assert np.isnan(behind).all()
    assert not cam.in_fov(behind[..., 0], behind[..., 1]).any()
    d = -cam.pixel_to_enu_ray(u, v)  # directions opposite to every viewing direction
    az, el, _ = enu_to_azel(d[..., 0], d[..., 1], d[..., 2])
    ub, vb, front = cam.azel_to_pixel(az, el)
    assert not front.any() and not cam.in_fov(ub, vb).any()
    ue, ve, front = cam.enu_to_pixel(d * 5000.0)
    assert not front.any() and not cam.in_fov(ue, ve).any()
    assert not cam.above_treeline(ue, ve).any()


def test_in_fov_bounds_follow_pixel_centre_convention():
    cam = CAMS[1]
    assert cam.in_fov(-0.5, -0.5) and cam.in_fov(639.49, 511.49)
    assert not cam.in_fov(639.5, 0) and not cam.in_fov(0, 511.5) and not cam.in_fov(-0.51, 0)
    assert not cam.in_fov(np.nan, 10) and not cam.above_treeline(np.nan, 10)
    assert not cam.above_treeline(-3.0, 10.0)


def test_strong_distortion_fold_over_is_rejected():
    """Past the radius where r * (1 + k1 r^2) turns back, rays must not land in the image."""
    cam = CameraModel(K=CAMS[8].K, dist=np.array([-0.3, 0.0, 0.0, 0.0, 0.0]), R=np.eye(3))
    # r_d(r) = r - 0.3 r^3 peaks at r = 1/sqrt(0.9); r = 1.5 folds back to r_d = 0.4875.
    uv = cam.ray_to_pixel(np.array([[1.5, 0.0, 1.0], [0.5, 0.0, 1.0]]))
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()


# ------------------------------------------------------------------ rotations


def test_rotation_rows_follow_the_documented_convention():
    R = world_to_camera_rotation(0.0, 0.0, 0.0)  # looking north, level
    np.testing.assert_allclose(R, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    az, el = 37.0, 90.0
    R = world_to_camera_rotation(az, el, 0.0)
    a = np.radians(az)
    np.testing.assert_allclose(R[1], [np.sin(a), np.cos(a), 0.0], atol=1e-15)  # down -> az
    np.testing.assert_allclose(R[2], [0, 0, 1], atol=1e-15)
    for R in world_to_camera_rotation(*np.random.default_rng(1).uniform(-90, 360, (3, 50))):
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.isclose(np.linalg.det(R), 1.0)


def test_positive_roll_turns_the_scene_clockwise_in_the_image():
    K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 255.5], [0.0, 0.0, 1.0]])  # square pixels
    cam = CameraModel(K=K, dist=np.zeros(5), R=world_to_camera_rotation(0, 0, 10.0))
    ul, vl, _ = cam.azel_to_pixel(-20.0, 0.0)  # horizon, left of centre
    ur, vr, _ = cam.azel_to_pixel(20.0, 0.0)  # horizon, right of centre
    assert ur > ul and vr > vl  # right end lower: clockwise on screen (y down)
    slope = np.degrees(np.arctan2(vr - vl, ur - ul))
    assert abs(slope - 10.0) < 0.1


def test_orientation_round_trip_random():
    rng = np.random.default_rng(2024)
    az = rng.uniform(0, 360, 2000)
    el = rng.uniform(-89.9, 89.9, 2000)
    roll = rng.uniform(-179.9, 179.9, 2000)
    R = world_to_camera_rotation(az, el, roll)
    az2, el2, roll2 = orientation_from_rotation(R)
    np.testing.assert_allclose(az2, az, atol=1e-9)
    np.testing.assert_allclose(el2, el, atol=1e-9)
    np.testing.assert_allclose(roll2, roll, atol=1e-9)
    np.testing.assert_allclose(world_to_camera_rotation(az2, el2, roll2), R, atol=1e-13)
    for cam in CAMS.values():  # configured cameras, zenith (gimbal lock) included
        np.testing.assert_allclose(world_to_camera_rotation(*cam.orientation), cam.R, atol=1e-13)


def test_gimbal_lock_reproduces_the_matrix():
    for el in (90.0, -90.0):
        R = world_to_camera_rotation(40.0, el, 25.0)
        az2, el2, roll2 = orientation_from_rotation(R)
        assert el2 == pytest.approx(el) and roll2 == 0.0
        np.testing.assert_allclose(world_to_camera_rotation(az2, el2, roll2), R, atol=1e-13)


def test_rotation_angle_and_deltas():
    R0 = world_to_camera_rotation(286.0, 30.0, 0.0)
    assert rotation_angle_deg(R0, R0) == pytest.approx(0.0, abs=1e-12)
    assert rotation_angle_deg(world_to_camera_rotation(286.0, 30.0, 0.3), R0) == pytest.approx(
        0.3, abs=1e-12
    )
    assert rotation_angle_deg(world_to_camera_rotation(286.0, 30.0, 1e-6), R0) == pytest.approx(
        1e-6, rel=1e-6
    )
    assert rotation_angle_deg(world_to_camera_rotation(286.0, 30.0, 180.0), R0) == pytest.approx(
        180.0
    )
    daz, de, dr = orientation_delta_deg(
        world_to_camera_rotation(359.5, 30.0, 179.8), world_to_camera_rotation(0.5, 29.0, -179.9)
    )
    assert (daz, de, dr) == (pytest.approx(1.0), pytest.approx(-1.0), pytest.approx(0.3))
    rvec = rvec_from_rotation(R0)
    np.testing.assert_allclose(rotation_from_rvec(rvec), R0, atol=1e-14)


def test_with_orientation_keeps_centre_and_intrinsics():
    nominal = CameraModel.from_config(SITE.camera(2), SITE, center_enu=(3.0, -2.0, 1.5))
    true = nominal.with_orientation(337.93, 30.4, -0.7)
    np.testing.assert_allclose(true.center_enu, [3.0, -2.0, 1.5], atol=1e-12)
    assert true.orientation == pytest.approx((337.93, 30.4, -0.7))
    assert np.array_equal(true.K, nominal.K) and true.mask_path == nominal.mask_path
    assert rotation_angle_deg(true.R, nominal.R) == pytest.approx(
        rotation_angle_deg(world_to_camera_rotation(337.93, 30.4, -0.7), nominal.R)
    )
    # An off-centre camera sees a point relative to its own centre.
    d = azel_to_enu_unit(340.0, 35.0)
    u, v, _ = true.enu_to_pixel(true.center_enu + 7000.0 * d)
    ua, va, _ = true.azel_to_pixel(340.0, 35.0)
    assert abs(u - ua) < 1e-9 and abs(v - va) < 1e-9


# ------------------------------------------------------------------ geodesy


def test_point_1000m_north_same_height():
    lat0, lon0, h0 = SITE.latitude_deg, SITE.longitude_deg, SITE.height_m
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    s = np.sin(np.radians(lat0))
    meridian_radius = a * (1 - e2) / (1 - e2 * s * s) ** 1.5
    dlat = np.degrees(1000.0 / meridian_radius)
    e, n, u = geodetic_to_enu(lat0 + dlat, lon0, h0, lat0, lon0, h0)
    az, el, rng = enu_to_azel(e, n, u)
    assert abs(e) < 1e-6 and min(az, 360.0 - az) < 1e-7
    # Earth curvature: the chord to a point at the same height dips by d / (2 R) rad.
    assert el < 0 and el == pytest.approx(-np.degrees(1000.0 / (2 * meridian_radius)), abs=2e-5)
    assert rng == pytest.approx(1000.0, abs=0.01)
    e, n, u = geodetic_to_enu(lat0, lon0, h0 + 1000.0, lat0, lon0, h0)
    az, el, rng = enu_to_azel(e, n, u)
    assert el == pytest.approx(90.0, abs=1e-9) and rng == pytest.approx(1000.0, abs=1e-6)


def test_enu_matches_proj_topocentric_and_round_trips():
    lat0, lon0, h0 = SITE.latitude_deg, SITE.longitude_deg, SITE.height_m
    rng = np.random.default_rng(11)
    lat = lat0 + rng.uniform(-0.5, 0.5, 5000)
    lon = lon0 + rng.uniform(-0.5, 0.5, 5000)
    h = rng.uniform(-50.0, 12000.0, 5000)
    enu = geodetic_to_enu(lat, lon, h, lat0, lon0, h0)
    topo = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
        "+xy_out=rad +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )
    ref = np.stack(topo.transform(lat, lon, h), axis=-1)
    np.testing.assert_allclose(enu, ref, atol=1e-6)
    lat2, lon2, h2 = enu_to_geodetic(enu, lat0, lon0, h0)
    np.testing.assert_allclose(lat2, lat, atol=1e-10)
    np.testing.assert_allclose(lon2, lon, atol=1e-10)
    np.testing.assert_allclose(h2, h, atol=1e-6)
    enu2 = geodetic_to_enu(lat2, lon2, h2, lat0, lon0, h0)
    np.testing.assert_allclose(enu2, enu, atol=1e-6)
    np.testing.assert_allclose(geodetic_to_ecef(lat0, lon0, h0), site_frame(SITE).origin_ecef)


def test_azel_unit_vectors_round_trip():
    az, el, r = enu_to_azel(*azel_to_enu_unit([0, 90, 180, 270, 45], [0, 0, 10, -10, 89]).T)
    np.testing.assert_allclose(az, [0, 90, 180, 270, 45], atol=1e-12)
    np.testing.assert_allclose(el, [0, 0, 10, -10, 89], atol=1e-12)
    np.testing.assert_allclose(r, 1.0)
    az, el, _ = enu_to_azel(-1e-18, 1.0, 0.0)
    assert 0.0 <= az < 360.0


def test_geodetic_to_pixel_accepts_any_shape():
    cam = CAMS[5]
    lat = np.full((4, 3), SITE.latitude_deg - 0.02)
    u, v, front = cam.geodetic_to_pixel(lat, SITE.longitude_deg + 0.02, 1500.0)
    assert u.shape == v.shape == front.shape == (4, 3)
    assert cam.in_fov(u, v).all()  # SE of the site, ~2.8 km, 1.5 km up: camera 5 (SE)
    uu, vv, _ = cam.azel_to_pixel(np.float64(131.72), 30.0)
    assert np.ndim(uu) == 0


# ------------------------------------------------------------------ report


def test_site_report_is_json_and_describes_every_camera():
    rep = json.loads(json.dumps(site_report(SITE)))
    assert rep["site"]["latitude_deg"] == SITE.latitude_deg
    assert [c["id"] for c in rep["cameras"]] == IDS
    for c in rep["cameras"]:
        cam = CAMS[c["id"]]
        np.testing.assert_allclose(c["R_world_to_camera"], cam.R, atol=1e-12)
        assert c["resolution"] == [640, 512] and len(c["K"]) == 3
        assert c["fov_model_deg"] == pytest.approx(cam.measured_fov_deg(), abs=1e-3)
        assert 0.0 <= c["masked_fraction"] <= 1.0
    hemi = [c for c in rep["cameras"] if c["id"] in HEMI]
    assert all(c["masked_fraction"] > 0.02 for c in hemi)
    for c in rep["cameras"]:
        K = np.array(c["K"])
        assert K[0, 0] == K[1, 1]
        assert c["fov_diagonal_model_deg"] > max(c["fov_model_deg"])


def test_sky_coverage_states_the_gaps_of_the_array():
    """Hemispherical cameras leave gaps at their bottom corners and a ring below the zenith
    camera's short side; everything else from ~15 deg up is seen at every azimuth."""
    cov = site_report(SITE)["sky_coverage"]
    runs = [(r["coverage"], r["el_deg"]) for r in cov["fov"]]
    assert [k for k, _ in runs] == ["none", "partial", "full", "partial", "full"]
    (_, none), (_, low), (_, mid), (_, ring), (_, top) = runs
    assert none[1] == low[0] and 7.0 < low[0] < 9.5  # bottom corners at ~8 deg
    assert 14.0 < low[1] < 17.0 and 47.0 < ring[0] < 49.0 and 53.0 < ring[1] < 55.0
    assert top[1] == 90.0
    # The zenith camera's short half-FOV (36.09 deg) sets the ring's top: 90 - 36.09 = 53.9.
    _, el = CAMS[8].pixel_to_azel(319.5, -0.5)
    assert abs(float(el) - ring[1]) <= cov["step_deg"]
    # Masks hide the trees: clear sky all round starts higher than the image coverage.
    sky = [r for r in cov["sky"] if r["coverage"] == "full"]
    assert sky[0]["el_deg"][0] > mid[0]
    assert (
        0.8
        < cov["fraction_of_sky_above_10deg"]["sky"]
        < cov["fraction_of_sky_above_10deg"]["fov"]
        < 1.0
    )
