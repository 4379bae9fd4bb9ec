"""Benchmark of the noise-sky segment writer against OpenCV's mp4v encoder alone.

    .venv/bin/python benchmarks/simulate.py [--frames 3000] [--check]

Each measurement runs in a fresh subprocess so that its peak RSS (``resource.getrusage``) is its
own; every mode runs at 1x and 3x the length to show that memory stays flat (frames are
streamed, never collected). Modes:

* ``encoder``     OpenCV's mp4v writer alone (grey, ``isColor=False``) on 32 pre-made noise-sky
                  frames, cycled: the physical limit of the writer.
* ``encoder-bgr`` the same with GRAY2BGR conversion and a colour writer (the alternative).
* ``sky``         the noise-sky generator alone (no encoding).
* ``noise-sky``   generator + :class:`SegmentWriter` (what ``simulate_archive`` does per segment).

Each figure is the best of ``--repeat`` runs (default 3), as timeit does, since other load on
the machine only ever slows a run down. ``--check`` exits 1 if ``noise-sky`` is under the
300 frames/s target.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from dalek_assets.synthetic.archive import CameraSky, make_sky, noise_frames
from dalek_assets.synthetic.presets import PRESETS
from dalek_assets.synthetic.writer import SegmentWriter

TARGET_FPS = 300.0
W, H = 640, 512
SKY = CameraSky(camera=1, level=100.0, vignetting=0.15, noise_std=1.5)
MODES = ("encoder", "encoder-bgr", "sky", "noise-sky")


def _model():
    return make_sky(SKY, W, H, PRESETS["demo"], seed=0)


def run_mode(mode: str, frames: int, folder: Path) -> dict:
    """Time one mode in this process; returns frames/s and this process's peak RSS."""
    rng = np.random.default_rng(0)
    model = _model()
    ffc = ((50, 8), (1850, 7))  # two FFC pauses per 5-minute segment, as in the presets
    out = folder / f"{mode}.mp4"
    if mode in ("encoder", "encoder-bgr"):
        bank = [f.copy() for f in noise_frames(model, 32, rng)]
        colour = mode == "encoder-bgr"
        writer = cv2.VideoWriter(
            str(out),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*"mp4v"),
            10.0,
            (W, H),
            isColor=colour,
        )
        t = time.perf_counter()
        for i in range(frames):
            f = bank[i % len(bank)]
            writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) if colour else f)
        writer.release()
    elif mode == "sky":
        t = time.perf_counter()
        for _ in noise_frames(model, frames, rng, ffc):
            pass
    elif mode == "noise-sky":
        t = time.perf_counter()
        with SegmentWriter(out) as writer:
            for f in noise_frames(model, frames, rng, ffc):
                writer.write(f)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    dt = time.perf_counter() - t
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    size = out.stat().st_size if out.exists() else 0
    return {
        "mode": mode,
        "frames": frames,
        "seconds": dt,
        "fps": frames / dt,
        "peak_rss_mib": peak_kib / 1024,
        "mb_per_5min": size / frames * 3000 / 1e6 if size else None,
    }


def _child(mode: str, frames: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, __file__, "--child", mode, "--frames", str(frames), "--dir", tmp]
        res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000, help="1x length (3000 = one segment)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--check", action="store_true", help="exit 1 if under the fps target")
    ap.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--dir", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_mode(args.child, args.frames, Path(args.dir))))
        return 0

    print(f"cv2 {cv2.__version__}, numpy {np.__version__}, 640x512 grey, mp4v, 10 fps")
    print(
        f"{'mode':<12} {'frames':>7} {'s':>7} {'frames/s':>9} {'peak RSS MiB':>13} {'MB/5 min':>9}"
    )
    results = []
    for mode in MODES:
        for mult in (1, 3):
            runs = [_child(mode, args.frames * mult) for _ in range(max(1, args.repeat))]
            r = max(runs, key=lambda x: x["fps"])
            r["peak_rss_mib"] = max(x["peak_rss_mib"] for x in runs)
            results.append(r)
            size = f"{r['mb_per_5min']:.1f}" if r["mb_per_5min"] else "-"
            print(
                f"{mode:<12} {r['frames']:>7} {r['seconds']:>7.2f} {r['fps']:>9.0f} "
                f"{r['peak_rss_mib']:>13.1f} {size:>9}"
            )
    noise = min(r["fps"] for r in results if r["mode"] == "noise-sky")
    enc = min(r["fps"] for r in results if r["mode"] == "encoder")
    verdict = "meets" if noise >= TARGET_FPS else "MISSES"
    print(
        f"noise-sky writer: {noise:.0f} frames/s ({100 * noise / enc:.0f}% of the encoder "
        f"alone), {verdict} the {TARGET_FPS:.0f} frames/s target"
    )
    return 0 if (noise >= TARGET_FPS or not args.check) else 1


if __name__ == "__main__":
    sys.exit(main())
