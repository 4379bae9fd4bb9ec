"""Traffic parameters of the synthetic site: the five lanes, their hourly rates and geometry.

Paper, section "Performance Evaluations Using ADS-B-Equipped Aircraft": the site sees distinct
traffic populations, each with its own schedule (commercial approaches busiest in the early
evening, flight-school trainers at mid-day, ...). :class:`TrafficParams` holds the mean
flights per local hour of each lane (:data:`LANES`) and the lane geometry in the site's ENU
frame; :mod:`.routes` draws the flights' paths from it, :mod:`.traffic` the day's plan.

The random stream ids are kept here, in one table, so that no two parts of the traffic
simulation ever share a stream (the second entry of every seed sequence of the traffic).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ENV_STREAM",
    "FLEET_STREAM",
    "FLIGHT_STREAM",
    "LANES",
    "PLAN_STREAM",
    "TrafficParams",
    "expected_hourly_rates",
]

LANES = ("approach", "regional", "school", "overflight", "helicopter")

# Random stream ids (second entry of every seed sequence of the traffic simulation).
PLAN_STREAM, FLIGHT_STREAM, ENV_STREAM, FLEET_STREAM = 101, 102, 103, 104


# ---------------------------------------------------------------------------------- parameters

# Mean flights per local hour (0..23) by the hour the flight starts.
_APPROACH_RATE = (0.5, 0.2, 0.1, 0.1, 0.2, 0.8, 2.0, 3.0, 3.5, 3.0, 3.0, 3.0,
                  3.5, 3.5, 4.0, 5.0, 7.0, 10.0, 11.0, 10.0, 6.0, 4.0, 3.0, 1.5)
_REGIONAL_RATE = (0.1, 0.05, 0.0, 0.0, 0.05, 0.2, 0.8, 1.8, 2.5, 3.0, 3.0, 3.0,
                  3.0, 3.0, 3.0, 3.0, 3.5, 4.0, 4.0, 3.5, 2.0, 1.0, 0.5, 0.2)
_SCHOOL_RATE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.8, 1.8, 3.0, 4.0, 4.5,
                4.5, 4.5, 4.0, 3.0, 1.8, 0.8, 0.3, 0.1, 0.0, 0.0, 0.0, 0.0)
_OVERFLIGHT_RATE = (5.0, 2.0, 1.5, 1.5, 2.0, 3.0, 5.0, 6.0, 6.0, 6.0, 6.0, 6.0,
                    6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0)
_HELICOPTER_RATE = (0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.4, 0.4, 0.4, 0.4, 0.4,
                    0.4, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4, 0.2, 0.2, 0.2, 0.2)


@dataclass(frozen=True)
class TrafficParams:
    """Rates (flights per local hour, by start hour) and lane geometry (site ENU metres).

    The defaults give ~290 flights a day within ~40 km, ~200 of them within 10 km of the site
    (the paper: ~210 airplanes a day viewable within ~10 km). Geometry defaults are the paper's
    site: Boston Logan ~30 km ENE, a regional airport 6.7 km SSE (runway 10/28, 1.8 km).
    """

    approach_rate: tuple[float, ...] = _APPROACH_RATE
    regional_rate: tuple[float, ...] = _REGIONAL_RATE
    school_rate: tuple[float, ...] = _SCHOOL_RATE
    overflight_rate: tuple[float, ...] = _OVERFLIGHT_RATE
    helicopter_rate: tuple[float, ...] = _HELICOPTER_RATE
    # Approach lane: touchdown point and final course of the major airport, CPA range.
    major_airport_enu: tuple[float, float] = (29_000.0, 6_000.0)
    major_final_course_deg: float = 35.0
    approach_cpa_m: tuple[float, float] = (2_300.0, 4_700.0)
    # Regional airport: runway centre, heading of its low-numbered end, length.
    regional_airport_enu: tuple[float, float] = (1_500.0, -6_500.0)
    regional_runway_heading_deg: float = 100.0
    regional_runway_length_m: float = 1_800.0
    west_flow_probability: float = 0.65  # prevailing westerlies: runway 28 in use
    # Regional lane: share of circuits / departures / arrivals, business-jet share by hour.
    regional_kinds: tuple[tuple[str, float], ...] = (
        ("circuit", 0.35), ("departure", 0.30), ("arrival", 0.35)
    )
    bizjet_share: float = 0.12
    bizjet_share_evening: float = 0.40  # 16-20 h local: "private jets arriving at the end of day"
    school_area_enu: tuple[float, float] = (-7_000.0, 5_000.0)
    school_area_radius_m: float = 4_000.0
    overflight_offset_m: float = 25_000.0  # max lateral distance of an overflight track
    domain_radius_m: float = 40_000.0  # flights enter and leave at this distance
    geoid_undulation_m: float = -28.0  # geoid above ellipsoid (EGM96, eastern Massachusetts)

    def __post_init__(self) -> None:
        for f in ("approach_rate", "regional_rate", "school_rate", "overflight_rate",
                  "helicopter_rate"):
            rate = getattr(self, f)
            if len(rate) != 24 or min(rate) < 0:
                raise ValueError(f"{f}: needs 24 non-negative hourly rates, got {rate}")
        lo, hi = self.approach_cpa_m
        if not 0 < lo <= hi:
            raise ValueError(f"approach_cpa_m must satisfy 0 < lo <= hi, got {self.approach_cpa_m}")
        if abs(sum(w for _, w in self.regional_kinds) - 1) > 1e-9:
            raise ValueError("regional_kinds weights must sum to 1")


def expected_hourly_rates(params: TrafficParams | None = None) -> dict[str, np.ndarray]:
    """Mean flights per local hour (index 0..23, by start hour) for each lane."""
    p = params or TrafficParams()
    return {lane: np.asarray(getattr(p, f"{lane}_rate"), dtype=float) for lane in LANES}
