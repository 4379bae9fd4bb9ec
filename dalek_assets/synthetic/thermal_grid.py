"""A simulated thermal-calibration grid with a known truth (paper, section "Thermal Calibration").

The lab procedure the paper describes, per target temperature (foam in an incubator or freezer,
fixed levels in [-20, 60] C): warm the camera to 60 C, put it in front of the target and record
while it cools back to room temperature; cool it to -20 C, record while it warms back up. We
model the camera's sensor temperature as Newtonian relaxation to room temperature,
``T(t) = T_room + (T_start - T_room) exp(-t / tau)``, sampled every ``interval_s`` until it is
within ``stop_within_c`` of the room, and the recorded value as the mean of a 32x32 box:

- ``model="polynomial"``: pixel = TRUE_COEFFS bi-quadratic (9 terms) of (sensor T, target T), so
  a fit can be checked coefficient by coefficient;
- ``model="physical"``: pixel = offset(T_s) + gain(T_s) * L(T_target), L the band radiance of
  ``calibration.thermal`` with the foam's emissivity: not a polynomial, so it measures what the
  bi-quadratic's form costs.

Noise: Gaussian on the box mean (``noise_dn``, DN), on the camera's reported sensor temperature
(``sensor_sigma_c``) and on the probe's target reading (``probe_sigma_c``); the true values are
kept in ``true_*`` columns. Everything is drawn from ``default_rng(seed)``. All numbers are
synthetic, chosen to look like the paper's 16-bit values (~2e4 DN), not measured on a Boson.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dalek_assets.calibration.thermal import EPS_FOAM, KELVIN, band_radiance, write_grid_csv

__all__ = ["LEVELS_C", "TRUE_COEFFS", "thermal_grid", "true_pixel", "write_thermal_grid"]

LEVELS_C = tuple(float(t) for t in range(-20, 61, 10))
# c[i, j] multiplies sensor^i * target^j (deg C): a synthetic camera, monotone in the target
# temperature over [-20, 60]^2 (d pixel / d target between 71 and 260 DN/C).
TRUE_COEFFS = np.array([
    [16000.0, 120.0, 0.9],
    [25.0, -0.4, -0.003],
    [0.05, 0.002, 0.00002],
])


def _physical(sensor_c, target_c):
    """offset(T_s) + gain(T_s) L(T_t): ~2e4 DN, gain falling 0.4 %/C with sensor temperature."""
    ds = np.asarray(sensor_c, float) - 20.0
    offset = 15000.0 + 30.0 * ds + 0.08 * ds**2
    gain = 110.0 * (1.0 - 0.004 * ds)  # DN per W m^-2 sr^-1
    return offset + gain * band_radiance(np.asarray(target_c, float) + KELVIN, EPS_FOAM)


def true_pixel(sensor_c, target_c, model: str = "polynomial"):
    """The noiseless box-mean value of the synthetic camera."""
    if model == "polynomial":
        x, y = np.asarray(sensor_c, float), np.asarray(target_c, float)
        xp = np.stack([np.ones_like(x), x, x * x])
        yp = np.stack([np.ones_like(y), y, y * y])
        return np.einsum("ij,i...,j...->...", TRUE_COEFFS, xp, yp)
    if model == "physical":
        return _physical(sensor_c, target_c)
    raise ValueError("model must be 'polynomial' or 'physical'")


def thermal_grid(
    seed: int, model: str = "polynomial", levels_c=LEVELS_C, camera: int = 1,
    room_c: float = 22.0, hot_c: float = 60.0, cold_c: float = -20.0, tau_s: float = 900.0,
    interval_s: float = 20.0, stop_within_c: float = 1.0, noise_dn: float = 4.0,
    sensor_sigma_c: float = 0.05, probe_sigma_c: float = 0.05,
) -> pd.DataFrame:
    """The measurements of one camera: one row per recorded frame (box mean)."""
    rng = np.random.default_rng(seed)
    rows = []
    for level in levels_c:
        for phase, start in (("cooling", hot_c), ("warming", cold_c)):
            t_end = tau_s * np.log(abs(start - room_c) / stop_within_c)
            t = np.arange(0.0, t_end + 1e-9, interval_s)
            ts = room_c + (start - room_c) * np.exp(-t / tau_s)
            tt = np.full_like(ts, level)
            rows.append(pd.DataFrame({
                "camera": camera, "phase": phase, "time_s": t,
                "true_sensor_temp_c": ts, "true_target_temp_c": tt,
            }))
    df = pd.concat(rows, ignore_index=True)
    n = len(df)
    truth = true_pixel(df["true_sensor_temp_c"], df["true_target_temp_c"], model)
    df["true_pixel"] = truth
    df["sensor_temp_c"] = df["true_sensor_temp_c"] + rng.normal(0.0, sensor_sigma_c, n)
    df["target_temp_c"] = df["true_target_temp_c"] + rng.normal(0.0, probe_sigma_c, n)
    df["pixel_mean"] = truth + rng.normal(0.0, noise_dn, n)
    return df[["camera", "phase", "time_s", "sensor_temp_c", "target_temp_c", "pixel_mean",
               "true_sensor_temp_c", "true_target_temp_c", "true_pixel"]]


def write_thermal_grid(path, seed: int, model: str = "polynomial", **kwargs):
    """Write ``thermal_grid(...)`` as the CSV layout ``calibration.thermal.read_grid_csv`` reads."""
    df = thermal_grid(seed, model=model, **kwargs)
    header = (f"simulated thermal-calibration grid: model={model} seed={seed} "
              f"(dalek_assets.synthetic.thermal_grid)")
    return write_grid_csv(df, path, header)
