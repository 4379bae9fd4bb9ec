"""What else the Dalek sees besides airplanes: seeded birds, flocks, clouds, leaves and the Moon.

Paper, "Environment Effects on Spatial Distribution of Detection Counts per Camera": besides the
ADS-B traffic (airplanes, and helicopters as class ``rotorcraft``, both from
:mod:`~dalek_assets.synthetic.traffic`), the cameras record birds (with "preferential perches or
nests ... at the edges of the treeline"), blowing leaves, the edges of clouds, and "cameras 1
and 4 often capture the Moon at night". This module generates those objects as truth
trajectories in the site's local ENU frame (metres, origin at the camera centre), once for the
whole site; every camera then sees the part of the sky its (true) pointing covers.

Objects and their laws (rates in :class:`~dalek_assets.synthetic.presets.SceneParams`):

* **bird** (class 2): 0.3-1 m, 20-300 m away (log-uniform), low (elevation from a little below
  the tree tops up, exponentially fewer higher up; a quarter take off from a perch at the
  treeline), 6-16 m/s, erratic (heading and climb rate are Ornstein-Uhlenbeck processes, wing
  beats modulate the speed), alive 4-30 s. Rate follows the Sun: peak at dawn and dusk (Sun near
  the horizon), a third of it in daylight, 2 % at night.
* **flock** (class 3): 5-25 birds (each a class-2 track whose ``parent`` is the flock) around a
  smoothly turning centre; the flock itself is a truth box around its visible members, not drawn.
* **cloud** (class 4): 600-3000 m up, 300-1500 m wide (bigger and more numerous with the hour's
  ``cloud_cover``), drifting with the hour's wind at 4-15 m/s, alive 20-60 min and fading in and
  out over 2 min; warm (clouds are warmer than the clear sky in LWIR) but of low contrast.
* **leaf** (class 5): 5-15 cm, 8-40 m away just above the tree tops, alive 0.5-3 s, blown by the
  wind with turbulent jitter and falling; only in daylight, more the windier the hour (Open-Meteo
  ``wind_speed_10m`` when the weather table has it, else a seeded daily wind with an afternoon
  maximum). Warmer or cooler than the sky.
* **moon** (class 6): a direction, not a position: the low-precision lunar ephemeris of the
  Astronomical Almanac (~0.3 deg, topocentric parallax applied) for the real date. To keep the
  paper's statement "cameras 1 and 4 capture the Moon at night" true, the synthetic Moon is
  CONSTRAINED: it is rendered only while the Sun is below ``night_sun_elevation_deg`` (-6 deg,
  civil night) and only by the cameras in ``moon_cameras`` (default 1 and 4: at 42 deg N the Moon
  rises in camera 4's azimuths and sets in camera 1's for positive declinations). Where the real
  Moon would stand in another camera's field of view (e.g. high in the south, or rising in the
  south-east at negative declination) it is simply not drawn there. Its contrast scales with the
  illuminated fraction.

Reproducibility: each class is generated per UTC hour from
``np.random.default_rng([seed, stream, class_id, hour])`` (hour = Unix seconds // 3600), so an
hour's objects never depend on which segments, cameras or days are simulated. Trajectory ids are
``class_id * 10**12 + hour * 10**5 + k`` (the Moon: per local night), unique across the archive.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.mot import CLASS_IDS
from dalek_assets.site import SiteConfig
from dalek_assets.synthetic.presets import SceneParams

__all__ = [
    "CLASS_IDS",
    "FlockTrack",
    "MoonTrack",
    "SampledTrack",
    "SkyScene",
    "Track",
    "WeatherTable",
    "moon_azel",
    "moon_illuminated_fraction",
    "sun_azel",
    "treeline_elevation",
]

_SCENE, _WIND, _WIND_DIR = 41, 42, 43  # random streams
_MOON_DISTANCE_M = 3.844e8
_MOON_DIAMETER_DEG = 0.52
_TID_CLASS = 10**12
_TID_HOUR = 10**5
_FLOCK_MEMBER_BASE = 50_000  # k of flock members: base + 100 * flock + member
_DEFAULT_TREELINE_DEG = 12.0
_CACHE_ENTRIES = 512  # (class, hour) lists kept; older than two days are dropped beyond it


def trajectory_id(cls: str, block: int, k: int) -> int:
    """Archive-unique id of a world object: class, generation block (hour / night / day), k."""
    return CLASS_IDS[cls] * _TID_CLASS + int(block) * _TID_HOUR + int(k)


# ------------------------------------------------------------------------------- astronomy


def _days_j2000(t_unix) -> np.ndarray:
    return np.asarray(t_unix, dtype=float) / 86400.0 + 2440587.5 - 2451545.0


def _sind(x):
    return np.sin(np.radians(x))


def _cosd(x):
    return np.cos(np.radians(x))


def _equatorial_to_azel(ra_deg, dec_deg, d, lat_deg, lon_deg):
    gmst = 280.46061837 + 360.98564736629 * d
    ha = np.radians(gmst + lon_deg - ra_deg)
    dec, lat = np.radians(dec_deg), np.radians(lat_deg)
    sin_el = np.sin(lat) * np.sin(dec) + np.cos(lat) * np.cos(dec) * np.cos(ha)
    el = np.degrees(np.arcsin(np.clip(sin_el, -1.0, 1.0)))
    az = np.degrees(
        np.arctan2(
            -np.sin(ha) * np.cos(dec),
            np.cos(lat) * np.sin(dec) - np.sin(lat) * np.cos(dec) * np.cos(ha),
        )
    )
    return az % 360.0, el


def _sun_ecliptic(d):
    g = 357.528 + 0.9856003 * d
    lam = 280.460 + 0.9856474 * d + 1.915 * _sind(g) + 0.020 * _sind(2 * g)
    return lam, 23.439 - 4e-7 * d


def _ecliptic_to_equatorial(lam, beta, eps):
    x = _cosd(beta) * _cosd(lam)
    y = _cosd(beta) * _sind(lam)
    z = _sind(beta)
    ye = y * _cosd(eps) - z * _sind(eps)
    ze = y * _sind(eps) + z * _cosd(eps)
    return np.degrees(np.arctan2(ye, x)), np.degrees(np.arcsin(np.clip(ze, -1, 1)))


def sun_azel(t_unix, lat_deg: float, lon_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Sun (azimuth, elevation) in degrees at Unix times (low precision, ~0.01 deg)."""
    d = _days_j2000(t_unix)
    lam, eps = _sun_ecliptic(d)
    ra, dec = _ecliptic_to_equatorial(lam, 0.0, eps)
    return _equatorial_to_azel(ra, dec, d, lat_deg, lon_deg)


def _moon_ecliptic(d):
    T = d / 36525.0
    lam = (
        218.32
        + 481267.881 * T
        + 6.29 * _sind(135.0 + 477198.87 * T)
        - 1.27 * _sind(259.3 - 413335.36 * T)
        + 0.66 * _sind(235.7 + 890534.22 * T)
        + 0.21 * _sind(269.9 + 954397.74 * T)
        - 0.19 * _sind(357.5 + 35999.05 * T)
        - 0.11 * _sind(186.5 + 966404.03 * T)
    )
    beta = (
        5.13 * _sind(93.3 + 483202.02 * T)
        + 0.28 * _sind(228.2 + 960400.89 * T)
        - 0.28 * _sind(318.3 + 6003.15 * T)
        - 0.17 * _sind(217.6 - 407332.21 * T)
    )
    parallax = (
        0.9508
        + 0.0518 * _cosd(135.0 + 477198.87 * T)
        + 0.0095 * _cosd(259.3 - 413335.36 * T)
        + 0.0078 * _cosd(235.7 + 890534.22 * T)
        + 0.0028 * _cosd(269.9 + 954397.74 * T)
    )
    return lam, beta, parallax


def moon_azel(t_unix, lat_deg: float, lon_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Topocentric Moon (azimuth, elevation) in degrees (Astronomical Almanac low precision)."""
    d = _days_j2000(t_unix)
    lam, beta, parallax = _moon_ecliptic(d)
    ra, dec = _ecliptic_to_equatorial(lam, beta, 23.439 - 4e-7 * d)
    az, el = _equatorial_to_azel(ra, dec, d, lat_deg, lon_deg)
    return az, el - parallax * _cosd(el)


def moon_illuminated_fraction(t_unix) -> np.ndarray:
    """Illuminated fraction of the lunar disc, (1 - cos elongation) / 2."""
    d = _days_j2000(t_unix)
    lam_m, beta, _ = _moon_ecliptic(d)
    lam_s, _ = _sun_ecliptic(d)
    cos_elong = _cosd(beta) * _cosd(lam_m - lam_s)
    return (1.0 - cos_elong) / 2.0


# ------------------------------------------------------------------------------- tracks


@dataclass(frozen=True, eq=False)
class Track:
    """A truth object: class, life [t0, t1] (Unix s), size (m) and contrast (DN at factor 1).

    ``kind`` tells the renderer how to draw it: ``point`` (a blob of the apparent size),
    ``cloud`` (a sprite), ``group`` (a flock: truth box only). ``positions(t)`` gives ENU metres
    (NaN outside the life).
    """

    trajectory_id: int
    cls: str
    t0: float
    t1: float
    size_m: float
    amplitude: float
    kind: str = "point"
    parent: int | None = None

    @property
    def class_id(self) -> int:
        return CLASS_IDS[self.cls]

    def overlaps(self, t0: float, t1: float) -> bool:
        return self.t0 <= t1 and self.t1 >= t0

    def positions(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def apparent_px(self, model: CameraModel, enu: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Apparent size in pixels: size_m over range, times the focal length."""
        rng = np.linalg.norm(enu, axis=-1)
        return self.size_m / rng * _focal(model)

    def amplitude_at(self, t: np.ndarray) -> np.ndarray:
        return np.full(np.shape(t), self.amplitude)


def _focal(model: CameraModel) -> float:
    return float(math.sqrt(model.K[0, 0] * model.K[1, 1]))


@dataclass(frozen=True, eq=False)
class SampledTrack(Track):
    """A track given by ENU samples (linear interpolation between them)."""

    times: np.ndarray = field(default=None, repr=False)
    enu: np.ndarray = field(default=None, repr=False)
    fade_s: float = 0.0
    sprite: int = -1
    aspect: float = 1.0

    def positions(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.empty(t.shape + (3,))
        for i in range(3):
            out[..., i] = np.interp(t, self.times, self.enu[:, i])
        out[(t < self.t0) | (t > self.t1)] = np.nan
        return out

    def amplitude_at(self, t: np.ndarray) -> np.ndarray:
        a = np.full(np.shape(t), self.amplitude)
        if self.fade_s > 0:
            edge = np.minimum(np.asarray(t) - self.t0, self.t1 - np.asarray(t)) / self.fade_s
            a *= np.clip(edge, 0.0, 1.0)
        return a


@dataclass(frozen=True, eq=False)
class FlockTrack(Track):
    """A flock: its truth box encloses the boxes of its visible members (drawn on their own)."""

    members: tuple[SampledTrack, ...] = ()

    def positions(self, t: np.ndarray) -> np.ndarray:
        stack = np.stack([m.positions(t) for m in self.members])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN outside the life
            return np.nanmean(stack, axis=0)


@dataclass(frozen=True, eq=False)
class MoonTrack(Track):
    """The Moon as a direction (drawn at its distance), only at night (see module docstring)."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    night_sun_el_deg: float = -6.0

    def positions(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        az, el = moon_azel(t, self.lat_deg, self.lon_deg)
        _, sun_el = sun_azel(t, self.lat_deg, self.lon_deg)
        a, e = np.radians(az), np.radians(el)
        out = _MOON_DISTANCE_M * np.stack(
            [np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)], axis=-1
        )
        out[(sun_el >= self.night_sun_el_deg) | (el <= 0) | (t < self.t0) | (t > self.t1)] = np.nan
        return out

    def apparent_px(self, model, enu, t):
        diameter = 2.0 * math.tan(math.radians(_MOON_DIAMETER_DEG / 2)) * _focal(model)
        return np.full(np.shape(t), diameter)

    def amplitude_at(self, t):
        return self.amplitude * (0.25 + 0.75 * moon_illuminated_fraction(t))


# ------------------------------------------------------------------------------- weather


class WeatherTable:
    """Hourly weather (Open-Meteo names, ``time`` in UTC) looked up at any Unix time: the value
    of the hour the instant falls in. Missing table or column: mild, clear defaults."""

    DEFAULTS = {
        "relative_humidity_2m": 60.0,
        "precipitation": 0.0,
        "visibility": 24_000.0,
        "cloud_cover": 30.0,
        "temperature_2m": 10.0,
    }

    def __init__(self, df: pd.DataFrame | None = None) -> None:
        self.df = df
        if df is None or len(df) == 0:
            self._t = None
            return
        t = pd.to_datetime(df["time"], utc=True)
        secs = (t - pd.Timestamp(0, tz="UTC")).dt.total_seconds().to_numpy()
        order = np.argsort(secs, kind="stable")
        self._t = secs[order]
        self._cols = {c: df[c].to_numpy(dtype=float)[order] for c in df.columns if c != "time"}

    def has(self, column: str) -> bool:
        return self._t is not None and column in self._cols

    def at(self, column: str, t_unix) -> np.ndarray:
        t = np.asarray(t_unix, dtype=float)
        if not self.has(column):
            return np.full(t.shape, self.DEFAULTS.get(column, np.nan))
        i = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, self._t.size - 1)
        return self._cols[column][i]


# ------------------------------------------------------------------------------- treeline


@lru_cache(maxsize=8)
def _treeline_table(site: SiteConfig) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, tree-top elevation) samples from the site's nominal masks (el < 80 cameras)."""
    az_all, el_all = [], []
    for cfg in site.cameras:
        if cfg.elevation_deg >= 80:
            continue
        model = CameraModel.from_config(cfg, site)
        try:
            mask = model.mask
        except (OSError, ValueError):
            continue
        cols = np.flatnonzero(mask.any(axis=0))
        if cols.size == 0:
            continue
        top = np.argmax(mask[:, cols], axis=0)  # first masked row from the top
        az, el = model.pixel_to_azel(cols.astype(float), top.astype(float) - 0.5)
        ok = np.isfinite(az) & np.isfinite(el)
        az_all.append(az[ok])
        el_all.append(el[ok])
    if not az_all:
        return np.array([0.0, 360.0]), np.full(2, _DEFAULT_TREELINE_DEG)
    az, el = np.concatenate(az_all), np.concatenate(el_all)
    bins = np.floor(az * 4).astype(int)  # 0.25 deg bins; overlapping cameras: the highest top
    out = pd.Series(el).groupby(bins).max()
    a = (out.index.to_numpy() + 0.5) / 4.0
    return a, out.to_numpy()


def treeline_elevation(site: SiteConfig, az_deg) -> np.ndarray:
    """Tree-top elevation (deg) at azimuths, read off the site's treeline masks (periodic)."""
    a, e = _treeline_table(site)
    return np.interp(np.asarray(az_deg, dtype=float) % 360.0, a, e, period=360.0)


# ------------------------------------------------------------------------------- generators


def _ou(rng: np.random.Generator, n: int, dt: float, tau: float, sigma: float) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck samples (n,) with correlation time tau and std sigma."""
    a = math.exp(-dt / tau)
    x = lfilter([sigma * math.sqrt(1 - a * a)], [1.0, -a], rng.standard_normal(n))
    return x + (a ** np.arange(1, n + 1)) * rng.normal(0.0, sigma)


def _unit(az_deg, el_deg) -> np.ndarray:
    a, e = np.radians(az_deg), np.radians(el_deg)
    return np.stack([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)], axis=-1)


def bird_activity(sun_el_deg) -> np.ndarray:
    """Relative bird activity vs Sun elevation: peak at dawn/dusk, a third by day, 2 % at night."""
    el = np.asarray(sun_el_deg, dtype=float)
    day = 1.0 / (1.0 + np.exp(-el / 3.0))
    return 0.02 + 0.3 * day + 0.7 * np.exp(-(((el - 2.0) / 6.0) ** 2))


def _erratic_path(
    rng, start: np.ndarray, n: int, dt: float, speed: float, tau: float, turn_sigma: float,
    climb_sigma: float, flap: bool,
) -> np.ndarray:
    heading = rng.uniform(0, 2 * np.pi) + np.cumsum(_ou(rng, n, dt, tau, turn_sigma)) * dt
    sp = speed * np.ones(n)
    if flap:
        sp *= 1.0 + 0.15 * np.sin(2 * np.pi * rng.uniform(2, 5) * np.arange(n) * dt)
    vz = rng.uniform(-0.5, 1.5) + _ou(rng, n, dt, 1.0, climb_sigma)
    v = np.stack([sp * np.sin(heading), sp * np.cos(heading), vz], axis=-1)
    p = start + np.vstack([np.zeros((1, 3)), np.cumsum(v[:-1] * dt, axis=0)])
    p[:, 2] = np.maximum(p[:, 2], 1.0)
    return p


class SkyScene:
    """All non-aircraft objects of a site for a seed, generated lazily per UTC hour (cached).

    ``objects(t0, t1, camera)`` returns the tracks alive during [t0, t1] that ``camera`` may see
    (flocks come with their members right after them; the Moon only for ``moon_cameras``).
    """

    _LOOKBACK_H = 2  # clouds live up to an hour: look this many hours back

    def __init__(
        self,
        site: SiteConfig,
        seed: int,
        params: SceneParams | None = None,
        weather: WeatherTable | pd.DataFrame | None = None,
    ) -> None:
        self.site = site
        self.seed = int(seed)
        self.params = params or SceneParams()
        self.weather = weather if isinstance(weather, WeatherTable) else WeatherTable(weather)
        self._cache: dict[tuple[str, int], list[Track]] = {}

    # -- environment
    def sun_elevation(self, t) -> np.ndarray:
        return sun_azel(t, self.site.latitude_deg, self.site.longitude_deg)[1]

    def wind_speed(self, hour: int) -> float:
        """10 m wind (m/s) of a UTC hour: the weather table's, else a seeded daily model."""
        t = hour * 3600.0 + 1800.0
        if self.weather.has("wind_speed_10m"):
            return float(self.weather.at("wind_speed_10m", t)) / 3.6  # Open-Meteo gives km/h
        day = int(t // 86400)
        rng = np.random.default_rng([self.seed, _WIND, day])
        mean = rng.uniform(1.0, 7.0)
        local_h = (t / 3600.0 + self.site.longitude_deg / 15.0) % 24.0
        diurnal = 1.0 + 0.5 * math.cos(2 * math.pi * (local_h - 15.0) / 24.0)
        gust = np.random.default_rng([self.seed, _WIND, day, hour]).lognormal(0.0, 0.3)
        return float(mean * diurnal * gust)

    def wind_direction(self, hour: int) -> float:
        """Direction (deg, towards which the wind blows) of a UTC hour; veers slowly."""
        day = hour // 24
        base = np.random.default_rng([self.seed, _WIND_DIR, day]).uniform(0, 360)
        nxt = np.random.default_rng([self.seed, _WIND_DIR, day + 1]).uniform(0, 360)
        f = (hour % 24) / 24.0
        d = ((nxt - base + 180) % 360) - 180
        return float((base + f * d) % 360)

    # -- per-hour generation
    def _rng(self, cls: str, hour: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, _SCENE, CLASS_IDS[cls], int(hour)])

    def _hour(self, cls: str, hour: int) -> list[Track]:
        key = (cls, hour)
        if key not in self._cache:
            if len(self._cache) >= _CACHE_ENTRIES:  # simulations run forward in time
                newest = max(h for _, h in self._cache)
                self._cache = {k: v for k, v in self._cache.items() if k[1] > newest - 48}
            self._cache[key] = getattr(self, f"_gen_{cls}")(hour)
        return self._cache[key]

    def _gen_bird(self, hour: int) -> list[Track]:
        p = self.params
        rng = self._rng("bird", hour)
        act = float(bird_activity(self.sun_elevation(hour * 3600.0 + 1800.0)))
        n = rng.poisson(p.birds_per_hour * act)
        out: list[Track] = []
        dt = 0.1
        for k in range(n):
            t0 = hour * 3600.0 + rng.uniform(0, 3600)
            life = rng.uniform(4.0, 30.0)
            m = int(math.ceil(life / dt)) + 1
            az = rng.uniform(0, 360)
            tree = float(treeline_elevation(self.site, az))
            el = tree - 0.5 if rng.random() < 0.25 else tree - 1.5 + rng.exponential(6.0)
            rng_m = math.exp(rng.uniform(math.log(20.0), math.log(300.0)))
            start = rng_m * _unit(az, min(el, 60.0))
            path = _erratic_path(
                rng, start, m, dt, rng.uniform(6, 16), 1.5, 0.8, 0.8, flap=True
            )
            out.append(
                SampledTrack(
                    trajectory_id=trajectory_id("bird", hour, k),
                    cls="bird",
                    t0=t0,
                    t1=t0 + (m - 1) * dt,
                    size_m=float(rng.uniform(0.3, 1.0)),
                    amplitude=float(rng.uniform(*p.bird_dn)),
                    times=t0 + dt * np.arange(m),
                    enu=path,
                )
            )
        return out

    def _gen_flock(self, hour: int) -> list[Track]:
        p = self.params
        rng = self._rng("flock", hour)
        act = float(bird_activity(self.sun_elevation(hour * 3600.0 + 1800.0)))
        n = min(rng.poisson(p.flocks_per_hour * act), 99)
        out: list[Track] = []
        dt = 0.1
        for k in range(n):
            t0 = hour * 3600.0 + rng.uniform(0, 3600)
            life = rng.uniform(8.0, 40.0)
            m = int(math.ceil(life / dt)) + 1
            az = rng.uniform(0, 360)
            el = float(treeline_elevation(self.site, az)) + rng.exponential(8.0)
            start = math.exp(rng.uniform(math.log(60.0), math.log(400.0))) * _unit(az, min(el, 60))
            centre = _erratic_path(
                rng, start, m, dt, rng.uniform(8, 14), 4.0, 0.25, 0.3, flap=False
            )
            spread = rng.uniform(2.0, 8.0)
            count = int(rng.integers(5, 26))
            tid = trajectory_id("flock", hour, k)
            members = []
            for j in range(count):
                offset = rng.normal(0, spread, 3) * [1.0, 1.0, 0.4]
                jitter = np.stack([_ou(rng, m, dt, 2.0, 0.5) for _ in range(3)], axis=-1)
                members.append(
                    SampledTrack(
                        trajectory_id=trajectory_id("bird", hour, _FLOCK_MEMBER_BASE + 100 * k + j),
                        cls="bird",
                        t0=t0,
                        t1=t0 + (m - 1) * dt,
                        size_m=float(rng.uniform(0.3, 0.6)),
                        amplitude=float(rng.uniform(*p.bird_dn)),
                        parent=tid,
                        times=t0 + dt * np.arange(m),
                        enu=centre + offset + jitter,
                    )
                )
            out.append(
                FlockTrack(
                    trajectory_id=tid,
                    cls="flock",
                    t0=t0,
                    t1=t0 + (m - 1) * dt,
                    size_m=float(2 * spread),
                    amplitude=0.0,
                    kind="group",
                    members=tuple(members),
                )
            )
        return out

    def _gen_cloud(self, hour: int) -> list[Track]:
        p = self.params
        rng = self._rng("cloud", hour)
        cc = float(self.weather.at("cloud_cover", hour * 3600.0 + 1800.0))
        cc = min(max(cc, 0.0), 100.0) / 100.0
        n = rng.poisson(p.clouds_per_hour * cc)
        direction = math.radians(self.wind_direction(hour))
        out: list[Track] = []
        dt = 10.0
        for k in range(n):
            t0 = hour * 3600.0 + rng.uniform(0, 3600)
            life = rng.uniform(20 * 60, 60 * 60)
            m = int(math.ceil(life / dt)) + 1
            r = 12_000.0 * math.sqrt(rng.random())
            phi = rng.uniform(0, 2 * np.pi)
            start = np.array([r * math.sin(phi), r * math.cos(phi), rng.uniform(600, 3000)])
            speed = rng.uniform(4, 15)
            vel = speed * np.array([math.sin(direction), math.cos(direction), 0.0])
            path = start + np.arange(m)[:, None] * dt * vel
            out.append(
                SampledTrack(
                    trajectory_id=trajectory_id("cloud", hour, k),
                    cls="cloud",
                    t0=t0,
                    t1=t0 + (m - 1) * dt,
                    size_m=float(rng.uniform(300, 1500) * (0.6 + 0.8 * cc)),
                    amplitude=float(rng.uniform(*p.cloud_dn)),
                    kind="cloud",
                    times=t0 + dt * np.arange(m),
                    enu=path,
                    fade_s=120.0,
                    sprite=int(rng.integers(0, 1 << 16)),
                    aspect=float(rng.uniform(1.3, 2.5)),
                )
            )
        return out

    def _gen_leaf(self, hour: int) -> list[Track]:
        p = self.params
        rng = self._rng("leaf", hour)
        mid = hour * 3600.0 + 1800.0
        daylight = float(np.clip(self.sun_elevation(mid) / 5.0, 0.0, 1.0))
        windy = min(max((self.wind_speed(hour) - 2.0) / 6.0, 0.0), 1.0)
        n = rng.poisson(p.leaves_per_hour * daylight * windy)
        direction = math.radians(self.wind_direction(hour))
        out: list[Track] = []
        dt = 0.1
        for k in range(n):
            t0 = hour * 3600.0 + rng.uniform(0, 3600)
            m = int(math.ceil(rng.uniform(0.5, 3.0) / dt)) + 1
            az = rng.uniform(0, 360)
            el = float(treeline_elevation(self.site, az)) + rng.uniform(-0.3, 2.5)
            start = rng.uniform(8, 40) * _unit(az, el)
            w = rng.uniform(1, 5)
            v = np.stack(
                [
                    w * math.sin(direction) + _ou(rng, m, dt, 0.3, 2.0),
                    w * math.cos(direction) + _ou(rng, m, dt, 0.3, 2.0),
                    -rng.uniform(0.5, 1.5) + _ou(rng, m, dt, 0.3, 1.0),
                ],
                axis=-1,
            )
            path = start + np.vstack([np.zeros((1, 3)), np.cumsum(v[:-1] * dt, axis=0)])
            sign = 1.0 if rng.random() < 0.6 else -1.0
            out.append(
                SampledTrack(
                    trajectory_id=trajectory_id("leaf", hour, k),
                    cls="leaf",
                    t0=t0,
                    t1=t0 + (m - 1) * dt,
                    size_m=float(rng.uniform(0.05, 0.15)),
                    amplitude=sign * float(rng.uniform(*p.leaf_dn)),
                    times=t0 + dt * np.arange(m),
                    enu=path,
                )
            )
        return out

    def moon(self, t: float) -> MoonTrack:
        """The Moon track of the local night (noon to noon, solar time) containing ``t``."""
        offset = self.site.longitude_deg / 15.0 * 3600.0
        night = int(math.floor((t + offset - 43200.0) / 86400.0))
        start = night * 86400.0 + 43200.0 - offset
        return MoonTrack(
            trajectory_id=trajectory_id("moon", night, 0),
            cls="moon",
            t0=start,
            t1=start + 86400.0,
            size_m=3_474_800.0,
            amplitude=self.params.moon_dn,
            lat_deg=self.site.latitude_deg,
            lon_deg=self.site.longitude_deg,
            night_sun_el_deg=self.params.night_sun_elevation_deg,
        )

    def objects(
        self, t0: float, t1: float, camera: int | None = None, classes: Sequence[str] | None = None
    ) -> list[Track]:
        """Tracks alive in [t0, t1] (Unix s) that ``camera`` may show (None: any camera, the
        Moon included); ``classes`` restricts the classes (default: all of this module's)."""
        p = self.params
        if not p.enabled:
            return []
        classes = classes or ("bird", "flock", "cloud", "leaf", "moon")
        out: list[Track] = []
        h0 = int(math.floor(t0 / 3600.0)) - self._LOOKBACK_H
        h1 = int(math.floor(t1 / 3600.0))
        for cls in ("bird", "flock", "cloud", "leaf"):
            if cls not in classes:
                continue
            for h in range(h0, h1 + 1):
                for tr in self._hour(cls, h):
                    if tr.overlaps(t0, t1):
                        out.append(tr)
                        if isinstance(tr, FlockTrack):
                            out.extend(tr.members)
        moon_ok = camera is None or int(camera) in {int(c) for c in p.moon_cameras}
        if p.moon and "moon" in classes and moon_ok:
            seen = set()
            for t in (t0, t1):
                m = self.moon(t)
                if m.trajectory_id not in seen:
                    seen.add(m.trajectory_id)
                    out.append(m)
        return out
