"""Atmospheric transmission tau ~ P_H2O P_CO2 from the shipped Passman-Larmore tables (paper,
"Object Temperature Measurement"; Minkina & Klecha 2016 eq. (6), tables 1 and 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dalek_assets.calibration.atmosphere import (
    atmospheric_transmission,
    co2_table,
    h2o_table,
    precipitable_water_mm,
    saturated_water_mm_per_km,
)


def test_tables_are_the_sourced_values():
    h2o, co2 = h2o_table(), co2_table()
    np.testing.assert_array_equal(h2o.wavelength_um, [7.5, 8, 9, 10, 11, 12, 13])
    np.testing.assert_array_equal(h2o.amount, [0, 0.2, 0.5, 1, 2, 5, 10, 20])
    # the 10 um rows, as both open-source transcriptions quote them
    np.testing.assert_array_equal(h2o.values[3, 1:7], [0.998, 0.994, 0.988, 0.975, 0.940, 0.883])
    np.testing.assert_array_equal(co2.values[3, 1:7], [1, 1, 0.999, 0.997, 0.994, 0.989])
    for t in (h2o, co2):  # transmission never rises with more absorber
        assert (np.diff(t.values, axis=1) <= 0).all()
        assert (t.values[:, 0] == 1).all()


def test_co2_columns_are_kilometres_beer_lambert():
    co2 = co2_table()
    row = co2.values[-1, 1:]  # 13 um: -ln P proportional to the path
    k = -np.log(row) / co2.amount[1:]
    assert k.max() / k.min() < 1.04


def test_interpolation_and_extrapolation():
    h2o = h2o_table()
    p, ext = h2o(10.5, 20.0)
    assert float(p) == pytest.approx(0.7795) and not ext
    assert float(h2o(10.0, 15.0)[0]) == pytest.approx((0.883 + 0.780) / 2)
    p, ext = h2o(10.0, 40.0)  # Beer-Lambert beyond the last column
    assert float(p) == pytest.approx(0.780**2) and ext
    assert np.isnan(h2o(14.0, 1.0)[0]) and np.isnan(h2o(7.0, 1.0)[0])
    assert float(h2o(13.0, 0.0)[0]) == 1.0


def test_precipitable_water_equation_6():
    # Minkina & Klecha eq. (6) (Gaussorgues' cubic) at 22 C, and FLIR's exponential
    assert float(saturated_water_mm_per_km(22.0)) == pytest.approx(20.04796, abs=1e-5)
    assert float(saturated_water_mm_per_km(22.0, "flir")) == pytest.approx(19.2583, abs=1e-4)
    assert float(precipitable_water_mm(0.44, 22.0, 5000.0)) == pytest.approx(44.1055, abs=1e-4)
    with pytest.raises(ValueError):
        precipitable_water_mm(44.0, 22.0, 5000.0)  # a percentage, not a fraction
    with pytest.raises(ValueError):
        saturated_water_mm_per_km(22.0, "lowtran")


def test_paper_conditions_with_our_tables():
    """lambda 10.5 um, d 5 km, 44 %, 22 C: the paper prints 0.544, 0.978, 0.532; our sourced
    tables give 0.577, 0.9935, 0.574 (README: why the paper's numbers do not follow)."""
    r = atmospheric_transmission(10.5, 5000.0, 0.44, 22.0)
    assert r.w_mm == pytest.approx(44.11, abs=0.01)
    assert r.p_h2o == pytest.approx(0.7795 ** (r.w_mm / 20.0)) and r.h2o_extrapolated
    assert round(r.p_h2o, 3) == 0.577
    assert r.p_co2 == pytest.approx(0.9935) and not r.co2_extrapolated
    assert round(r.tau, 3) == 0.574
    assert r.tau == pytest.approx(r.p_h2o * r.p_co2)
    assert round(0.544 * 0.978, 3) == 0.532  # the paper's product does follow from its P values
    # the paper's P_H2O = 0.544 needs w = 48.9 mm under the same Beer-Lambert extrapolation
    assert 20.0 * math.log(0.544) / math.log(0.7795) == pytest.approx(48.9, abs=0.05)
    near = atmospheric_transmission(10.5, 100.0, 0.44, 22.0)
    assert 0.98 < near.tau < 0.995 and not near.h2o_extrapolated  # w = 0.88 mm
