"""Ground-truth traffic of the synthetic site (paper, "Performance Evaluations Using
ADS-B-Equipped Aircraft": lanes, schedules, sizes): determinism, daily pattern, geometry and
physically consistent kinematics."""

from __future__ import annotations

import dataclasses
from datetime import date, timedelta

import numpy as np
import pyproj
import pytest

from dalek_assets.calibration.geodesy import site_frame
from dalek_assets.site import load_site
from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES, CATEGORIES
from dalek_assets.synthetic.traffic import (
    LANES,
    Flight,
    TrafficParams,
    expected_hourly_rates,
    msl_from_pressure_altitude,
    pressure_altitude,
    simulate_flights,
    simulate_period,
)

SITE = load_site()
DAY = date(2024, 1, 16)
GEOD = pyproj.Geod(ellps="WGS84")

REQUIRED = {
    "light": ["C172", "PA28", "SR22", "DA40", "C182", "BE36"],
    "regional": ["E145", "E170", "E75L", "CRJ9", "DH8D"],
    "airliner": ["A319", "A320", "A321", "B737", "B738", "B39M", "A20N", "A21N"],
    "widebody": ["B763", "B772", "B77W", "B789", "A333", "A359"],
    "rotorcraft": ["R44", "EC35", "S76"],
}


@pytest.fixture(scope="module")
def flights() -> list[Flight]:
    return simulate_flights(SITE, DAY, seed=0)


@pytest.fixture(scope="module")
def three_days() -> dict[date, list[Flight]]:
    days = [DAY + timedelta(days=i) for i in range(3)]
    return {d: simulate_flights(SITE, d, seed=0) for d in days}


def _local_hour(t: float) -> int:
    from datetime import datetime

    return datetime.fromtimestamp(t, SITE.tz).hour


def _enu(f: Flight) -> np.ndarray:
    return site_frame(SITE).geodetic_to_enu(f.lat, f.lon, f.alt_geo_m)


def _same(a: Flight, b: Flight) -> bool:
    arrays = ("t", "lat", "lon", "alt_geo_m", "alt_baro_m", "velocity", "heading", "vertrate",
              "on_ground")
    return (a.icao24, a.callsign, a.typecode, a.lane, a.flight_id) == (
        b.icao24, b.callsign, b.typecode, b.lane, b.flight_id
    ) and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in arrays)


def test_aircraft_types_have_real_dimensions():
    for category, codes in REQUIRED.items():
        for code in codes:
            t = AIRCRAFT_TYPES[code]
            assert t.category == category
            assert t.size_m == max(t.length_m, t.wingspan_m)
    assert {t.category for t in AIRCRAFT_TYPES.values()} <= set(CATEGORIES)
    # Spot checks against the manufacturers' figures.
    assert AIRCRAFT_TYPES["C172"].wingspan_m == pytest.approx(11.0, abs=0.05)
    assert AIRCRAFT_TYPES["B738"].length_m == pytest.approx(39.47, abs=0.05)
    assert AIRCRAFT_TYPES["B77W"].size_m == pytest.approx(73.86, abs=0.05)
    assert AIRCRAFT_TYPES["A359"].wingspan_m == pytest.approx(64.75, abs=0.05)
    sizes = {c: [AIRCRAFT_TYPES[k].size_m for k in REQUIRED[c]] for c in REQUIRED}
    assert max(sizes["light"]) < min(sizes["regional"]) < max(sizes["airliner"])
    assert max(sizes["airliner"]) < min(sizes["widebody"])


def test_flight_fields(flights):
    assert 200 < len(flights) < 450
    ids = [f.icao24 for f in flights]
    assert len(set(ids)) == len(ids), "icao24 repeats within a day"
    for f in flights:
        assert len(f.icao24) == 6 and int(f.icao24, 16) >= 0
        assert f.lane in LANES and f.typecode in AIRCRAFT_TYPES
        assert f.t.dtype == np.float64 and np.all(np.diff(f.t) == 1.0)
        assert np.all(f.t == np.round(f.t))
        n = len(f.t)
        for k in ("lat", "lon", "alt_geo_m", "alt_baro_m", "velocity", "heading", "vertrate"):
            arr = getattr(f, k)
            assert arr.shape == (n,) and np.all(np.isfinite(arr)), (f.flight_id, k)
        assert f.on_ground.dtype == bool and f.on_ground.shape == (n,)
        assert np.all((f.heading >= 0) & (f.heading < 360))
        assert f.size_m == AIRCRAFT_TYPES[f.typecode].size_m
        assert f.alt_geo_m.min() >= SITE.height_m - 1e-9
    t0, t1 = _day_bounds(DAY)
    assert all(f.end >= t0 and f.start < t1 for f in flights)


def _day_bounds(day: date) -> tuple[float, float]:
    from datetime import datetime, time

    a = datetime.combine(day, time(0), tzinfo=SITE.tz).timestamp()
    b = datetime.combine(day + timedelta(days=1), time(0), tzinfo=SITE.tz).timestamp()
    return a, b


def test_deterministic_and_independent_of_neighbours(flights, three_days):
    again = simulate_flights(SITE, DAY, seed=0)
    assert len(again) == len(flights) and all(map(_same, again, flights))
    # The same day inside a multi-day run: identical flights (simulated in another order).
    period = {f.flight_id: f for f in simulate_period(SITE, [DAY + timedelta(1), DAY], 0)}
    for f in flights:
        if f.flight_id in period:
            assert _same(period[f.flight_id], f)
    assert {f.flight_id for f in flights} <= set(period)
    assert all(map(_same, three_days[DAY], flights))
    other = simulate_flights(SITE, DAY, seed=1)
    assert [f.icao24 for f in other] != [f.icao24 for f in flights]
    # A midnight crosser is in both days' lists, once in the period.
    t_mid = _day_bounds(DAY + timedelta(1))[0]
    crossers = [f for f in three_days[DAY + timedelta(1)] if f.start < t_mid]
    own = {f.flight_id: f for f in three_days[DAY]}
    for f in crossers:
        assert _same(own[f.flight_id], f)


def test_daily_pattern(three_days):
    """Per-lane counts by local start hour over three days, against the model's rates."""
    counts = {lane: np.zeros(24, dtype=int) for lane in LANES}
    for day, fl in three_days.items():
        t0, _ = _day_bounds(day)
        for f in fl:
            if f.start >= t0:  # the day's own flights
                counts[f.lane][_local_hour(f.start)] += 1
    rates = expected_hourly_rates()
    print("\nflights per local start hour over 3 days")
    print("lane        " + " ".join(f"{h:3d}" for h in range(24)) + "  total expected")
    for lane in LANES:
        print(f"{lane:<11} " + " ".join(f"{c:3d}" for c in counts[lane])
              + f"  {counts[lane].sum():5d} {3 * rates[lane].sum():8.1f}")
    for lane in LANES:
        exp = 3 * rates[lane].sum()
        assert abs(counts[lane].sum() - exp) < 4 * np.sqrt(exp) + 2, lane
    a = counts["approach"]
    assert 16 <= int(np.argmax(a)) <= 20
    assert a[17:21].mean() > 2.0 * a[7:16].mean()
    s = counts["school"]
    assert s[9:16].sum() >= 0.7 * s.sum()
    assert s[np.r_[0:6, 20:24]].sum() == 0
    o = counts["overflight"]
    assert o[1:5].mean() < 0.5 * o[8:21].mean()


def test_overflights_high_and_level(flights):
    over = [f for f in flights if f.lane == "overflight"]
    assert len(over) > 50
    for f in over:
        assert np.all((f.alt_geo_m > 9_000) & (f.alt_geo_m < 12_000))
        assert np.all((f.alt_baro_m > 9_000) & (f.alt_baro_m < 12_000))
        assert np.abs(f.vertrate).max() < 0.1
        assert AIRCRAFT_TYPES[f.typecode].category in ("airliner", "widebody")


def test_approach_lane_geometry(flights):
    """The paper: lanes 2-5 km from the site; jets pass at 1-3 km altitude, descending."""
    app = [f for f in flights if f.lane == "approach"]
    assert len(app) > 40
    for f in app:
        enu = _enu(f)
        r = np.hypot(enu[:, 0], enu[:, 1])
        i = int(np.argmin(r))
        assert 2_000 <= r[i] <= 5_000, f.flight_id
        assert 1_000 <= f.alt_geo_m[i] - SITE.height_m <= 3_000
        assert f.vertrate[i] < -1.0
        assert AIRCRAFT_TYPES[f.typecode].category in ("airliner", "regional", "widebody")
        assert f.on_ground[-1] and not f.on_ground[0]  # lands at the major airport


def test_local_lanes(flights):
    """School and regional-airport traffic stays low; trainers are school types."""
    for f in flights:
        agl = f.alt_geo_m - SITE.height_m
        if f.lane == "school":
            assert f.typecode in ("C172", "PA28", "DA40")
            assert agl.max() <= 1_550 and agl.max() >= 600
            assert f.on_ground[0] and f.on_ground[-1]
        if f.lane == "regional" and f.kind == "circuit":
            assert AIRCRAFT_TYPES[f.typecode].category == "light"
            assert 250 <= agl.max() <= 1_000
        if f.lane == "helicopter":
            assert AIRCRAFT_TYPES[f.typecode].category == "rotorcraft"
            assert agl.max() < 600
    assert sum(f.lane == "school" for f in flights) > 10


def test_kinematics_consistent_with_positions(flights):
    """Reported speed, track and vertical rate agree with finite differences of the positions
    (what a later stage interpolates), and stay within what the type can do."""
    for f in flights:
        az, _, dist = GEOD.inv(f.lon[:-2], f.lat[:-2], f.lon[2:], f.lat[2:])
        v_fd = dist / 2.0
        v = f.velocity[1:-1]
        assert np.all(np.abs(v_fd - v) <= 0.5 + 0.025 * v), f.flight_id
        moving = v > 10.0
        dh = (az % 360.0 - f.heading[1:-1] + 180.0) % 360.0 - 180.0
        # Where a turn starts, ends or reverses (bank changes at once between an arc and the
        # next leg) the chord differs from the tangent by up to half a second of turning.
        step = np.abs((np.diff(f.heading) + 180.0) % 360.0 - 180.0)
        tol = 0.5 + 0.5 * np.maximum(step[:-1], step[1:])
        assert np.all(np.abs(dh[moving]) <= tol[moving]), f.flight_id
        assert np.allclose(f.vertrate, np.gradient(f.alt_geo_m))
        t = AIRCRAFT_TYPES[f.typecode]
        wind = 60.0 if f.lane == "overflight" else 0.0
        assert v.max() <= 1.1 * t.cruise_speed_mps + wind
        assert np.abs(np.gradient(f.velocity)).max() <= 3.0
        assert np.abs(np.gradient(f.vertrate)).max() <= 2.0
        assert np.abs(f.vertrate).max() <= t.climb_rate_mps + 0.5
        om = np.gradient(np.unwrap(np.radians(f.heading)))
        bank = np.degrees(np.arctan(f.velocity * np.abs(om) / 9.80665))[~f.on_ground]
        assert bank.max(initial=0) <= (52.0 if f.lane == "school" else 36.0), f.flight_id
        # On the ground only at runway height, and only at rolling speeds.
        assert np.all(f.alt_geo_m[f.on_ground] == SITE.height_m)
        assert np.all(f.velocity[f.on_ground] < 90.0)


def test_positions_at_interpolates(flights):
    f = next(f for f in flights if f.lane == "approach")
    ts = f.t[10] + np.array([0.0, 0.25, 0.5])
    lat, lon, h = f.positions_at(ts)
    assert lat[0] == f.lat[10] and h[0] == f.alt_geo_m[10]
    assert min(f.lat[10], f.lat[11]) <= lat[1] <= max(f.lat[10], f.lat[11])
    out = f.positions_at([f.t[0] - 0.5, f.t[-1] + 0.5])
    assert all(np.isnan(x).all() for x in out)
    st = f.state_at([f.t[0] - 1, f.t[5]])
    assert np.isnan(st["velocity"][0]) and st["velocity"][1] == f.velocity[5]


def test_lanes_follow_the_site():
    moved = dataclasses.replace(SITE, latitude_deg=40.0, longitude_deg=-105.0, height_m=1600.0)
    fl = simulate_flights(moved, DAY, seed=3, params=TrafficParams(
        regional_rate=(0.0,) * 24, school_rate=(0.0,) * 24, overflight_rate=(0.0,) * 24,
        helicopter_rate=(0.0,) * 24))
    assert fl and all(f.lane == "approach" for f in fl)
    frame = site_frame(moved)
    for f in fl:
        enu = frame.geodetic_to_enu(f.lat, f.lon, f.alt_geo_m)
        assert 2_000 <= np.hypot(enu[:, 0], enu[:, 1]).min() <= 5_000
        assert f.alt_geo_m.min() == pytest.approx(1600.0)


def test_pressure_altitude_inverse():
    h = np.array([0.0, 1_000.0, 9_500.0, 11_800.0])
    for qnh, dev in ((995.0, -8.0), (1013.25, 0.0), (1035.0, 8.0)):
        p = pressure_altitude(h, qnh, dev)
        assert np.allclose(msl_from_pressure_altitude(p, qnh, dev), h, atol=1e-3)
    # Cold air and low pressure make the altimeter read high.
    assert pressure_altitude(3_000.0, 1013.25, -10.0) > 3_000.0
    assert pressure_altitude(0.0, 1000.0, 0.0) > 0.0
