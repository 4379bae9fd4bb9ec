"""Treeline masks rendered from a site horizon profile.

Paper, "The Dalek Infrared Camera Array": the development site is surrounded by forest, every
camera has trees in the lower part of its field of view, and post-processing only analyses the
sky above a per-camera treeline mask. The paper's masks were drawn with SAM on real frames; until
a deployment provides its own, this module makes geometrically consistent stand-ins: a seeded,
smooth tree-top elevation profile around the horizon (canopy roughly 11-18 deg, varying with
azimuth, plus a few taller individual crowns reaching ~20 deg) rasterised into each camera through
its :class:`~dalek_assets.calibration.camera.CameraModel` (pixel -> az/el -> below the tree tops
=> masked). Because they go through the camera model, the masks move with a camera's orientation,
which is what a simulator of a perturbed camera needs.

Masks are 8-bit single-channel PNGs, 255 = treeline/obstructed, 0 = sky, of the camera's size.
Regenerate the packaged ones with :func:`regenerate_packaged_masks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "DEFAULT_TREELINE_SEED",
    "HorizonProfile",
    "horizon_profile",
    "regenerate_packaged_masks",
    "render_mask",
    "write_masks",
]

DEFAULT_TREELINE_SEED = 20240507  # the date of most frames of the paper's mosaic figure

_CANOPY_DEG = (11.0, 18.0)  # smooth canopy range (tree tops vs azimuth)
_N_HARMONICS = 24
_N_CROWNS = 36
_CROWN_HEIGHT_DEG = (0.8, 2.4)
_CROWN_HALF_WIDTH_DEG = (0.6, 2.2)
_TABLE_STEP_DEG = 0.002


@dataclass(frozen=True, eq=False)
class HorizonProfile:
    """Tree-top elevation (deg) as a smooth 360-deg-periodic function of azimuth (deg).

    canopy(az) = offset + scale * sum_k a_k cos(k az + phi_k), rescaled to ``_CANOPY_DEG``,
    plus the tallest of the individual crowns covering az, each a smooth (C1) bump
    h * (1 - (d / w)^2)^2 for |d| < w.
    """

    seed: int
    amplitudes: np.ndarray  # (K,) for harmonics k = 1..K
    phases: np.ndarray  # (K,)
    offset: float
    scale: float
    crown_az_deg: np.ndarray  # (C,)
    crown_half_width_deg: np.ndarray  # (C,)
    crown_height_deg: np.ndarray  # (C,)

    def canopy(self, az_deg) -> np.ndarray:
        """The smooth canopy alone (no individual crowns)."""
        az = np.radians(np.asarray(az_deg, dtype=float))
        k = np.arange(1, self.amplitudes.size + 1)
        s = np.cos(az[..., None] * k + self.phases) @ self.amplitudes
        return self.offset + self.scale * s

    def crowns(self, az_deg) -> np.ndarray:
        """Extra height of the individual taller crowns (0 where there is none)."""
        az = np.asarray(az_deg, dtype=float)
        d = (az[..., None] - self.crown_az_deg + 180.0) % 360.0 - 180.0
        q = np.clip(1.0 - (d / self.crown_half_width_deg) ** 2, 0.0, None)
        return np.max(self.crown_height_deg * q * q, axis=-1)

    def exact(self, az_deg) -> np.ndarray:
        """Tree-top elevation from the analytic sum (slow: harmonics x crowns per point)."""
        return self.canopy(az_deg) + self.crowns(az_deg)

    @cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        az = np.linspace(0.0, 360.0, int(round(360.0 / _TABLE_STEP_DEG)) + 1)
        return az, self.exact(az)

    def __call__(self, az_deg) -> np.ndarray:
        """Tree-top elevation in degrees at each azimuth (any shape).

        Linear interpolation of :meth:`exact` tabulated every 0.002 deg (error < 2e-3 deg,
        where two crowns meet; 1/40 of a pixel), so a whole image renders in milliseconds.
        """
        grid, table = self._table
        az = np.asarray(az_deg, dtype=float)
        return np.interp(az % 360.0, grid, table)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@lru_cache(maxsize=16)
def horizon_profile(seed: int = DEFAULT_TREELINE_SEED) -> HorizonProfile:
    """Deterministic forest horizon for ``seed`` (same seed, same profile, on every machine).

    Cached: the profile is immutable and its lookup table costs ~0.5 s to build.
    """
    rng = np.random.default_rng(seed)
    k = np.arange(1, _N_HARMONICS + 1)
    amplitudes = rng.normal(size=k.size) / k**1.1  # red spectrum: broad stands, finer texture
    phases = rng.uniform(0.0, 2.0 * np.pi, size=k.size)
    grid = np.radians(np.arange(0.0, 360.0, 0.05))
    raw = np.cos(grid[:, None] * k + phases) @ amplitudes
    lo, hi = _CANOPY_DEG
    scale = (hi - lo) / (raw.max() - raw.min())
    offset = lo - scale * raw.min()
    return HorizonProfile(
        seed=int(seed),
        amplitudes=_frozen(amplitudes),
        phases=_frozen(phases),
        offset=float(offset),
        scale=float(scale),
        crown_az_deg=_frozen(rng.uniform(0.0, 360.0, size=_N_CROWNS)),
        crown_half_width_deg=_frozen(rng.uniform(*_CROWN_HALF_WIDTH_DEG, size=_N_CROWNS)),
        crown_height_deg=_frozen(rng.uniform(*_CROWN_HEIGHT_DEG, size=_N_CROWNS)),
    )


def render_mask(camera_model, profile: HorizonProfile) -> np.ndarray:
    """uint8 (H, W) mask, 255 where the pixel centre looks below the tree tops (or where the
    camera model cannot map the pixel to a direction), 0 for sky."""
    H, W = camera_model.height, camera_model.width
    v, u = np.mgrid[0:H, 0:W].astype(float)
    az, el = camera_model.pixel_to_azel(u, v)
    with np.errstate(invalid="ignore"):
        sky = el >= profile(np.nan_to_num(az))
    return np.where(sky, 0, 255).astype(np.uint8)


def write_masks(site, out_dir, seed: int = DEFAULT_TREELINE_SEED) -> dict[int, Path]:
    """Render every camera of ``site`` and write ``out_dir/<mask file name of the config>``."""
    from .camera import site_cameras

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    profile = horizon_profile(seed)
    written: dict[int, Path] = {}
    for cam_id, model in site_cameras(site).items():
        name = model.mask_path.name if model.mask_path is not None else f"cam{cam_id}.png"
        path = out / name
        png = [cv2.IMWRITE_PNG_COMPRESSION, 9]
        if not cv2.imwrite(str(path), render_mask(model, profile), png):
            raise OSError(f"could not write {path}")
        written[cam_id] = path
    return written


def regenerate_packaged_masks(seed: int = DEFAULT_TREELINE_SEED) -> dict[int, Path]:
    """Rewrite ``resources/masks/cam*.png`` of the default site from the horizon profile."""
    from dalek_assets.site import DEFAULT_SITE_FILE, load_site

    return write_masks(load_site(DEFAULT_SITE_FILE), DEFAULT_SITE_FILE.parent / "masks", seed)
