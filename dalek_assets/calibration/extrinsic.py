"""A camera's rotation from (world direction, detection pixel) pairs, with errors.

Paper, "Extrinsic Calibration with ADS-B-Equipped Airplanes": the translation is the site's GPS
position (fixed); the rotation comes from airplanes whose ADS-B positions are associated with
their pixels, through OpenCV's PnP. "Monitoring Camera Orientation Changes": the orientation is
refitted as three angles by an L-BFGS minimisation, with "errors derived from the inverse Hessian
matrix". Three steps, pure numpy/scipy/OpenCV:

1. **First solution**: Kabsch (the SVD solution of Wahba's problem) on unit rays -- world unit
   vectors w_i against camera rays c_i = ``model.pixel_to_ray(pixel)`` (the distortion undone) --
   inside a RANSAC over minimal sets of 2 pairs. Chosen over ``cv2.solvePnP`` (kept as
   :func:`pnp_rotation`, a cross-check the tests compare): with the camera centre fixed the
   problem is a pure rotation, which Kabsch solves in closed form, while OpenCV's PnP always
   estimates a translation too (no fixed-t mode), weakly determined by points 1-2 km away and
   partly traded against the rotation, and undistorts with ``cv2.undistortPoints``' few fixed
   iterations (88 px off in the zenith lens's corners). Measured (``benchmarks/
   extrinsic_solver.py``: 800 ENU points 0.5-2 km away, 0.5 px, 10 seeds, worst rotation error):
   Kabsch + refinement 8.5 / 8.9 mdeg (camera 3 / zenith camera 8), solvePnP on our undistorted
   rays 11.2 / 29.6 mdeg, solvePnP undistorting itself 11.2 / 247 mdeg. Kabsch also needs only 2
   pairs per RANSAC sample.
2. **Refinement** over the three camera-frame angles omega = (pitch, yaw, roll) of
   ``R = Rodrigues(omega) @ R_ref`` (``notes/i11/shared.md``; about the reference camera's x
   right, y down, z optical axes, defined for every camera, the zenith one included), by
   scipy ``minimize(method="L-BFGS-B")`` as the paper does, of a robust loss of the pixel
   reprojection residual |r_i|: ``sum_i s^2/2 rho(|r_i|^2 / s^2)`` with scipy.least_squares'
   rho's (soft_l1 by default, scale s = 3 px: quadratic for the ~1 px noise of box centres, linear
   for mismatches, convex so the minimum is unique).
3. **Errors**, from the exact Hessian H at the minimum (central differences of the gradient; the
   gradient's Jacobian by central differences of the projection), not from L-BFGS-B's ``hess_inv``,
   a low-rank update built along the path that is not the Hessian (its errors are reported as
   ``errors_lbfgs_deg`` for comparison: 1.0-12x the exact ones over 200 seeds, median 1.26-1.64x
   for camera 3, 1.02-1.11x for the zenith camera). ``cov = (b/a) H^-1`` (Huber's M-estimator
   covariance per residual coordinate, m of them per pair: a = mean(rho' + (2/m) z rho''), b =
   sum(rho'^2 |r|^2) / (mN - 3); for the plain quadratic loss this is sigma^2 (J^T J)^-1 with the
   residual variance; the paper does not say how its inverse Hessian was scaled). Also the
   per-aircraft cluster-robust sandwich ``H^-1 (sum_c g_c g_c^T) H^-1 G/(G-1)`` (g_c the summed
   gradient of one aircraft's points): points of one aircraft share its ADS-B errors (altitude
   quantised in 25 ft steps, constant along a level track; latency), so they are not independent
   and the inverse-Hessian errors are too small when those dominate. The inverse-Hessian errors are
   what the paper plots; the cluster errors are the honest ones and the default error bars of
   :mod:`.plots` (a 5 m altitude error per aircraft gives inverse-Hessian pulls of width 3-10 and
   cluster pulls of width 0.9-1.0 on camera 3 in the benchmark's synthetic weeks).

Residuals are 2-D pixel offsets, or (``normals``) their 1-D component across the aircraft's
track (point-to-line), which the weekly refit uses: the time along a track is what the +-5 s
matching window leaves free, so only the across-track offset measures the orientation.

Absolute (az, el, roll) come from :func:`.rotation.orientation_from_rotation` with errors
propagated by the numeric Jacobian; az and roll errors are NaN within ``GIMBAL_LOCK_DEG`` of the
zenith (the zenith camera: az and roll are then one degree of freedom).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import CameraModel
from .rotation import orientation_from_rotation

__all__ = [
    "ANGLE_NAMES",
    "GIMBAL_LOCK_DEG",
    "LOSSES",
    "RotationFit",
    "absolute_orientation",
    "camera_frame_angles",
    "kabsch_rotation",
    "pnp_rotation",
    "ransac_kabsch",
    "refine_rotation",
    "rotation_from_camera_angles",
    "solve_rotation",
    "unit_directions",
]

ANGLE_NAMES = ("pitch", "yaw", "roll")
LOSSES = ("linear", "soft_l1", "cauchy", "huber")
#: az and roll errors are NaN when the optical axis is this close to the zenith (or nadir).
GIMBAL_LOCK_DEG = 1.0
_JAC_STEP = 1e-6  # rad, central differences of the projection
_HESS_STEP = 1e-5  # rad, central differences of the gradient
_NAN_RESIDUAL_PX = 1e3  # a point that stops projecting during a line search
_PNP_DIRECTION_RANGE_M = 1500.0  # directions become points this far away for cv2.solvePnP


def _rho(z: np.ndarray, loss: str):
    """(rho, rho', rho'') of scipy.optimize.least_squares' losses, z = |r|^2 / s^2."""
    if loss == "linear":
        return z, np.ones_like(z), np.zeros_like(z)
    if loss == "soft_l1":
        t = 1.0 + z
        sq = np.sqrt(t)
        return 2.0 * (sq - 1.0), 1.0 / sq, -0.5 / (t * sq)
    if loss == "cauchy":
        t = 1.0 + z
        return np.log1p(z), 1.0 / t, -1.0 / (t * t)
    if loss == "huber":
        big = z > 1.0
        sz = np.sqrt(np.where(big, z, 1.0))
        rho = np.where(big, 2.0 * sz - 1.0, z)
        return rho, np.where(big, 1.0 / sz, 1.0), np.where(big, -0.5 / (sz * z), 0.0)
    raise ValueError(f"loss must be one of {LOSSES}, not {loss!r}")


# --------------------------------------------------------------------------- angles


def rotation_from_camera_angles(angles_deg, R_ref) -> np.ndarray:
    """``Rodrigues(radians(angles_deg)) @ R_ref``: camera-frame (pitch, yaw, roll) -> R."""
    Rw, _ = cv2.Rodrigues(np.radians(np.asarray(angles_deg, dtype=float)).reshape(3, 1))
    return Rw @ np.asarray(R_ref, dtype=float)


def camera_frame_angles(R, R_ref) -> np.ndarray:
    """(pitch, yaw, roll) degrees of the change ``R @ R_ref.T`` (its Rodrigues vector)."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=float) @ np.asarray(R_ref, dtype=float).T)
    return np.degrees(rvec.reshape(3))


def unit_directions(world, center_enu=None) -> np.ndarray:
    """World unit vectors (N, 3): ``world`` normalised, minus ``center_enu`` first if given
    (ENU points seen from the camera centre, which the GPS fixes)."""
    w = np.asarray(world, dtype=float).reshape(-1, 3)
    if center_enu is not None:
        w = w - np.asarray(center_enu, dtype=float).reshape(1, 3)
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def absolute_orientation(R, cov_rad=None, *, R_ref=None,
                         gimbal_lock_deg: float = GIMBAL_LOCK_DEG):
    """(az, el, roll) of ``R`` and their errors (deg) from ``cov_rad``, the 3x3 covariance (rad)
    of the camera-frame angles omega of ``R = Rodrigues(omega) @ R_ref`` (``R_ref`` None: of a
    small change applied on the left of R). Errors of az and roll are NaN within
    ``gimbal_lock_deg`` of the zenith; all NaN without ``cov_rad``."""
    R = np.asarray(R, dtype=float)
    ang = np.asarray(orientation_from_rotation(R), dtype=float)
    err = np.full(3, np.nan)
    if cov_rad is None or not np.all(np.isfinite(cov_rad)):
        return ang, err
    base = R if R_ref is None else np.asarray(R_ref, dtype=float)
    omega = np.zeros(3) if R_ref is None else camera_frame_angles(R, base)
    h = 1e-6
    J = np.empty((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = np.degrees(h)
        a1 = np.asarray(orientation_from_rotation(rotation_from_camera_angles(omega + e, base)))
        a0 = np.asarray(orientation_from_rotation(rotation_from_camera_angles(omega - e, base)))
        J[:, k] = ((a1 - a0 + 180.0) % 360.0 - 180.0) / (2.0 * h)
    cov = J @ np.asarray(cov_rad, dtype=float) @ J.T
    err = _errors(cov, degrees=False)
    if 90.0 - abs(ang[1]) < gimbal_lock_deg:
        err[0] = err[2] = np.nan
    return ang, err


# --------------------------------------------------------------------------- first solution


def kabsch_rotation(world_dirs, cam_rays, weights=None) -> np.ndarray:
    """Rotation R minimising sum w_i |c_i - R w_i|^2 (Kabsch / Wahba, SVD, det = +1)."""
    w = np.asarray(world_dirs, dtype=float).reshape(-1, 3)
    c = np.asarray(cam_rays, dtype=float).reshape(-1, 3)
    wt = np.ones(len(w)) if weights is None else np.asarray(weights, dtype=float)
    M = (c * wt[:, None]).T @ w
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def ransac_kabsch(world_dirs, cam_rays, threshold_rad: float, *, iterations: int = 256,
                  seed: int = 0, score_points: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """(R, inlier mask): RANSAC over 2-pair minimal sets scored by the MSAC cost of the
    angular residual |c - R w| (truncated at ``threshold_rad``) on a random subset of at most
    ``score_points`` pairs, then Kabsch on all the inliers of the best.
    Pairs closer than 0.5 deg in direction are not sampled together (degenerate)."""
    w = np.asarray(world_dirs, dtype=float).reshape(-1, 3)
    c = np.asarray(cam_rays, dtype=float).reshape(-1, 3)
    n = len(w)
    if n < 2:
        raise ValueError(f"at least 2 pairs are needed, got {n}")
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, iterations)
    j = rng.integers(0, n, iterations)
    ok = np.linalg.norm(np.cross(w[i], w[j]), axis=1) > np.sin(np.radians(0.5))
    if not ok.any():
        return kabsch_rotation(w, c), np.ones(n, dtype=bool)
    i, j = i[ok], j[ok]
    M = c[i][:, :, None] * w[i][:, None, :] + c[j][:, :, None] * w[j][:, None, :]
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    Rs = U @ Vt  # (K, 3, 3)
    t2 = threshold_rad**2
    sub = rng.choice(n, score_points, replace=False) if n > score_points else np.arange(n)
    ws, cs = w[sub], c[sub]
    best_cost, best = np.inf, 0
    for s in range(0, len(Rs), 32):  # blocks of hypotheses keep the (K, N, 3) temporaries small
        pred = np.einsum("kab,nb->kna", Rs[s:s + 32], ws)
        e2 = np.minimum(np.sum((pred - cs[None]) ** 2, axis=2), t2).sum(axis=1)
        k = int(np.argmin(e2))
        if e2[k] < best_cost:
            best_cost, best = float(e2[k]), s + k
    inl = np.sum((w @ Rs[best].T - c) ** 2, axis=1) <= t2
    if inl.sum() < 2:
        return Rs[best], inl
    R = kabsch_rotation(w[inl], c[inl])
    inl = np.sum((w @ R.T - c) ** 2, axis=1) <= t2
    return kabsch_rotation(w[inl], c[inl]) if inl.sum() >= 2 else R, inl


def pnp_rotation(world, pixels, model: CameraModel, *, points: bool = False, ransac: bool = True,
                 reprojection_px: float = 8.0, undistort: str = "model",
                 seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) from OpenCV's PnP (``SOLVEPNP_SQPNP``, in ``solvePnPRansac`` when ``ransac``),
    the paper's method, kept to cross-check :func:`ransac_kabsch`.

    The object points are ENU points minus the camera centre (``points``) or unit directions
    placed 1.5 km away; OpenCV has no fixed-translation PnP, so t (ideally 0) is estimated too and
    returned, and only R is compared. ``undistort="model"`` hands OpenCV pixels undistorted by
    :meth:`CameraModel.pixel_to_ray` (K = I, no distortion); ``"opencv"`` lets solvePnP undistort
    them itself with ``cv2.undistortPoints``' few fixed iterations, which leave up to 88 px of
    error in the zenith lens's corners (measured) and a 0.4 deg rotation error on exact data.
    """
    w = np.asarray(world, dtype=float).reshape(-1, 3)
    obj = (w - model.center_enu if points else unit_directions(w) * _PNP_DIRECTION_RANGE_M)
    obj = obj.reshape(-1, 1, 3)
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if undistort == "model":
        ray = model.pixel_to_ray(px[:, 0], px[:, 1])
        img, K, dist = ray[:, :2] / ray[:, 2:], np.eye(3), None
        thr = reprojection_px / float(model.K[0, 0])
    elif undistort == "opencv":
        img, K, dist, thr = px, model.K, model.dist, reprojection_px
    else:
        raise ValueError(f"undistort must be 'model' or 'opencv', not {undistort!r}")
    img = np.ascontiguousarray(img).reshape(-1, 1, 2)
    if ransac:
        cv2.setRNGSeed(int(seed))
        ok, rvec, tvec, _ = cv2.solvePnPRansac(
            obj, img, K, dist, reprojectionError=float(thr), iterationsCount=500,
            confidence=0.999, flags=cv2.SOLVEPNP_SQPNP)
    else:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise RuntimeError("cv2.solvePnP found no solution")
    R, _ = cv2.Rodrigues(rvec)
    return R, tvec.reshape(3)


# --------------------------------------------------------------------------- refinement


@dataclass(frozen=True, eq=False)
class RotationFit:
    """Result of :func:`refine_rotation` / :func:`solve_rotation`; angles and errors in degrees
    (camera-frame change from ``R_ref``), covariances in rad^2."""

    R: np.ndarray
    R_ref: np.ndarray
    angles_deg: np.ndarray
    errors_deg: np.ndarray           # inverse Hessian (the paper's), Huber-scaled
    errors_cluster_deg: np.ndarray | None  # per-cluster (aircraft) sandwich; None without clusters
    errors_lbfgs_deg: np.ndarray     # the same formula with L-BFGS-B's hess_inv (comparison only)
    cov_rad: np.ndarray
    cov_cluster_rad: np.ndarray | None
    hessian: np.ndarray              # d2/domega2 of sum s^2/2 rho(|r|^2/s^2), px^2/rad^2
    abs_deg: np.ndarray              # (az, el, roll) of R
    abs_errors_deg: np.ndarray       # from cov_rad (az, roll NaN at gimbal lock)
    abs_errors_cluster_deg: np.ndarray | None
    residuals_px: np.ndarray         # (N, 2) predicted - observed, all pairs ((N, 1) normals)
    used: np.ndarray                 # bool (N,): the pairs the refinement used
    n_clusters: int
    loss: str
    loss_scale_px: float
    nit: int
    success: bool
    message: str

    @property
    def residual_norm_px(self) -> np.ndarray:
        return np.linalg.norm(self.residuals_px, axis=1)

    @property
    def residual_rms_px(self) -> float:
        """RMS of |r| over the used pairs."""
        r = self.residual_norm_px[self.used]
        return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")


def _residuals(pred, d, normals):
    """(N, 2) pixel residuals, or (N, 1) their components along ``normals``."""
    r = pred - d
    return r if normals is None else np.sum(r * normals, axis=1, keepdims=True)


class _Objective:
    """sum_i s^2/2 rho(|r_i(omega)|^2 / s^2) with ``R(omega) = Rodrigues(omega) @ R_ref``,
    r_i = p_i - d_i (2-D) or its component along a unit normal n_i (1-D, point-to-line)."""

    def __init__(self, w, d, model, R_ref, loss, scale, normals=None):
        self.w, self.d, self.model, self.normals = w, d, model, normals
        self.R_ref, self.loss, self.s2 = R_ref, loss, scale * scale
        self.dim = 2 if normals is None else 1

    def pixels(self, omega):
        Rw, _ = cv2.Rodrigues(np.asarray(omega, dtype=float).reshape(3, 1))
        return self.model.ray_to_pixel(self.w @ (Rw @ self.R_ref).T)

    def residuals_jacobian(self, omega):
        r = _residuals(self.pixels(omega), self.d, self.normals)
        J = np.empty((len(r), self.dim, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = _JAC_STEP
            J[:, :, k] = (_residuals(self.pixels(omega + e), self.d, self.normals)
                          - _residuals(self.pixels(omega - e), self.d, self.normals)) / (
                2.0 * _JAC_STEP)
        bad = ~np.all(np.isfinite(r), axis=1) | ~np.all(np.isfinite(J), axis=(1, 2))
        if bad.any():  # stopped projecting: a large constant residual, no gradient
            r[bad] = _NAN_RESIDUAL_PX
            J[bad] = 0.0
        return r, J

    def terms(self, omega):
        """Loss, per-point gradients (N, 3), residuals, z, rho', rho''."""
        r, J = self.residuals_jacobian(omega)
        z = np.sum(r * r, axis=1) / self.s2
        rho, d1, d2 = _rho(z, self.loss)
        g = d1[:, None] * np.einsum("nak,na->nk", J, r)
        return 0.5 * self.s2 * rho.sum(), g, r, z, d1, d2

    def value_grad(self, omega):
        f, g, *_ = self.terms(omega)
        return f, g.sum(axis=0)

    def hessian(self, omega):
        H = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = _HESS_STEP
            H[:, k] = (self.value_grad(omega + e)[1] - self.value_grad(omega - e)[1]) / (
                2.0 * _HESS_STEP)
        return 0.5 * (H + H.T)


def _errors(cov, degrees: bool = True):
    """sqrt(diag(cov)), NaN where a variance is negative (a degenerate geometry)."""
    v = np.diag(np.asarray(cov, dtype=float))
    with np.errstate(invalid="ignore"):
        e = np.where(v >= 0, np.sqrt(np.abs(v)), np.nan)
    return np.degrees(e) if degrees else e


def refine_rotation(world_dirs, pixels, model: CameraModel, R0, *, R_ref=None, clusters=None,
                    loss: str = "soft_l1", loss_scale_px: float = 3.0, used=None,
                    normals=None) -> RotationFit:
    """Robust least-squares refinement of R over the camera-frame angles (module docstring).

    ``world_dirs`` (N, 3) ENU unit vectors from the camera centre, ``pixels`` (N, 2) observed;
    ``R0`` the start, ``R_ref`` the reference the angles are measured from (default ``R0``);
    ``clusters`` (N,) labels (icao24) for the sandwich errors; ``used`` (N,) bool selects pairs;
    ``normals`` (N, 2) unit vectors: fit only the residual along them (point-to-line: the refit's
    pairs lie on an aircraft's track whose time along it the clock offsets leave free).
    """
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {LOSSES}, not {loss!r}")
    w = unit_directions(world_dirs)
    d = np.asarray(pixels, dtype=float).reshape(-1, 2)
    R0 = np.asarray(R0, dtype=float)
    R_ref = R0 if R_ref is None else np.asarray(R_ref, dtype=float)
    use = np.ones(len(w), dtype=bool) if used is None else np.asarray(used, dtype=bool).copy()
    nrm = None if normals is None else np.asarray(normals, dtype=float).reshape(-1, 2)
    use &= np.all(np.isfinite(d), axis=1) & np.all(np.isfinite(w), axis=1)
    if nrm is not None:
        use &= np.all(np.isfinite(nrm), axis=1)
    if use.sum() < 3:
        raise ValueError(f"at least 3 usable pairs are needed, got {int(use.sum())}")
    obj = _Objective(w[use], d[use], model, R_ref, loss, float(loss_scale_px),
                     None if nrm is None else nrm[use])
    n = int(use.sum())
    x0 = camera_frame_angles(R0, R_ref)
    to_rad = np.pi / 180.0

    def fun(x):  # degrees and the mean loss keep L-BFGS-B's tolerances meaningful
        f, g = obj.value_grad(x * to_rad)
        return f / n, g * to_rad / n

    from scipy.optimize import minimize  # lazily (start-up cost)
    res = minimize(fun, x0, jac=True, method="L-BFGS-B",
                   options={"maxiter": 200, "ftol": 1e-14, "gtol": 1e-7})
    omega = res.x * to_rad
    H = obj.hessian(omega)
    _, g_pt, _, z, d1, d2 = obj.terms(omega)
    m = obj.dim  # Huber's a, b per residual coordinate (module docstring)
    a = float(np.mean(d1 + (2.0 / m) * d2 * z))
    b = float(np.sum(d1 * d1 * z * obj.s2) / max(m * n - 3, 1))
    Hinv = np.linalg.inv(H)
    cov = (b / a) * Hinv
    h_lbfgs = np.asarray(res.hess_inv.todense()) / (n * (180.0 / np.pi) ** 2)
    cov_cl, n_cl = None, 0
    if clusters is not None:
        lab = np.asarray(clusters)[use]
        codes, inv = np.unique(lab, return_inverse=True)
        n_cl = len(codes)
        G = np.zeros((n_cl, 3))
        np.add.at(G, inv, g_pt)
        if n_cl > 1:
            cov_cl = Hinv @ (G.T @ G) @ Hinv * (n_cl / (n_cl - 1.0))
    R = rotation_from_camera_angles(np.degrees(omega), R_ref)
    abs_deg, abs_err = absolute_orientation(R, cov, R_ref=R_ref)
    abs_err_cl = absolute_orientation(R, cov_cl, R_ref=R_ref)[1] if cov_cl is not None else None
    resid = np.full((len(w), obj.dim), np.nan)
    ok = np.all(np.isfinite(w), axis=1)
    resid[ok] = _residuals(model.ray_to_pixel(w[ok] @ R.T), d[ok],
                           None if nrm is None else nrm[ok])
    return RotationFit(
        R=R, R_ref=R_ref, angles_deg=np.degrees(omega), errors_deg=_errors(cov),
        errors_cluster_deg=_errors(cov_cl) if cov_cl is not None else None,
        errors_lbfgs_deg=_errors((b / a) * h_lbfgs), cov_rad=cov, cov_cluster_rad=cov_cl,
        hessian=H, abs_deg=abs_deg, abs_errors_deg=abs_err, abs_errors_cluster_deg=abs_err_cl,
        residuals_px=resid, used=use, n_clusters=n_cl, loss=loss,
        loss_scale_px=float(loss_scale_px), nit=int(res.nit), success=bool(res.success),
        message=str(res.message),
    )


def solve_rotation(world, pixels, model: CameraModel, *, points: bool = False, R_ref=None,
                   R0=None, clusters=None, loss: str = "soft_l1", loss_scale_px: float = 3.0,
                   ransac_px: float = 10.0, ransac_iterations: int = 256,
                   drop_outliers: bool = True, normals=None, seed: int = 0) -> RotationFit:
    """The whole solver: first solution (RANSAC-Kabsch unless ``R0``), robust refinement, errors.

    ``world``: (N, 3) ENU unit directions, or ENU points (``points=True``) seen from
    ``model.center_enu``; ``pixels`` (N, 2) detection centres; ``model`` gives K and distortion
    (its R is the default reference). With ``drop_outliers`` the refinement uses only the pairs
    within ``ransac_px`` of the current solution (re-selected after each refinement, at most 3
    passes); otherwise every pair, the robust loss alone bounding the mismatches. ``normals``:
    see :func:`refine_rotation` (the RANSAC start uses the full 2-D pairs).
    """
    w = unit_directions(world, model.center_enu if points else None)
    d = np.asarray(pixels, dtype=float).reshape(-1, 2)
    R_ref = model.R if R_ref is None else np.asarray(R_ref, dtype=float)
    finite = np.all(np.isfinite(w), axis=1) & np.all(np.isfinite(d), axis=1)
    rays = np.full_like(w, np.nan)
    rays[finite] = model.pixel_to_ray(d[finite, 0], d[finite, 1])
    finite &= np.all(np.isfinite(rays), axis=1)
    idx = np.flatnonzero(finite)
    if R0 is None:
        fx = float(model.K[0, 0])
        R0, _ = ransac_kabsch(w[idx], rays[idx], ransac_px / fx, iterations=ransac_iterations,
                              seed=seed)
    used = finite.copy()
    fit = None
    for _ in range(3):
        if drop_outliers:
            pred = model.ray_to_pixel(w @ np.asarray(R0).T)
            res = _residuals(pred, d, None if normals is None else np.asarray(normals, float))
            new = finite & (np.linalg.norm(res, axis=1) <= ransac_px)
            if fit is not None and np.array_equal(new, used):
                break
            used = new
        fit = refine_rotation(w, d, model, R0, R_ref=R_ref, clusters=clusters, loss=loss,
                              loss_scale_px=loss_scale_px, used=used, normals=normals)
        R0 = fit.R
        if not drop_outliers:
            break
    return fit
