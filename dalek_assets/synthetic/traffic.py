"""Ground-truth air traffic around a synthetic Dalek site: who flies where, when and how.

The paper's site (section "The Dalek Infrared Camera Array": Massachusetts, within 5 miles of a
regional airport) sees distinct traffic populations, each with its own path, altitude, size and
schedule (section "Performance Evaluations Using ADS-B-Equipped Aircraft"): commercial jets on
approach to a major airport (Boston Logan) busiest in the early evening, flight-school trainers
at mid-day, private and business aircraft at the regional airport, high overflights and the
occasional helicopter. This module is the public entry: it plans a day (who flies, when, in
which aircraft) and composes the parts, each in its own module:

:mod:`.traffic_params`  the five lanes, their hourly rates and geometry (:class:`TrafficParams`);
:mod:`.fleet`           operators, fleet mixes, ICAO addresses and registrations;
:mod:`.atmosphere`      the day's QNH, temperature and upper wind; barometric altitude;
:mod:`.routes`          the lanes' procedures as waypoints (approach, regional, school,
                        overflight, helicopter);
:mod:`.kinematics`      waypoints -> rounded path -> positions, track and speed on a 1 s grid.

Positions come out in WGS 84 (:func:`~dalek_assets.calibration.geodesy.site_frame`); the true
heading is the site-frame track rotated into the aircraft's own local frame. The geoid
undulation (``TrafficParams.geoid_undulation_m``) turns ellipsoidal heights into MSL, and the
day's QNH and ISA deviation turn MSL into the barometric altitude ADS-B reports.

Reproducibility: a day's flights come from ``numpy.random.default_rng([seed, stream,
day.toordinal()])`` (plan and identities) and ``default_rng([seed, stream, ordinal, lane, k])``
(each flight's geometry), so a day does not depend on which other days are simulated. A flight
airborne across local midnight belongs to the day it started and is also returned for the next
day (``simulate_flights`` returns every flight airborne during the day; use
:func:`simulate_period` for several days without repeats). Aircraft identities come from a
fleet drawn once per seed; aircraft recur across days but never twice in one day, and
consecutive days draw from disjoint halves of the fleet, so a day's list never repeats an
``icao24``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import date, datetime, timedelta

import numpy as np

from dalek_assets.calibration.geodesy import site_frame
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES, AircraftType, aircraft_type
from dalek_assets.synthetic.atmosphere import (
    day_env,
    msl_from_pressure_altitude,
    pressure_altitude,
)
from dalek_assets.synthetic.fleet import OPERATORS, Operator, draw_fleet, fleet_sizes, fleet_table
from dalek_assets.synthetic.kinematics import build_path, sample_path
from dalek_assets.synthetic.routes import Runway, World, build_route
from dalek_assets.synthetic.traffic_params import (
    FLIGHT_STREAM,
    LANES,
    PLAN_STREAM,
    TrafficParams,
    expected_hourly_rates,
)

__all__ = [
    "LANES",
    "OPERATORS",
    "Flight",
    "Operator",
    "TrafficParams",
    "expected_hourly_rates",
    "fleet_table",
    "msl_from_pressure_altitude",
    "pressure_altitude",
    "simulate_flights",
    "simulate_period",
]

MAX_FLIGHT_S = 3 * 3600  # no simulated flight lasts longer (school sorties are the longest)


# ------------------------------------------------------------------------------------ flights


@dataclass(eq=False)
class Flight:
    """One flight's true trajectory on a 1 s grid (Unix seconds), WGS 84 positions.

    ``alt_geo_m`` is the ellipsoidal height (what the camera geometry needs), ``alt_baro_m`` the
    pressure altitude an altimeter at 1013.25 hPa reads; ``heading`` is the true track angle at
    the aircraft, ``velocity`` the ground speed, ``vertrate`` d(alt_geo_m)/dt.
    """

    icao24: str
    callsign: str
    registration: str
    typecode: str
    lane: str
    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt_geo_m: np.ndarray
    alt_baro_m: np.ndarray
    velocity: np.ndarray
    heading: np.ndarray
    vertrate: np.ndarray
    on_ground: np.ndarray
    squawk: str = "1200"
    operator_icao: str = ""
    flight_id: str = ""
    kind: str = ""  # regional lane: circuit / departure / arrival

    @property
    def aircraft_type(self) -> AircraftType:
        return aircraft_type(self.typecode)

    @property
    def size_m(self) -> float:
        """max(length, wingspan) of the type (paper: apparent size uses the larger one)."""
        return self.aircraft_type.size_m

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def _interp(self, times, values: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=float)
        out = np.interp(t, self.t, values)
        out = np.where((t >= self.t[0]) & (t <= self.t[-1]), out, np.nan)
        return out

    def positions_at(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat, lon, ellipsoidal height) at arbitrary times by linear interpolation of the 1 s
        truth (chord error < 1 mm at these turn radii); NaN outside the flight."""
        lon = np.unwrap(self.lon, period=360.0)
        lon_i = self._interp(times, lon)
        lon_i = (lon_i + 180.0) % 360.0 - 180.0
        return self._interp(times, self.lat), lon_i, self._interp(times, self.alt_geo_m)

    def state_at(self, times) -> dict[str, np.ndarray]:
        """Everything else ADS-B reports, interpolated at ``times`` (NaN / False outside)."""
        t = np.asarray(times, dtype=float)
        hdg = self._interp(t, np.unwrap(self.heading, period=360.0)) % 360.0
        idx = np.clip(np.floor(t - self.t[0] + 1e-9).astype(np.int64), 0, len(self.t) - 1)
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        return {
            "velocity": self._interp(t, self.velocity),
            "heading": hdg,
            "vertrate": self._interp(t, self.vertrate),
            "alt_baro_m": self._interp(t, self.alt_baro_m),
            "on_ground": self.on_ground[idx] & inside,
        }



# ------------------------------------------------------------------------------ day plans


@dataclass(frozen=True)
class _Spec:
    """Everything drawn for one flight before its geometry."""

    flight_id: str
    lane: str
    lane_index: int
    k: int
    t0: float
    fleet_row: int
    callsign: str
    squawk: str
    kind: str


def _local_day_bounds(site, day: date) -> tuple[float, float]:
    start, end = local_day_bounds(day, site.tz)
    return start.timestamp(), end.timestamp()


def _squawk(rng) -> str:
    while True:
        code = "".join(map(str, [rng.integers(1, 7), *rng.integers(0, 8, 3)]))
        if code not in ("1200", "2000", "7000", "7500", "7600", "7700"):
            return code


def _plan_day(site, day: date, seed: int, p: TrafficParams) -> list[_Spec]:
    """Start times (Poisson per local hour, uniform inside it), kinds and aircraft of a day."""
    rng = np.random.default_rng([seed, PLAN_STREAM, day.toordinal()])
    fleet = draw_fleet(int(seed), fleet_sizes(p))
    used = np.zeros(len(fleet.icao24), dtype=bool)
    parity = day.toordinal() % 2
    t_start, t_end = _local_day_bounds(site, day)
    hour_starts = np.arange(t_start, t_end, 3600.0)
    local_hours = np.array([datetime.fromtimestamp(h, site.tz).hour for h in hour_starts])
    rates = expected_hourly_rates(p)
    kinds, kind_w = zip(*p.regional_kinds, strict=True)
    w_circuit = dict(p.regional_kinds).get("circuit", 0.0)
    specs: list[_Spec] = []

    def pick(group: str, category: str) -> int:
        ok = np.flatnonzero((fleet.group == group) & (fleet.category == category)
                            & (fleet.parity == parity) & ~used)
        if ok.size == 0:
            raise RuntimeError(f"fleet exhausted for {group}/{category} on {day}")
        row = int(ok[rng.integers(ok.size)])
        used[row] = True
        return row

    for li, lane in enumerate(LANES):
        counts = rng.poisson(rates[lane][local_hours])
        starts = np.sort(np.concatenate(
            [h + rng.uniform(0, 3600.0, c) for h, c in zip(hour_starts, counts, strict=True)]))
        for k, t0 in enumerate(starts):
            hour = datetime.fromtimestamp(t0, site.tz).hour
            kind = ""
            if lane == "approach":
                cat = rng.choice(["airliner", "regional", "widebody"], p=[0.62, 0.30, 0.08])
                row = pick("airline", str(cat))
            elif lane == "overflight":
                cat = rng.choice(["airliner", "widebody"], p=[0.55, 0.45])
                row = pick("airline", str(cat))
            elif lane == "regional":
                kind = str(rng.choice(kinds, p=kind_w))
                share = p.bizjet_share_evening if 16 <= hour <= 20 else p.bizjet_share
                jet = kind != "circuit" and rng.random() < share / (1 - w_circuit)
                row = pick("bizjet", "regional") if jet else pick("ga", "light")
            elif lane == "school":
                row = pick("school", "light")
            else:
                row = pick("heli", "rotorcraft")
            op = str(fleet.operator[row])
            if op:
                lo, hi = OPERATORS[op].flight_numbers
                callsign = f"{op}{rng.integers(lo, hi + 1)}"
                squawk = _squawk(rng)
            else:
                callsign = str(fleet.registration[row]).replace("-", "")
                squawk = "1200"
            specs.append(_Spec(f"{day.isoformat()}-{lane}-{k:03d}", lane, li, k, float(t0),
                               row, callsign, squawk, kind))
    return specs


def _build_flights(site, day: date, seed: int, p: TrafficParams,
                   specs: list[_Spec]) -> list[Flight]:
    """Geometry of the given specs of ``day``; each flight from its own random stream."""
    if not specs:
        return []
    fleet = draw_fleet(int(seed), fleet_sizes(p))
    env = day_env(seed, day, p)
    rw_heading = math.radians(p.regional_runway_heading_deg + (180.0 if env.west_flow else 0.0))
    world = World(p, float(site.height_m), env,
                   Runway(np.array(p.regional_airport_enu), rw_heading,
                           p.regional_runway_length_m))
    frame = site_frame(site)
    out = []
    for spec in specs:
        rng = np.random.default_rng([seed, FLIGHT_STREAM, day.toordinal(), spec.lane_index, spec.k])
        typecode = str(fleet.typecode[spec.fleet_row])
        ac = AIRCRAFT_TYPES[typecode]
        route = build_route(rng, world, ac, spec.lane, spec.kind)
        grid, x, y, psi, speed, h, on_ground, _ = sample_path(
            build_path(route), spec.t0, world.ground)
        if grid.size < 3:
            continue
        enu = np.stack([x, y, np.zeros_like(x)], axis=-1)
        lat, lon, _ = frame.enu_to_geodetic(enu)
        # True track at the aircraft: the site-frame direction rotated into the local frame.
        d_ecef = np.stack([np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=-1)
        d_ecef = d_ecef @ frame.ecef_to_enu
        la, lo = np.radians(lat), np.radians(lon)
        east = -np.sin(lo) * d_ecef[:, 0] + np.cos(lo) * d_ecef[:, 1]
        north = (-np.sin(la) * np.cos(lo) * d_ecef[:, 0] - np.sin(la) * np.sin(lo) * d_ecef[:, 1]
                 + np.cos(la) * d_ecef[:, 2])
        heading = np.degrees(np.arctan2(east, north)) % 360.0
        baro = pressure_altitude(h - p.geoid_undulation_m, env.qnh_hpa, env.isa_dev_k)
        out.append(Flight(
            icao24=str(fleet.icao24[spec.fleet_row]),
            callsign=spec.callsign,
            registration=str(fleet.registration[spec.fleet_row]),
            typecode=typecode,
            lane=spec.lane,
            t=grid,
            lat=lat,
            lon=lon,
            alt_geo_m=h,
            alt_baro_m=baro,
            velocity=speed,
            heading=heading,
            vertrate=np.gradient(h),
            on_ground=on_ground,
            squawk=spec.squawk,
            operator_icao=str(fleet.operator[spec.fleet_row]),
            flight_id=spec.flight_id,
            kind=spec.kind,
        ))
    return out


def simulate_flights(site, day: date, seed: int,
                     params: TrafficParams | None = None) -> list[Flight]:
    """Every flight airborne (or rolling) during the LOCAL ``day`` (site.tz), sorted by start.

    Deterministic in (seed, day): the day's own flights, plus those of the previous day still
    flying after local midnight (rebuilt from that day's streams).
    """
    p = params or TrafficParams()
    seed = int(seed)
    t_start, _ = _local_day_bounds(site, day)
    flights = _build_flights(site, day, seed, p, _plan_day(site, day, seed, p))
    prev = day - timedelta(days=1)
    late = [s for s in _plan_day(site, prev, seed, p) if s.t0 > t_start - MAX_FLIGHT_S]
    flights += [f for f in _build_flights(site, prev, seed, p, late) if f.end >= t_start]
    for f in flights:
        if f.end - f.start > MAX_FLIGHT_S:
            raise AssertionError(f"{f.flight_id} lasts {f.end - f.start:.0f} s > MAX_FLIGHT_S")
    return sorted(flights, key=lambda f: (f.start, f.flight_id))


def simulate_period(site, days, seed: int, params: TrafficParams | None = None) -> list[Flight]:
    """Flights airborne during any of ``days``, each once (midnight crossers are not repeated)."""
    seen: dict[str, Flight] = {}
    for day in sorted(set(days)):
        for f in simulate_flights(site, day, seed, params):
            seen.setdefault(f.flight_id, f)
    return sorted(seen.values(), key=lambda f: (f.start, f.flight_id))
