"""The five traffic lanes of the synthetic site and the procedures they fly, as waypoints.

The paper's site (section "The Dalek Infrared Camera Array": Massachusetts, within 5 miles of a
regional airport) sees distinct traffic populations, each with its own path, altitude, size and
schedule (section "Performance Evaluations Using ADS-B-Equipped Aircraft"). Five lanes model
them, in the site's local ENU frame (metres, x east, y north), so they follow the site wherever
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

Each generator returns a :class:`~.kinematics.Route`; :func:`build_route` picks the lane's.
Performance (speeds, climb and descent rates, pattern sizes) comes from the aircraft type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dalek_assets.synthetic.aircraft_types import AircraftType
from dalek_assets.synthetic.atmosphere import DayEnv, msl_from_pressure_altitude
from dalek_assets.synthetic.kinematics import GROUND_LEAD_S, Route, turn_radius, unit
from dalek_assets.synthetic.traffic_params import TrafficParams

__all__ = ["Runway", "World", "build_route"]


@dataclass(frozen=True)
class Runway:
    center: np.ndarray
    heading: float  # radians, direction of take-off and landing in use
    length: float

    @property
    def u(self) -> np.ndarray:
        return unit(self.heading)

    @property
    def left(self) -> np.ndarray:
        return unit(self.heading - math.pi / 2)

    def pt(self, along: float, left: float = 0.0) -> np.ndarray:
        return self.center + along * self.u + left * self.left


@dataclass(frozen=True)
class World:
    params: TrafficParams
    ground: float  # ellipsoidal height of the (flat) terrain
    env: DayEnv
    runway: Runway

    def edge(self, origin, bearing: float) -> np.ndarray:
        """Where the ray from ``origin`` along ``bearing`` leaves the simulated domain."""
        o = np.asarray(origin, dtype=float)
        d = unit(bearing)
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


def _liftoff(route: Route, w: World, p: _Perf, along: float, v_from: float) -> float:
    """Accelerate on the runway from ``along`` until lift-off at the rotation speed; the last
    ground waypoint sits ``GROUND_LEAD_S`` later (see :func:`sample_path`)."""
    v_lo = p.v_rot + GROUND_LEAD_S * p.accel
    a_lo = along + (v_lo**2 - v_from**2) / (2 * p.accel)
    route.add(w.runway.pt(a_lo), w.ground, v_lo, ground=True)
    return a_lo


def _takeoff(route: Route, w: World, p: _Perf) -> float:
    """Line up, roll at constant acceleration, lift off; returns the lift-off point (along)."""
    a0 = -w.runway.length / 2 + 30.0
    route.add(w.runway.pt(a0), w.ground, 3.0, ground=True)
    return _liftoff(route, w, p, a0, 3.0)


def _upwind_crosswind(route: Route, w: World, p: _Perf, a_lo: float) -> None:
    """Climb out on the runway heading, turn crosswind and onto the downwind leg."""
    rw, g = w.runway, w.ground
    h_cw = 0.7 * p.pattern_agl
    a_cw = max(rw.length / 2 + 300.0, a_lo + h_cw * p.v_climb / p.initial_climb)
    route.add(rw.pt(a_cw), g + h_cw, p.v_climb)
    route.add(rw.pt(a_cw, p.downwind), g + p.pattern_agl, p.v_pattern)


def _downwind_to_touchdown(route: Route, w: World, p: _Perf, touch_and_go: bool) -> float:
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
    a_set = a_td + GROUND_LEAD_S * 0.98 * p.v_td  # where the wheels actually touch
    route.add(rw.pt(a_set), g, 0.96 * p.v_td, ground=True)
    if touch_and_go:
        v_slow = 0.85 * p.v_td
        a_roll = a_set + 250.0
        route.add(rw.pt(a_roll), g, v_slow, ground=True)
        return _liftoff(route, w, p, a_roll, v_slow)
    a_end = a_set + ((0.96 * p.v_td) ** 2 - 100.0) / (2 * p.decel)
    route.add(rw.pt(a_end), g, 10.0, ground=True)
    return a_end


def _pattern_entry(w: World, p: _Perf) -> tuple[np.ndarray, np.ndarray]:
    """The 45 deg entry point of the downwind leg and the mid-downwind point it leads to."""
    rw = w.runway
    mid = rw.pt(0.0, p.downwind)
    k_len = 4_000.0 if p.jet else 1_500.0
    return mid + k_len * (rw.u + rw.left) / math.sqrt(2), mid


def _join_pattern(route: Route, w: World, p: _Perf) -> None:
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


def _route_approach(rng, w: World, t: AircraftType) -> Route:
    """Approach to the major airport: a straight descending lane abeam the site at a random
    CPA (site on its left), a turn onto the final course at the intermediate fix 20 km out,
    3 deg glide path from 11 km, landing and roll-out."""
    par, g, p = w.params, w.ground, _perf(t)
    m = np.array(par.major_airport_enu)
    u_f = unit(math.radians(par.major_final_course_deg))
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
    route = Route()
    route.add(entry, g + rng.uniform(3_000.0, 4_200.0), 128.0)
    route.add(abeam, g + rng.uniform(1_500.0, 2_400.0), 115.0)
    route.add(fix, g + rng.uniform(900.0, 1_050.0), 95.0)
    route.add(m - 11_000.0 * u_f, g + 11_000.0 * math.tan(p.glide), 80.0)
    route.add(m, g + 15.0, p.v_app)
    route.add(m + 300.0 * u_f, g, p.v_td, ground=True)
    a_set = 300.0 + GROUND_LEAD_S * 0.98 * p.v_td
    route.add(m + a_set * u_f, g, 0.96 * p.v_td, ground=True)
    a_end = a_set + ((0.96 * p.v_td) ** 2 - 225.0) / (2 * p.decel)
    route.add(m + a_end * u_f, g, 15.0, ground=True)
    return route


def _route_regional(rng, w: World, t: AircraftType, kind: str) -> Route:
    """Regional airport: circuits with touch-and-goes, a departure to the domain edge, or an
    arrival from it through the traffic pattern."""
    g, p = w.ground, _perf(t)
    route = Route()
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
    return 300.0 + 1.8 * turn_radius(1.1 * v, 25.0)


def _orbit(route: Route, heading: float, v: float, bank: float, n_rev: int,
           direction: float, descend_m: float = 0.0) -> None:
    """Constant-bank 360 deg turn(s): an octagon whose corners round into an exact circle;
    ``descend_m`` > 0 makes it a descending spiral."""
    h = route.last_h
    r = turn_radius(v, bank)
    u = unit(heading)
    tan_pt = route.last + _lead_out(v) * u
    center = tan_pt + r * unit(heading + direction * math.pi / 2)
    b_t = heading - direction * math.pi / 2
    rc = r / math.cos(math.pi / 8)
    n = 8 * n_rev
    for k in range(n):
        b = b_t + direction * (k + 0.5) * math.pi / 4
        route.add(center + rc * unit(b), h - descend_m * (k + 1) / n, v, bank)
    route.add(tan_pt + _lead_out(v) * u, h - descend_m, v, bank)


def _s_turns(route: Route, heading: float, v: float, bank: float, n: int,
             direction: float) -> None:
    """Alternating half circles across a line (ground-reference S-turns)."""
    h = route.last_h
    r = turn_radius(v, bank)
    rc = r / math.cos(math.pi / 8)
    tan_pt = route.last + _lead_out(v) * unit(heading)
    for _ in range(n):
        center = tan_pt + r * unit(heading + direction * math.pi / 2)
        b_t = heading - direction * math.pi / 2
        for k in range(4):
            route.add(center + rc * unit(b_t + direction * (k + 0.5) * math.pi / 4), h, v, bank)
        tan_pt = center + r * unit(b_t + direction * math.pi)
        heading += math.pi
        direction = -direction
    route.add(tan_pt + _lead_out(v) * unit(heading), h, v, bank)


def _route_school(rng, w: World, t: AircraftType) -> Route:
    """Training sortie: depart, transit to the practice area, 25-50 min of manoeuvres at
    600-1500 m AGL, return to the pattern, 0-2 touch-and-goes, full stop."""
    par, g, p = w.params, w.ground, _perf(t)
    route = Route()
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
            spent += (2 * math.pi * turn_radius(v, 45.0) * n_rev + 600.0) / v
        elif choice == "s_turns":
            v = 0.8 * p.v_cruise
            n = int(rng.integers(4, 7))
            _s_turns(route, heading, v, 30.0, n, float(rng.choice([-1.0, 1.0])))
            spent += (math.pi * turn_radius(v, 30.0) * n + 600.0) / v
        else:
            for _ in range(20):
                q = zone + R * math.sqrt(rng.random()) * unit(rng.uniform(0, 2 * math.pi))
                if float(np.hypot(*(q - here))) > 2_500.0:
                    break
            v = 0.65 * p.v_cruise if rng.random() < 0.15 else v_cr
            dist = float(np.hypot(*(q - here)))
            h_new = h_here
            if rng.random() < 0.5:
                # The faster end sets the vertical rate; rounded corners shorten the leg.
                v_ref = max(v, route.pts[-1][3])
                d_eff = max(dist - 2.2 * turn_radius(1.1 * v_ref, 25.0), 0.25 * dist)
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
        per_rev = 0.8 * 2 * math.pi * turn_radius(v, 30.0) * p.descent / v
        n_rev = math.ceil(excess / per_rev)
        _orbit(route, route.heading, v, 30.0, n_rev, float(rng.choice([-1.0, 1.0])), excess)
    _join_pattern(route, w, p)
    n_tg = int(rng.choice([0, 1, 2], p=[0.4, 0.4, 0.2]))
    a_lo = _downwind_to_touchdown(route, w, p, touch_and_go=n_tg > 0)
    if n_tg:
        _circuits(route, w, p, a_lo, n_tg - 1)
    return route


def _route_overflight(rng, w: World, t: AircraftType) -> Route:
    """Straight level track at a cruise flight level (odd thousands eastbound, even westbound,
    FL320-FL370), ground speed = cruise airspeed + the day's upper wind along the track."""
    par, env = w.params, w.env
    base = rng.choice([60.0, 240.0, 25.0, 205.0], p=[0.3, 0.3, 0.2, 0.2])
    brg = math.radians((base + rng.normal(0.0, 4.0)) % 360.0)
    u = unit(brg)
    abeam = rng.uniform(-1, 1) * par.overflight_offset_m * unit(brg + math.pi / 2)
    eastbound = math.sin(brg) >= 0
    fl = rng.choice([330, 350, 370] if eastbound else [320, 340, 360])
    h_msl = float(msl_from_pressure_altitude(fl * 100 * 0.3048, env.qnh_hpa, env.isa_dev_k))
    h = h_msl + par.geoid_undulation_m
    wind = env.wind_mps * float(unit(math.radians(env.wind_toward_deg)) @ u)
    v = t.cruise_speed_mps * rng.uniform(0.97, 1.03) + wind
    half = par.domain_radius_m + 5_000.0
    route = Route()
    for a in (-half, 0.0, half):
        route.add(abeam + a * u, h, v)
    return route


def _route_helicopter(rng, w: World, t: AircraftType) -> Route:
    """Low transit across the domain through one or two points within 15 km of the site."""
    g = w.ground
    v = 0.85 * t.cruise_speed_mps
    b_in = rng.uniform(0, 2 * math.pi)
    b_out = b_in + math.pi + rng.uniform(-1.2, 1.2)
    route = Route()
    route.add(w.edge((0.0, 0.0), b_in), g + rng.uniform(150, 450), v, 20.0)
    for _ in range(int(rng.integers(1, 3))):
        q = 15_000.0 * math.sqrt(rng.random()) * unit(rng.uniform(0, 2 * math.pi))
        route.add(q, g + rng.uniform(150, 450), v, 20.0)
    route.add(w.edge((0.0, 0.0), b_out), g + rng.uniform(150, 450), v, 20.0)
    return route


def build_route(rng, w: World, t: AircraftType, lane: str, kind: str = "") -> Route:
    """The waypoints of one flight of ``lane`` (``kind``: the regional lane's circuit /
    departure / arrival), drawn from the flight's own stream ``rng``."""
    if lane == "approach":
        return _route_approach(rng, w, t)
    if lane == "regional":
        return _route_regional(rng, w, t, kind)
    if lane == "school":
        return _route_school(rng, w, t)
    if lane == "overflight":
        return _route_overflight(rng, w, t)
    return _route_helicopter(rng, w, t)
