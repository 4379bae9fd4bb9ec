"""``dalek thermal``: the paper's worked example, grid fits, transmission, inversion.

    dalek thermal --paper [--json]              every step of the paper's worked example
    dalek thermal fit GRID.csv [--json] [--out CAL.json] [--step 2] [--points] [--terms total]
    dalek thermal simulate OUT.csv [--seed N] [--model polynomial|physical]
    dalek thermal tau [--wavelength 10.5 --distance 5000 --rh 0.44 --t-atm 22] [--json]
    dalek thermal invert CAL.json PIXEL SENSOR_C [--json]

The worked example (paper, "Object Temperature Measurement") is recomputed from its stated
inputs with the stated formulae; each step says what the paper printed and whether it follows.
The lead wires it: ``p = sub.add_parser("thermal"); thermal_cli.add_arguments(p)``.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from dalek_assets.calibration import atmosphere as atm
from dalek_assets.calibration import thermal as th

__all__ = ["add_arguments", "paper_example", "run"]

# The paper's stated numbers
PAPER = {
    "lambda_um": 10.5, "d_m": 5000.0, "omega": 0.44, "T_atm_C": 22.0,
    "P_H2O": 0.544, "P_CO2": 0.978, "tau": 0.532,
    "L_observed": 21307.0, "L_ambient": 19748.0, "L_atmosphere": 19765.0,
    "epsilon_foam": 0.997, "L_object": 22672.0,
    "radiance_calibration": 53.0, "radiance_aircraft": 37.0, "epsilon_aircraft": 0.7,
    "T_aircraft_C": 24.0,
}


def _step(section, name, value, unit="", paper=None, reproduced=None, note=""):
    return {"section": section, "name": name, "value": value, "unit": unit, "paper": paper,
            "reproduced": reproduced, "note": note}


def _close(value: float, paper: float, digits: int) -> bool:
    return round(value, digits) == round(paper, digits)


def paper_example() -> list[dict]:
    """The worked example, step by step (names as the paper writes them)."""
    p, s = PAPER, []
    sec = "atmospheric transmission (Passman-Larmore, Minkina & Klecha 2016)"
    s += [_step(sec, "lambda", p["lambda_um"], "um", p["lambda_um"], True),
          _step(sec, "d", p["d_m"], "m", p["d_m"], True),
          _step(sec, "omega", p["omega"], "", p["omega"], True, "relative humidity 44 %"),
          _step(sec, "T_atm", p["T_atm_C"], "C", p["T_atm_C"], True)]
    tab = atm.atmospheric_transmission(p["lambda_um"], p["d_m"], p["omega"], p["T_atm_C"])
    flir = atm.atmospheric_transmission(p["lambda_um"], p["d_m"], p["omega"], p["T_atm_C"],
                                        formula="flir")
    s += [
        _step(sec, "w_sat", tab.saturated_mm_per_km, "mm/km", None, None,
              "eq. (6): 1.6667e-4 t^3 + 0.01 t^2 + 0.38333 t + 5 (FLIR's exp form: "
              f"{flir.saturated_mm_per_km:.2f})"),
        _step(sec, "w", tab.w_mm, "mm", None, None,
              f"omega * d_km * w_sat = 0.44 * 5 * {tab.saturated_mm_per_km:.3f} "
              f"(FLIR form: {flir.w_mm:.2f})"),
        _step(sec, "P_H2O (our tables)", tab.p_h2o, "", p["P_H2O"],
              _close(tab.p_h2o, p["P_H2O"], 3),
              "10.5 um = mean of the 10 and 11 um rows, 0.7795 at 20 mm; w > 20 mm (the last "
              "sourced column): Beer-Lambert 0.7795^(w/20). 0.544 needs w = 48.9 mm this way"),
        _step(sec, "P_CO2 (our tables)", tab.p_co2, "", p["P_CO2"],
              _close(tab.p_co2, p["P_CO2"], 3),
              "mean of 0.994 (10 um) and 0.993 (11 um) at 5 km; 0.978 is the table's 10 um "
              "entry at 20 km"),
        _step(sec, "tau (our tables)", tab.tau, "", p["tau"], _close(tab.tau, p["tau"], 3),
              "P_H2O * P_CO2"),
        _step(sec, "tau = P_H2O P_CO2 (paper's P)", p["P_H2O"] * p["P_CO2"], "", p["tau"],
              _close(p["P_H2O"] * p["P_CO2"], p["tau"], 3), "0.544 * 0.978 = 0.532032"),
    ]
    sec = "observed brightness -> object brightness (pixel values)"
    eps, tau = p["epsilon_foam"], p["tau"]
    l_obj = float(th.object_brightness(p["L_observed"], p["L_ambient"], p["L_atmosphere"],
                                       eps, tau))
    l_swap = float(th.object_brightness(p["L_observed"], p["L_atmosphere"], p["L_ambient"],
                                        eps, tau))
    s += [
        _step(sec, "L_observed", p["L_observed"], "DN", p["L_observed"], True),
        _step(sec, "L_ambient", p["L_ambient"], "DN", p["L_ambient"], True,
              "pixels around the object (first of '19,748 and 19,765')"),
        _step(sec, "L_atmosphere", p["L_atmosphere"], "DN", p["L_atmosphere"], True,
              "top-left quarter of the frame"),
        _step(sec, "epsilon", eps, "", eps, True, "the foam's"),
        _step(sec, "tau", tau, "", tau, True),
        _step(sec, "L_object", l_obj, "DN", p["L_object"], _close(l_obj, p["L_object"], 0),
              f"(21307 - {tau}*{1 - eps:.3f}*19748 - {1 - tau:.3f}*19765) / ({eps}*{tau}) = "
              f"(21307 - {tau * (1 - eps) * 19748:.2f} - {(1 - tau) * 19765:.2f}) / "
              f"{eps * tau:.6f}"),
        _step(sec, "L_object (ambient and atmosphere swapped)", l_swap, "DN", p["L_object"],
              _close(l_swap, p["L_object"], 0), "the other assignment does not give 22,672"),
    ]
    sec = "radiance -> temperature (band 7.5-13.5 um)"
    t53 = float(th.temperature_from_radiance(p["radiance_calibration"], 1.0)) - th.KELVIN
    t53f = float(th.temperature_from_radiance(p["radiance_calibration"], eps)) - th.KELVIN
    t37 = float(th.temperature_from_radiance(p["radiance_aircraft"],
                                             p["epsilon_aircraft"])) - th.KELVIN
    s += [
        _step(sec, "L (calibration, sensor 30 C)", p["radiance_calibration"], "W/m^2/sr",
              p["radiance_calibration"], None,
              "not reproducible: the paper's fitted polynomial is not published"),
        _step(sec, "T for 53 W/m^2/sr, epsilon = 1", t53, "C", None, None,
              f"epsilon = 0.997: {t53f:.2f} C"),
        _step(sec, "L (aircraft)", p["radiance_aircraft"], "W/m^2/sr",
              p["radiance_aircraft"], None, "from the solid-angle scaling, see below"),
        _step(sec, "epsilon (aircraft)", p["epsilon_aircraft"], "", p["epsilon_aircraft"], True),
        _step(sec, "T", t37, "C", p["T_aircraft_C"], _close(t37, p["T_aircraft_C"], 0),
              "L(T) = 0.7/pi int C1 l^-5 / (exp(C2/(l T)) - 1) dl = 37"),
    ]
    sec = "solid-angle scaling 53 -> 37 W/m^2/sr"
    a_om_air, a_om_lab = 8.0 * 8.0 * 7e-6, 0.25 * 1e-3
    ifov = 12e-6 / 8.7e-3
    s += [
        _step(sec, "A Omega (aircraft)", a_om_air, "m^2 sr", None, None, "8 x 8 m^2 * 7e-6 sr"),
        _step(sec, "A Omega (foam)", a_om_lab, "m^2 sr", None, None, "0.25 m^2 * 0.001 sr"),
        _step(sec, "53 * (A Omega)_foam / (A Omega)_aircraft", 53.0 * a_om_lab / a_om_air,
              "W/m^2/sr", 37.0, False, f"the inverse ratio gives {53.0 * a_om_air / a_om_lab:.1f}"),
        _step(sec, "0.7 * 53", 0.7 * 53.0, "W/m^2/sr", 37.0, True,
              "37/53 = 0.698: the 37 equals epsilon_aircraft * 53, so T(37, 0.7) = T(53, 1)"),
        _step(sec, "pixel footprint at 5.3 km", ifov * 5300.0, "m", 8.0, None,
              "12 um pixel / 8.7 mm lens = 1.379 mrad (paper: ~8 m)"),
    ]
    sec = "foam emissivity (probe 23 C, IR thermometer at epsilon = 1: 22 C)"
    t_probe, t_ir = 23.0 + th.KELVIN, 22.0 + th.KELVIN
    band = float(th.band_radiance(t_ir) / th.band_radiance(t_probe))
    n_band = math.log(band) / math.log(t_ir / t_probe)  # d ln L / d ln T in the band
    s += [
        _step(sec, "epsilon = T_IR / T_probe (kelvin)", t_ir / t_probe, "", 0.997,
              _close(t_ir / t_probe, 0.997, 3), "295.15 / 296.15"),
        _step(sec, "epsilon = (T_IR / T_probe)^4", (t_ir / t_probe) ** 4, "", 0.997, False,
              "total radiance ratio (Stefan-Boltzmann)"),
        _step(sec, "epsilon = L(T_IR) / L(T_probe), 7.5-13.5 um", band, "", 0.997, False,
              "band radiance ratio: what an epsilon = 1 radiometer reading means (reflected "
              "room radiance neglected)"),
        _step(sec, "sigma_epsilon (linear, kelvin ratio)", (0.5 + 1.5) / (296.15), "", 0.007,
              _close(2.0 / 296.15, 0.007, 3),
              f"(0.5 + 1.5) / 296.15; with the band ratio ({n_band:.2f} x): "
              f"{n_band * 2.0 / 296.15:.3f}"),
    ]
    sec = "aircraft check (not reproduced by the stated numbers)"
    t_lapse = 20.0 - 2.0 * 11.45
    r = (3 * (83000.0 / 2700.0) / (4 * math.pi)) ** (1 / 3)
    tc = 83000.0 * 903.0 / (5.0 * 4 * math.pi * r * r)
    t5 = 2.0 + 18.0 * math.exp(-300.0 / tc)
    s += [
        _step(sec, "20 C - 2 C/1000 ft * 11,450 ft", t_lapse, "C", 2.0, False,
              "the paper expects ~2 C"),
        _step(sec, "Newton cooling time constant m c / (h A)", tc, "s", None, None,
              f"aluminium sphere of 83 t: r = {r:.2f} m"),
        _step(sec, "T after 5 min, 20 C -> 2 C", t5, "C", 18.0, False,
              "T = 2 + 18 exp(-300 / tau)"),
    ]
    return s


def _fmt(v) -> str:
    if isinstance(v, float):
        if v == 0 or 1e-3 <= abs(v) < 1e5:
            return f"{v:.6g}" if abs(v) < 100 else f"{v:,.1f}"
        return f"{v:.3e}"
    return str(v)


def _print_paper(steps: list[dict]) -> None:
    section = None
    for st in steps:
        if st["section"] != section:
            section = st["section"]
            print(f"\n== {section}")
        mark = {True: "ok", False: "DIFFERS", None: ""}[st["reproduced"]]
        paper = "" if st["paper"] is None else f"  [paper: {_fmt(st['paper'])}] {mark}"
        print(f"  {st['name']} = {_fmt(st['value'])} {st['unit']}{paper}")
        if st["note"]:
            print(f"      {st['note']}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--paper", action="store_true",
                        help="recompute the paper's worked example step by step")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    sub = parser.add_subparsers(dest="thermal_command")
    q = sub.add_parser("fit", help="fit a calibration grid CSV (sensor_temp_c, target_temp_c, "
                       "pixel_mean)")
    q.add_argument("grid")
    q.add_argument("--step", type=float, default=2.0, help="grid step in C (default 2)")
    q.add_argument("--radius", type=float, default=None, help="IDW radius in C (0.75 step)")
    q.add_argument("--no-smooth", action="store_true", help="skip the 3x3 smoothing")
    q.add_argument("--terms", choices=["tensor", "total"], default="tensor",
                   help="tensor: all x^i y^j, i, j <= 2 (9); total: degree <= 2 (6)")
    q.add_argument("--points", action="store_true", help="fit the raw points, no gridding")
    q.add_argument("--out", help="write the calibration as JSON")
    q.add_argument("--json", action="store_true", default=argparse.SUPPRESS)
    q = sub.add_parser("simulate", help="write a simulated calibration grid CSV")
    q.add_argument("out")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--model", choices=["polynomial", "physical"], default="polynomial")
    q = sub.add_parser("tau", help="atmospheric transmission from the Passman-Larmore tables")
    q.add_argument("--wavelength", type=float, default=10.5, help="um")
    q.add_argument("--distance", type=float, default=5000.0, help="m")
    q.add_argument("--rh", type=float, default=0.44, help="relative humidity, fraction")
    q.add_argument("--t-atm", type=float, default=22.0, help="C")
    q.add_argument("--formula", choices=list(atm.FORMULAS), default="minkina")
    q.add_argument("--json", action="store_true", default=argparse.SUPPRESS)
    q = sub.add_parser("invert", help="target temperature and radiance of a pixel value")
    q.add_argument("calibration", help="JSON written by 'dalek thermal fit --out'")
    q.add_argument("pixel", type=float)
    q.add_argument("sensor_c", type=float)
    q.add_argument("--json", action="store_true", default=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def _emit(obj: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(obj, indent=2, default=lambda v: v.tolist() if hasattr(v, "tolist")
                         else str(v)))
    else:
        for k, v in obj.items():
            print(f"{k}: {_fmt(v) if not isinstance(v, dict) else json.dumps(v)}")


def run(args: argparse.Namespace) -> int:
    cmd = getattr(args, "thermal_command", None)
    as_json = bool(getattr(args, "json", False))
    if cmd is None:
        if not args.paper:
            print("dalek thermal: give --paper or a sub-command (fit, simulate, tau, invert)")
            return 2
        steps = paper_example()
        if as_json:
            print(json.dumps({"steps": steps}, indent=2))
        else:
            _print_paper(steps)
        return 0
    if cmd == "fit":
        df = th.read_grid_csv(args.grid)
        if args.points:
            cal = th.fit_points(df, terms=args.terms)
        else:
            cal = th.calibrate(df, step_c=args.step, radius_c=args.radius,
                               smooth=not args.no_smooth, terms=args.terms)
        out = cal.to_dict()
        if args.out:
            with open(args.out, "w") as f:
                json.dump(out, f, indent=2)
        _emit(out, as_json)
        return 0
    if cmd == "simulate":
        from dalek_assets.synthetic.thermal_grid import write_thermal_grid

        print(write_thermal_grid(args.out, args.seed, model=args.model))
        return 0
    if cmd == "tau":
        r = atm.atmospheric_transmission(args.wavelength, args.distance, args.rh, args.t_atm,
                                         formula=args.formula)
        _emit(r.to_dict(), as_json)
        return 0
    if cmd == "invert":
        with open(args.calibration) as f:
            cal = th.ThermalCalibration.from_dict(json.load(f))
        t = float(cal.target_temperature(args.pixel, args.sensor_c))
        lr = float(cal.radiance(args.pixel, args.sensor_c))
        _emit({"pixel": args.pixel, "sensor_c": args.sensor_c, "target_c": t,
               "radiance_w_m2_sr": lr, "eps_target": cal.eps_target,
               "in_calibrated_range": bool(
                   cal.target_range_c[0] <= t <= cal.target_range_c[1]
                   and cal.sensor_range_c[0] <= args.sensor_c <= cal.sensor_range_c[1])
               if np.isfinite(t) else False}, as_json)
        return 0
    raise ValueError(f"unknown thermal command {cmd!r}")
