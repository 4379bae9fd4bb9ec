"""Presets of the simulated archive: which cameras, days and hours, how faulty, what sky.

The real archive (paper, section "The Dalek Infrared Camera Array") runs from November 2023 to
May 2024 with eight cameras recording 5-minute segments on the sunshade schedule; uptime only
stabilised in January 2024 and cameras 2 and 6 lost the most time to a failing USB cable until
it was replaced. The presets sample that archive: ``demo`` is tiny and fast (and picks, in each
sampled hour, the slots where airplanes cross the cameras' fields of view, so that it shows
traffic: ``slot_choice="traffic"``), the others are placeholders for larger runs. Every preset
also says what the rendered sky holds (:class:`SceneParams`) and how the true camera pointing
departs from the site file (:class:`OrientationParams`: drift, and a 1.5 deg step of camera 3
on the 10th day; the 4th day for ``week``).

Cost, measured on this 2-core machine (``benchmarks/simulate.py``; a sample of 23 full
5-minute segments of the ``week`` preset, cameras 1, 5 and 7 at 0, 6, 17 and 18 h): rendering +
encoding runs at ~730 frames/s for typical segments (the mp4v encoder alone: ~1000; a busy
segment with ~10 objects in every frame: ~500-570), i.e. ~4 s and ~3.6 MB per full segment,
plus ~0.1 MB of truth per segment and, per simulated day, ~2.5 s and ~3.7 MB of ADS-B files.
Planned figures (seed 0, schedule and faults applied; the upper bound from
:func:`upper_bound_frames` ignores the schedule):

=========== ======= ==== ===== =========== ======== =========== ========= ===================
preset      cameras days hours segs / hour segments frames      time      disk
=========== ======= ==== ===== =========== ======== =========== ========= ===================
demo        1, 2    2    3     2 x 30 s    20       6 000       ~15 s     ~6 MB + 8 MB inputs
week        1-8     7    24    3 x 300 s   2 835    8.5 M       ~3-3.5 h  ~10 GB
month       1-8     31   24    2 x 300 s   8 370    25 M        ~9-10 h   ~30 GB
five-months 1-8     213  24    1 x 300 s   28 755   86 M        ~30-34 h  ~100 GB
=========== ======= ==== ===== =========== ======== =========== ========= ===================

Only ``demo`` is meant to run routinely; the others are placeholders (their plans, without
pixels, take a few seconds: :func:`~dalek_assets.synthetic.archive.plan_archive`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from datetime import date, timedelta


@dataclass(frozen=True)
class FaultRates:
    """How often each fault happens, per camera-day (gaps) or per segment (the rest).

    A segment draws at most one of ``missing`` (never written), ``empty`` (0 bytes),
    ``truncated`` (an mp4 cut at a random fraction of its bytes, so its index is lost) and
    ``corrupt`` (garbage bytes); the four must sum to at most 1.
    """

    gap_per_day: float = 0.1
    gap_hours: tuple[float, float] = (1.0, 6.0)
    # Multiplier of ``gap_per_day`` per camera (paper: cameras 2 and 6 had USB cable failures).
    flaky_cameras: tuple[tuple[int, float], ...] = ((2, 3.0), (6, 3.0))
    missing: float = 0.02
    empty: float = 0.01
    truncated: float = 0.02
    corrupt: float = 0.01

    def __post_init__(self) -> None:
        rates = (self.missing, self.empty, self.truncated, self.corrupt)
        if min(rates) < 0 or sum(rates) > 1:
            raise ValueError(f"segment fault rates must be >= 0 and sum to <= 1, got {rates}")
        if not 0 <= self.gap_per_day <= 1:
            raise ValueError(f"gap_per_day must be in [0, 1], got {self.gap_per_day}")
        lo, hi = self.gap_hours
        if not 0 < lo <= hi <= 24:
            raise ValueError(f"gap_hours must satisfy 0 < lo <= hi <= 24, got {self.gap_hours}")

    def gap_rate(self, camera: int) -> float:
        return min(1.0, self.gap_per_day * dict(self.flaky_cameras).get(int(camera), 1.0))


@dataclass(frozen=True)
class SkyParams:
    """Ranges the per-camera noise sky is drawn from (8-bit digital numbers).

    Background level, fixed-pattern noise (per-pixel and per-column, Boson FPN) and radial
    vignetting are constant per camera; temporal noise is drawn per frame.
    """

    level: tuple[float, float] = (70.0, 130.0)
    vignetting: tuple[float, float] = (0.08, 0.25)  # fractional fall-off at the corners
    fpn_std: float = 0.6
    column_fpn_std: float = 0.4
    noise_std: tuple[float, float] = (1.0, 2.0)


@dataclass(frozen=True)
class FFCParams:
    """Flat-field correction pauses (paper: FFC "interrupts the recordings, overlaying a green
    square in the top right of the frame"): every ``interval_s`` (+-20%) the image freezes for
    ``frames`` frames with a bright uniform ``size`` px square ``margin`` px from the top and
    right edges, at grey level ``level`` (the 8-bit grey rendering of the green overlay).

    ``colour_bgr``: None (default) writes grey videos, the square at ``level``; a (B, G, R)
    triple writes colour videos (grey sky in all three channels) with the square in that
    colour, as the paper's cameras show it."""

    interval_s: float = 180.0
    frames: tuple[int, int] = (5, 10)
    size: int = 40
    margin: int = 10
    level: int = 240
    colour_bgr: tuple[int, int, int] | None = None

    def __post_init__(self) -> None:
        c = self.colour_bgr
        if c is not None and (len(c) != 3 or not all(0 <= int(v) <= 255 for v in c)):
            raise ValueError(f"colour_bgr must be None or (B, G, R) in 0..255, got {c}")


@dataclass(frozen=True)
class WeatherShift:
    """A harsher (or milder) weather mix than the site's simulated climate: added to / scaling
    the hourly Open-Meteo variables before rendering (identity by default). Used by the
    out-of-distribution preset to test the detector under weather its training never saw."""

    humidity_add_pct: float = 0.0
    precipitation_scale: float = 1.0
    visibility_scale: float = 1.0
    cloud_add_pct: float = 0.0

    @property
    def identity(self) -> bool:
        return self == WeatherShift()


@dataclass(frozen=True)
class OrientationParams:
    """How the TRUE pointing of each camera departs from the site file (paper, "Monitoring Camera
    Orientation Changes"): a slow smooth drift (thermal expansion of the bench; ``drift_deg`` is
    the largest change over ``drift_days``), plus one sudden step of ``step_deg`` (d_az, d_el,
    d_roll) on camera ``step_camera`` from local day ``step_day`` (0-based index from the
    preset's first day) on, as after a dome opening: the weekly ADS-B refit must find it, and
    1.5 deg trips the paper's 1-degree alarm. ``step_camera=None`` disables the step.

    ``timestamp_error_s``: each segment's frames show the sky at the file name's start plus an
    error uniform in +-timestamp_error_s (paper: "less-than-ideal timestamp accuracy", the
    pipeline matches ADS-B within +-5 s).
    """

    drift_deg: float = 0.2
    drift_days: float = 30.0
    step_camera: int | None = 3
    step_day: int = 9
    step_deg: tuple[float, float, float] = (1.5, 0.0, 0.0)
    timestamp_error_s: float = 2.0

    def __post_init__(self) -> None:
        if self.drift_deg < 0 or self.drift_days <= 0 or self.timestamp_error_s < 0:
            raise ValueError("drift_deg, timestamp_error_s must be >= 0 and drift_days > 0")
        if len(self.step_deg) != 3 or self.step_day < 0:
            raise ValueError("step_deg is (d_az, d_el, d_roll) and step_day >= 0")


@dataclass(frozen=True)
class SceneParams:
    """What the rendered sky holds besides noise (paper, "Environment Effects on Spatial
    Distribution of Detection Counts per Camera": airplanes, birds and their perches at the
    treeline, blowing leaves, cloud edges, the Moon on cameras 1 and 4 at night, the FFC square).

    Rates are for the whole sky around the site (every camera sees its share): birds and flocks
    at their dawn/dusk peak, clouds per hour at 100 % cloud cover, leaves per daylight hour at
    full wind. Contrasts are peak DN over the sky at an IR contrast factor of 1 (before the
    weather and range attenuation). ``enabled=False`` renders the bare sky and treeline only.
    """

    enabled: bool = True
    aircraft: bool = True
    birds_per_hour: float = 150.0
    flocks_per_hour: float = 12.0
    clouds_per_hour: float = 30.0
    leaves_per_hour: float = 300.0
    moon: bool = True
    moon_cameras: tuple[int, ...] = (1, 4)
    night_sun_elevation_deg: float = -6.0
    aircraft_dn: tuple[float, float] = (80.0, 160.0)
    bird_dn: tuple[float, float] = (30.0, 70.0)
    leaf_dn: tuple[float, float] = (10.0, 30.0)
    cloud_dn: tuple[float, float] = (3.0, 10.0)
    moon_dn: float = 120.0
    psf_px: float = 1.5  # optical blur (FWHM, px) a sub-pixel object is drawn with
    tree_dn: tuple[float, float] = (20.0, 45.0)  # trees are warmer than the sky by this much
    blank_level: float = 40.0  # grey level seen while the sunshade is closed

    def __post_init__(self) -> None:
        rates = (self.birds_per_hour, self.flocks_per_hour, self.clouds_per_hour,
                 self.leaves_per_hour)
        if min(rates) < 0:
            raise ValueError(f"scene rates must be >= 0, got {rates}")
        if not 40 <= self.blank_level <= 255:
            raise ValueError("blank_level must be in [40, 255] (the noise bank needs 32 DN)")


#: How ``plan_archive`` picks the sampled slots of an hour: at random, or the slots where the
#: most airplanes cross the camera's field of view (the demo, so that it shows traffic).
SLOT_CHOICES = ("random", "traffic", "first")


@dataclass(frozen=True)
class Preset:
    """What to simulate: cameras, days (local), sampled local hours and segment sampling.

    ``hours=None`` samples every hour; ``segments_per_hour=None`` keeps every grid slot of a
    sampled hour (a slot is ``segment_seconds`` long, on a UTC grid from the epoch).
    """

    name: str
    cameras: tuple[int, ...]
    first_day: date
    n_days: int
    hours: tuple[int, ...] | None
    segments_per_hour: int | None
    segment_seconds: int
    faults: FaultRates = field(default_factory=FaultRates)
    sky: SkyParams = field(default_factory=SkyParams)
    ffc: FFCParams = field(default_factory=FFCParams)
    orientation: OrientationParams = field(default_factory=OrientationParams)
    scene: SceneParams = field(default_factory=SceneParams)
    slot_choice: str = "random"
    #: The archive's video codec (an OpenCV FourCC in the mp4 container): the paper's archive
    #: and the training frames use ``mp4v``; ``mjpa`` (Motion JPEG) is for domain-shift tests.
    codec: str = "mp4v"
    weather: WeatherShift = field(default_factory=WeatherShift)

    def __post_init__(self) -> None:
        if len(self.codec) != 4:
            raise ValueError(f"preset {self.name!r}: codec must be a 4-character FourCC")
        if self.slot_choice not in SLOT_CHOICES:
            raise ValueError(f"preset {self.name!r}: slot_choice must be one of {SLOT_CHOICES}")
        if not self.cameras or self.n_days < 1 or self.segment_seconds < 1:
            raise ValueError(f"preset {self.name!r}: needs cameras, n_days >= 1, segment >= 1 s")
        if self.hours is not None and not all(0 <= h <= 23 for h in self.hours):
            raise ValueError(f"preset {self.name!r}: hours must be in 0..23, got {self.hours}")
        if self.segments_per_hour is not None and self.segments_per_hour < 1:
            raise ValueError(f"preset {self.name!r}: segments_per_hour must be >= 1")

    @property
    def days(self) -> list[date]:
        return [self.first_day + timedelta(days=i) for i in range(self.n_days)]


def upper_bound_frames(preset: Preset, fps: float = 10.0) -> int:
    """Frames the preset writes if every sampled hour were recorded (the schedule cuts this)."""
    hours = 24 if preset.hours is None else len(preset.hours)
    per_hour = (
        3600 // preset.segment_seconds
        if preset.segments_per_hour is None
        else preset.segments_per_hour
    )
    return int(
        len(preset.cameras) * preset.n_days * hours * per_hour * preset.segment_seconds * fps
    )


ALL_CAMERAS = (1, 2, 3, 4, 5, 6, 7, 8)

_LABELED = Preset(
    name="labeled",
    cameras=ALL_CAMERAS,
    first_day=date(2024, 1, 8),
    n_days=3,
    hours=(0, 12, 18),
    segments_per_hour=1,
    segment_seconds=300,
    faults=FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0),
    slot_choice="first",
)


PRESETS: dict[str, Preset] = {
    # The paper's manual dataset sampled midnight, noon and 6 PM (January 2024); camera 1 is off
    # 13:00-20:59 local, so its 18 h sample is (correctly) never recorded.
    "demo": Preset(
        name="demo",
        cameras=(1, 2),
        first_day=date(2024, 1, 15),
        n_days=2,
        hours=(0, 12, 18),
        segments_per_hour=2,
        segment_seconds=30,
        faults=FaultRates(
            gap_per_day=0.25,
            gap_hours=(0.5, 2.0),
            missing=0.08,
            empty=0.06,
            truncated=0.08,
            corrupt=0.06,
        ),
        ffc=FFCParams(interval_s=20.0),
        slot_choice="traffic",
    ),
    # Benchmark dataset (a), like the paper's hand-labeled set: per camera, the five-minute
    # videos starting at midnight, noon and 6 PM local time ("first" slot of those hours), on a
    # few January days, without file faults; the ground truth is in truth/.
    "labeled": _LABELED,
    # The labeled set shifted away from everything the packaged detector trained on (its frames
    # share the renderer, the mp4v codec and the labeler with "labeled"): Motion JPEG instead
    # of mp4v (no H.264 encoder in opencv-python-headless here), noisier, more vignetted, a
    # brighter sky at lower gain (object contrasts x 0.75), a harsher weather mix, the FFC square
    # in colour; synthetic/shifted.py adds another treeline (seed) and labels it.
    "labeled-shifted": replace(
        _LABELED,
        name="labeled-shifted",
        sky=SkyParams(level=(95.0, 160.0), vignetting=(0.30, 0.45), noise_std=(2.0, 3.0)),
        ffc=FFCParams(colour_bgr=(0, 255, 0)),
        scene=SceneParams(
            aircraft_dn=(60.0, 120.0), bird_dn=(22.5, 52.5), leaf_dn=(7.5, 22.5),
            cloud_dn=(2.25, 7.5), moon_dn=90.0, tree_dn=(15.0, 33.75),
        ),
        codec="mjpa",
        weather=WeatherShift(humidity_add_pct=15.0, precipitation_scale=2.0,
                             visibility_scale=0.5, cloud_add_pct=25.0),
    ),
    "week": Preset(
        name="week",
        cameras=ALL_CAMERAS,
        first_day=date(2024, 1, 15),
        n_days=7,
        hours=None,
        segments_per_hour=3,
        segment_seconds=300,
        orientation=OrientationParams(step_day=3),  # the step inside the week
    ),
    "month": Preset(
        name="month",
        cameras=ALL_CAMERAS,
        first_day=date(2024, 1, 1),
        n_days=31,
        hours=None,
        segments_per_hour=2,
        segment_seconds=300,
    ),
    # The commissioning period, 2023-11-01 to 2024-05-31 (213 local days).
    "five-months": Preset(
        name="five-months",
        cameras=ALL_CAMERAS,
        first_day=date(2023, 11, 1),
        n_days=213,
        hours=None,
        segments_per_hour=1,
        segment_seconds=300,
    ),
}


def get_preset(preset: str | Preset) -> Preset:
    """A preset by name (``demo``, ``week``, ``month``, ``five-months``), or ``preset`` itself."""
    if isinstance(preset, Preset):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}") from None


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list | tuple) else value


def preset_from_dict(data: dict) -> Preset:
    """Rebuild a :class:`Preset` from its JSON form (as stored in ``manifest.json``)."""
    nested = {
        "faults": FaultRates,
        "sky": SkyParams,
        "ffc": FFCParams,
        "orientation": OrientationParams,
        "scene": SceneParams,
        "weather": WeatherShift,
    }
    kwargs = {}
    for f in fields(Preset):
        if f.name not in data and f.name in ("orientation", "scene", "slot_choice", "codec",
                                             "weather"):
            continue  # a manifest written before these existed: defaults
        value = data[f.name]
        if f.name in nested:
            value = nested[f.name](**{k: _tuples(v) for k, v in value.items()})
        elif f.name == "first_day":
            value = date.fromisoformat(value)
        else:
            value = _tuples(value)
        kwargs[f.name] = value
    return Preset(**kwargs)
