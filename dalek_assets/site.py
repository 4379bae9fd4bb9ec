"""Site configuration: where the Dalek stands and how each of its eight cameras is mounted.

The shipped default (``resources/site.toml``) describes the array of the commissioning paper,
section "The Dalek Infrared Camera Array": seven hemispherical FLIR Boson 640 cameras at 30 deg
elevation with a 50 x 40 deg field of view and one zenith camera with 95 x 72 deg. A deployment
points ``DALEK_SITE`` (or ``--site``) at its own file; every value is validated on load and a bad
one raises :class:`SiteConfigError` naming the offending field.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np

DEFAULT_SITE_FILE = Path(str(resources.files("dalek_assets") / "resources" / "site.toml"))
SITE_ENV_VAR = "DALEK_SITE"


class SiteConfigError(ValueError):
    """A site configuration file that cannot describe a real site."""


@dataclass(frozen=True)
class CameraConfig:
    """One camera's nominal mounting and intrinsic calibration (paper, "Calibration")."""

    id: int
    azimuth_deg: float
    elevation_deg: float
    roll_deg: float
    width: int
    height: int
    fov_deg: tuple[float, float]
    K: np.ndarray
    distortion: np.ndarray
    mask_path: Path

    def __hash__(self) -> int:
        return hash(self.id)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, CameraConfig)
            and self.id == other.id
            and self.azimuth_deg == other.azimuth_deg
            and self.elevation_deg == other.elevation_deg
            and self.roll_deg == other.roll_deg
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.distortion, other.distortion)
        )


@dataclass(frozen=True)
class ArchiveConfig:
    """How segment files are laid out in the raw video archive."""

    pattern: str
    segment_seconds: int
    fps: float


@dataclass(frozen=True)
class SiteConfig:
    """The resolved site: position, timezone, archive layout, sunshade schedule and cameras."""

    name: str
    latitude_deg: float
    longitude_deg: float
    height_m: float
    timezone: str
    archive: ArchiveConfig
    sunshade_schedule_path: Path
    cameras: tuple[CameraConfig, ...]
    source: Path

    @property
    def tz(self) -> ZoneInfo:
        return ZoneInfo(self.timezone)

    @property
    def camera_ids(self) -> list[int]:
        return [c.id for c in self.cameras]

    def camera(self, camera_id: int) -> CameraConfig:
        for cam in self.cameras:
            if cam.id == int(camera_id):
                return cam
        raise KeyError(f"camera {camera_id} is not in site {self.source} (has {self.camera_ids})")

    def __hash__(self) -> int:
        return hash(self.source)


def _get(table: dict, key: str, where: str, kind: type | tuple[type, ...]):
    if key not in table:
        raise SiteConfigError(f"{where}: missing required field '{key}'")
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        raise SiteConfigError(f"{where}.{key}: expected {name}, got {value!r}")
    return value


def _in_range(value: float, lo: float, hi: float, where: str) -> float:
    if not (lo <= value <= hi):
        raise SiteConfigError(f"{where}: {value} is outside [{lo}, {hi}]")
    return value


def _camera(table: dict, index: int, base: Path) -> CameraConfig:
    where = f"cameras[{index}]"
    cam_id = _get(table, "id", where, int)
    where = f"cameras[id={cam_id}]"
    az = _in_range(_get(table, "azimuth_deg", where, float), 0.0, 360.0, f"{where}.azimuth_deg")
    el = _in_range(
        _get(table, "elevation_deg", where, float), -90.0, 90.0, f"{where}.elevation_deg"
    )
    roll = _in_range(_get(table, "roll_deg", where, float), -180.0, 180.0, f"{where}.roll_deg")
    width = _get(table, "width", where, int)
    height = _get(table, "height", where, int)
    if width <= 0 or height <= 0:
        raise SiteConfigError(f"{where}: resolution {width}x{height} must be positive")
    fov = _get(table, "fov_deg", where, list)
    if len(fov) != 2 or not all(0 < float(f) < 180 for f in fov):
        raise SiteConfigError(
            f"{where}.fov_deg: expected [horizontal, vertical] in (0, 180), got {fov}"
        )
    try:
        K = np.asarray(_get(table, "K", where, list), dtype=float)
    except (TypeError, ValueError) as exc:
        raise SiteConfigError(f"{where}.K: not a numeric 3x3 matrix ({exc})") from exc
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise SiteConfigError(
            f"{where}.K: expected [[fx,0,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0, got {K.tolist()}"
        )
    dist = np.asarray(_get(table, "distortion", where, list), dtype=float)
    if dist.ndim != 1 or dist.size not in (4, 5, 8, 12, 14):
        raise SiteConfigError(
            f"{where}.distortion: OpenCV takes 4, 5, 8, 12 or 14 coefficients, got {dist.size}"
        )
    mask = base / _get(table, "mask", where, str)
    if not mask.is_file():
        raise SiteConfigError(f"{where}.mask: file {mask} does not exist")
    return CameraConfig(
        id=cam_id,
        azimuth_deg=az,
        elevation_deg=el,
        roll_deg=roll,
        width=width,
        height=height,
        fov_deg=(float(fov[0]), float(fov[1])),
        K=K,
        distortion=dist,
        mask_path=mask,
    )


def parse_site(data: dict, source: Path) -> SiteConfig:
    """Validate a parsed site document; relative paths resolve against ``source``'s folder."""
    base = source.parent
    site = data.get("site")
    if not isinstance(site, dict):
        raise SiteConfigError(f"{source}: missing [site] table")
    lat = _in_range(_get(site, "latitude_deg", "site", float), -90, 90, "site.latitude_deg")
    lon = _in_range(_get(site, "longitude_deg", "site", float), -180, 180, "site.longitude_deg")
    h = _in_range(_get(site, "height_m", "site", float), -500, 9000, "site.height_m")
    tz = _get(site, "timezone", "site", str)
    try:
        ZoneInfo(tz)
    except (ZoneInfoNotFoundError, ValueError) as exc:
        raise SiteConfigError(f"site.timezone: unknown IANA timezone {tz!r}") from exc

    arch = data.get("archive", {})
    archive = ArchiveConfig(
        pattern=_get(arch, "pattern", "archive", str),
        segment_seconds=_get(arch, "segment_seconds", "archive", int),
        fps=_get(arch, "fps", "archive", float),
    )
    for field in ("{camera}", "{start:"):
        if field not in archive.pattern:
            raise SiteConfigError(f"archive.pattern: must contain {field}...: {archive.pattern!r}")
    if archive.segment_seconds <= 0 or archive.fps <= 0:
        raise SiteConfigError("archive: segment_seconds and fps must be positive")

    shade = data.get("sunshade", {})
    schedule = base / _get(shade, "schedule", "sunshade", str)
    if not schedule.is_file():
        raise SiteConfigError(f"sunshade.schedule: file {schedule} does not exist")

    cams_raw = data.get("cameras")
    if not isinstance(cams_raw, list) or not cams_raw:
        raise SiteConfigError(f"{source}: needs at least one [[cameras]] entry")
    cameras = tuple(_camera(c, i, base) for i, c in enumerate(cams_raw))
    ids = [c.id for c in cameras]
    if len(set(ids)) != len(ids):
        raise SiteConfigError(f"cameras: duplicate camera ids in {ids}")
    return SiteConfig(
        name=str(site.get("name", source.stem)),
        latitude_deg=lat,
        longitude_deg=lon,
        height_m=h,
        timezone=tz,
        archive=archive,
        sunshade_schedule_path=schedule,
        cameras=cameras,
        source=source,
    )


@lru_cache(maxsize=8)
def _load(path: Path) -> SiteConfig:
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SiteConfigError(f"site file {path} does not exist") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SiteConfigError(f"{path}: not valid TOML ({exc})") from exc
    return parse_site(data, path)


def load_site(path: str | os.PathLike | None = None) -> SiteConfig:
    """Load and validate a site file: ``path``, else ``$DALEK_SITE``, else the packaged default."""
    chosen = path or os.environ.get(SITE_ENV_VAR) or DEFAULT_SITE_FILE
    return _load(Path(chosen).resolve())
