"""Intrinsic calibration from chessboard views (paper, "Intrinsic Calibration").

The paper calibrates each Boson in the laboratory with OpenCV's chessboard method (Zhang): a
chessboard cut out of a metal sheet, cooled to -20 C, in front of a plate heated to 50 C, moved
by hand to cover the field of view. This module is that procedure, for a folder of real images
(8- or 16-bit PNG/TIFF/JPEG/BMP) or images in memory (the simulator's self-check):

1. Every image must be the camera's width x height (an error naming the file otherwise: a wrong
   size is the wrong camera or a resampled file, never something to calibrate around). 16-bit
   and float images (a Boson's raw 16-bit output) are stretched to 8 bits per image between
   their 0.5 and 99.5 percentiles, because the detector wants 8 bits and a thermal board uses a
   few hundred of the 65536 counts. Unreadable files and constant images are rejected, named.
2. Inner corners: ``findChessboardCorners`` (the paper's OpenCV method), and where it finds
   nothing ``findChessboardCornersSB`` (the sector-based detector, which finds more boards in
   the zenith camera's strongly distorted corners); then ``cornerSubPix`` with a window sized
   to the board in the image. Measured on the simulator's sets (cameras 3 and 8, seeds 0-2, 20
   views each; corner error vs the rendered truth): classic + cornerSubPix 0.045-0.064 px RMS;
   SB with its own sub-pixel fit 0.09-0.46 px; SB + cornerSubPix as classic where both find
   the board, and 5 more of the 60 zenith views found (one a wrong grid, which the outlier rule
   rejects) — hence the default ``detector="auto"``. A fixed 11 x 11 window instead of the
   sized one: 0.054-0.069 px (``benchmarks/intrinsic_detectors.py``).
3. ``calibrateCameraExtended``: K, distortion, the standard errors of every fitted parameter
   (``stdDeviationsIntrinsics``) and the per-view reprojection RMS. A view whose per-view RMS is
   more than ``OUTLIER_FACTOR`` x the median AND more than ``OUTLIER_FLOOR_PX`` is rejected (a
   mis-ordered grid, motion blur, a board bent by handling), named with its RMS, and the rest is
   refitted until no view is rejected. Fewer than ``MIN_VIEWS`` views left is an error.

Distortion (departure from OpenCV's default, which fits k1, k2, p1, p2, k3): the site file's
camera model (``resources/site.toml``, :class:`~dalek_assets.calibration.camera.CameraModel`)
has radial k1, k2 only (p1 = p2 = k3 = 0), so the default ``dist_model="k1k2"`` fixes the others
(``CALIB_ZERO_TANGENT_DIST | CALIB_FIX_K3``): the calibration fits exactly the coefficients
the model in force has (``dist_model`` also offers k1k2k3, k1k2p1p2 and OpenCV's k1k2p1p2k3 for
a lens that needs them; on the simulator's k1, k2 truth all four agree within 0.02 % in fx and
0.5 px in the principal point, so the default is about consistency, not accuracy there).
fx and fy are fitted separately (no ``CALIB_FIX_ASPECT_RATIO``) and the principal point is free:
square pixels and a centred axis are the site file's assumptions, which the lab measures.
Reprojection RMS is OpenCV's: the RMS over corners of the Euclidean pixel distance.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "DEFAULT_DETECTOR",
    "DEFAULT_DIST_MODEL",
    "DEFAULT_PATTERN",
    "DEFAULT_SQUARE_M",
    "DETECTORS",
    "DIST_MODELS",
    "IMAGE_EXTENSIONS",
    "MIN_VIEWS",
    "OUTLIER_FACTOR",
    "OUTLIER_FLOOR_PX",
    "CalibrationError",
    "CalibrationResult",
    "View",
    "board_object_points",
    "calibrate_folder",
    "calibrate_views",
    "compare_intrinsics",
    "detect_corners",
    "flag_names",
    "list_images",
    "load_views",
    "to_gray8",
]

DEFAULT_PATTERN = (9, 6)  # inner corners (per row, per column), OpenCV's patternSize
DEFAULT_SQUARE_M = 0.05
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
MIN_VIEWS = 3
OUTLIER_FACTOR = 3.0
OUTLIER_FLOOR_PX = 0.5
STRETCH_PERCENTILES = (0.5, 99.5)
_MAX_ROUNDS = 10

# Coefficients fitted -> flags that keep OpenCV from fitting the others (k4..k6, s1..s4 and
# tau are off unless their own flags are set, which these never do).
DIST_MODELS: dict[str, tuple[tuple[str, ...], int]] = {
    "k1k2": (("k1", "k2"), cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3),
    "k1k2k3": (("k1", "k2", "k3"), cv2.CALIB_ZERO_TANGENT_DIST),
    "k1k2p1p2": (("k1", "k2", "p1", "p2"), cv2.CALIB_FIX_K3),
    "k1k2p1p2k3": (("k1", "k2", "p1", "p2", "k3"), 0),
}
DEFAULT_DIST_MODEL = "k1k2"
DETECTORS = ("auto", "classic", "sb")
DEFAULT_DETECTOR = "auto"

_INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")  # stdDeviations order
_FLAG_NAMES = [
    "CALIB_USE_INTRINSIC_GUESS", "CALIB_FIX_ASPECT_RATIO", "CALIB_FIX_PRINCIPAL_POINT",
    "CALIB_ZERO_TANGENT_DIST", "CALIB_FIX_FOCAL_LENGTH", "CALIB_FIX_K1", "CALIB_FIX_K2",
    "CALIB_FIX_K3", "CALIB_FIX_K4", "CALIB_FIX_K5", "CALIB_FIX_K6", "CALIB_RATIONAL_MODEL",
    "CALIB_THIN_PRISM_MODEL", "CALIB_FIX_S1_S2_S3_S4", "CALIB_TILTED_MODEL",
    "CALIB_FIX_TAUX_TAUY", "CALIB_USE_LU", "CALIB_USE_QR",
]
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-12)


class CalibrationError(ValueError):
    """Input that cannot be calibrated (no images, wrong size, too few views with a board)."""


def board_object_points(pattern=DEFAULT_PATTERN, square_m: float = DEFAULT_SQUARE_M) -> np.ndarray:
    """Inner-corner coordinates on the board (z = 0), float32 (N, 3), in OpenCV's order (row by
    row, x fastest), the ``objectPoints`` of ``cv2.calibrateCamera``."""
    cols, rows = pattern
    pts = np.zeros((rows * cols, 3), np.float32)
    pts[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * np.float32(square_m)
    return pts


def flag_names(flags: int) -> list[str]:
    """The ``cv2.CALIB_*`` names set in ``flags`` (for provenance a person can read)."""
    return [n for n in _FLAG_NAMES if hasattr(cv2, n) and flags & getattr(cv2, n)]


def to_gray8(img: np.ndarray, percentiles=STRETCH_PERCENTILES) -> np.ndarray | None:
    """One grey 8-bit image: colour -> grey; 16-bit or float stretched between its
    ``percentiles`` (a board spans a small part of the 65536 counts); 8-bit as is. None when the
    image has no contrast at all (constant, apart from the outer percentiles)."""
    img = np.asarray(img)
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code) if img.shape[2] in (3, 4) else img[..., 0]
    if img.ndim != 2 or img.size == 0:
        return None
    lo, hi = np.percentile(img, percentiles)
    if not hi > lo:
        return None
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    out = (img.astype(np.float64) - lo) * (255.0 / (hi - lo))
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _min_spacing(corners: np.ndarray, pattern) -> float:
    """Smallest distance between neighbouring corners of the grid (px)."""
    cols, rows = pattern
    g = corners.reshape(rows, cols, 2)
    d = [np.linalg.norm(np.diff(g, axis=1), axis=2), np.linalg.norm(np.diff(g, axis=0), axis=2)]
    return float(min(x.min() for x in d))


def _refine(img: np.ndarray, corners: np.ndarray, pattern) -> np.ndarray:
    half = int(np.clip(0.4 * _min_spacing(corners.reshape(-1, 2), pattern), 3, 11))
    corners = np.ascontiguousarray(corners, np.float32).reshape(-1, 1, 2)
    return cv2.cornerSubPix(img, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)


def detect_corners(img: np.ndarray, pattern=DEFAULT_PATTERN,
                   detector: str = DEFAULT_DETECTOR) -> np.ndarray | None:
    """Inner corners (N, 1, 2) float32 in OpenCV's order, or None where the board is not found.

    ``classic``: ``findChessboardCorners`` (adaptive threshold, normalised image); ``sb``:
    ``findChessboardCornersSB`` (EXHAUSTIVE, ACCURACY); ``auto``: classic, SB where classic
    finds nothing. Every detection is then refined by ``cornerSubPix`` with a half-window of
    40 % of the smallest corner spacing (3-11 px), so the window never reaches the next corner
    on a small or steeply tilted board (SB's own sub-pixel corners measured twice the error)."""
    if detector not in DETECTORS:
        raise ValueError(f"detector must be one of {DETECTORS}, not {detector!r}")
    pattern = (int(pattern[0]), int(pattern[1]))
    if detector in ("classic", "auto"):
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCorners(img, pattern, flags=flags)
        if ok:
            return _refine(img, corners, pattern)
        if detector == "classic":
            return None
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    ok, corners = cv2.findChessboardCornersSB(img, pattern, flags=flags)
    return _refine(img, corners, pattern) if ok else None


@dataclass(frozen=True)
class View:
    """One input image as the calibration sees it (:func:`load_views`)."""

    name: str
    image: np.ndarray | None  # grey 8-bit, None if unusable
    reason: str | None = None  # why unusable
    sha256: str | None = None


def list_images(folder: str | os.PathLike) -> list[Path]:
    """The image files of ``folder`` (``IMAGE_EXTENSIONS``, any case), sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f"{folder}: no such folder")
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        raise CalibrationError(
            f"{folder}: no images ({', '.join(e[1:] for e in IMAGE_EXTENSIONS)})")
    return files


def load_views(folder: str | os.PathLike, width: int, height: int) -> list[View]:
    """Every image of ``folder`` as a grey 8-bit view (or a named reason it is unusable);
    raises :class:`CalibrationError` for a folder without images or an image of another size."""
    views = []
    for path in list_images(folder):
        data = path.read_bytes()
        sha = hashlib.sha256(data).hexdigest()
        raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        if raw is None:
            views.append(View(path.name, None, "unreadable (not an image, or corrupt)", sha))
            continue
        h, w = raw.shape[:2]
        if (w, h) != (int(width), int(height)):
            raise CalibrationError(
                f"{path}: {w}x{h} pixels, the camera's images are {width}x{height} "
                "(wrong camera, or a resampled file?)")
        gray = to_gray8(raw)
        reason = None if gray is not None else "blank (no contrast)"
        views.append(View(path.name, gray, reason, sha))
    return views


@dataclass(frozen=True)
class CalibrationResult:
    """What a calibration recovered, and from what (every field goes into the provenance).

    ``K`` 3x3; ``dist`` OpenCV's (k1, k2, p1, p2, k3), fixed terms 0; ``std`` the standard error
    of each fitted parameter (px for fx, fy, cx, cy); ``per_view_rms_px`` of the views used (final
    fit); ``rejected`` view name -> reason; ``corners`` the detected (N, 2) per input view (None
    where not found)."""

    rms_px: float
    K: np.ndarray
    dist: np.ndarray
    std: dict[str, float]
    n_views: int
    used: tuple[str, ...]
    per_view_rms_px: dict[str, float]
    rejected: dict[str, str]
    corners: tuple[np.ndarray | None, ...]
    image_size: tuple[int, int]
    pattern: tuple[int, int]
    square_m: float
    dist_model: str
    detector: str
    flags: int
    rounds: int
    files: dict[str, str] = field(default_factory=dict)  # file name -> sha256 (folders)
    folder: str | None = None
    coverage_mask: np.ndarray | None = field(default=None, repr=False)  # (H, W) bool
    outlier_factor: float = OUTLIER_FACTOR
    outlier_floor_px: float = OUTLIER_FLOOR_PX

    @property
    def coverage(self) -> float:
        """Fraction of the image inside at least one used view's outer corners: where the
        calibration is measured rather than extrapolated (the image corners rarely are)."""
        return float(self.coverage_mask.mean()) if self.coverage_mask is not None else 0.0

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def parameters(self) -> dict[str, float]:
        """fx, fy, cx, cy and the fitted distortion coefficients by name."""
        d = dict(zip(("k1", "k2", "p1", "p2", "k3"), map(float, self.dist[:5]), strict=True))
        out = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        out.update({k: d[k] for k in DIST_MODELS[self.dist_model][0]})
        return out

    def provenance(self) -> dict:
        """JSON-able record of how this calibration was made (the calibrations table's)."""
        return {
            "folder": self.folder,
            "images": [{"file": n, "sha256": s} for n, s in self.files.items()],
            "used": list(self.used),
            "rejected": dict(self.rejected),
            "per_view_rms_px": {k: round(v, 5) for k, v in self.per_view_rms_px.items()},
            "rms_px": round(self.rms_px, 5),
            "std": {k: float(f"{v:.6g}") for k, v in self.std.items()},
            "pattern": list(self.pattern),
            "square_mm": round(self.square_m * 1000.0, 6),
            "image_size": list(self.image_size),
            "dist_model": self.dist_model,
            "detector": self.detector,
            "flags": flag_names(self.flags),
            "outlier_rule": (f"per-view RMS > {self.outlier_factor:g} x median and > "
                             f"{self.outlier_floor_px:g} px, refit until none"),
            "stretch_percentiles_16bit": list(STRETCH_PERCENTILES),
            "rounds": self.rounds,
            "coverage": round(self.coverage, 4),
            "opencv": cv2.__version__,
        }


def _fit(objp, points, size, flags):
    n = len(points)
    try:
        out = cv2.calibrateCameraExtended(
            [objp] * n, points, size, None, None, flags=flags, criteria=_CALIB_CRITERIA)
    except cv2.error as exc:
        raise CalibrationError(f"calibrateCamera failed on {n} views: {exc}") from exc
    rms, K, dist, _, _, std_i, _, per_view = out
    return float(rms), K, dist.reshape(-1), std_i.reshape(-1), per_view.reshape(-1)


def _calibrate(views: Sequence[View], size, pattern, square_m, dist_model, detector,
               outlier_factor, outlier_floor_px, files=None, folder=None) -> CalibrationResult:
    if dist_model not in DIST_MODELS:
        raise ValueError(f"dist_model must be one of {list(DIST_MODELS)}, not {dist_model!r}")
    pattern = (int(pattern[0]), int(pattern[1]))
    coeffs, flags = DIST_MODELS[dist_model]
    objp = board_object_points(pattern, square_m)
    rejected: dict[str, str] = {}
    corners: list[np.ndarray | None] = []
    active: list[tuple[str, np.ndarray]] = []
    for v in views:
        found = None if v.image is None else detect_corners(v.image, pattern, detector)
        corners.append(None if found is None else found.reshape(-1, 2).astype(float))
        if v.image is None:
            rejected[v.name] = v.reason or "unusable"
        elif found is None:
            rejected[v.name] = f"board not found ({pattern[0]}x{pattern[1]} inner corners)"
        else:
            active.append((v.name, found))

    def too_few(n):
        why = "; ".join(f"{k}: {r}" for k, r in rejected.items())
        return CalibrationError(f"only {n} of {len(views)} views usable, {MIN_VIEWS} needed"
                                + (f" (rejected: {why})" if why else ""))

    rounds = 0
    while True:
        if len(active) < MIN_VIEWS:
            raise too_few(len(active))
        rms, K, dist, std_i, per_view = _fit(objp, [c for _, c in active], size, flags)
        rounds += 1
        med = float(np.median(per_view))
        bad = [i for i, e in enumerate(per_view)
               if e > outlier_factor * med and e > outlier_floor_px]
        if not bad or rounds >= _MAX_ROUNDS:
            break
        for i in bad:
            rejected[active[i][0]] = (
                f"outlier: per-view RMS {per_view[i]:.3f} px > {outlier_factor:g} x median "
                f"{med:.3f} px and > {outlier_floor_px:g} px")
        active = [a for i, a in enumerate(active) if i not in set(bad)]
    names = tuple(n for n, _ in active)
    cover = np.zeros((int(size[1]), int(size[0])), np.uint8)
    for _, c in active:
        hull = cv2.convexHull(np.rint(c.reshape(-1, 2)).astype(np.int32))
        cv2.fillConvexPoly(cover, hull, 1)
    fitted = ("fx", "fy", "cx", "cy", *coeffs)
    std = {n: float(s) for n, s in zip(_INTRINSIC_NAMES, std_i, strict=False) if n in fitted}
    dist5 = np.zeros(5)
    dist5[: min(5, dist.size)] = dist[:5]
    return CalibrationResult(
        rms_px=rms, K=np.asarray(K, float), dist=dist5, std=std, n_views=len(active),
        used=names, per_view_rms_px=dict(zip(names, map(float, per_view), strict=True)),
        rejected=rejected, corners=tuple(corners), image_size=tuple(int(x) for x in size),
        pattern=pattern, square_m=float(square_m), dist_model=dist_model, detector=detector,
        flags=int(flags), rounds=rounds, files=dict(files or {}), folder=folder,
        coverage_mask=cover.astype(bool), outlier_factor=float(outlier_factor),
        outlier_floor_px=float(outlier_floor_px))


def calibrate_views(
    images,
    pattern=DEFAULT_PATTERN,
    square_m: float = DEFAULT_SQUARE_M,
    *,
    names: Sequence[str] | None = None,
    image_size: tuple[int, int] | None = None,
    dist_model: str = DEFAULT_DIST_MODEL,
    detector: str = DEFAULT_DETECTOR,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_floor_px: float = OUTLIER_FLOOR_PX,
) -> CalibrationResult:
    """Calibrate from images in memory (grey or colour, 8/16-bit; None = unreadable).

    ``image_size`` (width, height) is the camera's; by default the first image's. Every image
    must have it (:class:`CalibrationError` naming the view otherwise). ``names`` label the views
    in the result (default ``view_000`` ...)."""
    images = list(images)
    names = list(names) if names is not None else [f"view_{i:03d}" for i in range(len(images))]
    if len(names) != len(images):
        raise ValueError(f"{len(names)} names for {len(images)} images")
    if not images:
        raise CalibrationError("no images")
    views = []
    for name, img in zip(names, images, strict=True):
        if img is None:
            views.append(View(name, None, "unreadable (not an image, or corrupt)"))
            continue
        h, w = np.asarray(img).shape[:2]
        image_size = image_size or (w, h)
        if (w, h) != tuple(image_size):
            raise CalibrationError(f"{name}: {w}x{h} pixels, the camera's images are "
                                   f"{image_size[0]}x{image_size[1]}")
        gray = to_gray8(img)
        views.append(View(name, gray, None if gray is not None else "blank (no contrast)"))
    if image_size is None:
        raise CalibrationError("no readable image")
    return _calibrate(views, image_size, pattern, square_m, dist_model, detector,
                      outlier_factor, outlier_floor_px)


def calibrate_folder(
    folder: str | os.PathLike,
    width: int,
    height: int,
    pattern=DEFAULT_PATTERN,
    square_m: float = DEFAULT_SQUARE_M,
    *,
    dist_model: str = DEFAULT_DIST_MODEL,
    detector: str = DEFAULT_DETECTOR,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_floor_px: float = OUTLIER_FLOOR_PX,
) -> CalibrationResult:
    """Calibrate from the images of ``folder`` (sorted by name), all ``width`` x ``height``;
    the result carries every file's sha256 for the provenance."""
    views = load_views(folder, width, height)
    return _calibrate(views, (int(width), int(height)), pattern, square_m, dist_model, detector,
                      outlier_factor, outlier_floor_px,
                      files={v.name: v.sha256 for v in views}, folder=str(Path(folder).resolve()))


def compare_intrinsics(result: CalibrationResult, K_ref, dist_ref, step_px: int = 8) -> dict:
    """The change from a reference calibration (the one in force): per parameter the new and
    reference values, the difference and (fx, fy, cx, cy, k1, k2 ...) the difference in %;
    plus ``shift_px``: how far a pixel of the reference model moves when its ray goes through
    the new one (max and RMS over a ``step_px`` grid of the image, and max inside the boards'
    coverage) — the figure that says whether re-projecting with the new calibration matters."""
    from dalek_assets.calibration.camera import CameraModel

    w, h = result.image_size
    K_ref = np.asarray(K_ref, float)
    d_ref = np.zeros(5)
    d_ref[: min(5, np.size(dist_ref))] = np.asarray(dist_ref, float).reshape(-1)[:5]
    ref_vals = {"fx": K_ref[0, 0], "fy": K_ref[1, 1], "cx": K_ref[0, 2], "cy": K_ref[1, 2]}
    ref_vals.update(zip(("k1", "k2", "p1", "p2", "k3"), d_ref, strict=True))
    params = {}
    for name, new in result.parameters().items():
        ref = float(ref_vals[name])
        params[name] = {"new": new, "ref": ref, "delta": new - ref,
                        "delta_pct": 100.0 * (new - ref) / ref if ref else None}
    eye = np.eye(3)
    old = CameraModel(K=K_ref, dist=d_ref, R=eye, width=w, height=h)
    new = CameraModel(K=result.K, dist=result.dist, R=eye, width=w, height=h)
    us, vs = np.meshgrid(np.arange(0, w, step_px, dtype=float), np.arange(0, h, step_px, float))
    rays = old.pixel_to_ray(us.ravel(), vs.ravel())
    uv = new.ray_to_pixel(rays.reshape(-1, 3))
    d = np.hypot(uv[:, 0] - us.ravel(), uv[:, 1] - vs.ravel())
    inside = np.zeros(d.shape, bool)
    if result.coverage_mask is not None:
        inside = result.coverage_mask[vs.ravel().astype(int), us.ravel().astype(int)]
    ok = np.isfinite(d)
    shift = None
    if ok.any():
        shift = {"max": float(d[ok].max()), "rms": float(np.sqrt(np.mean(d[ok] ** 2))),
                 "max_covered": float(d[ok & inside].max()) if (ok & inside).any() else None}
    return {"parameters": params, "shift_px": shift, "coverage": result.coverage}
