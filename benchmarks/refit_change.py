"""Within-week change detection and the robust loss of the weekly refit, against the truth.

Paper, "Monitoring Camera Orientation Changes" (``calibration/refit.py``, ``refit_change.py``).
Simulates two weeks of the ``month`` preset without video (``synthetic/refit_detections.py``:
every slot recorded, detections drawn from the truth, in distribution, idealised detector):
2024-01-08 (camera 3 steps 1.5 deg in azimuth on Wednesday 01-10) and 2024-01-15. Every camera x
week is refitted from the SITE FILE (no adoption: camera 3's second week starts 1.5 deg off),
with the site's timezone, for each (loss, scale px, range m, hermite) and prints per config:

* no-step camera-weeks: how many ok, false within-week changes, the largest split sigma and
  jump, median / max |fit - truth| deg, cluster-error pulls (std, share within 1 sigma);
* the step week: change_day, sigma, jump, alarm, and |post - post-step truth| of the result
  (its re-matched refit, or the split fit of the days after the step when those had < 20
  aircraft and the week fit was kept).

Truth of a camera-week: the mean of the true daily rotations weighted by the result's pairs per
local day (``mean_rotation``); of the step: the mean over the days from 01-10.

    nice .venv/bin/python benchmarks/refit_change.py [--seed 0] [--ranges 2000 10000]
        [--losses soft_l1:3 cauchy:3 soft_l1:1.5 cauchy:1.5 soft_l1:6] [--chords]
        [--cache /tmp/month.pkl]
"""

from __future__ import annotations

import argparse
import pickle
from datetime import date, timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.extrinsic import camera_frame_angles, rotation_from_camera_angles
from dalek_assets.calibration.refit import RefitConfig, orientation_alarm, refit_orientation
from dalek_assets.calibration.refit_change import local_days
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.synthetic.refit_detections import mean_rotation, simulate_month

WEEKS = (date(2024, 1, 8), date(2024, 1, 15))
STEP_CAMERA, STEP_WEEK, STEP_DAY = 3, date(2024, 1, 8), date(2024, 1, 10)
NAMES = ("pitch", "yaw", "roll")


def _month(seed: int, cache: str | None):
    if cache and Path(cache).exists():
        return pickle.loads(Path(cache).read_bytes())
    days = [WEEKS[0] + timedelta(days=i) for i in range(14)]
    m = simulate_month("month", seed=seed, cameras=range(1, 9), days=days, continuous=True)
    if cache:
        Path(cache).write_bytes(pickle.dumps(m))
    return m


def refits(m, cfg: RefitConfig) -> pd.DataFrame:
    cams, tz, rows = site_cameras(m.site), m.site.timezone, []
    for monday in WEEKS:
        days = [monday + timedelta(days=i) for i in range(7)]
        for cam in range(1, 9):
            model = cams[cam]
            r = refit_orientation(m.week_states(days), m.week_detections(cam, days), model, cfg,
                                  timezone=tz)
            row = {"camera": cam, "week": monday, "status": r.status, "n_aircraft": r.n_aircraft,
                   "change_day": r.change_day, "sigma": r.change_sigma,
                   "jump_deg": r.change_jump_deg,
                   "alarm": ",".join(n for n, _ in orientation_alarm(r))}
            if r.status == "ok":
                pday = local_days(r.pairs["timestamp"], tz)
                truth = mean_rotation([m.truth[(cam, d)] for d in days],
                                      [int((pday == d).sum()) for d in days])
                post = mean_rotation([m.truth[(cam, d)] for d in days if d >= STEP_DAY],
                                     [1] * sum(d >= STEP_DAY for d in days))
                now = (rotation_from_camera_angles(r.post_change_angles_deg, model.R)
                       if np.all(np.isfinite(r.post_change_angles_deg)) else r.R)
                row["error_deg"] = rotation_angle_deg(r.R, truth)
                row["post_error_deg"] = rotation_angle_deg(now, post)
                ta = camera_frame_angles(truth, model.R)
                for i, n in enumerate(NAMES):
                    row[f"pull_{n}"] = (r.angles_deg[i] - ta[i]) / r.errors_cluster_deg[i]
            rows.append(row)
    return pd.DataFrame(rows)


def summary(t: pd.DataFrame) -> dict:
    step = (t["camera"] == STEP_CAMERA) & (t["week"] == STEP_WEEK)
    ok = t[~step & (t["status"] == "ok")]
    pulls = ok[[f"pull_{n}" for n in NAMES]].to_numpy(float).ravel()
    pulls = pulls[np.isfinite(pulls)]
    s = t[step].iloc[0]
    return {
        "ok weeks": len(ok), "false changes": int(ok["change_day"].notna().sum()),
        "max sigma": float(ok["sigma"].max()), "max jump": float(ok["jump_deg"].max()),
        "median err": float(ok["error_deg"].median()), "max err": float(ok["error_deg"].max()),
        "pull std": float(pulls.std(ddof=1)), "within 1": float(np.mean(np.abs(pulls) <= 1)),
        "step ac": int(s["n_aircraft"]), "step change": str(s["change_day"]),
        "step sigma": float(s["sigma"]), "step alarm": s["alarm"],
        "step |post-truth|": float(s.get("post_error_deg", np.nan)),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ranges", type=float, nargs="+", default=[2000.0, 10000.0])
    ap.add_argument("--losses", nargs="+", default=["soft_l1:3", "cauchy:3"])
    ap.add_argument("--chords", action="store_true", help="also hermite=False")
    ap.add_argument("--cache", default=None, help="pickle of the simulation (read or written)")
    a = ap.parse_args(argv)
    m = _month(a.seed, a.cache)
    rows = []
    for rng in a.ranges:
        for spec in a.losses:
            loss, scale = spec.split(":")
            for herm in (True, False) if a.chords else (True,):
                cfg = RefitConfig(loss=loss, loss_scale_px=float(scale), max_range_m=rng,
                                  hermite=herm)
                t = refits(m, cfg)
                rows.append({"range m": rng, "loss": loss, "scale": float(scale),
                             "hermite": herm, **summary(t)})
                print(pd.DataFrame(rows[-1:]).round(3).to_string(index=False), flush=True)
    with pd.option_context("display.width", 250, "display.max_columns", 40):
        print(pd.DataFrame(rows).round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
