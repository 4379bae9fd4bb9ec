"""``dalek thermal``: the paper's worked example printed step by step with its numbers pinned to
the paper's printed precision, and the fit / invert sub-commands on a simulated grid file."""

from __future__ import annotations

import json

import pytest

from dalek_assets import cli
from dalek_assets.synthetic.thermal_grid import true_pixel


def _run(argv, capsys):
    """``dalek thermal ARGV`` through the real command line."""
    rc = cli.main(["thermal", *argv])
    return rc, capsys.readouterr().out


def _steps(capsys) -> dict:
    rc, out = _run(["--paper", "--json"], capsys)
    assert rc == 0
    return {s["name"]: s for s in json.loads(out)["steps"]}


def test_paper_example_numbers(capsys):
    s = _steps(capsys)
    assert round(s["tau = P_H2O P_CO2 (paper's P)"]["value"], 3) == 0.532
    assert round(s["L_object"]["value"]) == 22672 and s["L_object"]["reproduced"]
    swapped = s["L_object (ambient and atmosphere swapped)"]
    assert round(swapped["value"]) == 22687 and swapped["reproduced"] is False
    assert round(s["T"]["value"]) == 24 and s["T"]["reproduced"]
    assert round(s["epsilon = T_IR / T_probe (kelvin)"]["value"], 5) == 0.99662
    assert round(s["epsilon = (T_IR / T_probe)^4"]["value"], 4) == 0.9866
    assert round(s["epsilon = L(T_IR) / L(T_probe), 7.5-13.5 um"]["value"], 4) == 0.9838
    assert round(s["w"]["value"], 2) == 44.11
    assert round(s["P_H2O (our tables)"]["value"], 3) == 0.577
    assert round(s["P_CO2 (our tables)"]["value"], 4) == 0.9935
    assert round(s["53 * (A Omega)_foam / (A Omega)_aircraft"]["value"], 1) == 29.6
    assert round(s["T for 53 W/m^2/sr, epsilon = 1"]["value"], 1) == 24.0
    assert s["L (calibration, sensor 30 C)"]["reproduced"] is None  # polynomial unpublished


def test_paper_example_text_uses_the_papers_names(capsys):
    rc, out = _run(["--paper"], capsys)
    assert rc == 0
    for name in ("P_H2O", "P_CO2", "tau", "L_object", "L_observed", "L_ambient",
                 "L_atmosphere", "epsilon", "T_atm", "T = 23.8"):
        assert name in out
    assert "L_object = 22,672.3 DN  [paper: 22,672.0] ok" in out


def test_no_subcommand_no_paper_is_an_error(capsys):
    rc, out = _run([], capsys)
    assert rc == 2 and "--paper" in out


def test_simulate_fit_invert(tmp_path, capsys):
    grid, cal = tmp_path / "grid.csv", tmp_path / "cal.json"
    rc, _ = _run(["simulate", str(grid), "--seed", "5", "--model", "polynomial"], capsys)
    assert rc == 0 and grid.exists()
    rc, out = _run(["fit", str(grid), "--json", "--out", str(cal)], capsys)
    fit = json.loads(out)
    assert rc == 0 and len(fit["coefficients"]) == 9 and fit["n_points"] > 2000
    assert fit["rms_points_dn"] < 12.0
    assert json.loads(cal.read_text()) == fit
    rc, out = _run(["fit", str(grid), "--json", "--terms", "total", "--points"], capsys)
    assert len(json.loads(out)["coefficients"]) == 6
    pixel = float(true_pixel(30.0, 24.0))
    rc, out = _run(["invert", str(cal), str(pixel), "30", "--json"], capsys)
    inv = json.loads(out)
    assert inv["target_c"] == pytest.approx(24.0, abs=0.05) and inv["in_calibrated_range"]


def test_tau_subcommand(capsys):
    rc, out = _run(["tau", "--json"], capsys)
    r = json.loads(out)
    assert rc == 0 and round(r["tau"], 3) == 0.574 and r["h2o_extrapolated"]
