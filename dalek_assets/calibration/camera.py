"""Camera model: pixel <-> ray <-> (azimuth, elevation) <-> ENU / geodetic points.

Paper, "Calibration": the intrinsic calibration (OpenCV chessboard: K and the distortion
coefficients) and the extrinsic one (rotation R and translation t, from GPS and ADS-B airplanes,
"Extrinsic Calibration with ADS-B-Equipped Airplanes") together map an image pixel to a direction
in the sky and an airplane's ADS-B position to a pixel; "Performance Evaluations Using
ADS-B-Equipped Aircraft" then asks whether that pixel is in the field of view and above the
treeline mask.

Conventions (see also :mod:`dalek_assets.calibration.rotation`):

* World frame: local ENU at the site; azimuth clockwise from true north, elevation above the
  horizon, both in degrees. Camera frame: OpenCV (x right, y down, z forward).
* ``p_cam = R @ p_enu + t`` with ``t = -R @ C``, C the camera centre in ENU (the site origin by
  default, so t = 0). Directions (az/el) ignore t: they are points at infinity.
* Pixels: OpenCV's, pixel centres at integer coordinates, so the image spans
  ``-0.5 <= u < width - 0.5`` and ``-0.5 <= v < height - 0.5``.
* Distortion: OpenCV's model with up to 12 coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1,
  s2, s3, s4]]]), implemented here in vectorised numpy (bit-for-bit the formula of
  ``cv2.projectPoints``, several times faster) and inverted by Newton's method to 1e-9 px, because
  ``cv2.undistortPoints``' default 5 iterations leave errors of a few 0.01 px in the corners.
  The tilted-sensor terms (tau_x, tau_y) are not supported.
* Points behind the camera (z <= 0), and rays beyond the radius where the radial distortion stops
  being monotonic (where the polynomial folds back into the image), project to NaN pixels, so they
  can never be reported in the field of view.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path

import cv2
import numpy as np

from .geodesy import LocalFrame, geodetic_to_ecef_xyz, site_frame
from .rotation import orientation_from_rotation, world_to_camera_rotation

__all__ = ["CameraModel", "site_cameras"]

_NEWTON_TOL_PX = 1e-9  # stop once every point reprojects within this many pixels
_NEWTON_MAX_ITER = 30
_VALID_TOL_PX = 1e-6  # a point that ends worse than this did not converge -> NaN
_CHUNK = 1 << 16  # points per block: keeps the temporaries of one block in cache


def _as_float(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def _monotonic_r2(k: tuple[float, ...]) -> float:
    """Largest r^2 up to which the radial distortion keeps increasing with r (else inf).

    Beyond it the polynomial folds back, so rays far outside the field of view would land
    inside the image; those are rejected. Tangential/prism terms are small and ignored.
    """
    rho = np.concatenate([np.linspace(0.0, 10.0, 20001)[1:], np.geomspace(10.0, 1e4, 4000)])
    r2 = rho * rho
    num = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]))
    dnum = k[0] + r2 * (2.0 * k[1] + 3.0 * k[4] * r2)
    den = 1.0 + r2 * (k[5] + r2 * (k[6] + r2 * k[7]))
    dden = k[5] + r2 * (2.0 * k[6] + 3.0 * k[7] * r2)
    with np.errstate(all="ignore"):
        slope = num / den + 2.0 * r2 * (dnum * den - num * dden) / (den * den)
    bad = ~(slope > 0) | ~(den > 0)
    if not bad.any():
        return float("inf")
    first = int(np.argmax(bad))
    return float(r2[first - 1]) if first > 0 else 0.0


@dataclass(frozen=True, eq=False)
class CameraModel:
    """One calibrated camera: intrinsics K and distortion, extrinsics R and t, treeline mask.

    Build it from the site file with :meth:`from_config`, or directly (e.g. a simulator's
    perturbed "true" camera via :meth:`with_orientation`). ``mask`` is loaded lazily from
    ``mask_path`` unless ``mask_array`` is given; True = treeline/obstructed.
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    width: int = 640
    height: int = 512
    id: int | None = None
    frame: LocalFrame | None = None
    mask_path: Path | None = None
    mask_array: np.ndarray | None = field(default=None, repr=False)
    fov_nominal_deg: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        K, R, t = _readonly(self.K), _readonly(self.R), _readonly(self.t).reshape(3)
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            raise ValueError(f"K must be [[fx,0,cx],[0,fy,cy],[0,0,1]], got {K.tolist()}")
        if K[0, 1] != 0 or K[1, 0] != 0:
            raise ValueError("K with skew is not supported (OpenCV's distortion model ignores it)")
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError("R must be a 3x3 orthonormal matrix")
        if np.linalg.det(R) <= 0:
            raise ValueError("R must be a proper rotation (det = +1)")
        dist = _readonly(np.asarray(self.dist, dtype=float).reshape(-1))
        if dist.size not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"OpenCV takes 4, 5, 8, 12 or 14 distortion coefficients: {dist.size}")
        if dist.size == 14 and np.any(dist[12:] != 0):
            raise NotImplementedError("tilted-sensor distortion (tau_x, tau_y) is not supported")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"resolution {self.width}x{self.height} must be positive")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        for name, value in (("K", K), ("R", R), ("t", t), ("dist", dist)):
            object.__setattr__(self, name, value)
        k = np.zeros(12)
        k[: min(dist.size, 12)] = dist[:12]
        setattr_ = object.__setattr__
        setattr_(self, "_k", k)
        setattr_(self, "_tangential", bool(k[2] or k[3]))
        setattr_(self, "_rational", bool(k[5] or k[6] or k[7]))
        setattr_(self, "_prism", bool(np.any(k[8:12])))
        setattr_(self, "_r2_max", _monotonic_r2(tuple(k.tolist())))

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_config(cls, cam, site, center_enu=(0.0, 0.0, 0.0)) -> CameraModel:
        """Camera of a site file (``CameraConfig`` + ``SiteConfig``), centred at ``center_enu``."""
        R = world_to_camera_rotation(cam.azimuth_deg, cam.elevation_deg, cam.roll_deg)
        return cls(
            K=cam.K,
            dist=cam.distortion,
            R=R,
            t=-R @ _as_float(center_enu),
            width=cam.width,
            height=cam.height,
            id=cam.id,
            frame=site_frame(site),
            mask_path=Path(cam.mask_path),
            fov_nominal_deg=tuple(cam.fov_deg),
        )

    def with_rotation(self, R) -> CameraModel:
        """Same camera, same centre, another world -> camera rotation (mask carried over as is)."""
        R = _as_float(R)
        return replace(self, R=R, t=-R @ self.center_enu)

    def reoriented(self, R) -> CameraModel:
        """Same camera turned to rotation ``R`` with its treeline mask moved too (the trees are
        fixed in the world: :func:`moved_mask`)."""
        turned = self.with_rotation(R)
        if np.allclose(turned.R, self.R, rtol=0.0, atol=1e-12):
            return turned
        return turned.with_mask(moved_mask(self, turned))

    def with_orientation(self, az_deg: float, el_deg: float, roll_deg: float = 0.0) -> CameraModel:
        """Same camera re-pointed to (az, el, roll); see :mod:`.rotation` for the convention."""
        return self.with_rotation(world_to_camera_rotation(az_deg, el_deg, roll_deg))

    def with_mask(self, mask) -> CameraModel:
        """Same camera with another treeline mask (bool or 0/255 array of shape (H, W))."""
        return replace(self, mask_array=np.asarray(mask))

    # ---------------------------------------------------------------- properties

    @property
    def center_enu(self) -> np.ndarray:
        """Camera centre C in ENU metres (``t = -R @ C``)."""
        return -self.R.T @ self.t

    @property
    def orientation(self) -> tuple[float, float, float]:
        """(azimuth, elevation, roll) in degrees of the optical axis."""
        return orientation_from_rotation(self.R)

    @cached_property
    def mask(self) -> np.ndarray:
        """Treeline mask, bool (H, W), True = obstructed; all False when the camera has none."""
        if self.mask_array is not None:
            m = np.asarray(self.mask_array)
            m = m > 127 if m.dtype != bool else m.copy()
            source = "mask_array"
        elif self.mask_path is not None:
            img = cv2.imread(str(self.mask_path), cv2.IMREAD_UNCHANGED)
            if img is None or img.ndim != 2:
                raise ValueError(f"{self.mask_path}: not a single-channel image")
            m = img > 127
            source = str(self.mask_path)
        else:
            m = np.zeros((self.height, self.width), dtype=bool)
            source = "default"
        if m.shape != (self.height, self.width):
            raise ValueError(f"{source}: mask shape {m.shape} != {(self.height, self.width)}")
        m.setflags(write=False)
        return m

    # ---------------------------------------------------------------- distortion model

    def _distort(self, x, y):
        """OpenCV distortion of normalised coordinates; returns (xd, yd, r2)."""
        k = self._k
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]))
        if self._rational:
            radial /= 1.0 + r2 * (k[5] + r2 * (k[6] + r2 * k[7]))
        xd = x * radial
        yd = y * radial
        if self._tangential:
            xy2 = 2.0 * x * y
            xd += k[2] * xy2 + k[3] * (r2 + 2.0 * x * x)
            yd += k[2] * (r2 + 2.0 * y * y) + k[3] * xy2
        if self._prism:
            xd += r2 * (k[8] + k[9] * r2)
            yd += r2 * (k[10] + k[11] * r2)
        return xd, yd, r2

    def _distort_jacobian(self, x, y):
        """Distorted (xd, yd) and the 2x2 Jacobian d(xd, yd)/d(x, y) entries."""
        k = self._k
        r2 = x * x + y * y
        num = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]))
        dnum = k[0] + r2 * (2.0 * k[1] + 3.0 * k[4] * r2)
        if self._rational:
            den = 1.0 + r2 * (k[5] + r2 * (k[6] + r2 * k[7]))
            dden = k[5] + r2 * (2.0 * k[6] + 3.0 * k[7] * r2)
            radial = num / den
            g = (dnum * den - num * dden) / (den * den)
        else:
            radial, g = num, dnum
        g2 = 2.0 * g
        xd, yd = x * radial, y * radial
        j11 = radial + g2 * x * x
        j22 = radial + g2 * y * y
        j12 = g2 * x * y
        j21 = j12.copy()
        if self._tangential:
            p1, p2 = k[2], k[3]
            xy2 = 2.0 * x * y
            xd += p1 * xy2 + p2 * (r2 + 2.0 * x * x)
            yd += p1 * (r2 + 2.0 * y * y) + p2 * xy2
            j11 += 2.0 * p1 * y + 6.0 * p2 * x
            j22 += 6.0 * p1 * y + 2.0 * p2 * x
            cross = 2.0 * p1 * x + 2.0 * p2 * y
            j12 += cross
            j21 += cross
        if self._prism:
            s1, s2, s3, s4 = k[8:12]
            xd += r2 * (s1 + s2 * r2)
            yd += r2 * (s3 + s4 * r2)
            a, b = 2.0 * (s1 + 2.0 * s2 * r2), 2.0 * (s3 + 2.0 * s4 * r2)
            j11 += a * x
            j12 += a * y
            j21 += b * x
            j22 += b * y
        return xd, yd, j11, j12, j21, j22

    def _undistort(self, xd: np.ndarray, yd: np.ndarray):
        """Newton inversion of :meth:`_distort`; NaN where it does not converge."""
        fx, fy = self.K[0, 0], self.K[1, 1]
        x, y = xd.copy(), yd.copy()
        if not (self._tangential or self._rational or self._prism):
            # Radial-only start: one fixed-point step, good to ~1e-3 even in fisheye corners.
            r2 = x * x + y * y
            radial = 1.0 + r2 * (self._k[0] + r2 * (self._k[1] + r2 * self._k[4]))
            with np.errstate(all="ignore"):
                ok = radial > 0.1
                x = np.where(ok, xd / radial, xd)
                y = np.where(ok, yd / radial, yd)
        if x.size == 0:
            return x, y
        with np.errstate(all="ignore"):  # diverging points overflow; they end up NaN below
            for _ in range(_NEWTON_MAX_ITER):
                dxd, dyd, j11, j12, j21, j22 = self._distort_jacobian(x, y)
                ex, ey = dxd - xd, dyd - yd
                err = np.maximum(np.abs(ex) * fx, np.abs(ey) * fy)
                if not (np.fmax.reduce(err) > _NEWTON_TOL_PX):  # NaN-safe: all-NaN also stops
                    break
                det = j11 * j22 - j12 * j21
                x -= (j22 * ex - j12 * ey) / det
                y -= (j11 * ey - j21 * ex) / det
            else:
                dxd, dyd, *_ = self._distort_jacobian(x, y)
                err = np.maximum(np.abs(dxd - xd) * fx, np.abs(dyd - yd) * fy)
            bad = ~(err <= _VALID_TOL_PX) | (x * x + y * y > self._r2_max)
        if bad.any():
            x[bad] = np.nan
            y[bad] = np.nan
        return x, y

    # ---------------------------------------------------------------- core (flat arrays)

    def _project_cam(self, X, Y, Z):
        """Camera-frame points (flat arrays) -> pixels u, v (NaN if unprojectable), in_front."""
        in_front = Z > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            iz = 1.0 / Z
            x = X * iz
            y = Y * iz
            xd, yd, r2 = self._distort(x, y)
        u = xd * self.K[0, 0]
        u += self.K[0, 2]
        v = yd * self.K[1, 1]
        v += self.K[1, 2]
        bad = ~in_front
        if self._r2_max != float("inf"):
            bad |= ~(r2 <= self._r2_max)
        if bad.any():
            u[bad] = np.nan
            v[bad] = np.nan
        return u, v, in_front

    def _pixel_to_normalized(self, u, v):
        u, v = np.broadcast_arrays(_as_float(u), _as_float(v))
        shape = u.shape
        xd = (u.reshape(-1) - self.K[0, 2]) / self.K[0, 0]
        yd = (v.reshape(-1) - self.K[1, 2]) / self.K[1, 1]
        out_x, out_y = np.empty_like(xd), np.empty_like(yd)
        for s in range(0, xd.size, _CHUNK):
            sl = slice(s, s + _CHUNK)
            out_x[sl], out_y[sl] = self._undistort(xd[sl], yd[sl])
        return out_x, out_y, shape

    def _rotate_to_cam(self, a, b, c, M, offset):
        """(X, Y, Z) = M @ (a, b, c) + offset on flat arrays, component-wise (no (N,3) copy)."""
        X = M[0, 0] * a + M[0, 1] * b + M[0, 2] * c
        Y = M[1, 0] * a + M[1, 1] * b + M[1, 2] * c
        Z = M[2, 0] * a + M[2, 1] * b + M[2, 2] * c
        if offset is not None:
            X += offset[0]
            Y += offset[1]
            Z += offset[2]
        return X, Y, Z

    def _project_chunked(self, to_cam, n: int, shape):
        u, v = np.empty(n), np.empty(n)
        front = np.empty(n, dtype=bool)
        for s in range(0, n, _CHUNK):
            sl = slice(s, s + _CHUNK)
            u[sl], v[sl], front[sl] = self._project_cam(*to_cam(sl))
        return u.reshape(shape), v.reshape(shape), front.reshape(shape)

    # ---------------------------------------------------------------- public mapping API

    def pixel_to_ray(self, u, v) -> np.ndarray:
        """Pixels -> unit rays in the camera frame, shape ``broadcast_shape + (3,)`` (NaN if the
        pixel is outside the invertible domain of the distortion model)."""
        x, y, shape = self._pixel_to_normalized(u, v)
        inv = 1.0 / np.sqrt(x * x + y * y + 1.0)
        return np.stack([x * inv, y * inv, inv], axis=-1).reshape(*shape, 3)

    def ray_to_pixel(self, rays_cam) -> np.ndarray:
        """Camera-frame rays or points (..., 3) -> pixels (..., 2); NaN behind the camera.

        Same numbers as ``cv2.projectPoints`` with rvec = tvec = 0 for points in front (which
        instead mirrors points behind the camera into the image) and inside the monotonic range
        of the distortion (always, for the default site's cameras).
        """
        p = _as_float(rays_cam)
        flat = p.reshape(-1, 3)
        u, v, _ = self._project_chunked(
            lambda sl: (flat[sl, 0], flat[sl, 1], flat[sl, 2]), flat.shape[0], p.shape[:-1]
        )
        return np.stack([u, v], axis=-1)

    def pixel_to_enu_ray(self, u, v) -> np.ndarray:
        """Pixels -> unit viewing directions in ENU, shape ``broadcast_shape + (3,)``."""
        return self.pixel_to_ray(u, v) @ self.R

    def pixel_to_azel(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Pixels -> (azimuth deg in [0, 360), elevation deg) of the viewing direction."""
        x, y, shape = self._pixel_to_normalized(u, v)
        R = self.R  # world direction = R.T @ (x, y, 1); the length does not matter for angles
        e = R[0, 0] * x + R[1, 0] * y + R[2, 0]
        n = R[0, 1] * x + R[1, 1] * y + R[2, 1]
        up = R[0, 2] * x + R[1, 2] * y + R[2, 2]
        az = np.degrees(np.arctan2(e, n)) % 360.0
        az = np.where(az >= 360.0, az - 360.0, az)
        el = np.degrees(np.arctan2(up, np.hypot(e, n)))
        return az.reshape(shape), el.reshape(shape)

    def azel_to_pixel(self, az_deg, el_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Directions (az, el in degrees) -> (u, v, in_front); u, v NaN where not in front."""
        az, el = np.broadcast_arrays(np.radians(_as_float(az_deg)), np.radians(_as_float(el_deg)))
        shape = az.shape
        az, el = az.reshape(-1), el.reshape(-1)

        def to_cam(sl):
            ce = np.cos(el[sl])
            return self._rotate_to_cam(
                np.sin(az[sl]) * ce, np.cos(az[sl]) * ce, np.sin(el[sl]), self.R, None
            )

        return self._project_chunked(to_cam, az.size, shape)

    def enu_to_pixel(self, points_enu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ENU points (..., 3) metres -> (u, v, in_front); uses the camera centre (t)."""
        p = _as_float(points_enu)
        flat = p.reshape(-1, 3)
        return self._project_chunked(
            lambda sl: self._rotate_to_cam(flat[sl, 0], flat[sl, 1], flat[sl, 2], self.R, self.t),
            flat.shape[0],
            p.shape[:-1],
        )

    @cached_property
    def _ecef_to_cam(self) -> np.ndarray:
        if self.frame is None:
            raise ValueError("camera has no site frame: build it with from_config or frame=...")
        return self.R @ self.frame.ecef_to_enu

    def geodetic_to_pixel(self, lat_deg, lon_deg, h_m) -> tuple[np.ndarray, ...]:
        """WGS 84 (lat, lon deg, ellipsoidal height m) -> (u, v, in_front), e.g. ADS-B fixes."""
        M = self._ecef_to_cam
        shape = np.broadcast_shapes(np.shape(lat_deg), np.shape(lon_deg), np.shape(h_m))
        x, y, z = geodetic_to_ecef_xyz(lat_deg, lon_deg, h_m)
        o = self.frame.origin_ecef
        x -= o[0]
        y -= o[1]
        z -= o[2]
        return self._project_chunked(
            lambda sl: self._rotate_to_cam(x[sl], y[sl], z[sl], M, self.t), x.size, shape
        )

    def in_fov(self, u, v) -> np.ndarray:
        """Pixel inside the image (``-0.5 <= u < W - 0.5``, same for v). Projections of points
        behind the camera are NaN, so they are never in the field of view."""
        u, v = _as_float(u), _as_float(v)
        return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def above_treeline(self, u, v) -> np.ndarray:
        """True where the pixel is in the image and the mask (nearest pixel) is clear sky."""
        u, v = np.broadcast_arrays(_as_float(u), _as_float(v))
        inside = self.in_fov(u, v)
        out = np.zeros(u.shape, dtype=bool)
        col = np.floor(u[inside] + 0.5).astype(np.intp)
        row = np.floor(v[inside] + 0.5).astype(np.intp)
        out[inside] = ~self.mask[row, col]
        return out

    def measured_fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) angular extent through the model, edge to edge along the
        image centre row and column; compare with the nominal FOV of the paper."""
        cu, cv = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        ends = self.pixel_to_ray(
            [-0.5, self.width - 0.5, cu, cu], [cv, cv, -0.5, self.height - 0.5]
        )
        h = np.degrees(np.arccos(np.clip(ends[0] @ ends[1], -1.0, 1.0)))
        v = np.degrees(np.arccos(np.clip(ends[2] @ ends[3], -1.0, 1.0)))
        return float(h), float(v)


def moved_mask(source: CameraModel, target: CameraModel) -> np.ndarray:
    """``source``'s treeline mask as ``target`` sees it (another rotation, K or distortion of
    the same camera): each pixel of ``target`` takes the mask value of the pixel of ``source``
    that sees the same direction (nearest; edge replicated outside ``source``'s image)."""
    v, u = np.mgrid[0 : target.height, 0 : target.width].astype(float)
    rays = target.pixel_to_enu_ray(u, v)  # (H, W, 3) unit ENU directions
    uv = source.ray_to_pixel(rays @ source.R.T)  # directions: the translation does not matter
    mx = np.nan_to_num(uv[..., 0], nan=-1e4).astype(np.float32)
    my = np.nan_to_num(uv[..., 1], nan=1e4).astype(np.float32)
    src = source.mask.astype(np.uint8) * 255
    moved = cv2.remap(src, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    return moved > 127


def site_cameras(site) -> dict[int, CameraModel]:
    """All cameras of a :class:`~dalek_assets.site.SiteConfig`, keyed by camera id."""
    return {cam.id: CameraModel.from_config(cam, site) for cam in site.cameras}
