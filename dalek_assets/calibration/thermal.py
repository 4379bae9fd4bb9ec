"""Thermal calibration of the Boson 16-bit output and object temperatures through the atmosphere.

Paper, sections "Thermal Calibration" and "Object Temperature Measurement":

- The calibration grid: mean 16-bit value of a 32x32 box on a black-body foam target, with the
  camera's sensor temperature x and the target (probe) temperature y both swept over
  [-20, 60] C. CSV layout (``read_grid_csv``): ``sensor_temp_c, target_temp_c, pixel_mean``
  (+ optional ``camera``, ``phase``, ``time_s``), ``#`` comment lines allowed.
- "We grid the pixel values using inverse distance weighting interpolation and 3x3 smoothing.
  The result is fitted to a bi-quadratic polynomial": ``idw_grid``, ``smooth3x3``,
  ``fit_biquadratic``; ``calibrate`` runs the three. **Bi-quadratic = quadratic in each
  variable, the tensor product x^i y^j, i, j <= 2 (9 coefficients)**, as bilinear and bicubic
  mean; ``terms="total"`` is the total-degree-2 alternative (6: no x^2 y, x y^2, x^2 y^2), whose
  gain d(pixel)/d(target) is linear in sensor temperature and whose curvature in target
  temperature cannot vary with it. Measured on the simulator's physical camera (offset + gain *
  L(T), seeds 1-5): 6 terms are 75-77 DN (1.9 C) off at worst, 9 terms 8-10 DN
  (0.13-0.16 C). Departures: the IDW is local (points within ``radius_c``, default 0.75 grid step,
  weights 1/d^2) and nodes with no point that close stay empty and are not fitted: a wide or
  global IDW fills the 10 C gaps between the fixed target temperatures with plateaus, which the
  simulator measures at 43-59 DN (0.37-0.42 C) of fit error against 2-4 DN. The 3x3 smoothing is
  NaN-aware and symmetric (``smooth3x3``), so empty nodes never shift a neighbour's mean.
  ``fit_points`` fits the raw points directly, without
  gridding, for comparison (README: what the gridding costs, measured on the simulator).
- Inversion: a pixel value and sensor temperature give the target temperature by solving the
  quadratic in y, z = A(x) + B(x) y + C(x) y^2, on the branch where dz/dy > 0 (hotter target,
  brighter pixel): y = 2 (z - A) / (B + sqrt(B^2 - 4 C (A - z))), which is the root with
  dz/dy = +sqrt(disc) and stays finite as C -> 0. Then the radiance L(T).
- Band radiance, the paper's formula with its misplaced parenthesis fixed (the paper prints
  ``exp(C2/(lambda T)-1`` with one parenthesis unclosed; Planck's law is
  ``1 / (exp(C2/(lambda T)) - 1)``): L(T) = eps/pi * int_{7.5}^{13.5} C1 lambda^-5 /
  (exp(C2/(lambda T)) - 1) d lambda, C1 = 3.7415e8 W m^-2 um^4 (the paper's units
  "W m^2 um^4" have the sign of the m exponent wrong), C2 = 1.43879e4 um K. Integrated in
  x = C2/(lambda T) with fixed Gauss-Legendre nodes (vectorised; lambda1 = 0 and lambda2 = inf
  allowed, so the whole spectrum gives sigma T^4 / pi). T(L) by monotone interpolation on a
  1 K table and Newton steps.
- The observed brightness L_obs = eps tau L_obj + tau (1 - eps) L_amb + (1 - tau) L_atm and its
  solution for L_obj. The three weights sum to 1, so the equation holds in pixel values as
  well as in radiance whenever the pixel value is an affine function of radiance at the
  camera's temperature (what the paper's worked example assumes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

__all__ = [
    "BAND_UM",
    "C1",
    "C2",
    "EPS_FOAM",
    "GRID_COLUMNS",
    "ThermalCalibration",
    "band_radiance",
    "calibrate",
    "fit_biquadratic",
    "fit_points",
    "idw_grid",
    "object_brightness",
    "observed_brightness",
    "poly_eval",
    "read_grid_csv",
    "smooth3x3",
    "temperature_from_radiance",
    "write_grid_csv",
]

C1 = 3.7415e8  # W m^-2 um^4 (2 pi h c^2), the paper's value
C2 = 1.43879e4  # um K (h c / k), the paper's value
BAND_UM = (7.5, 13.5)  # Boson 640 band, paper
EPS_FOAM = 0.997  # the paper's foam emissivity
KELVIN = 273.15
GRID_COLUMNS = ("sensor_temp_c", "target_temp_c", "pixel_mean")
_X_MAX = 80.0  # x = C2/(lambda T) beyond which x^3/(e^x - 1) < 1e-28: "lambda -> 0"


@cache
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(n)


def _planck_x_integral(x_lo: np.ndarray, x_hi: np.ndarray, n: int) -> np.ndarray:
    """int_{x_lo}^{x_hi} x^3 / (e^x - 1) dx, vectorised (fixed Gauss-Legendre, split at 20)."""
    total = np.zeros(np.broadcast(x_lo, x_hi).shape)
    # two panels: [x_lo, min(x_hi, 20)] and [max(x_lo, 20), x_hi] keep the whole spectrum exact
    for a, b in ((x_lo, np.minimum(x_hi, 20.0)), (np.maximum(x_lo, 20.0), x_hi)):
        a, b = np.broadcast_arrays(a, b)
        width = np.clip(b - a, 0.0, None)
        nodes, weights = _gauss_legendre(n)
        x = a[..., None] + (nodes + 1.0) * 0.5 * width[..., None]
        f = x**3 / np.expm1(x)
        total = total + 0.5 * width * (f * weights).sum(axis=-1)
    return total


def band_radiance(t_k, eps=1.0, band_um: tuple[float, float] = BAND_UM, n_nodes: int = 48):
    """Band radiance L(T) in W m^-2 sr^-1 of a grey body at ``t_k`` kelvin (array), paper formula.

    ``band_um = (0, inf)`` gives the whole spectrum, (pi^4/15) C1 T^4 / (pi C2^4) = sigma T^4/pi.
    """
    t = np.asarray(t_k, dtype=float)
    lo, hi = band_um
    if not 0 <= lo < hi:
        raise ValueError("band must satisfy 0 <= lambda1 < lambda2")
    with np.errstate(divide="ignore", invalid="ignore"):
        x_hi = np.minimum(C2 / (lo * t), _X_MAX) if lo > 0 else np.full_like(t, _X_MAX)
        x_lo = C2 / (hi * t) if math.isfinite(hi) else np.zeros_like(t)
        out = np.asarray(eps, dtype=float) / np.pi * C1 * (t / C2) ** 4 * _planck_x_integral(
            x_lo, x_hi, n_nodes
        )
    return np.where(t > 0, out, np.nan)


@cache
def _radiance_table(band_um: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(100.0, 1500.0 + 0.5, 1.0)
    return t, band_radiance(t, 1.0, band_um)


def temperature_from_radiance(radiance, eps=1.0, band_um: tuple[float, float] = BAND_UM):
    """Inverse of ``band_radiance``: kelvin for a radiance (array); NaN outside 100-1500 K."""
    lbb = np.asarray(radiance, dtype=float) / np.asarray(eps, dtype=float)
    t_tab, l_tab = _radiance_table(tuple(band_um))
    t = np.interp(lbb, l_tab, t_tab)
    for _ in range(4):  # Newton on the monotone L(T); the table start is within 1 K
        h = 1e-3
        dl = (band_radiance(t + h, 1.0, band_um) - band_radiance(t - h, 1.0, band_um)) / (2 * h)
        t = t - (band_radiance(t, 1.0, band_um) - lbb) / dl
    return np.where((lbb >= l_tab[0]) & (lbb <= l_tab[-1]), t, np.nan)


def observed_brightness(l_object, l_ambient, l_atmosphere, eps, tau):
    """L_obs = eps tau L_obj + tau (1 - eps) L_amb + (1 - tau) L_atm (paper)."""
    return eps * tau * l_object + tau * (1 - eps) * l_ambient + (1 - tau) * l_atmosphere


def object_brightness(l_observed, l_ambient, l_atmosphere, eps, tau):
    """The observed-brightness equation solved for L_obj."""
    if np.any(np.asarray(eps * tau) <= 0):
        raise ValueError("eps * tau must be > 0")
    return (l_observed - tau * (1 - eps) * l_ambient - (1 - tau) * l_atmosphere) / (eps * tau)


# -- the grid -------------------------------------------------------------------------------

def read_grid_csv(path: str | Path) -> pd.DataFrame:
    """A calibration grid CSV: columns ``sensor_temp_c, target_temp_c, pixel_mean`` (+ any)."""
    df = pd.read_csv(path, comment="#")
    missing = [c for c in GRID_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (need {', '.join(GRID_COLUMNS)})")
    df = df.dropna(subset=list(GRID_COLUMNS))
    if df.empty:
        raise ValueError(f"{path}: no measurements")
    return df


def write_grid_csv(df: pd.DataFrame, path: str | Path, header: str = "") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        for line in header.splitlines():
            f.write(f"# {line}\n")
        df.to_csv(f, index=False, float_format="%.4f")
    return path


def idw_grid(x, y, z, x_nodes, y_nodes, power: float = 2.0, radius_c: float = 1.5):
    """Inverse-distance-weighted values at the (y, x) nodes, NaN where no point is within radius.

    Distances in deg C on both axes (both are temperatures). A point on a node gives its value.
    """
    x, y, z = (np.asarray(a, dtype=float) for a in (x, y, z))
    gx, gy = np.meshgrid(np.asarray(x_nodes, float), np.asarray(y_nodes, float))
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    pairs = cKDTree(nodes).sparse_distance_matrix(
        cKDTree(np.column_stack([x, y])), radius_c, output_type="ndarray"
    )
    i, j, d = pairs["i"], pairs["j"], pairs["v"]
    w = 1.0 / np.maximum(d, 1e-6) ** power
    num = np.bincount(i, weights=w * z[j], minlength=len(nodes))
    den = np.bincount(i, weights=w, minlength=len(nodes))
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(den > 0, num / den, np.nan)
    return g.reshape(gx.shape)


def smooth3x3(grid: np.ndarray) -> np.ndarray:
    """3x3 mean, NaN-aware and symmetric: a neighbour counts only with its mirror image.

    Each of the four opposite pairs (N-S, E-W, NE-SW, NW-SE) enters the mean when both of its
    nodes hold a value, so a linear trend is never shifted (a plain NaN-aware mean over a
    one-sided window moves an edge node by half a step times the slope: 70-250 DN at a 2 C
    step on the simulator's camera); empty nodes stay empty.
    """
    g = np.asarray(grid, dtype=float)
    p = np.pad(g, 1, constant_values=np.nan)
    h, w = g.shape

    def at(dr: int, dc: int) -> np.ndarray:
        return p[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]

    total, count = g.copy(), np.ones_like(g)
    for dr, dc in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a, b = at(dr, dc), at(-dr, -dc)
        both = np.isfinite(a) & np.isfinite(b)
        total = total + np.where(both, a + b, 0.0)
        count = count + 2.0 * both
    return np.where(np.isfinite(g), total / count, np.nan)


def _exponents(terms: str) -> list[tuple[int, int]]:
    if terms == "tensor":
        return [(i, j) for i in range(3) for j in range(3)]
    if terms == "total":
        return [(i, j) for i in range(3) for j in range(3) if i + j <= 2]
    raise ValueError("terms must be 'tensor' (9 coefficients) or 'total' (6)")


def poly_eval(coeffs: np.ndarray, x, y):
    """z = sum_ij c[i, j] x^i y^j (c is 3x3)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    xp = np.stack([np.ones_like(x), x, x * x])
    yp = np.stack([np.ones_like(y), y, y * y])
    return np.einsum("ij,i...,j...->...", np.asarray(coeffs, float), xp, yp)


def fit_biquadratic(x, y, z, terms: str = "tensor") -> tuple[np.ndarray, float]:
    """Least-squares bi-quadratic z(x, y) -> (3x3 coefficients c[i, j] of x^i y^j, RMS)."""
    x, y, z = (np.asarray(a, dtype=float).ravel() for a in (x, y, z))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    x, y, z = x[ok], y[ok], z[ok]
    exps = _exponents(terms)
    if len(z) < len(exps):
        raise ValueError(f"{len(z)} values cannot fit {len(exps)} coefficients")
    a = np.column_stack([x**i * y**j for i, j in exps])
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    sol, *_ = np.linalg.lstsq(a / scale, z, rcond=None)
    c = np.zeros((3, 3))
    for (i, j), v in zip(exps, sol / scale, strict=True):
        c[i, j] = v
    rms = float(np.sqrt(np.mean((poly_eval(c, x, y) - z) ** 2)))
    return c, rms


@dataclass(frozen=True)
class ThermalCalibration:
    """A fitted pixel(sensor T, target T) polynomial and its inversion."""

    coeffs: np.ndarray  # 3x3, c[i, j] multiplies sensor_c^i * target_c^j
    terms: str = "tensor"
    method: str = "idw+smooth3x3+fit"
    sensor_range_c: tuple[float, float] = (-20.0, 60.0)
    target_range_c: tuple[float, float] = (-20.0, 60.0)
    rms_fit_dn: float = math.nan  # RMS of the fit over what it was fitted to (grid nodes/points)
    rms_points_dn: float = math.nan  # RMS against the raw measurements
    n_points: int = 0
    n_nodes: int = 0
    eps_target: float = EPS_FOAM
    band_um: tuple[float, float] = BAND_UM
    grid: dict = field(default_factory=dict, compare=False, repr=False)

    def pixel(self, sensor_c, target_c):
        return poly_eval(self.coeffs, sensor_c, target_c)

    def target_temperature(self, pixel, sensor_c):
        """Target temperature (C) for a pixel value at a sensor temperature; NaN if none."""
        z = np.asarray(pixel, dtype=float)
        x = np.asarray(sensor_c, dtype=float)
        c = self.coeffs
        a, b, q = (c[0, j] + c[1, j] * x + c[2, j] * x * x for j in range(3))
        disc = b * b - 4.0 * q * (a - z)
        with np.errstate(invalid="ignore", divide="ignore"):
            root = np.sqrt(disc)
            y_stable = 2.0 * (z - a) / (b + root)
            y_plain = (-b + root) / (2.0 * q)
            y = np.where(b + root > 0, y_stable, y_plain)
        return np.where(disc >= 0, y, np.nan)

    def radiance(self, pixel, sensor_c):
        """Target radiance (W m^-2 sr^-1): eps_target * L(T_target) in the band."""
        t = self.target_temperature(pixel, sensor_c)
        return band_radiance(t + KELVIN, self.eps_target, self.band_um)

    def to_dict(self) -> dict:
        return {
            "coefficients": {f"x{i}y{j}": float(self.coeffs[i, j])
                             for i, j in _exponents(self.terms)},
            "terms": self.terms, "method": self.method,
            "sensor_range_c": list(self.sensor_range_c),
            "target_range_c": list(self.target_range_c),
            "rms_fit_dn": self.rms_fit_dn, "rms_points_dn": self.rms_points_dn,
            "n_points": self.n_points, "n_nodes": self.n_nodes,
            "eps_target": self.eps_target, "band_um": list(self.band_um),
        }

    @classmethod
    def from_dict(cls, d: dict) -> ThermalCalibration:
        c = np.zeros((3, 3))
        for key, v in d["coefficients"].items():
            c[int(key[1]), int(key[3])] = v
        return cls(
            coeffs=c, terms=d["terms"], method=d.get("method", ""),
            sensor_range_c=tuple(d["sensor_range_c"]), target_range_c=tuple(d["target_range_c"]),
            rms_fit_dn=d.get("rms_fit_dn", math.nan),
            rms_points_dn=d.get("rms_points_dn", math.nan),
            n_points=d.get("n_points", 0), n_nodes=d.get("n_nodes", 0),
            eps_target=d.get("eps_target", EPS_FOAM), band_um=tuple(d.get("band_um", BAND_UM)),
        )


def _nodes(v: np.ndarray, step: float) -> np.ndarray:
    lo, hi = math.floor(v.min() / step) * step, math.ceil(v.max() / step) * step
    return np.arange(lo, hi + step / 2, step)


def calibrate(
    df: pd.DataFrame, step_c: float = 2.0, radius_c: float | None = None, power: float = 2.0,
    smooth: bool = True, terms: str = "tensor", eps_target: float = EPS_FOAM,
) -> ThermalCalibration:
    """The paper's procedure: IDW onto a regular grid, 3x3 smoothing, bi-quadratic fit.

    ``radius_c`` defaults to 0.75 grid step: a node takes the data of its own cell (IDW-weighted),
    nodes without data stay empty and are not fitted.
    """
    radius_c = 0.75 * step_c if radius_c is None else radius_c
    x, y, z = (df[c].to_numpy(float) for c in GRID_COLUMNS)
    xn, yn = _nodes(x, step_c), _nodes(y, step_c)
    g = idw_grid(x, y, z, xn, yn, power=power, radius_c=radius_c)
    if smooth:
        g = smooth3x3(g)
    gx, gy = np.meshgrid(xn, yn)
    coeffs, rms = fit_biquadratic(gx, gy, g, terms)
    resid = poly_eval(coeffs, x, y) - z
    return ThermalCalibration(
        coeffs=coeffs, terms=terms,
        method=f"idw(p={power:g}, r={radius_c:g} C, step={step_c:g} C)"
        + ("+smooth3x3" if smooth else "") + "+fit",
        sensor_range_c=(float(x.min()), float(x.max())),
        target_range_c=(float(y.min()), float(y.max())),
        rms_fit_dn=rms, rms_points_dn=float(np.sqrt(np.mean(resid**2))),
        n_points=len(z), n_nodes=int(np.isfinite(g).sum()), eps_target=eps_target,
        grid={"sensor_c": xn, "target_c": yn, "pixel": g},
    )


def fit_points(df: pd.DataFrame, terms: str = "tensor",
               eps_target: float = EPS_FOAM) -> ThermalCalibration:
    """The bi-quadratic fitted to the raw measurements (no gridding): the comparison."""
    x, y, z = (df[c].to_numpy(float) for c in GRID_COLUMNS)
    coeffs, rms = fit_biquadratic(x, y, z, terms)
    return ThermalCalibration(
        coeffs=coeffs, terms=terms, method="fit to points",
        sensor_range_c=(float(x.min()), float(x.max())),
        target_range_c=(float(y.min()), float(y.max())),
        rms_fit_dn=rms, rms_points_dn=rms, n_points=len(z), n_nodes=0, eps_target=eps_target,
    )
