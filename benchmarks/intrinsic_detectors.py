"""Corner detectors and the intrinsic calibration on the simulator's chessboard sets.

    python benchmarks/intrinsic_detectors.py [--cameras 3,8] [--seeds 0,1,2] [--views 20]

Renders each (camera, seed) set (``synthetic/chessboard.py``: idealised hot/cold board, blur
0.7 px, noise 1.5 DN — in-distribution for the detector, not real Boson frames) and prints per
detector: views where the board was found, the corner error against the rendered truth (RMS and
max over every corner found, wrong grids included), and for the pipeline's detectors
(``auto``, ``classic``, ``sb`` of :func:`~dalek_assets.calibration.intrinsic.detect_corners`)
the calibration's errors after the outlier rule. Two references that are not pipeline options:
``sb-own`` (``findChessboardCornersSB``'s own sub-pixel corners, no ``cornerSubPix``) and
``classic-11`` (a fixed 11 x 11 ``cornerSubPix`` window instead of the sized one).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from dalek_assets.calibration.intrinsic import (
    DETECTORS,
    calibrate_folder,
    detect_corners,
    load_views,
)
from dalek_assets.site import load_site
from dalek_assets.synthetic.chessboard import write_chessboard_set

PATTERN = (9, 6)
_CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)


def _reference_corners(img, name):
    if name == "sb-own":
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        ok, c = cv2.findChessboardCornersSB(img, PATTERN, flags=flags)
        return c if ok else None
    ok, c = cv2.findChessboardCorners(
        img, PATTERN, flags=cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
    return cv2.cornerSubPix(img, c, (5, 5), (-1, -1), _CRIT) if ok else None


def _corner_errors(found, truth_views) -> np.ndarray:
    errs = []
    for c, view in zip(found, truth_views, strict=True):
        if c is None:
            continue
        c = np.asarray(c, float).reshape(-1, 2)
        pts = np.array(view["image_points"])
        e1, e2 = np.linalg.norm(c - pts, axis=1), np.linalg.norm(c[::-1] - pts, axis=1)
        errs.append(e1 if e1.max() <= e2.max() else e2)  # OpenCV may start at either end
    return np.concatenate(errs) if errs else np.zeros(0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cameras", default="3,8")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--views", type=int, default=20)
    args = ap.parse_args(argv)
    site = load_site()
    print(f"opencv {cv2.__version__}; {args.views} views per set")
    with tempfile.TemporaryDirectory() as tmp:
        for cam in map(int, args.cameras.split(",")):
            for seed in map(int, args.seeds.split(",")):
                d = Path(tmp) / f"cam{cam}_s{seed}"
                t0 = time.perf_counter()
                truth = write_chessboard_set(d, cam, args.views, seed, site)
                render_s = time.perf_counter() - t0
                K0 = np.array(truth["K"])
                print(f"\ncam{cam} seed {seed} (rendered in {render_s:.1f} s)")
                images = [v.image for v in load_views(d, 640, 512)]
                for name in ("sb-own", "classic-11"):
                    found = [_reference_corners(img, name) for img in images]
                    e = _corner_errors(found, truth["views"])
                    print(f"  {name:10s} found {sum(f is not None for f in found):2d}  corners "
                          f"RMS {np.sqrt(np.mean(e ** 2)):.4f} max {e.max():.3f} px")
                for det in DETECTORS:
                    t0 = time.perf_counter()
                    res = calibrate_folder(d, 640, 512, detector=det)
                    dt = time.perf_counter() - t0
                    found = [detect_corners(img, PATTERN, det) for img in images]
                    e = _corner_errors(found, truth["views"])
                    print(f"  {det:10s} found {sum(f is not None for f in found):2d}  corners "
                          f"RMS {np.sqrt(np.mean(e ** 2)):.4f} max {e.max():.3f} px | used "
                          f"{res.n_views:2d}  fx {100 * (res.fx / K0[0, 0] - 1):+.3f} %  fy "
                          f"{100 * (res.fy / K0[1, 1] - 1):+.3f} %  cx {res.cx - K0[0, 2]:+.3f}"
                          f"  cy {res.cy - K0[1, 2]:+.3f} px  RMS {res.rms_px:.4f} px  "
                          f"({dt:.1f} s)")
                    outliers = {k: v for k, v in res.rejected.items() if v.startswith("outl")}
                    if outliers:
                        print("             " + json.dumps(outliers))
    return 0


if __name__ == "__main__":
    sys.exit(main())
