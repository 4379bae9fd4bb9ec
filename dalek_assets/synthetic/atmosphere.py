"""The day's atmosphere as the traffic sees it: barometric altitude, QNH, upper wind.

ADS-B's ``baroaltitude`` (which the paper's section "Performance Evaluations Using
ADS-B-Equipped Aircraft" matches against) is the pressure altitude, what an altimeter set to
1013.25 hPa reads, not the height: a per-day QNH and ISA temperature deviation turn MSL height
into pressure altitude, so baro and GNSS altitude differ by up to a few hundred m. The same
day's draw gives the upper wind (overflight ground speed) and the regional airport's runway in
use (prevailing westerlies), from its own stream ``default_rng([seed, ENV_STREAM, ordinal])``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import date

import numpy as np

from dalek_assets.synthetic.traffic_params import ENV_STREAM, TrafficParams

__all__ = ["DayEnv", "day_env", "msl_from_pressure_altitude", "pressure_altitude"]


def pressure_altitude(h_msl, qnh_hpa: float, isa_dev_k: float) -> np.ndarray:
    """MSL height -> pressure altitude (altimeter at 1013.25 hPa), the ADS-B ``baroaltitude``.

    ~8.2 m per hPa of QNH offset (high pressure reads low) and the hypsometric temperature
    factor T_isa / (T_isa + dT) over the column (cold air reads high).
    """
    h = np.asarray(h_msl, dtype=float)
    t_col = np.maximum(288.15 - 0.00325 * np.maximum(h, 0.0), 230.0)
    return h * t_col / (t_col + isa_dev_k) - 8.23 * (qnh_hpa - 1013.25)


def msl_from_pressure_altitude(p_alt, qnh_hpa: float, isa_dev_k: float) -> np.ndarray:
    """Inverse of :func:`pressure_altitude` (fixed point; converges to < 1 mm in 6 steps)."""
    p = np.asarray(p_alt, dtype=float)
    h = p.copy()
    for _ in range(6):
        t_col = np.maximum(288.15 - 0.00325 * np.maximum(h, 0.0), 230.0)
        h = (p + 8.23 * (qnh_hpa - 1013.25)) * (t_col + isa_dev_k) / t_col
    return h


@dataclass(frozen=True)
class DayEnv:
    """The day's conditions the traffic responds to (drawn from its own stream)."""

    qnh_hpa: float
    isa_dev_k: float
    wind_toward_deg: float  # upper-level wind, the direction it blows toward
    wind_mps: float
    west_flow: bool  # regional airport: runway 28 (west) in use


def day_env(seed: int, day: date, p: TrafficParams) -> DayEnv:
    rng = np.random.default_rng([seed, ENV_STREAM, day.toordinal()])
    doy = day.timetuple().tm_yday
    seasonal = -3.0 - 5.0 * math.cos(2 * math.pi * (doy - 20) / 365.25)
    return DayEnv(
        qnh_hpa=float(np.clip(rng.normal(1016.0, 8.0), 995.0, 1035.0)),
        isa_dev_k=float(np.clip(seasonal + rng.normal(0.0, 3.0), -8.0, 8.0)),
        wind_toward_deg=float(rng.uniform(60.0, 120.0)),
        wind_mps=float(rng.uniform(15.0, 55.0)),
        west_flow=bool(rng.random() < p.west_flow_probability),
    )
