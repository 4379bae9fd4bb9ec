"""Site geometry report: what the pipeline believes about each camera, as plain JSON.

Paper, "Calibration": the intrinsic parameters live in the camera configuration file and the
extrinsic rotation is refitted from ADS-B airplanes; this report puts the configured values next
to what the camera model actually does with them (field of view measured through the model,
masked fraction of the treeline mask), so a mis-typed focal length or a stale mask shows up
before it biases the ADS-B acceptance figures. Wired to ``dalek site --json``.
"""

from __future__ import annotations

import numpy as np

from .camera import CameraModel

__all__ = ["camera_report", "site_report"]


def _round(values, ndigits: int = 12):
    """numpy -> nested lists of Python floats (rounded to hide 1e-17 noise)."""
    return np.round(np.asarray(values, dtype=float), ndigits).tolist()


def camera_report(cam, model: CameraModel) -> dict:
    """One camera's entry: configured orientation/intrinsics and what the model measures."""
    h_fov, v_fov = model.measured_fov_deg()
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
        "mask_path": str(cam.mask_path),
        "masked_fraction": round(float(mask.mean()), 6),
    }


def site_report(site) -> dict:
    """JSON-serialisable description of a :class:`~dalek_assets.site.SiteConfig`'s geometry."""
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
        "cameras": [camera_report(cam, CameraModel.from_config(cam, site)) for cam in site.cameras],
    }
