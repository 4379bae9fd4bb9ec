"""Accuracy, error coverage (pulls) and speed of the extrinsic solver and the weekly refit
(paper, "Extrinsic Calibration with ADS-B-Equipped Airplanes", "Monitoring Camera Orientation
Changes"), on synthetic data through the packaged site's camera models (idealised: the truth is
known, detections are the true pixels plus Gaussian noise, no detector). Figures only.

* solver: ``--seeds`` random rotations (1 deg per angle) of cameras 3 (30 deg elevation) and 8
  (zenith), 600 (direction, pixel) pairs each, 0.7 px noise, 5 % mismatches up to 15 px, 30
  "aircraft" (clusters), without and with a 0.7 px offset shared by each aircraft; prints the
  pull widths of the inverse-Hessian and cluster errors, the L-BFGS-B ``hess_inv`` errors over
  the exact ones, the median |error| and the time per fit;
* PnP vs Kabsch: 10 seeds of 800 ENU points 0.5-2 km away, 0.5 px noise;
* refit: ``--weeks`` synthetic weeks (``tests/test_refit.py``'s generator: 30 aircraft, 2 s clock
  offset, 0.7 px, 5 % clutter) per camera, without and with a 5 m altitude error per aircraft.

    .venv/bin/python benchmarks/extrinsic_solver.py [--seeds 200] [--weeks 30]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dalek_assets.calibration import extrinsic as ex  # noqa: E402
from dalek_assets.calibration.camera import site_cameras  # noqa: E402
from dalek_assets.calibration.refit import refit_orientation  # noqa: E402
from dalek_assets.calibration.rotation import rotation_angle_deg  # noqa: E402
from dalek_assets.site import load_site  # noqa: E402
from tests.test_extrinsic import pairs  # noqa: E402
from tests.test_refit import synthetic_week  # noqa: E402


def fmt(a) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in np.ravel(a)) + "]"


def solver(m, seeds: int, cluster_px: float) -> None:
    p, pc, ratio, err, t = [], [], [], [], 0.0
    for s in range(seeds):
        w, d, truth, _, lab = pairs(m, seed=1000 + s, n=600, noise_px=0.7, outliers=0.05,
                                    outlier_px=15.0, clusters=30, cluster_px=cluster_px)
        t0 = time.perf_counter()
        fit = ex.solve_rotation(w, d, m, clusters=lab, seed=s, drop_outliers=False)
        t += time.perf_counter() - t0
        p.append((fit.angles_deg - truth) / fit.errors_deg)
        pc.append((fit.angles_deg - truth) / fit.errors_cluster_deg)
        ratio.append(fit.errors_lbfgs_deg / fit.errors_deg)
        err.append(np.abs(fit.angles_deg - truth))
    p, pc, ratio = np.array(p), np.array(pc), np.array(ratio)
    print(f"  camera {m.id}, shared {cluster_px} px: pull width hessian {fmt(p.std(0))} "
          f"cluster {fmt(pc.std(0))}; |error| median {fmt(np.median(err, 0) * 1e3)} mdeg; "
          f"L-BFGS/exact errors median {fmt(np.median(ratio, 0))} range "
          f"{ratio.min():.2f}-{ratio.max():.2f}; {t / seeds * 1e3:.0f} ms/fit")


def pnp(m) -> None:
    dk, dp, dpo = [], [], []
    for s in range(10):
        rng = np.random.default_rng(s)
        w, d, _, R_true, _ = pairs(m, seed=s, n=800, noise_px=0.5)
        P = m.center_enu + w * rng.uniform(500, 2000, (len(w), 1))
        fit = ex.solve_rotation(P, d, m, points=True)
        dk.append(rotation_angle_deg(fit.R, R_true))
        dp.append(rotation_angle_deg(ex.pnp_rotation(P, d, m, points=True, ransac=False)[0],
                                     R_true))
        dpo.append(rotation_angle_deg(ex.pnp_rotation(P, d, m, points=True, ransac=False,
                                                      undistort="opencv")[0], R_true))
    print(f"  camera {m.id}: rotation error max over 10 seeds: Kabsch+refinement "
          f"{max(dk) * 1e3:.1f} mdeg, solvePnP (t free) {max(dp) * 1e3:.1f} mdeg, solvePnP "
          f"with OpenCV's own undistortion {max(dpo) * 1e3:.1f} mdeg")


def refit(m, weeks: int, altitude_error_m: float) -> None:
    p, pc, err, t, passes = [], [], [], [], []
    for s in range(weeks):
        rng = np.random.default_rng(500 + s)
        R_true = ex.rotation_from_camera_angles(rng.normal(0.0, 0.5, 3), m.R)
        st, de = synthetic_week(m, R_true, seed=s, altitude_error_m=altitude_error_m)
        t0 = time.perf_counter()
        r = refit_orientation(st, de, m)
        t.append(time.perf_counter() - t0)
        if r.status != "ok":
            continue
        truth = ex.camera_frame_angles(R_true, m.R)
        p.append((r.angles_deg - truth) / r.errors_deg)
        pc.append((r.angles_deg - truth) / r.errors_cluster_deg)
        err.append(np.abs(r.angles_deg - truth))
        passes.append(r.iterations)
    p, pc = np.array(p), np.array(pc)
    print(f"  camera {m.id}, altitude error {altitude_error_m} m: {len(p)}/{weeks} ok, pull "
          f"width hessian {fmt(p.std(0))} cluster {fmt(pc.std(0))}; |error| max "
          f"{fmt(np.max(err, 0) * 1e3)} mdeg; passes {min(passes)}-{max(passes)}; "
          f"{np.mean(t):.2f} s/week")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--weeks", type=int, default=30)
    a = ap.parse_args()
    cams = site_cameras(load_site())
    print("solver (600 pairs, 0.7 px, 5 % mismatches):")
    for cam in (3, 8):
        for shared in (0.0, 0.7):
            solver(cams[cam], a.seeds, shared)
    print("PnP vs Kabsch (800 ENU points, 0.5 px):")
    for cam in (3, 8):
        pnp(cams[cam])
    print("refit (synthetic week: 30 aircraft, 2 s clock offset, 0.7 px, 5 % clutter):")
    for cam in (3, 8):
        for dz in (0.0, 5.0):
            refit(cams[cam], a.weeks, dz)


if __name__ == "__main__":
    main()
