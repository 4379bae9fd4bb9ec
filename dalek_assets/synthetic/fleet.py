"""The aircraft that can appear at the synthetic site: operators, fleet mixes, identities.

Paper, section "Performance Evaluations Using ADS-B-Equipped Aircraft": the ADS-B matches name
each aircraft by its ICAO 24-bit address and, through OpenSky's aircraft database, its type and
operator. The fleet is drawn once per seed (``default_rng([seed, FLEET_STREAM])``): unique
addresses inside each country's ICAO block, unique registrations in the country's format, and
types by each operator's mix; alternate rows go to even and odd days, so consecutive days draw
from disjoint halves and a day's list never repeats an ``icao24``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np

from dalek_assets.synthetic.traffic_params import FLEET_STREAM, TrafficParams, expected_hourly_rates

__all__ = ["OPERATORS", "Fleet", "Operator", "draw_fleet", "fleet_sizes", "fleet_table"]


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
class Fleet:
    """Columns of every aircraft that can appear (one row per icao24)."""

    icao24: np.ndarray
    registration: np.ndarray
    typecode: np.ndarray
    operator: np.ndarray
    group: np.ndarray  # airline / ga / bizjet / school / heli
    category: np.ndarray
    parity: np.ndarray


def fleet_sizes(p: TrafficParams) -> tuple[tuple[str, str, int], ...]:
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
def draw_fleet(seed: int, sizes: tuple[tuple[str, str, int], ...]) -> Fleet:
    """Draw the fleet once per seed: unique addresses in each country's block, unique
    registrations, types by operator mix. Alternate rows go to even and odd days."""
    rng = np.random.default_rng([seed, FLEET_STREAM])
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
    return Fleet(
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
    f = draw_fleet(int(seed), fleet_sizes(params or TrafficParams()))
    return {k.name: getattr(f, k.name) for k in fields(f)}
