"""Atmospheric transmission tau ~ P_H2O * P_CO2 from the Passman-Larmore tables.

Paper, section "Object Temperature Measurement": "We use the Passman-Larmore tables [...] equation
(6), table 1, and table 2 from Minkina & Klecha 2016 to compute the water vapor absorbance P_H2O
[...] and carbon dioxide absorbance P_CO2. Then [...] tau ~ P_H2O P_CO2" (Gaussorgues).

- Precipitable water along the path, Minkina & Klecha's equation (6) as three independent
  open-source implementations that cite it write it (we could not read the paper's text):
  Gaussorgues' cubic for the water content of saturated air, mm of condensed water per km:
  ``w = omega * d_km * (1.6667e-4 t^3 + 0.01 t^2 + 0.38333 t + 5)``, t in deg C, omega in [0, 1].
  FLIR's camera formula ``omega * exp(6.8455e-7 t^3 - 2.7816e-4 t^2 + 6.939e-2 t + 1.5587)``
  (g/m^3, i.e. mm per km) is the other common choice; both are here (``formula=``). At 22 C they
  give 20.05 and 19.26 mm/km.
- The tables: ``resources/passman_larmore_h2o.csv`` (P_H2O vs wavelength and w in mm) and
  ``passman_larmore_co2.csv`` (P_CO2 vs wavelength and d in km); their header comments name the
  source. Only a subset of the original rows/columns could be sourced (7.5-13 um, 0.2-20 mm /
  0.2-20 km).
- Interpolation (our choice; the sources do the same inside the table): linear in wavelength
  between rows and linear in w (or d) between columns. Beyond the last column (20 mm / 20 km)
  we extrapolate Beer-Lambert from the last column, ``P(x) = P(x_max) ** (x / x_max)``: the
  tabulated 10-13 um optical depths are proportional to w and d to the printed precision
  (e.g. 10 um: -ln P = 0.1244 at 10 mm, 0.2485 at 20 mm). Results say when they extrapolated.
  Outside 7.5-13 um we refuse (NaN): there is no sourced row.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import cache
from importlib import resources

import numpy as np
import pandas as pd

__all__ = [
    "AtmosphericTransmission",
    "PassmanLarmoreTable",
    "atmospheric_transmission",
    "co2_table",
    "h2o_table",
    "precipitable_water_mm",
    "saturated_water_mm_per_km",
]

FORMULAS = ("minkina", "flir")


def saturated_water_mm_per_km(t_atm_c, formula: str = "minkina"):
    """Condensed water of saturated air, mm per km of path (= g/m^3), at ``t_atm_c`` deg C.

    ``minkina``: Minkina & Klecha 2016 eq. (6) (Gaussorgues' cubic); ``flir``: FLIR's exponential.
    """
    t = np.asarray(t_atm_c, dtype=float)
    if formula == "minkina":
        return 1.6667e-4 * t**3 + 0.01 * t**2 + 0.38333 * t + 5.0
    if formula == "flir":
        return np.exp(6.8455e-7 * t**3 - 2.7816e-4 * t**2 + 6.939e-2 * t + 1.5587)
    raise ValueError(f"formula must be one of {FORMULAS}, not {formula!r}")


def precipitable_water_mm(rh, t_atm_c, distance_m, formula: str = "minkina"):
    """Precipitable water w (mm) along a horizontal path: omega * d_km * saturated content.

    ``rh`` is the relative humidity as a fraction (0.44 for 44 %).
    """
    rh = np.asarray(rh, dtype=float)
    if np.any((rh < 0) | (rh > 1)):
        raise ValueError("relative humidity is a fraction in [0, 1] (0.44 for 44 %)")
    return rh * (np.asarray(distance_m, dtype=float) / 1000.0) * saturated_water_mm_per_km(
        t_atm_c, formula
    )


@dataclass(frozen=True)
class PassmanLarmoreTable:
    """One Passman-Larmore table: transmission at (wavelength_um[i], amount[j])."""

    name: str
    wavelength_um: np.ndarray
    amount: np.ndarray  # precipitable water mm (H2O) or path km (CO2); starts at 0
    values: np.ndarray  # (n_wavelength, n_amount)

    @classmethod
    def from_csv(cls, name: str, path) -> PassmanLarmoreTable:
        df = pd.read_csv(path, comment="#")
        wl = df.iloc[:, 0].to_numpy(float)
        amount = np.array([float(c) for c in df.columns[1:]])
        values = df.iloc[:, 1:].to_numpy(float)
        if amount[0] != 0 or np.any(np.diff(amount) <= 0) or np.any(np.diff(wl) <= 0):
            raise ValueError(f"{path}: columns must start at 0 and increase, rows increase")
        if np.any((values < 0) | (values > 1)):
            raise ValueError(f"{path}: transmissions outside [0, 1]")
        return cls(name, wl, amount, values)

    def __call__(self, wavelength_um, amount) -> tuple[np.ndarray, np.ndarray]:
        """(transmission, extrapolated) for arrays of wavelength and amount (broadcast).

        Linear in wavelength and in amount inside the table; Beer-Lambert from the last column
        beyond it; NaN outside the tabulated wavelengths or for a negative amount.
        """
        wl, x = np.broadcast_arrays(
            np.asarray(wavelength_um, dtype=float), np.asarray(amount, dtype=float)
        )
        # per-column transmission at the requested wavelength
        inside_wl = (wl >= self.wavelength_um[0]) & (wl <= self.wavelength_um[-1])
        cols = np.stack(
            [np.interp(wl, self.wavelength_um, self.values[:, j]) for j in range(self.amount.size)],
            axis=-1,
        )
        x_max = self.amount[-1]
        xi = np.clip(x, 0.0, x_max)
        j = np.clip(np.searchsorted(self.amount, xi, side="right") - 1, 0, self.amount.size - 2)
        x0, x1 = self.amount[j], self.amount[j + 1]
        p0 = np.take_along_axis(cols, j[..., None], -1)[..., 0]
        p1 = np.take_along_axis(cols, (j + 1)[..., None], -1)[..., 0]
        p = p0 + (xi - x0) / (x1 - x0) * (p1 - p0)
        extrapolated = x > x_max
        p_last = cols[..., -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            p_ext = np.where(p_last > 0, p_last ** (x / x_max), 0.0)
        p = np.where(extrapolated, p_ext, p)
        p = np.where(inside_wl & (x >= 0), p, np.nan)
        return p, extrapolated


@cache
def h2o_table() -> PassmanLarmoreTable:
    """Table 1 (water vapour) as shipped in ``resources/passman_larmore_h2o.csv``."""
    ref = resources.files("dalek_assets") / "resources" / "passman_larmore_h2o.csv"
    with resources.as_file(ref) as path:
        return PassmanLarmoreTable.from_csv("P_H2O", path)


@cache
def co2_table() -> PassmanLarmoreTable:
    """Table 2 (carbon dioxide) as shipped in ``resources/passman_larmore_co2.csv``."""
    ref = resources.files("dalek_assets") / "resources" / "passman_larmore_co2.csv"
    with resources.as_file(ref) as path:
        return PassmanLarmoreTable.from_csv("P_CO2", path)


@dataclass(frozen=True)
class AtmosphericTransmission:
    """tau ~ P_H2O * P_CO2 at one wavelength, with the intermediate numbers."""

    wavelength_um: float
    distance_m: float
    rh: float
    t_atm_c: float
    formula: str
    saturated_mm_per_km: float
    w_mm: float  # precipitable water along the path
    p_h2o: float
    p_co2: float
    tau: float
    h2o_extrapolated: bool
    co2_extrapolated: bool

    def to_dict(self) -> dict:
        return asdict(self)


def atmospheric_transmission(
    wavelength_um: float, distance_m: float, rh: float, t_atm_c: float,
    formula: str = "minkina",
) -> AtmosphericTransmission:
    """The paper's recipe: w from eq. (6), P_H2O(lambda, w), P_CO2(lambda, d), tau = product."""
    sat = float(saturated_water_mm_per_km(t_atm_c, formula))
    w = float(precipitable_water_mm(rh, t_atm_c, distance_m, formula))
    p_h2o, ext_h = h2o_table()(wavelength_um, w)
    p_co2, ext_c = co2_table()(wavelength_um, distance_m / 1000.0)
    p_h2o, p_co2 = float(p_h2o), float(p_co2)
    tau = p_h2o * p_co2 if not (math.isnan(p_h2o) or math.isnan(p_co2)) else math.nan
    return AtmosphericTransmission(
        wavelength_um=float(wavelength_um), distance_m=float(distance_m), rh=float(rh),
        t_atm_c=float(t_atm_c), formula=formula, saturated_mm_per_km=sat, w_mm=w,
        p_h2o=p_h2o, p_co2=p_co2, tau=tau,
        h2o_extrapolated=bool(ext_h), co2_extrapolated=bool(ext_c),
    )
