"""Geodetic (WGS 84 lat, lon, ellipsoidal height) <-> ECEF <-> local ENU at the site.

Paper, "Extrinsic Calibration with ADS-B-Equipped Airplanes": airplanes report GPS latitude,
longitude and altitude, the Dalek's position comes from GPS too, and the pointing vectors ``w_i``
from the camera to the airplane are formed in a local world frame. That frame is ENU (x east,
y north, z up) with its origin at the site's geodetic position; azimuth is measured in degrees
clockwise from true north, elevation in degrees above the local horizon (the plane normal to the
ellipsoid normal at the site), so earth curvature makes distant level points appear slightly
below the horizon.

Geodetic <-> ECEF goes through PROJ (``pyproj.Transformer`` EPSG:4979 <-> EPSG:4978, built once
and cached); ECEF <-> ENU is the exact rotation about the site's geodetic latitude/longitude.
Heights are ellipsoidal (WGS 84), not above mean sea level: convert barometric or MSL altitudes
before calling. Angles in degrees throughout; arrays of any (broadcastable) shape are accepted.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pyproj

__all__ = [
    "LocalFrame",
    "azel_to_enu_unit",
    "ecef_to_enu_rotation",
    "ecef_to_geodetic",
    "enu_to_azel",
    "enu_to_geodetic",
    "geodetic_to_ecef",
    "geodetic_to_ecef_xyz",
    "geodetic_to_enu",
    "local_frame",
    "site_frame",
]

GEODETIC_3D = "EPSG:4979"  # WGS 84 lat/lon (deg) + ellipsoidal height (m)
ECEF = "EPSG:4978"  # WGS 84 geocentric X, Y, Z (m)


@lru_cache(maxsize=1)
def _to_ecef() -> pyproj.Transformer:
    return pyproj.Transformer.from_crs(GEODETIC_3D, ECEF, always_xy=True)


@lru_cache(maxsize=1)
def _from_ecef() -> pyproj.Transformer:
    return pyproj.Transformer.from_crs(ECEF, GEODETIC_3D, always_xy=True)


def _flat(*arrays) -> list[np.ndarray]:
    """Broadcast, then flatten to contiguous float64 1-D arrays (what PROJ iterates fastest)."""
    b = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    return [np.ascontiguousarray(x).reshape(-1) for x in b]


def geodetic_to_ecef_xyz(lat_deg, lon_deg, h_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic -> ECEF as three flat arrays (X, Y, Z); the fast path used by the camera model."""
    lat, lon, h = _flat(lat_deg, lon_deg, h_m)
    x, y, z = _to_ecef().transform(lon, lat, h, errcheck=True)
    return np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(z, dtype=float)


def geodetic_to_ecef(lat_deg, lon_deg, h_m) -> np.ndarray:
    """Geodetic (deg, deg, m ellipsoidal) -> ECEF metres, shape ``broadcast_shape + (3,)``."""
    shape = np.broadcast_shapes(np.shape(lat_deg), np.shape(lon_deg), np.shape(h_m))
    return np.stack(geodetic_to_ecef_xyz(lat_deg, lon_deg, h_m), axis=-1).reshape(*shape, 3)


def ecef_to_geodetic(xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF metres (..., 3) -> (lat deg, lon deg, ellipsoidal height m), each of shape (...)."""
    xyz = np.asarray(xyz, dtype=float)
    shape = xyz.shape[:-1]
    flat = xyz.reshape(-1, 3)
    lon, lat, h = _from_ecef().transform(
        np.ascontiguousarray(flat[:, 0]),
        np.ascontiguousarray(flat[:, 1]),
        np.ascontiguousarray(flat[:, 2]),
        errcheck=True,
    )
    return (np.reshape(lat, shape), np.reshape(lon, shape), np.reshape(h, shape))


def ecef_to_enu_rotation(lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """Rotation whose rows are the local east, north and up unit vectors in ECEF.

    ``enu = M @ (ecef - ecef_origin)``; "up" is the ellipsoid normal (geodetic latitude).
    """
    lat, lon = np.radians(lat0_deg), np.radians(lon0_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


@dataclass(frozen=True, eq=False)
class LocalFrame:
    """The site's ENU frame: origin (geodetic and ECEF) and the ECEF -> ENU rotation."""

    lat0_deg: float
    lon0_deg: float
    h0_m: float
    origin_ecef: np.ndarray
    ecef_to_enu: np.ndarray

    @classmethod
    def at(cls, lat0_deg: float, lon0_deg: float, h0_m: float) -> LocalFrame:
        origin = geodetic_to_ecef(lat0_deg, lon0_deg, h0_m).reshape(3)
        M = ecef_to_enu_rotation(lat0_deg, lon0_deg)
        origin.setflags(write=False)
        M.setflags(write=False)
        return cls(float(lat0_deg), float(lon0_deg), float(h0_m), origin, M)

    def ecef_to_enu_points(self, xyz) -> np.ndarray:
        """ECEF (..., 3) -> ENU (..., 3) metres."""
        return (np.asarray(xyz, dtype=float) - self.origin_ecef) @ self.ecef_to_enu.T

    def enu_to_ecef_points(self, enu) -> np.ndarray:
        """ENU (..., 3) -> ECEF (..., 3) metres."""
        return np.asarray(enu, dtype=float) @ self.ecef_to_enu + self.origin_ecef

    def geodetic_to_enu(self, lat_deg, lon_deg, h_m) -> np.ndarray:
        """Geodetic -> ENU metres, shape ``broadcast_shape + (3,)``."""
        shape = np.broadcast_shapes(np.shape(lat_deg), np.shape(lon_deg), np.shape(h_m))
        x, y, z = geodetic_to_ecef_xyz(lat_deg, lon_deg, h_m)
        o, M = self.origin_ecef, self.ecef_to_enu
        x, y, z = x - o[0], y - o[1], z - o[2]
        enu = np.empty((x.size, 3))
        for i in range(3):
            enu[:, i] = M[i, 0] * x + M[i, 1] * y + M[i, 2] * z
        return enu.reshape(*shape, 3)

    def enu_to_geodetic(self, enu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ENU metres (..., 3) -> (lat deg, lon deg, ellipsoidal height m)."""
        return ecef_to_geodetic(self.enu_to_ecef_points(enu))


@lru_cache(maxsize=32)
def local_frame(lat0_deg: float, lon0_deg: float, h0_m: float) -> LocalFrame:
    """Cached :class:`LocalFrame` at a geodetic origin."""
    return LocalFrame.at(float(lat0_deg), float(lon0_deg), float(h0_m))


def site_frame(site) -> LocalFrame:
    """The ENU frame of a :class:`~dalek_assets.site.SiteConfig` (origin = surveyed position)."""
    return local_frame(site.latitude_deg, site.longitude_deg, site.height_m)


def geodetic_to_enu(lat_deg, lon_deg, h_m, lat0_deg, lon0_deg, h0_m) -> np.ndarray:
    """Geodetic points -> ENU (..., 3) metres in the frame at (lat0, lon0, h0)."""
    return local_frame(lat0_deg, lon0_deg, h0_m).geodetic_to_enu(lat_deg, lon_deg, h_m)


def enu_to_geodetic(enu, lat0_deg, lon0_deg, h0_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ENU (..., 3) metres in the frame at (lat0, lon0, h0) -> (lat, lon, ellipsoidal h)."""
    return local_frame(lat0_deg, lon0_deg, h0_m).enu_to_geodetic(enu)


def enu_to_azel(e, n, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ENU components -> (azimuth deg in [0, 360) clockwise from north, elevation deg, range m).

    A point straight up or down gets azimuth 0.
    """
    e, n, u = (np.asarray(a, dtype=float) for a in (e, n, u))
    horiz = np.hypot(e, n)
    az = np.degrees(np.arctan2(e, n)) % 360.0
    az = np.where(az >= 360.0, az - 360.0, az)  # -tiny % 360 rounds to 360.0
    el = np.degrees(np.arctan2(u, horiz))
    return az, el, np.sqrt(horiz * horiz + u * u)


def azel_to_enu_unit(az_deg, el_deg) -> np.ndarray:
    """(azimuth, elevation) in degrees -> ENU unit vectors of shape ``broadcast_shape + (3,)``."""
    az, el = np.broadcast_arrays(np.radians(np.asarray(az_deg, float)), np.radians(el_deg))
    ce = np.cos(el)
    return np.stack([np.sin(az) * ce, np.cos(az) * ce, np.sin(el)], axis=-1)
