"""Benchmark of the simulator: encoder alone, noise sky, and the rendered sky with objects.

    .venv/bin/python benchmarks/simulate.py [--frames 3000] [--repeat 3] [--check]

Each measurement runs in a fresh subprocess so that its peak RSS (``resource.getrusage``) is its
own; every mode runs at 1x and 3x the length to show that memory stays flat (frames are
streamed, never collected; truth is streamed per chunk). Modes:

* ``encoder``       OpenCV's mp4v writer alone (grey, ``isColor=False``) on 32 pre-made
                    noise-sky frames, cycled: the physical limit of the writer.
* ``encoder-bgr``   the same with GRAY2BGR conversion and a colour writer (the alternative).
* ``sky``           the noise-sky generator alone (no encoding).
* ``noise-sky``     generator + :class:`SegmentWriter` (the former plain-noise archive).
* ``render``        the rendered sky of a BUSY segment (camera 5 at dawn: a stream of aircraft,
                    ~4 in view at a time, plus birds, flocks, leaves and overcast clouds at many
                    times the default rates), frames only, truth projected per chunk.
* ``render-encode`` the same + :class:`SegmentWriter` + the MOT truth file (what
                    ``simulate_archive`` does per segment).

For the two render modes, "1x" renders the busy sky of the 3x window as three consecutive
segments and "3x" as one segment three times as long: same sky, same frames, only the segment
length differs, so the two peak RSS figures show whether memory grows with it.

Each figure is the best of ``--repeat`` runs (default 3), as timeit does, since other load on
the machine only ever slows a run down. ``--check`` exits 1 if ``render-encode``
is under the 200 frames/s target.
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

TARGET_FPS = 200.0  # rendering + encoding of a busy segment
W, H = 640, 512
SKY = CameraSky(camera=1, level=100.0, vignetting=0.15, noise_std=1.5)
MODES = ("encoder", "encoder-bgr", "sky", "noise-sky", "render", "render-encode")
BUSY_CAMERA = 5
BUSY_START = (2024, 1, 15, 12, 30)  # UTC: 07:30 local, the Sun on the horizon (bird peak)


class _LineFlight:
    """A straight, level flight through the busy camera's field of view (traffic stand-in for
    a reproducible busy segment: the benchmark must not depend on when the lanes are busy)."""

    def __init__(self, frame, t_mid, az, el, rng_m, speed, heading, typecode, k):
        from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES

        a, e, h = np.radians(az), np.radians(el), np.radians(heading)
        p0 = rng_m * np.array([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)])
        self.t = np.round(t_mid) + np.arange(-150.0, 151.0)
        enu = p0 + (self.t - t_mid)[:, None] * speed * np.array([np.sin(h), np.cos(h), 0.0])
        self.lat, self.lon, self.alt_geo_m = frame.enu_to_geodetic(enu)
        self.heading = np.full(self.t.size, heading % 360.0)
        self.typecode, self.icao24, self.callsign = typecode, f"{0xA00000 + k:06x}", f"BNCH{k}"
        self.size_m = AIRCRAFT_TYPES[typecode].size_m

    def positions_at(self, times):
        t = np.asarray(times, dtype=float)
        out = [np.interp(t, self.t, a) for a in (self.lat, self.lon, self.alt_geo_m)]
        for a in out:
            a[(t < self.t[0]) | (t > self.t[-1])] = np.nan
        return tuple(out)


def busy_segment(frames: int, fps: float = 10.0):
    """(CameraView, tracks, t_start, weather, scene params) of the busy segment, built for
    ``frames`` frames."""
    import dataclasses
    from datetime import UTC, date, datetime

    import pandas as pd

    from dalek_assets.calibration.geodesy import site_frame
    from dalek_assets.site import load_site
    from dalek_assets.synthetic.orientation import true_camera_model
    from dalek_assets.synthetic.render import aircraft_tracks, camera_view
    from dalek_assets.synthetic.scene import SkyScene, WeatherTable

    site = load_site()
    preset = PRESETS["week"]
    scene_p = dataclasses.replace(
        preset.scene, birds_per_hour=3000.0, flocks_per_hour=120.0, clouds_per_hour=120.0,
        leaves_per_hour=4000.0,
    )
    day = date(*BUSY_START[:3])
    t0 = datetime(*BUSY_START, tzinfo=UTC).timestamp()
    hours = pd.date_range(datetime(*BUSY_START[:3], tzinfo=UTC), periods=48, freq="h")
    weather = WeatherTable(pd.DataFrame({
        "time": hours, "relative_humidity_2m": 70.0, "precipitation": 0.0,
        "visibility": 20_000.0, "cloud_cover": 100.0, "wind_speed_10m": 30.0,
    }))
    model = true_camera_model(site, BUSY_CAMERA, day, 0, preset)
    view = camera_view(model, dataclasses.replace(SKY, camera=BUSY_CAMERA), 0, preset.sky, scene_p)
    cfg = site.camera(BUSY_CAMERA)
    rng = np.random.default_rng(7)
    duration = frames / fps
    n_ac = int(duration / 12) + 4  # each is ~50 s in view: ~4 at a time
    types = ["C172", "E75L", "A320", "B738", "A21N", "B763", "CRJ9", "SR22"]
    flights = [
        _LineFlight(
            site_frame(site), t0 + rng.uniform(-40, duration + 40),
            cfg.azimuth_deg + rng.uniform(-15, 15), rng.uniform(15, 40), rng.uniform(3e3, 9e3),
            rng.uniform(60, 110), cfg.azimuth_deg + 90 + rng.choice([0, 180]) + rng.normal(0, 20),
            types[k % len(types)], k,
        )
        for k in range(n_ac)
    ]
    tracks = aircraft_tracks(flights, site_frame(site), day, 0, scene_p)
    tracks += SkyScene(site, 0, scene_p, weather).objects(t0, t0 + duration, BUSY_CAMERA)
    return view, tracks, t0, weather, scene_p


def _model():
    return make_sky(SKY, W, H, PRESETS["demo"], seed=0)


def run_mode(mode: str, frames: int, folder: Path, scene_frames: int | None = None) -> dict:
    """Time one mode in this process; returns frames/s and this process's peak RSS."""
    rng = np.random.default_rng(0)
    model = _model()
    segment_frames = frames
    written = 0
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
    elif mode in ("render", "render-encode"):
        from datetime import date

        from dalek_assets.synthetic.render import render_frames
        from dalek_assets.synthetic.truth import TruthWriter

        # The same busy sky of ``scene_frames`` frames, cut into segments of ``frames``: 1x is
        # three consecutive segments, 3x one segment three times as long.
        total = max(frames, scene_frames or 0)
        view, tracks, t0, weather, scene_p = busy_segment(total)
        drawn = []
        truth = TruthWriter(folder)

        def count(chunk):
            drawn.append(int((chunk.projection.peak != 0).sum()))

        t = time.perf_counter()
        for k in range(total // frames):
            start = t0 + k * frames / 10.0
            if mode == "render":
                for _ in render_frames(view, tracks, start, frames, 10.0, rng, ffc=ffc,
                                       weather=weather, scene=scene_p, sink=count):
                    pass
                continue
            sink = truth.segment(BUSY_CAMERA, date(2024, 1, 15), f"cam5/{mode}{k}.mp4")

            def both(chunk, sink=sink):
                count(chunk)
                sink(chunk)

            with SegmentWriter(out) as writer:
                for f in render_frames(view, tracks, start, frames, 10.0, rng, ffc=ffc,
                                       weather=weather, scene=scene_p, sink=both):
                    writer.write(f)
            sink.close()
            written += out.stat().st_size
        truth.abort()
        frames = total
        objects_per_frame = sum(drawn) / frames
    else:
        raise ValueError(f"unknown mode {mode!r}")
    dt = time.perf_counter() - t
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    size = written or (out.stat().st_size if out.exists() else 0)
    return {
        "mode": mode,
        "segment_frames": segment_frames,
        "frames": frames,
        "seconds": dt,
        "fps": frames / dt,
        "peak_rss_mib": peak_kib / 1024,
        "mb_per_5min": size / frames * 3000 / 1e6 if size else None,
        "objects_per_frame": locals().get("objects_per_frame"),
    }


def _child(mode: str, frames: int, scene_frames: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, __file__, "--child", mode, "--frames", str(frames), "--dir", tmp,
               "--scene-frames", str(scene_frames)]
        res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000, help="1x length (3000 = one segment)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--check", action="store_true", help="exit 1 if under the fps target")
    ap.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--dir", help=argparse.SUPPRESS)
    ap.add_argument("--scene-frames", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_mode(args.child, args.frames, Path(args.dir), args.scene_frames)))
        return 0

    print(f"cv2 {cv2.__version__}, numpy {np.__version__}, 640x512 grey, mp4v, 10 fps")
    print(
        f"{'mode':<14} {'segment':>7} {'frames':>7} {'s':>7} {'frames/s':>9} "
        f"{'peak RSS MiB':>13} {'MB/5 min':>9} {'objects/frame':>14}"
    )
    results = []
    for mode in args.modes:
        for mult in (1, 3):
            runs = [
                _child(mode, args.frames * mult, args.frames * 3)
                for _ in range(max(1, args.repeat))
            ]
            r = max(runs, key=lambda x: x["fps"])
            r["peak_rss_mib"] = max(x["peak_rss_mib"] for x in runs)
            results.append(r)
            size = f"{r['mb_per_5min']:.1f}" if r["mb_per_5min"] else "-"
            objs = f"{r['objects_per_frame']:.1f}" if r.get("objects_per_frame") else "-"
            print(
                f"{mode:<14} {r['segment_frames']:>7} {r['frames']:>7} {r['seconds']:>7.2f} "
                f"{r['fps']:>9.0f} {r['peak_rss_mib']:>13.1f} {size:>9} {objs:>14}"
            )
    def fps(mode: str) -> float:
        return min((r["fps"] for r in results if r["mode"] == mode), default=float("nan"))

    noise, enc, busy = fps("noise-sky"), fps("encoder"), fps("render-encode")
    rss = {
        r["segment_frames"]: r["peak_rss_mib"] for r in results if r["mode"] == "render-encode"
    }
    verdict = "meets" if busy >= TARGET_FPS else "MISSES"
    print(f"noise-sky writer: {noise:.0f} frames/s ({100 * noise / enc:.0f}% of the encoder alone)")
    print(
        f"busy rendered segment, rendering + encoding: {busy:.0f} frames/s, {verdict} the "
        f"{TARGET_FPS:.0f} frames/s target; peak RSS 1x/3x: "
        + " / ".join(f"{rss[k]:.1f}" for k in sorted(rss)) + " MiB"
    )
    return 0 if (busy >= TARGET_FPS or not args.check) else 1


if __name__ == "__main__":
    sys.exit(main())
