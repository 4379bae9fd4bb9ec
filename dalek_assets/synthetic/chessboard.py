"""Synthetic chessboard views with known intrinsics and distortion, for intrinsic calibration.

Paper, "Intrinsic Calibration": each Boson is calibrated in the laboratory with OpenCV's
chessboard method (Zhang), using a chessboard cut out of a metal sheet, cooled to -20 C and
mounted on insulating spacers in front of a metal plate heated to 50 C, held by a handle and moved
to cover the field of view. This module renders such views through a :class:`CameraModel` whose
K and distortion are the truth, so the calibration code can be checked against known numbers.
The calibration itself is pipeline code (:mod:`dalek_assets.calibration.intrinsic`): the
simulator renders boards and imports it only for the self-check of :func:`chessboard_main`.

Rendering is exact inverse mapping, not warping a template: every image pixel (supersampled 3 x
3) is mapped back through the inverse camera model (:meth:`CameraModel.pixel_to_ray`, which
undoes the distortion by Newton's method to 1e-9 px), intersected with the board plane, and
given the radiance of what it hits: the cold cut-out squares (dark), the warm plate around and
between them (bright, one square of margin so the board has the light border the OpenCV detector
wants) or the room behind (mid-grey). The sub-samples are averaged (anti-aliasing), then the
optics' slight blur (Gaussian, sigma 0.7 px) and sensor noise (1.5 DN) are applied. Plate and
squares get smooth temperature gradients, as a hand-assembled hot/cold board has. The few
millimetres of spacer between the cut-out and the plate are ignored (the squares are in the
plate's plane), as the calibration itself assumes.

Board poses: distance such that the board spans 35-65 % of the image width, a tilt of 10-45 deg
about a random in-plane axis (tilt is what makes the focal length observable), a roll of +-30 deg,
and the centre on a uniformly random pixel; a pose is redrawn until the grid and half a square of
the warm border around it are inside the image (3 px margin). Corner truth is the forward projection
(:meth:`CameraModel.ray_to_pixel`) of the object points. Everything is seeded:
``default_rng([seed, camera_id, stream, view])``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.calibration.intrinsic import (
    DEFAULT_PATTERN,
    DEFAULT_SQUARE_M,
    board_object_points,
    calibrate_folder,
)
from dalek_assets.calibration.rotation import rotation_from_rvec, rvec_from_rotation
from dalek_assets.site import SiteConfig, load_site

__all__ = [
    "DEFAULT_PATTERN",
    "DEFAULT_SQUARE_M",
    "DEFAULT_VIEWS",
    "board_object_points",
    "chessboard_main",
    "render_chessboard_views",
    "sample_board_poses",
    "write_chessboard_set",
]

DEFAULT_VIEWS = 20
TRUTH_FILE = "truth.json"

_SUPERSAMPLE = 3
_BLUR_SIGMA_PX = 0.7
_NOISE_DN = 1.5
_EDGE_MARGIN_PX = 3.0
_WIDTH_FRACTION = (0.35, 0.65)
_TILT_DEG = (10.0, 45.0)
_ROLL_DEG = 30.0
_MAX_TRIES = 500
_POSES, _PIXELS = 0, 1


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return rotation_from_rvec(np.asarray(axis, dtype=float) * angle)


def _outline(pattern, square_m: float, extra: float) -> np.ndarray:
    """Board-frame points along the border of the grid grown by ``extra`` squares."""
    cols, rows = pattern
    x0, x1 = -(1 + extra) * square_m, (cols + extra) * square_m
    y0, y1 = -(1 + extra) * square_m, (rows + extra) * square_m
    t = np.linspace(0.0, 1.0, 9)
    xs = np.concatenate([x0 + (x1 - x0) * t, np.full(9, x1), x1 - (x1 - x0) * t, np.full(9, x0)])
    ys = np.concatenate([np.full(9, y0), y0 + (y1 - y0) * t, np.full(9, y1), y1 - (y1 - y0) * t])
    return np.stack([xs, ys, np.zeros_like(xs)], axis=1)


def _camera_key(camera: CameraModel) -> int:
    return int(camera.id) if camera.id is not None else 0


def sample_board_poses(
    camera: CameraModel,
    n_views: int,
    seed: int,
    pattern=DEFAULT_PATTERN,
    square_m: float = DEFAULT_SQUARE_M,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n_views`` board poses (rvec, tvec: board -> camera, OpenCV's convention) whose grid and
    half a square of border are in the image; see the module docstring for the distributions."""
    rng = np.random.default_rng([seed, _camera_key(camera), _POSES])
    cols, rows = pattern
    centre = np.array([(cols - 1) / 2 * square_m, (rows - 1) / 2 * square_m, 0.0])
    outline = _outline(pattern, square_m, 0.5)
    board_w = (cols + 1) * square_m
    fx = camera.K[0, 0]
    lo = -0.5 + _EDGE_MARGIN_PX
    hi = np.array([camera.width, camera.height]) - 0.5 - _EDGE_MARGIN_PX
    poses = []
    for _ in range(n_views):
        for _ in range(_MAX_TRIES):
            depth = fx * board_w / (rng.uniform(*_WIDTH_FRACTION) * camera.width)
            phi = rng.uniform(0.0, 2.0 * math.pi)
            tilt_axis = np.array([math.cos(phi), math.sin(phi), 0.0])
            R = _rot(tilt_axis, math.radians(rng.uniform(*_TILT_DEG)))
            R = R @ _rot(np.array([0.0, 0.0, 1.0]), math.radians(rng.uniform(-1, 1) * _ROLL_DEG))
            u = rng.uniform(-0.5, camera.width - 0.5)
            v = rng.uniform(-0.5, camera.height - 0.5)
            ray = camera.pixel_to_ray(u, v)
            t = ray / ray[2] * depth - R @ centre
            uv = camera.ray_to_pixel(outline @ R.T + t)
            if np.all(np.isfinite(uv)) and np.all((uv >= lo) & (uv <= hi)):
                break
        else:
            raise RuntimeError(f"no board pose fits in camera {camera.id}'s image")
        poses.append((rvec_from_rotation(R).reshape(3), t))
    return poses


def _supersampled_rays(camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame rays (x/z, y/z, 1) of the s x s sub-pixel samples as two float32 arrays of
    shape (H*s, W*s) (the z component is 1); float32 is ~1e-4 px at the board."""
    s = _SUPERSAMPLE
    sub = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(camera.width)[:, None] + sub[None, :]).reshape(-1)
    vs = (np.arange(camera.height)[:, None] + sub[None, :]).reshape(-1)
    rays = camera.pixel_to_ray(us[None, :], vs[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        return (rays[..., 0] / rays[..., 2]).astype(np.float32), (
            rays[..., 1] / rays[..., 2]
        ).astype(np.float32)


def _render_view(
    rays: tuple[np.ndarray, np.ndarray],
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    pattern,
    square_m: float,
    rng: np.random.Generator,
) -> np.ndarray:
    cols, rows = pattern
    x, y = rays
    f32 = np.float32
    # Ray (x, y, 1) lam hits the plane n . X = n . t; board coords = R^T (lam (x, y, 1) - t).
    n, ex, ey = R[:, 2], R[:, 0], R[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = f32(n @ t) / (f32(n[0]) * x + f32(n[1]) * y + f32(n[2]))
    lam[~(lam > 0)] = np.nan  # behind the camera or parallel: no hit (NaN compares False)
    bx = lam * (f32(ex[0]) * x + f32(ex[1]) * y + f32(ex[2])) - f32(t @ ex)
    by = lam * (f32(ey[0]) * x + f32(ey[1]) * y + f32(ey[2])) - f32(t @ ey)
    bx /= f32(square_m)  # in squares from here on
    by /= f32(square_m)
    # Radiances (DN): room, warm plate, cold squares, with smooth temperature gradients.
    gx, gy = rng.uniform(-1.0, 1.0, 2)
    grad = (f32(gx) * bx + f32(gy) * by) / f32(cols + 1)
    room = rng.uniform(95.0, 130.0)
    warm = f32(rng.uniform(185.0, 215.0)) + f32(8.0) * grad
    cold = f32(rng.uniform(35.0, 60.0)) + f32(5.0) * grad
    with np.errstate(invalid="ignore"):
        qx, qy = np.floor(bx), np.floor(by)
        in_grid = (qx >= -1) & (qx < cols) & (qy >= -1) & (qy < rows)
        in_plate = (bx >= -2) & (bx < cols + 1) & (by >= -2) & (by < rows + 1)
        dark = in_grid & (np.mod(qx + qy, 2) == 0)
    img = np.where(in_plate, warm, f32(room))
    img = np.where(dark, cold, img)
    s = _SUPERSAMPLE
    img = img.reshape(camera.height, s, camera.width, s).mean(axis=(1, 3), dtype=np.float32)
    img = cv2.GaussianBlur(img, (0, 0), _BLUR_SIGMA_PX)
    img += rng.normal(0.0, _NOISE_DN, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _render(camera, n_views, seed, pattern, square_m):
    poses = sample_board_poses(camera, n_views, seed, pattern, square_m)
    objp = board_object_points(pattern, square_m)
    rays = _supersampled_rays(camera) if poses else None
    out = []
    for k, (rvec, t) in enumerate(poses):
        R = rotation_from_rvec(rvec)
        rng = np.random.default_rng([seed, _camera_key(camera), _PIXELS, k])
        img = _render_view(rays, camera, R, t, pattern, square_m, rng)
        truth = camera.ray_to_pixel(objp.astype(float) @ R.T + t)
        out.append((img, objp.copy(), truth, rvec, t))
    return out


def render_chessboard_views(
    camera_model: CameraModel,
    n_views: int,
    seed: int,
    pattern=DEFAULT_PATTERN,
    square_m: float = DEFAULT_SQUARE_M,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n_views`` renders of the hot/cold chessboard: (image uint8 HxW, object points float32
    (N, 3), true corner pixels float64 (N, 2)), corners in OpenCV's order for ``pattern``
    (inner corners per row, per column). Only the intrinsics (K, distortion) of the model matter.
    """
    return [v[:3] for v in _render(camera_model, n_views, seed, pattern, square_m)]


def _site(site) -> SiteConfig:
    return site if isinstance(site, SiteConfig) else load_site(site)


def write_chessboard_set(
    out: str | os.PathLike,
    camera_id: int,
    n_views: int = DEFAULT_VIEWS,
    seed: int = 0,
    site: SiteConfig | str | os.PathLike | None = None,
    *,
    pattern=DEFAULT_PATTERN,
    square_m: float = DEFAULT_SQUARE_M,
) -> dict:
    """Write ``view_NNN.png`` and ``truth.json`` (K, distortion, per-view rvec/tvec and true
    corners) for camera ``camera_id`` of ``site`` into ``out``; returns the truth document."""
    site = _site(site)
    camera = CameraModel.from_config(site.camera(camera_id), site)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    views = []
    for k, (img, _, truth, rvec, tvec) in enumerate(
        _render(camera, n_views, seed, pattern, square_m)
    ):
        name = f"view_{k:03d}.png"
        if not cv2.imwrite(str(out / name), img):
            raise OSError(f"cannot write {out / name}")
        views.append(
            {
                "file": name,
                "rvec": [round(float(x), 9) for x in rvec],
                "tvec": [round(float(x), 9) for x in tvec],
                "image_points": np.round(truth, 5).tolist(),
            }
        )
    doc = {
        "camera_id": int(camera_id),
        "seed": int(seed),
        "width": camera.width,
        "height": camera.height,
        "K": camera.K.tolist(),
        "distortion": camera.dist.tolist(),
        "pattern": list(pattern),
        "square_m": float(square_m),
        "pixel_convention": "OpenCV: pixel centres at integer coordinates",
        "pose_convention": "rvec, tvec: board -> camera, p_cam = R(rvec) p_board + tvec (m)",
        "views": views,
    }
    tmp = out / f".{TRUTH_FILE}.{os.getpid()}.partial"
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, out / TRUTH_FILE)
    return doc


def chessboard_main(out: Path, n_views: int = DEFAULT_VIEWS, seed: int = 0) -> str:
    """CLI entry (``dalek dataset chessboards``): a set per camera of the site in
    ``out/cam<id>/``, each checked by calibrating it with the pipeline's procedure
    (:func:`~dalek_assets.calibration.intrinsic.calibrate_folder`, what ``dalek calibrate
    intrinsic`` runs); returns a one-paragraph summary."""
    site = load_site()
    out = Path(out)
    worst = {"fx": 0.0, "c": 0.0, "k1": 0.0, "rms": 0.0}
    used = []
    for cam in site.cameras:
        write_chessboard_set(out / f"cam{cam.id}", cam.id, n_views, seed, site)
        res = calibrate_folder(out / f"cam{cam.id}", cam.width, cam.height)
        used.append(res.n_views)
        worst["fx"] = max(worst["fx"], *(abs(res.K[i, i] / cam.K[i, i] - 1) for i in (0, 1)))
        worst["c"] = max(worst["c"], *(abs(res.K[i, 2] - cam.K[i, 2]) for i in (0, 1)))
        worst["k1"] = max(worst["k1"], abs(res.dist[0] - cam.distortion[0]))
        worst["rms"] = max(worst["rms"], res.rms_px)
    return (
        f"chessboard sets (seed {seed}) in {out}: {len(site.cameras)} cameras x {n_views} views "
        f"of a {DEFAULT_PATTERN[0]}x{DEFAULT_PATTERN[1]}-corner board with "
        f"{DEFAULT_SQUARE_M * 1000:.0f} mm squares (cam<id>/view_NNN.png + {TRUTH_FILE} with K, "
        f"distortion and per-view poses). The intrinsic calibration of each set ({min(used)}-"
        f"{max(used)} views used) recovers the truth to worst |dfx/fx|, |dfy/fy| "
        f"{100 * worst['fx']:.3f} %, |dc| {worst['c']:.2f} px, |dk1| {worst['k1']:.4f}, RMS "
        f"reprojection {worst['rms']:.3f} px."
    )
