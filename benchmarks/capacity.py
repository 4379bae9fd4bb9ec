"""Capacity plan (issue 13, item 5): what each asset costs per partition here, and what the
five-month archive then costs on N workers, with and without a GPU worker for detection.

Measured: camera ``--camera`` on ``--day`` of a simulated archive with the archive's own 300-s
segments (the ``five-months`` preset's sampling: one five-minute segment an hour, its file
faults, no whole-day gap), at two sizes: ``--hours-small`` (default local hour 0: 3,000 frames)
and ``--hours`` (default 0, 4, 8, 12, 16, 20). Every asset runs in a child process of its own,
pinned to one core (``--pin``; onnxruntime then runs one thread: a worker is one core), through
the project's code location and a SQLite Dagster instance in the work folder
(``execute_in_process`` of the asset and its checks, its upstream materialized before it). Each
child reports:

* ``wall s``: the run (steps incl. their checks and Dagster's event writes);
* ``step s``: the asset's own step; ``compute s``: its body (``compute_s`` of its
  materialization; the archive-wide multi-assets' covers only their writes, so their step is
  used);
* ``cpu s``: user + system CPU of the child during the run (its core-seconds);
* ``peak MiB``: the child's peak RSS (``getrusage`` ``ru_maxrss``) and, beside it, how much of
  it the run added on top of the imported code location.

For ``detections`` it also times onnxruntime's ``InferenceSession.run`` (a timing wrapper, the
real session underneath), so the detector's rate splits into the model and the rest (decode,
FFC search, pre/post-processing) that a GPU does not speed up; and it measures decode-only
frames/s of the same segments (``cv2.VideoCapture``, one core): the physical limit of a CPU core.

Extrapolated (``--cameras 8 --days 213``, 24 h at 10 fps recorded: 864,000 frames per
camera-day; ``--duty`` scales that): each asset's work (body time capped by the run's CPU time)
= a + b x frames, fitted to the two sizes, per camera-day (camera-week and camera-month assets:
the frames of their 7 / 30.4 days); site-day assets: the mean per day; archive-wide assets: the
larger day's work x camera-days (ASSUMED linear: measured on one camera-day only). Time on N
workers = parallel core-seconds / N + the archive-wide assets once; each run costs
``--run-overhead-s`` of orchestration (benchmarks/backfill_overhead.py). The GPU's detection
rate is NOT measured (no GPU here): ``--gpu-model-fps`` is an assumption.

    nice python benchmarks/capacity.py [--seed 0] [--keep DIR] [--out benchmarks/out/capacity.txt]
    python benchmarks/capacity.py --replan benchmarks/out/capacity.json [--gpu-model-fps 2000]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import date, timedelta
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (asset(s) materialized together, partition kind), in dependency order.
STEPS = [
    (("video_segments",), "camera_day"),
    (("recording_efficiency",), "camera_day"),
    (("adsb_states",), "day"),
    (("weather_hourly",), "day"),
    (("detections",), "camera_day"),
    (("tracks",), "camera_day"),
    (("trajectories",), "camera_day"),
    (("adsb_projections",), "camera_day"),
    (("adsb_matches",), "camera_day"),
    (("extrinsic_refit",), "camera_week"),
    (("trajectory_census",), "camera_month"),
    (("acceptance_efficiency",), None),
    (("census_density",), None),  # the census_models multi-asset
    (("outlier_limit",), None),
]
#: How each asset's cost grows from the measured camera-day to the archive.
SCALING = {
    "video_segments": "frames", "recording_efficiency": "frames", "detections": "frames",
    "tracks": "frames", "trajectories": "frames", "adsb_projections": "frames",
    "adsb_matches": "frames", "adsb_states": "day", "weather_hourly": "day",
    "extrinsic_refit": "week", "trajectory_census": "month", "acceptance_efficiency": "archive",
    "census_density": "archive", "outlier_limit": "archive",
}


def partition_key(kind: str | None, camera: int, day: date) -> str | None:
    if kind == "camera_day":
        return f"{camera}|{day.isoformat()}"
    if kind == "day":
        return day.isoformat()
    if kind == "camera_week":
        return f"{camera}|{(day - timedelta(days=day.weekday())).isoformat()}"
    if kind == "camera_month":
        return f"{camera}|{day.replace(day=1).isoformat()}"
    return None


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(spec: dict) -> dict:
    """Materialize ``spec['assets']`` for ``spec['partition']`` in this process; its costs."""
    os.environ["DALEK_ARCHIVE"], os.environ["DALEK_WAREHOUSE"] = spec["archive"], spec["warehouse"]
    import dagster as dg

    from dalek_assets.definitions import defs

    model_s = [0.0]
    if "detections" in spec["assets"]:
        import onnxruntime as ort

        run = ort.InferenceSession.run

        def timed_run(self, *a, **k):
            t = time.perf_counter()
            try:
                return run(self, *a, **k)
            finally:
                model_s[0] += time.perf_counter() - t

        ort.InferenceSession.run = timed_run
    graph = defs.resolve_asset_graph()
    keys = dg.AssetSelection.assets(*spec["assets"]).required_multi_asset_neighbors().resolve(
        graph)
    job = defs.resolve_implicit_global_asset_job_def()
    base_rss = _rss_mib()
    project = Path(spec["project"])
    with contextlib.chdir(project), dg.DagsterInstance.from_config(str(project)) as instance:
        r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        result = job.execute_in_process(instance=instance, partition_key=spec["partition"],
                                        asset_selection=sorted(keys), raise_on_error=True)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
    out = {"assets": spec["assets"], "partition": spec["partition"], "wall_s": wall,
           "cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
           "peak_mib": _rss_mib(), "base_mib": base_rss, "compute_s": 0.0, "model_s": model_s[0],
           "rows": {}, "frames_read": None, "cores": len(os.sched_getaffinity(0))}
    seen = set()
    for mat in result.get_asset_materialization_events():
        m = mat.event_specific_data.materialization
        name = m.asset_key.to_user_string()
        meta = {k: v.value for k, v in m.metadata.items() if hasattr(v, "value")}
        out["rows"][name] = out["rows"].get(name, 0) + int(meta.get("dagster/row_count", 0) or 0)
        if name in spec["assets"] and name not in seen and "compute_s" in meta:
            out["compute_s"] += float(meta["compute_s"])  # once per asset (multi-partition runs
            seen.add(name)                               # repeat it in each partition's event)
        if name == "detections" and "frames_read" in meta:
            out["frames_read"] = int(meta["frames_read"])
    # the asset's own step (not its freshness-check steps): what the archive-wide multi-assets
    # need, whose compute_s covers only their writes
    out["step_s"] = sum(e.event_specific_data.duration_ms / 1000 for e in result.all_events
                        if e.event_type == dg.DagsterEventType.STEP_SUCCESS
                        and "inputs_unchanged" not in (e.step_key or ""))
    return out


def decode_fps(archive: Path, warehouse: Path, camera: int, day: date) -> tuple[int, float]:
    """Frames and frames/s of decoding the camera-day's ok segments, nothing else."""
    import cv2
    import pyarrow.parquet as pq

    from dalek_assets.warehouse.store import Warehouse

    wh = Warehouse(str(warehouse))
    segs = pq.read_table(wh.partition_path("video_segments", {"camera": camera, "day": day}))
    ok = [s for s, st in zip(segs.column("source").to_pylist(),
                             segs.column("status").to_pylist(), strict=True) if st == "ok"]
    frames, t0 = 0, time.perf_counter()
    for src in ok:
        cap = cv2.VideoCapture(str(archive / src))
        while cap.grab():
            ok_, _ = cap.retrieve()
            frames += bool(ok_)
        cap.release()
    return frames, frames / (time.perf_counter() - t0)


def simulate(work: Path, seed: int, camera: int, day: date, hours: tuple[int, ...]):
    from dalek_assets.synthetic.archive import simulate_archive
    from dalek_assets.synthetic.presets import PRESETS

    five = PRESETS["five-months"]
    preset = dataclasses.replace(
        five, name="capacity", cameras=(camera,), first_day=day, n_days=1, hours=hours,
        faults=dataclasses.replace(five.faults, gap_per_day=0.0))
    return simulate_archive(work / "archive", preset, seed=seed, overwrite=True)


def fmt_s(s: float) -> str:
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.1f} {unit}"
    return f"{s:.1f} s"


ARCHIVE_WIDE = ("acceptance_efficiency", "census_density", "outlier_limit")


def work_s(r: dict) -> float:
    """Core-seconds of the asset's own work in one run: the body's wall time (``compute_s``; the
    asset step's for the archive-wide multi-assets, whose compute_s covers only their writes),
    capped by the run's CPU time (the core is shared with other processes here)."""
    w = r["step_s"] if r["assets"][0] in ARCHIVE_WIDE else r["compute_s"]
    return min(w, r["cpu_s"])


def fit(small: dict, big: dict, f_small: int, f_big: int) -> tuple[float, float]:
    """(a, b): work = a + b x frames of the camera-day, from the two measured sizes."""
    w1, w2 = work_s(small), work_s(big)
    b = max(0.0, (w2 - w1) / (f_big - f_small))
    return max(0.0, w2 - b * f_big), b


def plan(small: list[dict], big: list[dict], f_small: int, f_big: int, dec_fps: float,
         args) -> list[str]:
    """Where the five-month archive's time goes, and how long it takes on N workers."""
    frames_day = 864_000 * args.duty
    camera_days = args.cameras * args.days
    weeks, months = -(-args.days // 7), -(-args.days // 30.4)
    census_cameras = min(args.cameras, 7)  # the zenith camera is not in the census
    lines = [f"Extrapolated to {args.cameras} cameras x {args.days} days, {frames_day:,.0f} "
             f"frames per camera-day ({camera_days * frames_day:.3g} frames; --duty 0.75 gives "
             f"the issue's ~1.1e9), from work = a + b x frames fitted to the two camera-days "
             f"({f_small:,} and {f_big:,} frames); site-day assets: their mean per day; "
             "archive-wide assets: the larger day's work x camera-days (ASSUMED linear: they "
             "were measured on one camera-day only)", "",
             f"{'asset':<22} {'partitions':>10} {'a: s/partition':>15} {'b: ms/frame':>12} "
             f"{'core-hours':>11} {'share':>7}"]
    core: dict[str, float] = {}
    entries, missing = [], []
    for s_row, b_row in zip(small, big, strict=True):
        name = b_row["assets"][0]
        if "error" in s_row and "error" not in b_row and SCALING[name] == "archive":
            s_row = b_row  # the census models need the larger day's trajectories
        if "error" in b_row or "error" in s_row:
            missing.append(f"{name:<22} not measured: {b_row.get('error') or s_row.get('error')}")
            continue
        a, b = fit(s_row, b_row, f_small, f_big)
        kind = SCALING[name]
        if kind == "day":  # site-wide: no camera frames in it
            n, a, b = args.days, (work_s(s_row) + work_s(b_row)) / 2, 0.0
            per = a
        elif kind == "frames":
            n, per = camera_days, a + b * frames_day
        elif kind == "week":
            n, per = args.cameras * weeks, a + b * 7 * frames_day
        elif kind == "month":
            n, per = census_cameras * months, a + b * 30.4 * frames_day
        else:  # archive-wide: ASSUMED linear in camera-days (measured on one, see docstring)
            n, a, b = 1, work_s(b_row), 0.0
            per = a * camera_days
        core[name] = n * per
        entries.append((name, n, a, b))
    runs = camera_days + args.days + -(-args.days // 31) + args.cameras * weeks + 2 * months
    orch = runs * args.run_overhead_s
    total = sum(core.values()) + orch
    for name, n, a, b in entries:
        lines.append(f"{name:<22} {n:>10,.0f} {a:>15.2f} {b * 1000:>12.4f} "
                     f"{core[name] / 3600:>11.1f} {core[name] / total:>7.1%}")
    lines.append(f"{'orchestration':<22} {runs:>10,.0f} {args.run_overhead_s:>15.2f} {'':>12} "
                 f"{orch / 3600:>11.1f} {orch / total:>7.1%}  (runs; s a run: launch + in-run)")
    lines += missing
    lines.append(f"{'all':<22} {'':>10} {'':>15} {'':>12} {total / 3600:>11.1f}")
    det = next(r for r in big if r["assets"][0] == "detections")
    c = work_s(det) / f_big  # core-s per frame of detection
    model_frac = min(1.0, det["model_s"] / det["compute_s"]) if det["compute_s"] else 0.0
    cpu_side = c * (1 - model_frac)
    gpu_fps = min(args.gpu_model_fps, args.gpu_host_cores / cpu_side)
    det_core = core["detections"]
    frames_all = camera_days * frames_day
    serial = sum(v for k, v in core.items() if k in ARCHIVE_WIDE)
    rest = total - det_core - serial
    lines += ["", f"Detection (CPU provider, one thread): {1 / c:.0f} frames/s per core; the "
              f"model (InferenceSession.run) is {model_frac:.0%} of its time, the rest (decode, "
              f"FFC search, pre/post-processing) runs at {1 / cpu_side:.0f} frames/s per core. "
              f"Decode alone: {dec_fps:.0f} frames/s per core.",
              f"GPU worker: ASSUMED, NOT MEASURED (no GPU here): the model at "
              f"{args.gpu_model_fps:,.0f} frames/s on the GPU, its CPU side on "
              f"{args.gpu_host_cores} host cores: min({args.gpu_model_fps:,.0f}, "
              f"{args.gpu_host_cores} x {1 / cpu_side:.0f}) = {gpu_fps:,.0f} frames/s.",
              "Time = (all parallel core-seconds) / N + the archive-wide assets once (serial); "
              "with the GPU worker, N cores and the GPU share detection: T = (rest + frames x "
              "c) / (N + gpu_fps x c).", "",
              f"{'workers (1 core each)':<22} {'CPU only':>12} {'+1 GPU worker':>14} "
              f"{'detection only':>15} {'decode-bound':>13}"]
    for n in args.workers:
        cpu_only = (total - serial) / n + serial
        t_gpu = (rest + frames_all * c) / (n + gpu_fps * c)
        t_gpu = min(t_gpu, rest / n + frames_all / gpu_fps) if gpu_fps * t_gpu > frames_all \
            else t_gpu
        lines.append(f"{n:<22} {fmt_s(cpu_only):>12} {fmt_s(t_gpu + serial):>14} "
                     f"{fmt_s(det_core / n):>15} {fmt_s(frames_all / (n * dec_fps)):>13}")
    return lines


def measure(work: Path, args, hours: tuple[int, ...]) -> tuple[list[dict], int, float]:
    """Simulate one camera-day sampled at ``hours`` in ``work`` and measure every asset."""
    project = work / "project"
    project.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    t0 = time.perf_counter()
    if not (args.reuse and (work / "archive").is_dir()):
        simulate(work, args.seed, args.camera, args.day, hours)
    print(f"simulated {hours} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    rows = []
    (work / "rows").mkdir(exist_ok=True)
    for assets, kind in STEPS:
        done = work / "rows" / f"{assets[0]}.json"
        if args.reuse and done.is_file():
            rows.append(json.loads(done.read_text()))
            continue
        spec = {"assets": list(assets), "partition": partition_key(kind, args.camera, args.day),
                "archive": str(work / "archive"), "warehouse": str(work / "warehouse"),
                "project": str(project)}
        # one core per child: a worker is one core (onnxruntime then runs one thread)
        proc = subprocess.run(["taskset", "-c", str(args.pin), sys.executable, __file__,
                               "--child", json.dumps(spec)],
                              capture_output=True, text=True, cwd=ROOT)
        if proc.returncode:
            # an archive-wide asset may need more data than one camera-day (the census models
            # need trajectories): recorded as not measured, with Dagster's reason
            failure = [ln for ln in proc.stderr.splitlines() if "Failure:" in ln or "Error:" in ln]
            if kind is not None:
                sys.stderr.write(proc.stderr[-3000:])
                raise SystemExit(f"{assets} failed")
            rows.append({"assets": list(assets), "partition": None,
                         "error": (failure or ["failed"])[-1].strip().split(": ", 1)[-1][:160]})
        else:
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        done.write_text(json.dumps(rows[-1]))
        print(f"  {assets[0]}: {rows[-1].get('wall_s', 0):.1f} s", file=sys.stderr, flush=True)
    det = next(r for r in rows if r["assets"][0] == "detections")
    return rows, det["frames_read"], det["rows"].get("detections", 0)


def table(rows: list[dict]) -> list[str]:
    lines = [f"{'asset':<22} {'partition':<14} {'wall s':>7} {'step s':>7} {'compute s':>9} "
             f"{'cpu s':>7} {'peak MiB':>8} {'run +MiB':>8} {'rows':>8}"]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['assets'][0]:<22} {'archive':<14} not measured: {r['error']}")
            continue
        lines.append(f"{r['assets'][0]:<22} {str(r['partition'] or 'archive'):<14} "
                     f"{r['wall_s']:>7.2f} {r['step_s']:>7.2f} {r['compute_s']:>9.2f} "
                     f"{r['cpu_s']:>7.2f} {r['peak_mib']:>8.0f} "
                     f"{r['peak_mib'] - r['base_mib']:>8.0f} {sum(r['rows'].values()):>8,}")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--camera", type=int, default=3)
    ap.add_argument("--day", type=date.fromisoformat, default=date(2024, 1, 16))
    ap.add_argument("--hours", default="0,4,8,12,16,20", help="local hours sampled (one 300-s "
                    "segment each) of the larger camera-day")
    ap.add_argument("--hours-small", default="0", help="the same, of the smaller one")
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--days", type=int, default=213)
    ap.add_argument("--duty", type=float, default=1.0, help="fraction of 24 h recorded")
    ap.add_argument("--workers", type=lambda s: [int(x) for x in s.split(",")],
                    default=[1, 8, 32, 128])
    ap.add_argument("--run-overhead-s", type=float, default=5.0,
                    help="core-seconds a run costs Dagster (benchmarks/backfill_overhead.py)")
    ap.add_argument("--gpu-model-fps", type=float, default=1000.0,
                    help="ASSUMED GPU model rate (frames/s), not measured here")
    ap.add_argument("--gpu-host-cores", type=int, default=8)
    ap.add_argument("--pin", type=int, default=(os.cpu_count() or 1) - 1,
                    help="the core every measuring child runs on")
    ap.add_argument("--keep", type=Path)
    ap.add_argument("--reuse", action="store_true", help="with --keep: reuse its archives and "
                    "the steps already measured there (to finish an interrupted run)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "capacity.txt")
    ap.add_argument("--replan", type=Path, metavar="JSON",
                    help="only redo the extrapolation from a saved capacity.json")
    ap.add_argument("--decode-fps", type=float, help="with --replan, if the JSON lacks it")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(json.loads(args.child))))
        return 0
    if args.replan:
        saved = json.loads(args.replan.read_text())
        small, big = saved["small"], saved["large"]
        f = [next(r for r in rows if r["assets"][0] == "detections")["frames_read"]
             for rows in (small, big)]
        print("\n".join(plan(small, big, f[0], f[1],
                             saved.get("decode_fps") or args.decode_fps, args)))
        return 0
    work = args.keep or Path(tempfile.mkdtemp(prefix="dalek-capacity-"))
    hours_small = tuple(int(h) for h in args.hours_small.split(","))
    hours = tuple(int(h) for h in args.hours.split(","))
    small, f_small, d_small = measure(work / "small", args, hours_small)
    big, f_big, d_big = measure(work / "large", args, hours)
    os.sched_setaffinity(0, {args.pin})  # decode on one core too
    dec_frames, dec_fps = decode_fps(work / "large" / "archive", work / "large" / "warehouse",
                                     args.camera, args.day)
    lines = [f"Capacity plan, measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
             f"this machine ({os.cpu_count()} cores shared with other work; load "
             f"{os.getloadavg()[0]:.1f} at the end), every asset in its own process on one core",
             f"Camera {args.camera}, {args.day}, seed {args.seed}, the five-months preset's "
             "sampling (one 300-s segment an hour, its file faults), packaged detector", ""]
    for name, rows, hrs, f, d in (("small", small, hours_small, f_small, d_small),
                                  ("large", big, hours, f_big, d_big)):
        lines += [f"Camera-day '{name}': local hours {hrs}: {f:,} frames read, {d:,} detections"]
        lines += table(rows) + [""]
    lines += [f"Decode only: {dec_frames:,} frames at {dec_fps:.0f} frames/s", ""]
    lines += plan(small, big, f_small, f_big, dec_fps, args)
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    args.out.with_suffix(".json").write_text(json.dumps(
        {"small": small, "large": big, "decode_fps": dec_fps, "header": lines[:2]}, indent=1))
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
