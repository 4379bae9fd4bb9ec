"""Camera orientation: (azimuth, elevation, roll) <-> world-to-camera rotation matrix.

Paper, "Extrinsic Calibration with ADS-B-Equipped Airplanes" and "Monitoring Camera Orientation
Changes": the extrinsic rotation of each camera is fitted from airplanes and tracked weekly as
three Euler angles; this module fixes what those angles mean.

Conventions (used by the whole ``dalek_assets.calibration`` package):

* World frame: local ENU (x east, y north, z up) at the site. Azimuth in degrees clockwise from
  true north (0 = N, 90 = E); elevation in degrees above the horizon.
* Camera frame: OpenCV's (x right, y down, z forward along the optical axis).
* ``R`` maps world (ENU) vectors to camera vectors, ``p_cam = R @ p_enu + t``; its rows are the
  camera axes (right, down, forward) expressed in ENU. For roll = 0::

      forward f = (sin az cos el, cos az cos el, sin el)
      right   r = (cos az, -sin az, 0)
      down    d = f x r = (sin el sin az, sin el cos az, -cos el)

  so the image is level (the horizon is horizontal in the image). For the zenith camera
  (el = 90) image "down" points to azimuth ``az``.
* Roll: positive roll rotates the *scene* clockwise as seen in the displayed image (x right,
  y down); e.g. a level horizon then runs from upper left to lower right. Equivalently, the camera
  body is turned counter-clockwise about its optical axis as seen from behind the camera. In
  formulas ``R = Rz(roll) @ R(az, el, 0)`` with ``Rz = [[c, -s, 0], [s, c, 0], [0, 0, 1]]``.
* The three angles are a proper Euler triple of ``R``; at el = +-90 only az + roll (el = 90) or
  az - roll (el = -90) is defined and :func:`orientation_from_rotation` returns roll = 0.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "orientation_delta_deg",
    "orientation_from_rotation",
    "rotation_angle_deg",
    "rotation_from_rvec",
    "rvec_from_rotation",
    "world_to_camera_rotation",
]

_SINGULAR = 1e-12  # |horizontal part of the optical axis| below which az and roll are coupled


def _level_axes(az_rad: np.ndarray, el_rad: np.ndarray) -> tuple[np.ndarray, ...]:
    """Right, down and forward axes (ENU, shape (..., 3)) of a camera with zero roll."""
    sa, ca = np.sin(az_rad), np.cos(az_rad)
    se, ce = np.sin(el_rad), np.cos(el_rad)
    zero = np.zeros_like(sa)
    right = np.stack([ca, -sa, zero], axis=-1)
    down = np.stack([se * sa, se * ca, -ce], axis=-1)
    forward = np.stack([sa * ce, ca * ce, se], axis=-1)
    return right, down, forward


def world_to_camera_rotation(az_deg, el_deg, roll_deg=0.0) -> np.ndarray:
    """World (ENU) -> camera (OpenCV) rotation for a camera pointing at (az, el) with ``roll``.

    Angles broadcast against each other; the result has shape ``broadcast_shape + (3, 3)``
    (a plain (3, 3) matrix for scalars). Rows are the camera right/down/forward axes in ENU.
    """
    az, el, roll = np.broadcast_arrays(
        *(np.radians(np.asarray(a, dtype=float)) for a in (az_deg, el_deg, roll_deg))
    )
    right, down, forward = _level_axes(az, el)
    c, s = np.cos(roll)[..., None], np.sin(roll)[..., None]
    return np.stack([c * right - s * down, s * right + c * down, forward], axis=-2)


def orientation_from_rotation(R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`world_to_camera_rotation`: (az in [0, 360), el, roll in (-180, 180]).

    Works on stacks of matrices (..., 3, 3). At el = +-90 (gimbal lock) roll is set to 0 and az
    absorbs the rotation about the vertical, which reproduces the same matrix.
    """
    R = np.asarray(R, dtype=float)
    fwd, right = R[..., 2, :], R[..., 0, :]
    horiz = np.hypot(fwd[..., 0], fwd[..., 1])
    el = np.arctan2(fwd[..., 2], horiz)
    singular = horiz < _SINGULAR
    az = np.where(
        singular,
        np.arctan2(-right[..., 1], right[..., 0]),
        np.arctan2(fwd[..., 0], fwd[..., 1]),
    )
    r0, d0, _ = _level_axes(az, el)
    roll = np.arctan2(-np.sum(right * d0, axis=-1), np.sum(right * r0, axis=-1))
    roll = np.where(singular, 0.0, roll)
    az_deg = np.degrees(az) % 360.0
    az_deg = np.where(az_deg >= 360.0, az_deg - 360.0, az_deg)
    roll_deg = np.degrees(roll) + 0.0  # no "-0.0"
    roll_deg = np.where(roll_deg <= -180.0, roll_deg + 360.0, roll_deg)
    if az_deg.ndim == 0:
        return float(az_deg), float(np.degrees(el)), float(roll_deg)
    return az_deg, np.degrees(el), roll_deg


def rotation_angle_deg(R1, R2) -> np.ndarray | float:
    """Angle (degrees) of the rotation taking ``R2`` to ``R1``: the size of an orientation change.

    Uses atan2(sin, cos) of ``R1 @ R2.T`` so small angles (the weekly ADS-B refit looks for
    changes of ~0.1-1 deg) keep full precision, unlike ``arccos((trace - 1) / 2)``.
    """
    R1, R2 = np.asarray(R1, dtype=float), np.asarray(R2, dtype=float)
    D = R1 @ np.swapaxes(R2, -1, -2)
    w = np.stack(
        [D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(w, axis=-1)
    cos = 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1.0)
    angle = np.degrees(np.arctan2(sin, cos))
    return float(angle) if np.ndim(angle) == 0 else angle


def orientation_delta_deg(R_ref, R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-angle change (d_az, d_el, d_roll), each wrapped to (-180, 180], from R_ref to R.

    The paper's alarm ("Monitoring Camera Orientation Changes") fires when a camera moves by more
    than one degree in any Euler angle; this is that comparison.
    """
    a0 = np.asarray(orientation_from_rotation(R_ref), dtype=float)
    a1 = np.asarray(orientation_from_rotation(R), dtype=float)
    d = (a1 - a0 + 180.0) % 360.0 - 180.0
    d = np.where(d <= -180.0, d + 360.0, d)
    return d[0], d[1], d[2]


def rotation_from_rvec(rvec) -> np.ndarray:
    """Rodrigues vector (as returned by ``cv2.solvePnP``) -> (3, 3) rotation matrix."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    return R


def rvec_from_rotation(R) -> np.ndarray:
    """(3, 3) rotation matrix -> Rodrigues vector (3,), the form ``cv2.solvePnP`` starts from."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=float))
    return rvec.reshape(3)
