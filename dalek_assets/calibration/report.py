"""Site geometry report: what the pipeline believes about each camera, as plain JSON.

Paper, "Calibration": the intrinsic parameters live in the camera configuration file and the
extrinsic rotation is refitted from ADS-B airplanes; this report puts the configured values next
to what the camera model actually does with them (field of view measured through the model,
masked fraction of the treeline mask), so a mis-typed focal length or a stale mask shows up
before it biases the ADS-B acceptance figures; :func:`sky_coverage` says which elevations the
array sees all round (paper, fig. ``fig:dalek_fov``: adjacent cameras overlap), so the gaps of the
configured geometry are stated, not guessed. Wired to ``dalek site --json``.
"""

from __future__ import annotations

import numpy as np

from .camera import CameraModel

__all__ = ["camera_report", "site_report", "sky_coverage"]


def _round(values, ndigits: int = 12):
    """numpy -> nested lists of Python floats (rounded to hide 1e-17 noise)."""
    return np.round(np.asarray(values, dtype=float), ndigits).tolist()


def camera_report(cam, model: CameraModel) -> dict:
    """One camera's entry: configured orientation/intrinsics and what the model measures."""
    h_fov, v_fov = model.measured_fov_deg()
    corners = model.pixel_to_ray([-0.5, model.width - 0.5], [-0.5, model.height - 0.5])
    d_fov = float(np.degrees(np.arccos(np.clip(corners[0] @ corners[1], -1.0, 1.0))))
    mask = model.mask
    return {
        "id": int(cam.id),
        "azimuth_deg": float(cam.azimuth_deg),
        "elevation_deg": float(cam.elevation_deg),
        "roll_deg": float(cam.roll_deg),
        "resolution": [int(cam.width), int(cam.height)],
        "K": _round(cam.K),
        "distortion": _round(cam.distortion),
        "R_world_to_camera": _round(model.R),
        "t": _round(model.t),
        "fov_deg": [float(f) for f in cam.fov_deg],  # nominal, as configured
        "fov_model_deg": [round(h_fov, 4), round(v_fov, 4)],
        "fov_diagonal_model_deg": round(d_fov, 4),
        "mask_path": str(cam.mask_path),
        "masked_fraction": round(float(mask.mean()), 6),
    }


def _runs(el: np.ndarray, frac: np.ndarray, step: float) -> list[dict]:
    """Contiguous elevation bands of one kind: 'none', 'partial' or 'full' azimuth coverage."""
    kind = np.where(frac >= 1.0, "full", np.where(frac <= 0.0, "none", "partial"))
    out: list[dict] = []
    start = 0
    for i in range(1, len(el) + 1):
        if i == len(el) or kind[i] != kind[start]:
            part = frac[start:i]
            out.append(
                {
                    "el_deg": [
                        round(float(el[start] - step / 2), 3),
                        round(float(el[i - 1] + step / 2), 3),
                    ],
                    "coverage": str(kind[start]),
                    "azimuth_fraction": [round(float(part.min()), 4), round(float(part.max()), 4)],
                }
            )
            start = i
    return out


def sky_coverage(models, step_deg: float = 0.25) -> dict:
    """Which elevations the cameras see at every azimuth, on an az x el grid of ``step_deg``.

    ``models``: the site's :class:`CameraModel` objects. For each elevation band, the fraction
    of azimuths inside at least one image (``fov``) and inside one above its treeline mask
    (``sky``), as runs of 'none' / 'partial' / 'full' coverage; ``fraction_of_sky_above_10deg``
    weights directions by solid angle (cos el). Bounds are good to one grid step.
    """
    az = np.arange(0.0, 360.0, step_deg) + step_deg / 2
    el = np.arange(0.0, 90.0, step_deg) + step_deg / 2
    A, E = np.meshgrid(az, el)
    seen = np.zeros(A.shape, dtype=bool)
    sky = np.zeros(A.shape, dtype=bool)
    for m in models:
        u, v, _ = m.azel_to_pixel(A, E)
        seen |= m.in_fov(u, v)
        sky |= m.above_treeline(u, v)
    w = np.cos(np.radians(E)) * (E >= 10.0)
    return {
        "step_deg": step_deg,
        "fov": _runs(el, seen.mean(axis=1), step_deg),
        "sky": _runs(el, sky.mean(axis=1), step_deg),
        "fraction_of_sky_above_10deg": {
            "fov": round(float((seen * w).sum() / w.sum()), 4),
            "sky": round(float((sky * w).sum() / w.sum()), 4),
        },
    }


def site_report(site) -> dict:
    """JSON-serialisable description of a :class:`~dalek_assets.site.SiteConfig`'s geometry."""
    models = {cam.id: CameraModel.from_config(cam, site) for cam in site.cameras}
    return {
        "site": {
            "name": site.name,
            "latitude_deg": float(site.latitude_deg),
            "longitude_deg": float(site.longitude_deg),
            "height_m": float(site.height_m),
            "timezone": site.timezone,
            "source": str(site.source),
        },
        "conventions": {
            "world": "ENU at the site; azimuth deg clockwise from true north, elevation deg",
            "camera": "OpenCV: x right, y down, z forward; p_cam = R @ p_enu + t",
            "pixels": "OpenCV: pixel centres at integers",
        },
        "cameras": [camera_report(cam, models[cam.id]) for cam in site.cameras],
        "sky_coverage": sky_coverage(list(models.values())),
    }
