"""Camera geometry of the Dalek (paper, section "Calibration").

World frame: local ENU at the site (azimuth deg clockwise from true north, elevation deg above the
horizon); camera frame: OpenCV (x right, y down, z forward); ``p_cam = R @ p_enu + t``. See
:mod:`.rotation` for the orientation angles, :mod:`.geodesy` for geodetic <-> ENU,
:mod:`.camera` for the pixel mapping, :mod:`.treeline` for the masks, :mod:`.report` for
``dalek site --json``.
"""

from .camera import CameraModel, site_cameras
from .geodesy import (
    LocalFrame,
    azel_to_enu_unit,
    ecef_to_enu_rotation,
    ecef_to_geodetic,
    enu_to_azel,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_ecef_xyz,
    geodetic_to_enu,
    local_frame,
    site_frame,
)
from .report import camera_report, site_report, sky_coverage
from .rotation import (
    orientation_delta_deg,
    orientation_from_rotation,
    rotation_angle_deg,
    rotation_from_rvec,
    rvec_from_rotation,
    world_to_camera_rotation,
)
from .treeline import (
    DEFAULT_TREELINE_SEED,
    HorizonProfile,
    horizon_profile,
    regenerate_packaged_masks,
    render_mask,
    write_masks,
)

__all__ = [
    "DEFAULT_TREELINE_SEED",
    "CameraModel",
    "HorizonProfile",
    "LocalFrame",
    "azel_to_enu_unit",
    "camera_report",
    "ecef_to_enu_rotation",
    "ecef_to_geodetic",
    "enu_to_azel",
    "enu_to_geodetic",
    "geodetic_to_ecef",
    "geodetic_to_ecef_xyz",
    "geodetic_to_enu",
    "horizon_profile",
    "local_frame",
    "orientation_delta_deg",
    "orientation_from_rotation",
    "regenerate_packaged_masks",
    "render_mask",
    "rotation_angle_deg",
    "rotation_from_rvec",
    "rvec_from_rotation",
    "site_cameras",
    "site_frame",
    "site_report",
    "sky_coverage",
    "world_to_camera_rotation",
    "write_masks",
]
