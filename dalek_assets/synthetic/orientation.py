"""The TRUE pointing and clock of each simulated camera, which the pipeline has to recover.

Paper, "Monitoring Camera Orientation Changes": the weekly ADS-B refit tracks each camera's three
Euler angles; they fluctuate slowly (thermal expansion of the aluminium bench; ~1 % in the
paper's figure) and can jump when the dome is opened or in high wind, which the 1-degree alarm
must catch. The simulator therefore renders every frame through a camera that is NOT the site
file's: the nominal (az, el, roll) plus

* a slow, smooth drift per camera and angle: a sinusoid of period 60-120 days and random phase
  whose largest rate of change is ``drift_deg`` per ``drift_days`` (default 0.2 deg a month),
  split over the three angles by a random unit vector. It is a function of the calendar day
  only (``date.toordinal()``), so it does not depend on which days are simulated;
* one step of ``step_deg`` (default 1.5 deg in azimuth) on ``step_camera`` (default 3) from the
  archive's ``step_day``-th local day on (default the 10th day).

The orientation is constant over a local day (the refit is weekly; a day is far finer). The
treeline, fixed in the world, moves in the image with the camera: :func:`true_camera_model`
carries a treeline mask resampled from the site mask through the change of rotation.

Clock: the file name says the nominal segment start; its frames show the sky at start + an error
uniform in +-``timestamp_error_s`` (paper, "less-than-ideal timestamp accuracy"), seeded per
segment by (camera, start).

Every draw is ``np.random.default_rng([seed, stream, camera, ...])``.
"""

from __future__ import annotations

from datetime import date, datetime
from functools import lru_cache

import numpy as np

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.calibration.rotation import world_to_camera_rotation
from dalek_assets.site import SiteConfig
from dalek_assets.synthetic.presets import OrientationParams, Preset

__all__ = [
    "orientation_params",
    "segment_time_error",
    "true_camera_model",
    "true_orientation",
]

_DRIFT, _CLOCK = 31, 32  # random streams (see the module docstring)
_PERIOD_DAYS = (60.0, 120.0)


def orientation_params(
    params: Preset | OrientationParams | None, first_day: date | None = None
) -> tuple[OrientationParams, date | None]:
    """(OrientationParams, first day of the archive) from a preset or the parameters alone."""
    if isinstance(params, Preset):
        return params.orientation, first_day or params.first_day
    return (params or OrientationParams()), first_day


@lru_cache(maxsize=256)
def _drift_terms(seed: int, camera: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per angle: amplitude weight (unit vector), angular frequency (rad/day), phase."""
    rng = np.random.default_rng([seed, _DRIFT, camera])
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    period = rng.uniform(*_PERIOD_DAYS, size=3)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=3)
    return direction, 2.0 * np.pi / period, phase


def _drift(seed: int, camera: int, day: date, p: OrientationParams) -> np.ndarray:
    """(d_az, d_el, d_roll) deg: each a sinusoid whose peak rate is its share of drift_deg."""
    w, omega, phase = _drift_terms(int(seed), int(camera))
    rate = p.drift_deg / p.drift_days  # deg/day at the steepest point
    amp = w * rate / omega
    return amp * np.sin(omega * day.toordinal() + phase)


def true_orientation(
    site: SiteConfig,
    camera: int,
    day: date,
    seed: int,
    params: Preset | OrientationParams | None = None,
    *,
    first_day: date | None = None,
) -> tuple[float, float, float]:
    """True (az, el, roll) in degrees of ``camera`` on local ``day``: nominal + drift (+ step).

    ``params``: a :class:`Preset` (its ``orientation`` and ``first_day``), or
    :class:`OrientationParams` with ``first_day`` given when a step is configured.
    """
    p, first = orientation_params(params, first_day)
    cfg = site.camera(camera)
    d = _drift(seed, camera, day, p)
    if p.step_camera is not None and int(camera) == int(p.step_camera):
        if first is None:
            raise ValueError("a step is configured: pass a Preset or first_day")
        if (day - first).days >= p.step_day:
            d = d + np.asarray(p.step_deg, dtype=float)
    az = (cfg.azimuth_deg + d[0]) % 360.0
    el = cfg.elevation_deg + d[1]
    roll = cfg.roll_deg + d[2]
    if el > 90.0:  # the zenith camera tilting "past" the zenith: the same rotation, re-expressed
        el, az, roll = 180.0 - el, (az + 180.0) % 360.0, roll + 180.0
    roll = (roll + 180.0) % 360.0 - 180.0
    return float(az), float(el), float(roll)


@lru_cache(maxsize=64)
def _true_model_cached(
    site: SiteConfig, camera: int, day: date, seed: int, p: OrientationParams, first: date | None
) -> CameraModel:
    cfg = site.camera(camera)
    nominal = CameraModel.from_config(cfg, site)
    az, el, roll = true_orientation(site, camera, day, seed, p, first_day=first)
    return nominal.reoriented(world_to_camera_rotation(az, el, roll))


def true_camera_model(
    site: SiteConfig,
    camera: int,
    day: date,
    seed: int,
    params: Preset | OrientationParams | None = None,
    *,
    first_day: date | None = None,
) -> CameraModel:
    """The camera as it really pointed on ``day`` (via ``with_orientation``), with the treeline
    mask moved accordingly; cached (the mask resampling costs ~0.2 s)."""
    p, first = orientation_params(params, first_day)
    return _true_model_cached(site, int(camera), day, int(seed), p, first)


def segment_time_error(
    seed: int,
    camera: int,
    start_utc: datetime,
    params: Preset | OrientationParams | None = None,
) -> float:
    """Clock error (s) of the segment starting at ``start_utc`` (name): frames show start + it."""
    p, _ = orientation_params(params)
    if p.timestamp_error_s == 0:
        return 0.0
    rng = np.random.default_rng([int(seed), _CLOCK, int(camera), int(start_utc.timestamp())])
    return round(float(rng.uniform(-p.timestamp_error_s, p.timestamp_error_s)), 3)
