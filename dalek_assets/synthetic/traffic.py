"""Ground-truth air traffic around a synthetic Dalek site: who flies where, when and how.

The paper's site (section "The Dalek Infrared Camera Array": Massachusetts, within 5 miles of a
regional airport) sees distinct traffic populations, each with its own path, altitude, size and
schedule (section "Performance Evaluations Using ADS-B-Equipped Aircraft"): commercial jets on
approach to a major airport (Boston Logan) busiest in the early evening, flight-school trainers
at mid-day, private and business aircraft at the regional airport, high overflights and the
occasional helicopter. Five lanes model them, in the site's local ENU frame (metres, x east,
y north; :func:`~dalek_assets.calibration.geodesy.site_frame`), so they follow the site wherever
the config puts it:

``approach``   descends from ~3-4 km through 1.5-2.4 km abeam the site, passing 2.3-4.7 km
               from it (the paper's "flight lanes within 2-5 km horizontal distance"), turns onto
               the major airport's final approach course and lands; airliners, regional jets,
               a few wide-bodies;
``regional``   circuits (touch-and-goes), departures and arrivals at the regional airport ~6-7 km
               south of the site (the paper's "airport to the south"), 300-450 m pattern
               altitude; light singles and business jets (more jets at the end of the day);
``school``     flight-school sorties (C172/PA28/DA40): depart, transit past the site to a
               practice area, fly legs, steep turns, S-turns and altitude changes at 600-1500 m
               AGL for 25-50 min, return and do touch-and-goes;
``overflight`` straight level tracks at FL320-FL370 (9-12 km), airliners and wide-bodies,
               ground speed = airspeed + the day's upper wind;
``helicopter`` R44/EC35/S76 transits at 150-450 m AGL.

Kinematics: each flight is a polyline of waypoints, each with an altitude, a speed and a bank
angle. Corners are rounded into circular arcs of radius v^2 / (g tan(bank)) (turns above 120 deg
are split in two), speed varies with constant acceleration between waypoints (v^2 linear in
distance), altitude linearly in distance between waypoints and then smoothed over ~10 s so
vertical rate changes gradually. Positions, true heading (rotated into the aircraft's own
local frame) and ground speed are analytic on the 1 s grid; vertical rate is the time
derivative of the smoothed height. Bank changes at once where an arc starts or ends (no
roll transition: positions and heading are continuous, turn rate is not). Terrain is flat at
the site's height; the geoid undulation (``TrafficParams.geoid_undulation_m``) turns
ellipsoidal heights into MSL, and a per-day QNH and ISA temperature deviation turn MSL into
barometric (pressure) altitude, which is what ADS-B's ``baroaltitude`` reports (so baro and
GNSS altitude differ by up to a few hundred m).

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
from dataclasses import dataclass, field, fields
from datetime import date, datetime, timedelta
from functools import lru_cache

import numpy as np

from dalek_assets.calibration.geodesy import site_frame
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES, AircraftType, aircraft_type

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

G = 9.80665
LANES = ("approach", "regional", "school", "overflight", "helicopter")

# Random stream ids (second entry of every seed sequence of this module).
_PLAN, _FLIGHT, _ENV, _FLEET = 101, 102, 103, 104

MAX_FLIGHT_S = 3 * 3600  # no simulated flight lasts longer (school sorties are the longest)
_SMOOTH_SIGMA_S = 4.0
_GROUND_SIGMA_S = 1.5
_GROUND_LEAD_S = 4.0  # the smoothed height leaves / meets the runway this long from a waypoint
_MAX_TURN = math.radians(120.0)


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


# ---------------------------------------------------------------------- barometric altitude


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


# -------------------------------------------------------------------------------- operators


@dataclass(frozen=True)
class Operator:
    """An aircraft operator as OpenSky's aircraft database names it."""

    icao: str
    iata: str
    name: str
    callsign: str
    country: str
    reg_suffix: str = ""
    flight_numbers: tuple[int, int] = (100, 2999)


OPERATORS: dict[str, Operator] = {
    o.icao: o
    for o in [
        Operator("JBU", "B6", "JetBlue Airways", "JETBLUE", "US", "JB"),
        Operator("DAL", "DL", "Delta Air Lines", "DELTA", "US", "DN"),
        Operator("AAL", "AA", "American Airlines", "AMERICAN", "US", "AA"),
        Operator("UAL", "UA", "United Airlines", "UNITED", "US", "UA"),
        Operator("SWA", "WN", "Southwest Airlines", "SOUTHWEST", "US", "WN"),
        Operator("NKS", "NK", "Spirit Airlines", "SPIRIT WINGS", "US", "NK"),
        Operator("ASA", "AS", "Alaska Airlines", "ALASKA", "US", "AS"),
        Operator("RPA", "YX", "Republic Airways", "BRICKYARD", "US", "YX", (3200, 4999)),
        Operator("EDV", "9E", "Endeavor Air", "ENDEAVOR", "US", "PQ", (4800, 5499)),
        Operator("JIA", "OH", "PSA Airlines", "BLUE STREAK", "US", "NN", (5000, 5999)),
        Operator("SKW", "OO", "SkyWest Airlines", "SKYWEST", "US", "SY", (3000, 5999)),
        Operator("PDT", "PT", "Piedmont Airlines", "PIEDMONT", "US", "PT", (4400, 4999)),
        Operator("JZA", "QK", "Jazz Aviation", "JAZZ", "CA", "", (7000, 8999)),
        Operator("ACA", "AC", "Air Canada", "AIR CANADA", "CA", "", (300, 999)),
        Operator("BAW", "BA", "British Airways", "SPEEDBIRD", "GB", "", (200, 299)),
        Operator("VIR", "VS", "Virgin Atlantic", "VIRGIN", "GB", "", (1, 199)),
        Operator("DLH", "LH", "Lufthansa", "LUFTHANSA", "DE", "", (400, 599)),
        Operator("AFR", "AF", "Air France", "AIRFRANS", "FR", "", (300, 399)),
        Operator("KLM", "KL", "KLM Royal Dutch Airlines", "KLM", "NL", "", (600, 699)),
        Operator("EIN", "EI", "Aer Lingus", "SHAMROCK", "IE", "", (130, 199)),
        Operator("ICE", "FI", "Icelandair", "ICEAIR", "IS", "", (600, 699)),
        Operator("EJA", "1I", "NetJets", "EXECJET", "US", "QS", (100, 999)),
        Operator("LXJ", "", "Flexjet", "FLEXJET", "US", "FX", (400, 599)),
    ]
}

# (operator, {type: weight}) for each fleet category; operator "" = private / no operator.
_AIRLINE_MIX: dict[str, list[tuple[str, dict[str, float]]]] = {
    "airliner": [
        ("JBU", {"A320": 4, "A321": 3, "A21N": 2, "A20N": 1}),
        ("DAL", {"A321": 3, "B738": 2, "A319": 2, "A320": 1}),
        ("AAL", {"A321": 3, "B738": 4, "A319": 2}),
        ("UAL", {"B738": 3, "B39M": 3, "A320": 2, "A319": 1}),
        ("SWA", {"B737": 4, "B738": 3}),
        ("NKS", {"A20N": 3, "A320": 2, "A21N": 1}),
        ("ASA", {"B39M": 2, "B738": 2}),
        ("ACA", {"A320": 2, "A321": 1}),
        ("EIN", {"A21N": 2}),
        ("ICE", {"B39M": 2}),
    ],
    "regional": [
        ("RPA", {"E75L": 4, "E170": 2}),
        ("EDV", {"CRJ9": 4}),
        ("JIA", {"CRJ9": 4}),
        ("SKW", {"E75L": 3, "CRJ9": 1}),
        ("PDT", {"E145": 3}),
        ("JZA", {"DH8D": 2}),
    ],
    "widebody": [
        ("BAW", {"B772": 2, "B77W": 1, "B789": 2}),
        ("VIR", {"A333": 2, "B789": 2}),
        ("DLH", {"A333": 2, "A359": 2}),
        ("AFR", {"B77W": 2, "A359": 2, "B772": 1}),
        ("KLM", {"B789": 2, "B772": 1, "A333": 1}),
        ("EIN", {"A333": 2}),
        ("ICE", {"B763": 2}),
        ("ACA", {"B789": 2, "A333": 1}),
        ("DAL", {"B763": 2, "A333": 2, "A359": 2}),
        ("UAL", {"B772": 2, "B763": 2, "B789": 2}),
        ("AAL", {"B772": 1, "B77W": 1, "B789": 2}),
    ],
}
_GA_MIX = {"C172": 3, "PA28": 2, "SR22": 2, "C182": 1.5, "BE36": 1, "DA40": 1}
_SCHOOL_MIX = {"C172": 5, "PA28": 3, "DA40": 2}
_BIZJET_MIX = [("EJA", {"C56X": 2, "E55P": 1, "CL35": 2}), ("LXJ", {"E55P": 2, "CL35": 1}),
               ("", {"C56X": 2, "E55P": 2, "CL35": 1})]
_HELI_MIX = {"R44": 5.5, "EC35": 4, "S76": 0.5}

# ICAO 24-bit address blocks by country of registration.
_ICAO_BLOCKS = {
    "US": (0xA00001, 0xADF7C7),
    "CA": (0xC00001, 0xC3FFFF),
    "GB": (0x400000, 0x43FFFF),
    "DE": (0x3C0000, 0x3FFFFF),
    "FR": (0x380000, 0x3BFFFF),
    "NL": (0x480000, 0x487FFF),
    "IE": (0x4CA000, 0x4CAFFF),
    "IS": (0x4CC000, 0x4CCFFF),
}
_REG_PREFIX = {"GB": "G-", "DE": "D-A", "FR": "F-H", "NL": "PH-", "IE": "EI-", "IS": "TF-"}
_LETTERS = np.array(list("ABCDEFGHJKLMNPQRSTUVWXYZ"))  # N-numbers use no I or O
_ALL_LETTERS = np.array(list("ABCDEFGHIJKLMNOPQRSTUVWXYZ"))


def _registration(rng: np.random.Generator, country: str, suffix: str) -> str:
    if country == "US":
        if suffix:
            return f"N{rng.integers(100, 1000)}{suffix}"
        digits = str(rng.integers(1, 10)) + "".join(map(str, rng.integers(0, 10, 3)))
        n_letters = int(rng.choice([0, 1, 2], p=[0.3, 0.3, 0.4]))
        body = digits[: 5 - n_letters] if n_letters else digits + str(rng.integers(0, 10))
        return "N" + body[: 5 - n_letters] + "".join(rng.choice(_LETTERS, n_letters))
    if country == "CA":
        return "C-" + str(rng.choice(["F", "G"])) + "".join(rng.choice(_ALL_LETTERS, 3))
    n = 4 if country == "GB" else 3
    return _REG_PREFIX[country] + "".join(rng.choice(_ALL_LETTERS, n))


@dataclass(frozen=True)
class _Fleet:
    """Columns of every aircraft that can appear (one row per icao24)."""

    icao24: np.ndarray
    registration: np.ndarray
    typecode: np.ndarray
    operator: np.ndarray
    group: np.ndarray  # airline / ga / bizjet / school / heli
    category: np.ndarray
    parity: np.ndarray


def _fleet_sizes(p: TrafficParams) -> tuple[tuple[str, str, int], ...]:
    """(group, category, n) with each day-parity half >= 4x the mean daily demand."""
    daily = {lane: float(np.sum(r)) for lane, r in expected_hourly_rates(p).items()}
    a, o, r = daily["approach"], daily["overflight"], daily["regional"]
    return (
        ("airline", "airliner", max(600, int(8 * (0.62 * a + 0.55 * o)))),
        ("airline", "regional", max(300, int(8 * 0.30 * a))),
        ("airline", "widebody", max(300, int(8 * (0.08 * a + 0.45 * o)))),
        ("ga", "light", max(400, int(8 * r))),
        ("bizjet", "regional", max(150, int(8 * r * p.bizjet_share_evening))),
        ("school", "light", max(100, int(8 * daily["school"]))),
        ("heli", "rotorcraft", max(60, int(8 * daily["helicopter"]))),
    )


@lru_cache(maxsize=8)
def _fleet(seed: int, sizes: tuple[tuple[str, str, int], ...]) -> _Fleet:
    """Draw the fleet once per seed: unique addresses in each country's block, unique
    registrations, types by operator mix. Alternate rows go to even and odd days."""
    rng = np.random.default_rng([seed, _FLEET])
    cols: dict[str, list] = {k: [] for k in ("icao24", "reg", "type", "op", "group", "cat", "par")}
    used_addr: set[int] = set()
    used_reg: set[str] = set()
    for group, cat, n in sizes:
        if group == "airline":
            mix = _AIRLINE_MIX[cat]
        elif group == "bizjet":
            mix = _BIZJET_MIX
        else:
            mix = [("", {"ga": _GA_MIX, "school": _SCHOOL_MIX, "heli": _HELI_MIX}[group])]
        pairs = [(op, t, w) for op, types in mix for t, w in types.items()]
        weights = np.array([w for *_, w in pairs], dtype=float)
        picks = rng.choice(len(pairs), size=n, p=weights / weights.sum())
        for i, k in enumerate(picks):
            op, typecode, _ = pairs[k]
            country = OPERATORS[op].country if op else "US"
            suffix = OPERATORS[op].reg_suffix if op else ""
            lo, hi = _ICAO_BLOCKS[country]
            addr = int(rng.integers(lo, hi + 1))
            while addr in used_addr:
                addr = int(rng.integers(lo, hi + 1))
            used_addr.add(addr)
            reg = _registration(rng, country, suffix)
            while reg in used_reg:
                reg = _registration(rng, country, suffix)
            used_reg.add(reg)
            for key, val in (("icao24", f"{addr:06x}"), ("reg", reg), ("type", typecode),
                             ("op", op), ("group", group), ("cat", cat), ("par", i % 2)):
                cols[key].append(val)
    return _Fleet(
        icao24=np.array(cols["icao24"]),
        registration=np.array(cols["reg"]),
        typecode=np.array(cols["type"]),
        operator=np.array(cols["op"]),
        group=np.array(cols["group"]),
        category=np.array(cols["cat"]),
        parity=np.array(cols["par"], dtype=np.int8),
    )


def fleet_table(seed: int, params: TrafficParams | None = None) -> dict[str, np.ndarray]:
    """The aircraft that can appear with this seed (icao24, registration, typecode, operator,
    group, category): the population the aircraft database describes."""
    f = _fleet(int(seed), _fleet_sizes(params or TrafficParams()))
    return {k.name: getattr(f, k.name) for k in fields(f)}


# ------------------------------------------------------------------------------- geometry


def _unit(bearing_rad: float) -> np.ndarray:
    """ENU horizontal unit vector of a bearing (radians clockwise from north)."""
    return np.array([math.sin(bearing_rad), math.cos(bearing_rad)])


def _bearing(v) -> float:
    return math.atan2(v[0], v[1])


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _turn_radius(v: float, bank_deg: float) -> float:
    return v * v / (G * math.tan(math.radians(bank_deg)))


@dataclass
class _Route:
    """Waypoints of one flight: ENU position, height (ellipsoidal), speed, bank, on ground."""

    pts: list = field(default_factory=list)

    def add(self, xy, h: float, v: float, bank: float = 25.0, ground: bool = False) -> None:
        self.pts.append((float(xy[0]), float(xy[1]), float(h), max(float(v), 1.0),
                         float(bank), bool(ground)))

    @property
    def last(self) -> np.ndarray:
        return np.array(self.pts[-1][:2])

    @property
    def last_h(self) -> float:
        return self.pts[-1][2]

    @property
    def heading(self) -> float:
        d = np.array(self.pts[-1][:2]) - np.array(self.pts[-2][:2])
        return _bearing(d)


def _split_turns(pts: list) -> list:
    """Drop repeated points and split corners sharper than 120 deg into two (a corner of
    nearly 180 deg cannot be rounded inside its legs)."""
    clean = [pts[0]]
    for p in pts[1:]:
        if math.hypot(p[0] - clean[-1][0], p[1] - clean[-1][1]) > 0.5:
            clean.append(p)
    out = [clean[0]]
    queue = list(clean[1:])
    guard = 0
    while queue:
        cur = queue.pop(0)
        if not queue:
            out.append(cur)
            break
        nxt = queue[0]
        prev = out[-1]
        u_in = np.array(cur[:2]) - np.array(prev[:2])
        u_out = np.array(nxt[:2]) - np.array(cur[:2])
        theta = float(_wrap(_bearing(u_out) - _bearing(u_in)))
        guard += 1
        if abs(theta) <= _MAX_TURN or guard > 10 * len(pts):
            out.append(cur)
            continue
        r = _turn_radius(cur[3], cur[4])
        e = r * math.tan(abs(theta) / 4)
        psi_in = _bearing(u_in)
        pa = np.array(cur[:2]) + e * _unit(psi_in)
        pb = pa + 2 * e * _unit(psi_in + theta / 2)
        out.append((pa[0], pa[1], *cur[2:]))
        queue.insert(0, (pb[0], pb[1], *cur[2:]))
    return out


@dataclass(frozen=True)
class _Path:
    """Lines and arcs (start distance, length, start point, start bearing, curvature) and the
    waypoint knots (distance, height, speed, on ground) along them."""

    s0: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    psi0: np.ndarray
    kappa: np.ndarray
    knot_s: np.ndarray
    knot_h: np.ndarray
    knot_v: np.ndarray
    knot_ground: np.ndarray

    def eval(self, s: np.ndarray):
        idx = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.s0) - 1)
        d = s - self.s0[idx]
        psi0 = self.psi0[idx]
        k = self.kappa[idx]
        psi = psi0 + k * d
        curved = k != 0
        ks = np.where(curved, k, 1.0)
        x = self.x0[idx] + np.where(curved, (np.cos(psi0) - np.cos(psi)) / ks, d * np.sin(psi0))
        y = self.y0[idx] + np.where(curved, (np.sin(psi) - np.sin(psi0)) / ks, d * np.cos(psi0))
        return x, y, psi, k


def _build_path(route: _Route) -> _Path:
    """Round each corner into the arc of radius v^2 / (g tan(bank)) tangent to both legs,
    shrinking radii where two arcs would not fit on the leg between them."""
    pts = _split_turns(route.pts)
    n = len(pts)
    if n < 2:
        raise ValueError("a route needs at least two distinct waypoints")
    P = np.array([p[:2] for p in pts])
    h = np.array([p[2] for p in pts])
    v = np.array([p[3] for p in pts])
    bank = np.array([p[4] for p in pts])
    ground = np.array([p[5] for p in pts])
    legs = np.diff(P, axis=0)
    L = np.hypot(legs[:, 0], legs[:, 1])
    psi = np.arctan2(legs[:, 0], legs[:, 1])
    theta = np.zeros(n)
    theta[1:-1] = _wrap(psi[1:] - psi[:-1])
    r = v * v / (G * np.tan(np.radians(bank)))
    T = r * np.tan(np.abs(theta) / 2)
    fit = np.minimum(1.0, L / np.maximum(T[:-1] + T[1:], 1e-9))
    scale = np.ones(n)
    scale[1:-1] = np.minimum(fit[:-1], fit[1:])
    T *= scale
    r *= scale
    prims: list[tuple[float, float, float, float, float]] = []  # s0, x0, y0, psi0, kappa
    knots = [0.0]
    s = 0.0
    cur = P[0]
    for i in range(1, n - 1):
        u_in = legs[i - 1] / L[i - 1]
        u_out = legs[i] / L[i]
        a = P[i] - T[i] * u_in
        length = float(np.hypot(*(a - cur)))
        if length > 1e-9:
            prims.append((s, cur[0], cur[1], psi[i - 1], 0.0))
            s += length
        arc = float(r[i] * abs(theta[i]))
        if arc > 1e-9:
            prims.append((s, a[0], a[1], psi[i - 1], math.copysign(1.0 / r[i], theta[i])))
        knots.append(s + arc / 2)
        s += arc
        cur = P[i] + T[i] * u_out
    prims.append((s, cur[0], cur[1], psi[-1], 0.0))
    knots.append(s + float(np.hypot(*(P[-1] - cur))))
    pr = np.array(prims)
    ks = np.array(knots)
    keep = np.concatenate([[True], np.diff(ks) > 1e-6])
    return _Path(
        s0=pr[:, 0], x0=pr[:, 1], y0=pr[:, 2], psi0=pr[:, 3], kappa=pr[:, 4],
        knot_s=ks[keep], knot_h=h[keep], knot_v=v[keep], knot_ground=ground[keep],
    )


def _smooth(h: np.ndarray, sigma: float) -> np.ndarray:
    rad = int(math.ceil(3 * sigma))
    kern = np.exp(-0.5 * (np.arange(-rad, rad + 1) / sigma) ** 2)
    return np.convolve(np.pad(h, rad, mode="edge"), kern / kern.sum(), mode="valid")


def _kinematics(path: _Path, t0: float, ground_h: float):
    """Sample a path on the integer-second grid from ``t0``: constant acceleration between
    knots; heights smoothed (Gaussian, sigma 4 s in the air, 1.5 s within ~10 s of ground
    roll, so vertical acceleration stays < ~0.1 g aloft and rotation/flare take a few s).
    The aircraft is on the ground where its waypoints say so and the smoothed height has come
    down to the runway (the smoothing lifts off ~4 s before the lift-off waypoint and touches
    down ~4 s after the touchdown waypoint; the procedures place their waypoints for that)."""
    sk, vk, hk, gk = path.knot_s, path.knot_v, path.knot_h, path.knot_ground
    ds = np.diff(sk)
    v0, v1 = vk[:-1], vk[1:]
    dt = 2.0 * ds / (v0 + v1)
    tk = np.concatenate([[0.0], np.cumsum(dt)])
    grid = np.arange(math.ceil(t0), math.floor(t0 + tk[-1]) + 1, dtype=np.float64)
    tau = grid - t0
    seg = np.clip(np.searchsorted(tk, tau, side="right") - 1, 0, len(ds) - 1)
    tl = tau - tk[seg]
    acc = (v1 * v1 - v0 * v0) / (2.0 * ds)
    s = np.minimum(sk[seg] + v0[seg] * tl + 0.5 * acc[seg] * tl * tl, sk[seg + 1])
    speed = v0[seg] + acc[seg] * tl
    h_lin = np.interp(s, sk, hk)
    flagged = gk[seg] & gk[seg + 1]
    h = _smooth(h_lin, _SMOOTH_SIGMA_S)
    if flagged.any():
        idx = np.flatnonzero(flagged)
        pos = np.clip(np.searchsorted(idx, np.arange(grid.size)), 1, idx.size - 1)
        near = np.minimum(np.abs(np.arange(grid.size) - idx[pos - 1]),
                          np.abs(np.arange(grid.size) - idx[np.minimum(pos, idx.size - 1)]))
        if idx.size == 1:
            near = np.abs(np.arange(grid.size) - idx[0])
        wgt = np.clip((near - 2 * _SMOOTH_SIGMA_S) / (2 * _SMOOTH_SIGMA_S), 0.0, 1.0)
        h = wgt * h + (1 - wgt) * _smooth(h_lin, _GROUND_SIGMA_S)
    h = np.maximum(h, ground_h)
    on_ground = flagged & (h - ground_h < 0.05)
    h[on_ground] = ground_h
    x, y, psi, kappa = path.eval(s)
    return grid, x, y, psi, speed, h, on_ground, kappa


# ----------------------------------------------------------------------------- the world


@dataclass(frozen=True)
class _DayEnv:
    """The day's conditions the traffic responds to (drawn from its own stream)."""

    qnh_hpa: float
    isa_dev_k: float
    wind_toward_deg: float  # upper-level wind, the direction it blows toward
    wind_mps: float
    west_flow: bool  # regional airport: runway 28 (west) in use


def _day_env(seed: int, day: date, p: TrafficParams) -> _DayEnv:
    rng = np.random.default_rng([seed, _ENV, day.toordinal()])
    doy = day.timetuple().tm_yday
    seasonal = -3.0 - 5.0 * math.cos(2 * math.pi * (doy - 20) / 365.25)
    return _DayEnv(
        qnh_hpa=float(np.clip(rng.normal(1016.0, 8.0), 995.0, 1035.0)),
        isa_dev_k=float(np.clip(seasonal + rng.normal(0.0, 3.0), -8.0, 8.0)),
        wind_toward_deg=float(rng.uniform(60.0, 120.0)),
        wind_mps=float(rng.uniform(15.0, 55.0)),
        west_flow=bool(rng.random() < p.west_flow_probability),
    )


@dataclass(frozen=True)
class _Runway:
    center: np.ndarray
    heading: float  # radians, direction of take-off and landing in use
    length: float

    @property
    def u(self) -> np.ndarray:
        return _unit(self.heading)

    @property
    def left(self) -> np.ndarray:
        return _unit(self.heading - math.pi / 2)

    def pt(self, along: float, left: float = 0.0) -> np.ndarray:
        return self.center + along * self.u + left * self.left


@dataclass(frozen=True)
class _World:
    params: TrafficParams
    ground: float  # ellipsoidal height of the (flat) terrain
    env: _DayEnv
    runway: _Runway

    def edge(self, origin, bearing: float) -> np.ndarray:
        """Where the ray from ``origin`` along ``bearing`` leaves the simulated domain."""
        o = np.asarray(origin, dtype=float)
        d = _unit(bearing)
        b = float(o @ d)
        R = self.params.domain_radius_m
        return o + (-b + math.sqrt(max(b * b - o @ o + R * R, 0.0))) * d


@dataclass(frozen=True)
class _Perf:
    """Speeds (m/s) and procedures of a type, light aircraft or jet."""

    v_app: float
    v_td: float
    v_rot: float
    v_climb: float
    v_pattern: float
    v_cruise: float
    climb: float
    descent: float
    accel: float
    decel: float
    pattern_agl: float
    downwind: float
    base: float
    glide: float
    td: float
    jet: bool

    @property
    def initial_climb(self) -> float:
        """Climb rate right after lift-off, capped so rotation stays gentle (< ~0.2 g)."""
        return min(0.8 * self.climb, 7.0)


def _perf(t: AircraftType) -> _Perf:
    va = t.approach_speed_mps
    if t.category in ("light", "rotorcraft"):
        return _Perf(va, 0.97 * va, 0.85 * va, 1.15 * va, 1.35 * va, t.cruise_speed_mps,
                     t.climb_rate_mps, 3.5, 1.5, 1.5, 300.0, 1200.0, 1500.0,
                     math.radians(4.0), 150.0, False)
    return _Perf(va, 0.97 * va, va, 1.3 * va, 1.3 * va, t.cruise_speed_mps, t.climb_rate_mps,
                 8.0, 2.0, 2.5, 450.0, 3500.0, 4000.0, math.radians(3.0), 300.0, True)


def _liftoff(route: _Route, w: _World, p: _Perf, along: float, v_from: float) -> float:
    """Accelerate on the runway from ``along`` until lift-off at the rotation speed; the last
    ground waypoint sits ``_GROUND_LEAD_S`` later (see :func:`_kinematics`)."""
    v_lo = p.v_rot + _GROUND_LEAD_S * p.accel
    a_lo = along + (v_lo**2 - v_from**2) / (2 * p.accel)
    route.add(w.runway.pt(a_lo), w.ground, v_lo, ground=True)
    return a_lo


def _takeoff(route: _Route, w: _World, p: _Perf) -> float:
    """Line up, roll at constant acceleration, lift off; returns the lift-off point (along)."""
    a0 = -w.runway.length / 2 + 30.0
    route.add(w.runway.pt(a0), w.ground, 3.0, ground=True)
    return _liftoff(route, w, p, a0, 3.0)


def _upwind_crosswind(route: _Route, w: _World, p: _Perf, a_lo: float) -> None:
    """Climb out on the runway heading, turn crosswind and onto the downwind leg."""
    rw, g = w.runway, w.ground
    h_cw = 0.7 * p.pattern_agl
    a_cw = max(rw.length / 2 + 300.0, a_lo + h_cw * p.v_climb / p.initial_climb)
    route.add(rw.pt(a_cw), g + h_cw, p.v_climb)
    route.add(rw.pt(a_cw, p.downwind), g + p.pattern_agl, p.v_pattern)


def _downwind_to_touchdown(route: _Route, w: _World, p: _Perf, touch_and_go: bool) -> float:
    """Downwind abeam the threshold, base, final on the glide path, touchdown, then either a
    full-stop roll-out or a touch-and-go (returns the new lift-off point, along the runway)."""
    rw, g = w.runway, w.ground
    thr = -rw.length / 2
    H = g + p.pattern_agl
    h_fc = g + (p.base + p.td) * math.tan(p.glide)
    h_base = H - (H - h_fc) * p.base / (p.base + p.downwind)
    route.add(rw.pt(thr, p.downwind), H, p.v_pattern)
    route.add(rw.pt(thr - p.base, p.downwind), h_base, 0.9 * p.v_pattern)
    route.add(rw.pt(thr - p.base), h_fc, 1.1 * p.v_app)
    route.add(rw.pt(thr), g + p.td * math.tan(p.glide), p.v_app)
    a_td = thr + p.td
    route.add(rw.pt(a_td), g, p.v_td, ground=True)
    a_set = a_td + _GROUND_LEAD_S * 0.98 * p.v_td  # where the wheels actually touch
    route.add(rw.pt(a_set), g, 0.96 * p.v_td, ground=True)
    if touch_and_go:
        v_slow = 0.85 * p.v_td
        a_roll = a_set + 250.0
        route.add(rw.pt(a_roll), g, v_slow, ground=True)
        return _liftoff(route, w, p, a_roll, v_slow)
    a_end = a_set + ((0.96 * p.v_td) ** 2 - 100.0) / (2 * p.decel)
    route.add(rw.pt(a_end), g, 10.0, ground=True)
    return a_end


def _pattern_entry(w: _World, p: _Perf) -> tuple[np.ndarray, np.ndarray]:
    """The 45 deg entry point of the downwind leg and the mid-downwind point it leads to."""
    rw = w.runway
    mid = rw.pt(0.0, p.downwind)
    k_len = 4_000.0 if p.jet else 1_500.0
    return mid + k_len * (rw.u + rw.left) / math.sqrt(2), mid


def _join_pattern(route: _Route, w: _World, p: _Perf) -> None:
    """From wherever the route is: head for a point on the extension of the 45 deg downwind
    entry (so the turn onto it never eats the leg), enter the downwind at pattern altitude,
    descending evenly over the way; the caller makes sure that descent fits the distance."""
    H = w.ground + p.pattern_agl
    entry, mid = _pattern_entry(w, p)
    far = mid + 3 * (entry - mid)
    d1 = float(np.hypot(*(far - route.last)))
    d2 = float(np.hypot(*(entry - far)))
    h0 = route.last_h
    route.add(far, H + max(h0 - H, 0.0) * d2 / (d1 + d2), p.v_pattern)
    route.add(entry, H, p.v_pattern)
    route.add(mid, H, p.v_pattern)


def _circuits(route, w, p, a_lo: float, n: int) -> None:
    """``n`` touch-and-go circuits after a lift-off, then one more circuit to a full stop."""
    for i in range(n + 1):
        _upwind_crosswind(route, w, p, a_lo)
        a_lo = _downwind_to_touchdown(route, w, p, touch_and_go=i < n)


def _feasible(h_from: float, h_to: float, dist: float, climb: float, descent: float,
              v: float) -> float:
    """``h_to`` limited to what the type can climb or descend over ``dist`` at speed ``v``."""
    up = h_from + 0.8 * dist * climb / v
    down = h_from - 0.8 * dist * descent / v
    return float(np.clip(h_to, down, up))


# ------------------------------------------------------------------------------ the lanes


def _route_approach(rng, w: _World, t: AircraftType) -> _Route:
    """Approach to the major airport: a straight descending lane abeam the site at a random
    CPA (site on its left), a turn onto the final course at the intermediate fix 20 km out,
    3 deg glide path from 11 km, landing and roll-out."""
    par, g, p = w.params, w.ground, _perf(t)
    m = np.array(par.major_airport_enu)
    u_f = _unit(math.radians(par.major_final_course_deg))
    fix = m - 20_000.0 * u_f
    rho = float(np.hypot(*fix))
    cpa = rng.uniform(*par.approach_cpa_m)
    phi = math.asin(min(cpa / rho, 0.99))
    w_dir = -fix / rho
    u = None
    for sgn in (1.0, -1.0):
        c, s = math.cos(sgn * phi), math.sin(sgn * phi)
        cand = -np.array([c * w_dir[0] - s * w_dir[1], s * w_dir[0] + c * w_dir[1]])
        to_site = -fix
        if cand[0] * to_site[1] - cand[1] * to_site[0] > 0:  # site on the left of the lane
            u = cand
    abeam = fix + float((-fix) @ u) * u
    entry = abeam - 40_000.0 * u
    route = _Route()
    route.add(entry, g + rng.uniform(3_000.0, 4_200.0), 128.0)
    route.add(abeam, g + rng.uniform(1_500.0, 2_400.0), 115.0)
    route.add(fix, g + rng.uniform(900.0, 1_050.0), 95.0)
    route.add(m - 11_000.0 * u_f, g + 11_000.0 * math.tan(p.glide), 80.0)
    route.add(m, g + 15.0, p.v_app)
    route.add(m + 300.0 * u_f, g, p.v_td, ground=True)
    a_set = 300.0 + _GROUND_LEAD_S * 0.98 * p.v_td
    route.add(m + a_set * u_f, g, 0.96 * p.v_td, ground=True)
    a_end = a_set + ((0.96 * p.v_td) ** 2 - 225.0) / (2 * p.decel)
    route.add(m + a_end * u_f, g, 15.0, ground=True)
    return route


def _route_regional(rng, w: _World, t: AircraftType, kind: str) -> _Route:
    """Regional airport: circuits with touch-and-goes, a departure to the domain edge, or an
    arrival from it through the traffic pattern."""
    g, p = w.ground, _perf(t)
    route = _Route()
    if kind == "circuit":
        a_lo = _takeoff(route, w, p)
        _circuits(route, w, p, a_lo, int(rng.integers(0, 3)))
    elif kind == "departure":
        a_lo = _takeoff(route, w, p)
        h1 = g + p.pattern_agl
        route.add(w.runway.pt(a_lo + p.pattern_agl * p.v_climb / p.initial_climb), h1, p.v_climb)
        exit_ = w.edge(route.last, rng.uniform(0, 2 * math.pi))
        v_exit = 128.0 if p.jet else 0.9 * p.v_cruise
        target = g + (rng.uniform(3_500, 6_000) if p.jet else rng.uniform(900, 2_500))
        dist = float(np.hypot(*(exit_ - route.last)))
        route.add(exit_, _feasible(h1, target, dist, p.climb, p.descent, v_exit), v_exit)
    else:
        entry = w.edge(w.runway.center, rng.uniform(0, 2 * math.pi))
        v_entry = 128.0 if p.jet else 0.9 * p.v_cruise
        extra = rng.uniform(2_000, 4_000) if p.jet else rng.uniform(600, 2_200)
        dist = float(np.hypot(*(entry - _pattern_entry(w, p)[0])))
        h_pat = g + p.pattern_agl
        # The highest entry from which the descent to the pattern still fits.
        h_entry = _feasible(h_pat, h_pat + extra, dist, p.descent, p.climb, v_entry)
        route.add(entry, h_entry, v_entry)
        _join_pattern(route, w, p)
        _downwind_to_touchdown(route, w, p, touch_and_go=False)
    return route


def _lead_out(v: float) -> float:
    """Straight before and after a manoeuvre, long enough for the adjacent (<= 120 deg,
    25 deg bank) turn."""
    return 300.0 + 1.8 * _turn_radius(1.1 * v, 25.0)


def _orbit(route: _Route, heading: float, v: float, bank: float, n_rev: int,
           direction: float, descend_m: float = 0.0) -> None:
    """Constant-bank 360 deg turn(s): an octagon whose corners round into an exact circle;
    ``descend_m`` > 0 makes it a descending spiral."""
    h = route.last_h
    r = _turn_radius(v, bank)
    u = _unit(heading)
    tan_pt = route.last + _lead_out(v) * u
    center = tan_pt + r * _unit(heading + direction * math.pi / 2)
    b_t = heading - direction * math.pi / 2
    rc = r / math.cos(math.pi / 8)
    n = 8 * n_rev
    for k in range(n):
        b = b_t + direction * (k + 0.5) * math.pi / 4
        route.add(center + rc * _unit(b), h - descend_m * (k + 1) / n, v, bank)
    route.add(tan_pt + _lead_out(v) * u, h - descend_m, v, bank)


def _s_turns(route: _Route, heading: float, v: float, bank: float, n: int,
             direction: float) -> None:
    """Alternating half circles across a line (ground-reference S-turns)."""
    h = route.last_h
    r = _turn_radius(v, bank)
    rc = r / math.cos(math.pi / 8)
    tan_pt = route.last + _lead_out(v) * _unit(heading)
    for _ in range(n):
        center = tan_pt + r * _unit(heading + direction * math.pi / 2)
        b_t = heading - direction * math.pi / 2
        for k in range(4):
            route.add(center + rc * _unit(b_t + direction * (k + 0.5) * math.pi / 4), h, v, bank)
        tan_pt = center + r * _unit(b_t + direction * math.pi)
        heading += math.pi
        direction = -direction
    route.add(tan_pt + _lead_out(v) * _unit(heading), h, v, bank)


def _route_school(rng, w: _World, t: AircraftType) -> _Route:
    """Training sortie: depart, transit to the practice area, 25-50 min of manoeuvres at
    600-1500 m AGL, return to the pattern, 0-2 touch-and-goes, full stop."""
    par, g, p = w.params, w.ground, _perf(t)
    route = _Route()
    a_lo = _takeoff(route, w, p)
    route.add(w.runway.pt(a_lo + p.pattern_agl * p.v_climb / p.initial_climb),
              g + p.pattern_agl, p.v_climb)
    R = par.school_area_radius_m
    zone = np.array(par.school_area_enu) + R / 3 * rng.uniform(-1, 1, 2)
    v_cr = 0.85 * p.v_cruise
    to_zone = route.last - zone
    entry = zone + R * to_zone / float(np.hypot(*to_zone))
    dist = float(np.hypot(*(entry - route.last)))
    h_area = _feasible(route.last_h, g + rng.uniform(700, 1_300), dist, p.climb, p.descent, v_cr)
    route.add(entry, h_area, v_cr)
    target_s = rng.uniform(25, 50) * 60.0
    spent = 0.0
    while spent < target_s:
        here, h_here, heading = route.last, route.last_h, route.heading
        far = float(np.hypot(*(here - zone))) > 1.2 * R
        choice = "leg" if far else rng.choice(["leg", "orbit", "s_turns"], p=[0.55, 0.25, 0.2])
        if choice == "orbit":
            v = 0.8 * p.v_cruise
            n_rev = int(rng.integers(1, 3))
            _orbit(route, heading, v, 45.0, n_rev, float(rng.choice([-1.0, 1.0])))
            spent += (2 * math.pi * _turn_radius(v, 45.0) * n_rev + 600.0) / v
        elif choice == "s_turns":
            v = 0.8 * p.v_cruise
            n = int(rng.integers(4, 7))
            _s_turns(route, heading, v, 30.0, n, float(rng.choice([-1.0, 1.0])))
            spent += (math.pi * _turn_radius(v, 30.0) * n + 600.0) / v
        else:
            for _ in range(20):
                q = zone + R * math.sqrt(rng.random()) * _unit(rng.uniform(0, 2 * math.pi))
                if float(np.hypot(*(q - here))) > 2_500.0:
                    break
            v = 0.65 * p.v_cruise if rng.random() < 0.15 else v_cr
            dist = float(np.hypot(*(q - here)))
            h_new = h_here
            if rng.random() < 0.5:
                # The faster end sets the vertical rate; rounded corners shorten the leg.
                v_ref = max(v, route.pts[-1][3])
                d_eff = max(dist - 2.2 * _turn_radius(1.1 * v_ref, 25.0), 0.25 * dist)
                h_new = _feasible(h_here, g + rng.uniform(600, 1_500), d_eff, p.climb, 3.0,
                                  v_ref)
            route.add(q, h_new, v)
            spent += dist / v
    # Spiral down first if the straight way home is too short to lose the height.
    entry, _ = _pattern_entry(w, p)
    home = float(np.hypot(*(route.last - entry)))
    excess = route.last_h - (g + p.pattern_agl) - 0.8 * home * p.descent / v_cr
    if excess > 0:
        v = 0.8 * p.v_cruise
        per_rev = 0.8 * 2 * math.pi * _turn_radius(v, 30.0) * p.descent / v
        n_rev = math.ceil(excess / per_rev)
        _orbit(route, route.heading, v, 30.0, n_rev, float(rng.choice([-1.0, 1.0])), excess)
    _join_pattern(route, w, p)
    n_tg = int(rng.choice([0, 1, 2], p=[0.4, 0.4, 0.2]))
    a_lo = _downwind_to_touchdown(route, w, p, touch_and_go=n_tg > 0)
    if n_tg:
        _circuits(route, w, p, a_lo, n_tg - 1)
    return route


def _route_overflight(rng, w: _World, t: AircraftType) -> _Route:
    """Straight level track at a cruise flight level (odd thousands eastbound, even westbound,
    FL320-FL370), ground speed = cruise airspeed + the day's upper wind along the track."""
    par, env = w.params, w.env
    base = rng.choice([60.0, 240.0, 25.0, 205.0], p=[0.3, 0.3, 0.2, 0.2])
    brg = math.radians((base + rng.normal(0.0, 4.0)) % 360.0)
    u = _unit(brg)
    abeam = rng.uniform(-1, 1) * par.overflight_offset_m * _unit(brg + math.pi / 2)
    eastbound = math.sin(brg) >= 0
    fl = rng.choice([330, 350, 370] if eastbound else [320, 340, 360])
    h_msl = float(msl_from_pressure_altitude(fl * 100 * 0.3048, env.qnh_hpa, env.isa_dev_k))
    h = h_msl + par.geoid_undulation_m
    wind = env.wind_mps * float(_unit(math.radians(env.wind_toward_deg)) @ u)
    v = t.cruise_speed_mps * rng.uniform(0.97, 1.03) + wind
    half = par.domain_radius_m + 5_000.0
    route = _Route()
    for a in (-half, 0.0, half):
        route.add(abeam + a * u, h, v)
    return route


def _route_helicopter(rng, w: _World, t: AircraftType) -> _Route:
    """Low transit across the domain through one or two points within 15 km of the site."""
    g = w.ground
    v = 0.85 * t.cruise_speed_mps
    b_in = rng.uniform(0, 2 * math.pi)
    b_out = b_in + math.pi + rng.uniform(-1.2, 1.2)
    route = _Route()
    route.add(w.edge((0.0, 0.0), b_in), g + rng.uniform(150, 450), v, 20.0)
    for _ in range(int(rng.integers(1, 3))):
        q = 15_000.0 * math.sqrt(rng.random()) * _unit(rng.uniform(0, 2 * math.pi))
        route.add(q, g + rng.uniform(150, 450), v, 20.0)
    route.add(w.edge((0.0, 0.0), b_out), g + rng.uniform(150, 450), v, 20.0)
    return route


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
    rng = np.random.default_rng([seed, _PLAN, day.toordinal()])
    fleet = _fleet(int(seed), _fleet_sizes(p))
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
    fleet = _fleet(int(seed), _fleet_sizes(p))
    env = _day_env(seed, day, p)
    rw_heading = math.radians(p.regional_runway_heading_deg + (180.0 if env.west_flow else 0.0))
    world = _World(p, float(site.height_m), env,
                   _Runway(np.array(p.regional_airport_enu), rw_heading,
                           p.regional_runway_length_m))
    frame = site_frame(site)
    out = []
    for spec in specs:
        rng = np.random.default_rng([seed, _FLIGHT, day.toordinal(), spec.lane_index, spec.k])
        typecode = str(fleet.typecode[spec.fleet_row])
        ac = AIRCRAFT_TYPES[typecode]
        if spec.lane == "approach":
            route = _route_approach(rng, world, ac)
        elif spec.lane == "regional":
            route = _route_regional(rng, world, ac, spec.kind)
        elif spec.lane == "school":
            route = _route_school(rng, world, ac)
        elif spec.lane == "overflight":
            route = _route_overflight(rng, world, ac)
        else:
            route = _route_helicopter(rng, world, ac)
        grid, x, y, psi, speed, h, on_ground, _ = _kinematics(
            _build_path(route), spec.t0, world.ground)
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
