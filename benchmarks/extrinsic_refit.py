"""The weekly extrinsic refit on a simulated month, against the truth (issue 11, Must show).

Paper, "Monitoring Camera Orientation Changes". Simulates the ``month`` preset without video
(:mod:`dalek_assets.synthetic.refit_detections`: ADS-B through the pipeline's cleaning,
detections drawn from the truth through the stated noise model), refits every camera x ISO
week with the pipeline's ``refit_orientation`` (the operator adopting a refit when the alarm
fires) and prints:

* the month's table at ``--range-m`` (camera, week, status, aircraft, points, camera-frame
  angles and errors, the truth, |fit - truth|, alarm);
* the pull distribution (fit - truth) / error per angle, inverse-Hessian and cluster errors,
  over all camera-weeks and without the step week;
* what the range threshold does: aircraft, points, camera-weeks with >= 20 aircraft, accuracy
  and pulls at each of ``--ranges`` (the paper's 2 km first);
* timing: simulation (plan, traffic, ADS-B, detections), refit per camera-week, and the
  physical limit of one pass: the projection + matching against the minimiser.

Measured on simulated data with an idealised detector (truth + noise), in distribution.
``--preset-sampling`` keeps the preset's 2-of-12 slots an hour instead of recording every slot.

    nice .venv/bin/python benchmarks/extrinsic_refit.py [--seed 0] [--frame-step 10]
        [--range-m 10000] [--ranges 2000 5000 10000] [--preset-sampling]
"""

from __future__ import annotations

import argparse
import time
from datetime import date

import pandas as pd

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.refit import RefitConfig
from dalek_assets.synthetic.refit_detections import (
    DetectionNoise,
    iso_weeks,
    pull_summary,
    simulate_month,
    weekly_refits,
)

STEP_CAMERA, STEP_WEEK = 3, date(2024, 1, 8)
TABLE_COLUMNS = [
    "camera", "week", "n_days", "change_day", "status", "n_aircraft", "n_points", "residual_rms_px",
    "pitch_deg", "yaw_deg", "roll_deg", "pitch_err_deg", "yaw_err_deg", "roll_err_deg",
    "pitch_err_cluster_deg", "yaw_err_cluster_deg", "roll_err_cluster_deg", "truth_pitch_deg",
    "truth_yaw_deg", "truth_roll_deg", "error_deg", "alarm", "alarm_angles", "refit_s",
]


def _step(t: pd.DataFrame) -> pd.Series:
    return (t["camera"] == STEP_CAMERA) & (t["week"] == STEP_WEEK)


def _fmt(s: dict) -> str:
    return (f"n={s['n']} ({s['camera_weeks']} camera-weeks) mean {s['mean']:+.2f} "
            f"std {s['std']:.2f} within 1 sigma {100 * s['coverage_1sigma']:.0f} %")


def range_row(t: pd.DataFrame, range_m: float) -> dict:
    ok = t[t["status"] == "ok"]
    cl, ih = pull_summary(t, "err_cluster"), pull_summary(t, "err")
    step = t[_step(t)].iloc[0]
    return {
        "range_km": range_m / 1000, "aircraft (sum)": int(t["n_aircraft"].sum()),
        "points (sum)": int(t["n_points"].sum()), "weeks >= 20": int((t["status"] == "ok").sum()),
        "median |fit-truth| deg": float(ok["error_deg"].median()),
        "max |fit-truth| deg": float(ok["error_deg"].max()),
        "median yaw err deg": float(ok["yaw_err_deg"].median()),
        "median yaw err cl deg": float(ok["yaw_err_cluster_deg"].median()),
        "pull cover cl": cl["coverage_1sigma"], "pull std cl": cl["std"],
        "pull cover ih": ih["coverage_1sigma"], "pull std ih": ih["std"],
        "step wk aircraft": int(step["n_aircraft"]), "step wk yaw": float(step["yaw_deg"]),
        "changes": ";".join(f"{c}@{w}" for c, w in t.loc[t["change_day"].notna(),
                                                          ["camera", "change_day"]]
                            .itertuples(index=False)),
        "alarms": ";".join(f"{c}@{w}" for c, w in t.loc[t["alarm"], ["camera", "week"]]
                           .itertuples(index=False)),
        "refit s/cw": float(t["refit_s"].mean()),
    }


def one_pass_cost(month, range_m: float) -> dict:
    """The busiest camera-week: one project + match pass vs one minimisation (s)."""
    from dalek_assets.calibration import refit as rf
    from dalek_assets.calibration.extrinsic import solve_rotation

    weeks = iso_weeks(month.days)
    cam, (_, days) = max(((c, w) for c in month.cameras for w in weeks),
                         key=lambda cw: len(month.week_detections(cw[0], cw[1][1])))
    cfg = RefitConfig(max_range_m=range_m)
    model = site_cameras(month.site)[cam]
    states, det = month.week_states(days), month.week_detections(cam, days)
    t = time.perf_counter()
    st, _ = rf._usable_states(states, model, cfg)  # private: the benchmark times the pieces
    d = rf._usable_detections(det)
    tracks = rf._Tracks(st, 2.0 * cfg.dt_s)
    prep = time.perf_counter() - t
    t = time.perf_counter()
    model.enu_to_pixel(tracks.enu)
    project = time.perf_counter() - t
    t = time.perf_counter()
    pairs = rf._match(st, tracks, d, model, cfg)
    match = time.perf_counter() - t
    t = time.perf_counter()
    solve_rotation(pairs[["dir_e", "dir_n", "dir_u"]].to_numpy(float),
                   pairs[["cx", "cy"]].to_numpy(float), model, R_ref=model.R,
                   clusters=pairs["icao24"].to_numpy(object), loss=cfg.loss,
                   loss_scale_px=cfg.loss_scale_px, drop_outliers=False,
                   normals=pairs[["normal_x", "normal_y"]].to_numpy(float), seed=cfg.seed)
    solve = time.perf_counter() - t
    return {"camera": cam, "week": days[0], "states": len(st), "detections": len(d),
            "pairs": len(pairs), "prepare_s": prep, "project_s": project,
            "match_s (incl. project)": match, "minimise_s": solve}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frame-step", type=int, default=10)
    ap.add_argument("--range-m", type=float, default=10_000.0)
    ap.add_argument("--ranges", type=float, nargs="*", default=[2000.0, 5000.0, 10_000.0])
    ap.add_argument("--preset-sampling", action="store_true")
    args = ap.parse_args(argv)
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 40)
    pd.set_option("display.max_rows", 200)

    noise = DetectionNoise(frame_step=args.frame_step)
    t0 = time.perf_counter()
    month = simulate_month("month", args.seed, noise=noise, continuous=not args.preset_sampling)
    sim_s = time.perf_counter() - t0
    n_det = sum(len(d) for d in month.detections.values())
    n_true = sum(int(d["truth_icao24"].notna().sum()) for d in month.detections.values())
    print(f"simulated month (seed {args.seed}, {noise}, "
          f"{'preset sampling' if args.preset_sampling else 'every slot recorded'}): "
          f"{sim_s:.1f} s = " + ", ".join(f"{k} {v:.1f} s" for k, v in month.timing_s.items()))
    print(f"  {sum(len(s) for s in month.states.values())} adsb_states rows, {n_det} detections "
          f"({n_true} of aircraft, {n_det - n_true} false), {len(month.detections)} camera-days")

    tables = {}
    for r in sorted(set(args.ranges) | {args.range_m}):
        t = time.perf_counter()
        tables[r] = weekly_refits(month, RefitConfig(max_range_m=r))
        print(f"refits at {r / 1000:g} km: {time.perf_counter() - t:.1f} s")

    main_t = tables[args.range_m]
    print(f"\nThe month at max_range_m = {args.range_m / 1000:g} km:")
    print(main_t[TABLE_COLUMNS].round(4).to_string(index=False))
    print("\nPulls (fit - truth) / error, three angles per camera-week:")
    for label, sel in (("without the step week", ~_step(main_t)), ("all", main_t.index >= 0)):
        for e, name in (("err", "inverse Hessian"), ("err_cluster", "cluster-robust")):
            print(f"  {label:22s} {name:16s} {_fmt(pull_summary(main_t[sel], e))}")
    print("\nRange threshold (all camera-weeks):")
    print(pd.DataFrame([range_row(tables[r], r) for r in sorted(tables)]).round(4)
          .to_string(index=False))
    ok = main_t["status"] == "ok"
    print(f"\nrefit per camera-week: mean {main_t['refit_s'].mean():.2f} s, "
          f"ok ones {main_t.loc[ok, 'refit_s'].mean():.2f} s, max {main_t['refit_s'].max():.2f} s")
    print("one pass on the busiest camera-week:", {k: (round(v, 3) if isinstance(v, float) else v)
                                                   for k, v in one_pass_cost(month, args.range_m)
                                                   .items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
