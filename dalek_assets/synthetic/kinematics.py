"""Kinematics of a synthetic flight: waypoints -> lines and arcs -> a 1 s trajectory.

Each flight is a polyline of waypoints (:class:`Route`), each with an altitude, a speed and a
bank angle. Corners are rounded into circular arcs of radius v^2 / (g tan(bank)) (turns above
120 deg are split in two), speed varies with constant acceleration between waypoints (v^2
linear in distance), altitude linearly in distance between waypoints and then smoothed over
~10 s so vertical rate changes gradually. Positions, track and ground speed are analytic on the
1 s grid (:func:`sample_path`). Bank changes at once where an arc starts or ends (no roll
transition: positions and heading are continuous, turn rate is not). Terrain is flat at the
site's height. All in the site's local ENU frame (metres, x east, y north).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "G",
    "GROUND_LEAD_S",
    "FlightPath",
    "Route",
    "build_path",
    "sample_path",
    "turn_radius",
    "unit",
]

G = 9.80665
_SMOOTH_SIGMA_S = 4.0
_GROUND_SIGMA_S = 1.5
GROUND_LEAD_S = 4.0  # the smoothed height leaves / meets the runway this long from a waypoint
_MAX_TURN = math.radians(120.0)


def unit(bearing_rad: float) -> np.ndarray:
    """ENU horizontal unit vector of a bearing (radians clockwise from north)."""
    return np.array([math.sin(bearing_rad), math.cos(bearing_rad)])


def _bearing(v) -> float:
    return math.atan2(v[0], v[1])


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def turn_radius(v: float, bank_deg: float) -> float:
    return v * v / (G * math.tan(math.radians(bank_deg)))


@dataclass
class Route:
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
        r = turn_radius(cur[3], cur[4])
        e = r * math.tan(abs(theta) / 4)
        psi_in = _bearing(u_in)
        pa = np.array(cur[:2]) + e * unit(psi_in)
        pb = pa + 2 * e * unit(psi_in + theta / 2)
        out.append((pa[0], pa[1], *cur[2:]))
        queue.insert(0, (pb[0], pb[1], *cur[2:]))
    return out


@dataclass(frozen=True)
class FlightPath:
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


def build_path(route: Route) -> FlightPath:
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
    return FlightPath(
        s0=pr[:, 0], x0=pr[:, 1], y0=pr[:, 2], psi0=pr[:, 3], kappa=pr[:, 4],
        knot_s=ks[keep], knot_h=h[keep], knot_v=v[keep], knot_ground=ground[keep],
    )


def _smooth(h: np.ndarray, sigma: float) -> np.ndarray:
    rad = int(math.ceil(3 * sigma))
    kern = np.exp(-0.5 * (np.arange(-rad, rad + 1) / sigma) ** 2)
    return np.convolve(np.pad(h, rad, mode="edge"), kern / kern.sum(), mode="valid")


def sample_path(path: FlightPath, t0: float, ground_h: float):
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
