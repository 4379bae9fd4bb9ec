"""Thermal calibration (paper, "Thermal Calibration" and "Object Temperature Measurement"):
band radiance against independent numbers, the grid -> fit -> inversion chain against a
simulated camera with a known truth."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import quad

from dalek_assets.calibration.thermal import (
    C1,
    C2,
    GRID_COLUMNS,
    KELVIN,
    ThermalCalibration,
    band_radiance,
    calibrate,
    fit_biquadratic,
    fit_points,
    idw_grid,
    object_brightness,
    observed_brightness,
    read_grid_csv,
    smooth3x3,
    temperature_from_radiance,
)
from dalek_assets.synthetic.thermal_grid import (
    TRUE_COEFFS,
    thermal_grid,
    true_pixel,
    write_thermal_grid,
)

SIGMA_CODATA = 5.670374419e-8  # W m^-2 K^-4
XS, YS = np.meshgrid(np.linspace(-20, 60, 81), np.linspace(-20, 60, 81))


def test_whole_spectrum_is_stefan_boltzmann():
    t = np.array([200.0, 253.15, 300.0, 500.0])
    full = band_radiance(t, band_um=(0.0, math.inf))
    exact = (math.pi**4 / 15) * C1 * (t / C2) ** 4 / math.pi
    np.testing.assert_allclose(full, exact, rtol=1e-12)
    # the paper's C1 = 3.7415e8 (CODATA 2 pi h c^2 = 3.74177e8) puts sigma 1.1e-4 low
    np.testing.assert_allclose(full, SIGMA_CODATA * t**4 / math.pi, rtol=1.2e-4)
    assert not np.allclose(full, SIGMA_CODATA * t**4 / math.pi, rtol=5e-5)


def test_band_fractions_match_blackbody_function_tables():
    # F(0 -> lambda T): 0.250108 at 2898 um K (Wien's peak), 0.914199 at 10000 um K (tables)
    t = 1000.0
    full = band_radiance(t, band_um=(0.0, math.inf))
    assert band_radiance(t, band_um=(0.0, 2.898)) / full == pytest.approx(0.250108, abs=1e-4)
    assert band_radiance(t, band_um=(0.0, 10.0)) / full == pytest.approx(0.914199, abs=1e-4)


@pytest.mark.parametrize("t_k", [233.15, 253.15, 296.15, 333.15, 400.0])
def test_band_radiance_matches_adaptive_quadrature_in_wavelength(t_k):
    ref = quad(lambda lam: C1 * lam**-5 / math.expm1(C2 / (lam * t_k)), 7.5, 13.5,
               epsabs=0, epsrel=1e-13)[0] / math.pi
    assert float(band_radiance(t_k)) == pytest.approx(ref, rel=1e-10)
    assert float(band_radiance(t_k, eps=0.7)) == pytest.approx(0.7 * ref, rel=1e-10)


def test_temperature_from_radiance_inverts_and_refuses_nonsense():
    t = np.linspace(200.0, 450.0, 251)
    np.testing.assert_allclose(temperature_from_radiance(band_radiance(t)), t, atol=1e-6)
    np.testing.assert_allclose(
        temperature_from_radiance(band_radiance(t, 0.7), 0.7), t, atol=1e-6)
    assert np.isnan(temperature_from_radiance(-1.0))
    # the paper's 37 W/m^2/sr at epsilon = 0.7 is 23.8 C ("24 C")
    assert float(temperature_from_radiance(37.0, 0.7)) - KELVIN == pytest.approx(23.83, abs=0.01)


def test_object_brightness_solves_the_observed_brightness_equation():
    rng = np.random.default_rng(3)
    l_obj, l_amb, l_atm = rng.uniform(1e4, 3e4, (3, 50))
    eps, tau = rng.uniform(0.5, 1.0, (2, 50))
    l_obs = observed_brightness(l_obj, l_amb, l_atm, eps, tau)
    np.testing.assert_allclose(object_brightness(l_obs, l_amb, l_atm, eps, tau), l_obj, rtol=1e-12)
    # weights sum to 1: a uniform scene reads its own value (why pixel values work too)
    assert observed_brightness(5.0, 5.0, 5.0, 0.3, 0.6) == pytest.approx(5.0)
    with pytest.raises(ValueError):
        object_brightness(1.0, 1.0, 1.0, 0.0, 0.5)


def test_idw_on_node_is_exact_and_far_nodes_stay_empty():
    g = idw_grid([0.0, 10.0], [0.0, 0.0], [5.0, 7.0], np.arange(0, 11, 2.0), [0.0, 2.0],
                 radius_c=1.5)
    assert g[0, 0] == pytest.approx(5.0) and g[0, -1] == pytest.approx(7.0)
    assert np.isnan(g[1]).all() and np.isnan(g[0, 1:-1]).all()


def test_symmetric_smoothing_keeps_a_plane_everywhere():
    x, y = np.meshgrid(np.arange(8.0), np.arange(6.0))
    plane = 3.0 + 2.0 * x - 5.0 * y
    holes = plane.copy()
    holes[2, 3] = holes[0, 0] = np.nan
    out = smooth3x3(holes)
    np.testing.assert_allclose(out[np.isfinite(holes)], plane[np.isfinite(holes)], atol=1e-12)
    assert np.isnan(out[2, 3]) and np.isnan(out[0, 0])
    bumpy = plane + np.where((x + y) % 2 == 0, 1.0, -1.0)  # a checkerboard is averaged away
    assert np.abs(smooth3x3(bumpy) - plane)[1:-1, 1:-1].max() < 0.12


def test_total_degree_polynomial_has_six_terms():
    x, y = np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9))
    c, rms = fit_biquadratic(x, y, 1 + x + y + x * y, terms="total")
    assert rms < 1e-12 and np.count_nonzero(np.abs(c) > 1e-9) == 4
    assert c[2, 1] == c[1, 2] == c[2, 2] == 0.0


@pytest.fixture(scope="module")
def grids():
    return {m: thermal_grid(1, model=m) for m in ("polynomial", "physical")}


def test_simulated_grid_follows_the_paper_procedure(grids):
    df = grids["polynomial"]
    assert set(df["true_target_temp_c"]) == {float(t) for t in range(-20, 61, 10)}
    assert df["true_sensor_temp_c"].min() == pytest.approx(-20.0)
    assert df["true_sensor_temp_c"].max() == pytest.approx(60.0)
    cooling = df[df["phase"] == "cooling"]
    assert (cooling.groupby("true_target_temp_c")["true_sensor_temp_c"]
            .apply(lambda s: s.is_monotonic_decreasing).all())
    assert thermal_grid(1).equals(thermal_grid(1))
    assert not thermal_grid(1)["pixel_mean"].equals(thermal_grid(2)["pixel_mean"])


def test_fit_recovers_the_known_polynomial(grids):
    df = grids["polynomial"]
    truth = true_pixel(XS, YS)
    cal = calibrate(df)  # IDW on a 2 C grid, 3x3 smoothing, 9-term fit
    assert np.abs(cal.pixel(XS, YS) - truth).max() < 5.0  # DN; measured 2.0 (noise 4 DN/frame)
    assert cal.rms_points_dn < 12.0  # frame noise + 0.05 C sensor and probe noise x slopes
    pts = fit_points(df)
    assert np.abs(pts.pixel(XS, YS) - truth).max() < 5.0
    assert np.all(np.abs(pts.coeffs[0] - TRUE_COEFFS[0]) < [1.0, 0.05, 0.005])  # 1, y, y^2
    # the total-degree-2 polynomial cannot represent it: measured 218 DN off
    assert np.abs(calibrate(df, terms="total").pixel(XS, YS) - truth).max() > 100.0
    # a wide IDW radius fills the 10 C gaps between target levels with IDW plateaus: 43 DN off
    assert np.abs(calibrate(df, radius_c=6.0).pixel(XS, YS) - truth).max() > 20.0


def test_inversion_recovers_target_temperatures(grids):
    for model, tol in (("polynomial", 0.08), ("physical", 0.25)):  # seed 1: 0.016, 0.13 C
        df = grids[model]
        cal = calibrate(df)
        t = cal.target_temperature(df["true_pixel"], df["true_sensor_temp_c"])
        assert np.abs(t - df["true_target_temp_c"]).max() < tol, model
        lr = cal.radiance(df["true_pixel"], df["true_sensor_temp_c"])
        ref = band_radiance(df["true_target_temp_c"] + KELVIN, cal.eps_target)
        assert np.abs(lr / ref - 1).max() < 0.01


def test_inversion_takes_the_rising_branch():
    c = np.zeros((3, 3))
    c[0] = [1000.0, 100.0, -0.5]  # rises up to y = 100; the other root of 2800 is y = 180
    cal = ThermalCalibration(coeffs=c)
    assert float(cal.target_temperature(2800.0, 0.0)) == pytest.approx(20.0)
    c2 = np.zeros((3, 3))
    c2[0, :2] = [1000.0, 100.0]  # no curvature: the linear solution
    assert float(ThermalCalibration(coeffs=c2).target_temperature(3000.0, 5.0)) == 20.0
    assert np.isnan(cal.target_temperature(1e6, 0.0))  # above the parabola's top: no root


def test_grid_csv_roundtrip_and_missing_columns(tmp_path):
    path = write_thermal_grid(tmp_path / "grid.csv", seed=4, model="physical")
    df = read_grid_csv(path)
    assert list(df.columns[:6]) == ["camera", "phase", "time_s", *GRID_COLUMNS]
    cal = calibrate(df)
    again = ThermalCalibration.from_dict(cal.to_dict())
    np.testing.assert_allclose(again.pixel(XS, YS), cal.pixel(XS, YS), rtol=1e-12)
    pd.DataFrame({"sensor_temp_c": [1.0], "pixel_mean": [2.0]}).to_csv(tmp_path / "b.csv")
    with pytest.raises(ValueError, match="target_temp_c"):
        read_grid_csv(tmp_path / "b.csv")
