"""Orchestration overhead of a UI backfill: what Dagster costs on top of the assets' own work.

A simulated archive (``--preset demo``: cameras 1-2 x 2 days, six 30-s segments per camera-day,
<= 1,800 frames; ``--preset demo-300s``: the same camera-days with the archive's 300-s segments,
one per sampled hour, <= 9,000 frames) is backfilled as a person does it from the UI: ``dagster
dev`` with the project's dagster.yaml (queued coordinator, two runs at a time, one detection run
at a time), one GraphQL ``launchPartitionBackfill`` of the camera-day assets (``ASSETS``: ingest,
recording efficiency, detections, tracks, trajectories; their asset checks come along as the UI
adds them). The backfill policies (``defs/automation.py``) make it chunk runs of the cheap assets
and one run per camera-day for detection and what follows it.

The metric, over **every run of the backfill** (chunk runs and camera-day runs alike):

* run wall = the run's ``RUN_SUCCESS`` (or failure) event time - its ``RUN_START`` event time
  (``get_run_stats``: ``end_time - start_time``), i.e. from the moment the run worker has loaded
  the code location and starts executing, to its end;
* asset compute = the sum, over the run's assets, of ``compute_s`` in their materialization
  metadata: the asset body's own wall time (``defs/metadata.py``). Counted once per asset and
  run: a chunked run's materialization events repeat the run's metadata in every partition;
  ``detection_segments`` shares the body of ``detections`` (one multi-asset) and is not added;
* orchestration overhead = run wall - asset compute, summed over runs, as a fraction of the
  summed run wall. It holds Dagster's per-run and per-step work (resource init, event log
  writes of every step start, output, materialization and check result) and the assets' freshness
  check steps (``inputs_unchanged``, our code, but not asset compute): the breakdown shows each.

Reported separately, as latency rather than overhead (they add wall-clock time to a backfill
but no work to a run): the **queue wait** (``RUN_ENQUEUED`` -> ``RUN_STARTING``: waiting for a
free run slot or the detector pool, and for the daemon's next dequeue pass), the **launch**
(``RUN_STARTING`` -> ``RUN_START``: the run worker's process start, importing Dagster and the
code location), and the backfill end to end (the backfill daemon submits the runs of the next
step of a backfill only on its next pass, every 30 s, fixed in Dagster). The physical limit is
zero overhead: the assets' compute time alone.

    python benchmarks/backfill_overhead.py [--preset demo|demo-300s] [--seed 0] [--keep DIR]
    python benchmarks/backfill_overhead.py --startup 5 [--tree DIR]   # the run worker's start
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import dagster as dg

from dalek_assets.devserver import dagster_dev
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.synthetic.presets import PRESETS

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ["video_segments", "recording_efficiency", "detections", "detection_segments",
          "tracks", "trajectories"]
#: The demo's camera-days with the archive's 300-s segments (one per sampled hour): 10x the
#: frames of ``demo`` per camera-day, i.e. longer runs for the same number of runs.
PRESET_300S = dataclasses.replace(PRESETS["demo"], name="demo-300s", segment_seconds=300,
                                  segments_per_hour=1)
E = dg.DagsterEventType


def run_breakdown(instance: dg.DagsterInstance, run_id: str) -> dict:
    """Where one run's wall time went, from its event log (see the module docstring)."""
    row: dict = defaultdict(float)
    started: dict[str, float] = {}
    seen: set[str] = set()
    first_step = last_step = prev_end = None
    for entry in instance.all_logs(run_id):
        event = entry.dagster_event
        if event is None:
            continue
        t = event.event_type
        row["events_in_run"] += bool(row.get("_in_run"))
        if t == E.RUN_START:
            row["_in_run"] = 1
        elif t in (E.RUN_SUCCESS, E.RUN_FAILURE):
            row["_in_run"] = 0
        elif t == E.STEP_START:
            started[entry.step_key] = entry.timestamp
            first_step = first_step or entry.timestamp
            if prev_end is not None:
                row["between_steps_s"] += entry.timestamp - prev_end
        elif t == E.STEP_SUCCESS:
            d = entry.timestamp - started[entry.step_key]
            prev_end = last_step = entry.timestamp
            row["check_steps_s" if "inputs_unchanged" in entry.step_key else "asset_steps_s"] += d
        elif t == E.ASSET_MATERIALIZATION:
            mat = event.event_specific_data.materialization
            name = mat.asset_key.to_user_string()
            if "compute_s" in mat.metadata and name != "detection_segments" and name not in seen:
                seen.add(name)  # once per asset and run (see the module docstring)
                row["compute_s"] += float(mat.metadata["compute_s"].value)
    stats = instance.get_run_stats(run_id)
    row["wall_s"] = stats.end_time - stats.start_time
    row["launch_s"] = stats.start_time - stats.launch_time
    row["queue_s"] = stats.launch_time - (stats.enqueued_time or stats.launch_time)
    row["run_edges_s"] = (first_step - stats.start_time) + (stats.end_time - last_step) \
        + row["between_steps_s"]
    row["asset_steps_outside_compute_s"] = row["asset_steps_s"] - row["compute_s"]
    return row


def run_stats(project: Path) -> list[dict]:
    rows = []
    # dagster.yaml's storage paths are relative to the folder dagster dev ran in.
    with contextlib.chdir(project), dg.DagsterInstance.from_config(str(project)) as instance:
        for record in instance.get_run_records():
            run = record.dagster_run
            row = run_breakdown(instance, run.run_id)
            # a chunked run (defs/automation.py) carries a partition range, not a key
            row["partition"] = run.tags.get("dagster/partition") or "{}..{}".format(
                run.tags.get("dagster/asset_partition_range_start"),
                run.tags.get("dagster/asset_partition_range_end"))
            row["status"] = run.status.value
            row["start"], row["end"] = record.start_time, record.end_time
            rows.append(row)
    return sorted(rows, key=lambda r: r["start"] or 0)


def event_write_ms(n: int = 50) -> tuple[float, float]:
    """ms per stored run event and per asset materialization, on the project's SQLite storage
    in a fresh folder here: what every step event of a run costs the run worker."""
    with tempfile.TemporaryDirectory() as d, contextlib.chdir(d):
        shutil.copy(ROOT / "dagster.yaml", Path(d) / "dagster.yaml")
        with dg.DagsterInstance.from_config(d) as instance:
            run = instance.create_run_for_job(dg.JobDefinition(
                graph_def=dg.GraphDefinition("noop", node_defs=[])))
            t0 = time.perf_counter()
            for i in range(n):
                instance.report_engine_event(f"event {i}", run)
            t1 = time.perf_counter()
            for i in range(n):
                instance.report_runless_asset_event(dg.AssetMaterialization("k", metadata={"i": i}))
            t2 = time.perf_counter()
    return (t1 - t0) / n * 1000, (t2 - t1) / n * 1000


#: What a run worker does before RUN_START, phase by phase, in a fresh interpreter.
_STARTUP = """
import json, time
t0 = time.perf_counter()
import dagster
t1 = time.perf_counter()
import importlib
for m in ("adsb_assets", "adsb_live", "calibration_assets", "census_assets", "checks",
          "detection_assets", "ingest_assets", "schedules", "sensors", "tracking_assets"):
    importlib.import_module("dalek_assets.defs." + m)
t2 = time.perf_counter()
from dalek_assets.defs.adsb_live import adsb_live_resources
from dalek_assets.defs.resources import default_resources
from dalek_assets.defs.versions import asset_code_versions
asset_code_versions({**default_resources(), **adsb_live_resources()})
t3 = time.perf_counter()
import dalek_assets.definitions
t4 = time.perf_counter()
print(json.dumps({"import dagster": t1 - t0, "import our modules": t2 - t1,
                  "code versions": t3 - t2, "definitions": t4 - t3}))
"""


def startup(n: int, tree: Path | None) -> None:
    """Median of ``n`` fresh processes: interpreter start to Definitions built, per phase (the
    second and later ones find the code-version cache warm, as run workers do)."""
    env = dict(os.environ)
    if tree:  # another checkout of the package, e.g. the code before a change
        env["PYTHONPATH"] = str(tree)
    phases: dict[str, list[float]] = defaultdict(list)
    for _ in range(n):
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", _STARTUP], capture_output=True, text=True,
                             env=env, cwd=tempfile.gettempdir(), check=True).stdout
        wall = time.perf_counter() - t0
        got = json.loads(out.strip().splitlines()[-1])
        for k, v in got.items():
            phases[k].append(v)
        phases["interpreter start + exit"].append(wall - sum(got.values()))
        phases["process total"].append(wall)
    print(f"code-location start-up, median of {n} fresh processes"
          f"{f' ({tree})' if tree else ''}:")
    for k, v in phases.items():
        print(f"  {k:<26} {statistics.median(v):6.2f} s")


def idle_s(rows: list[dict], t0: float, t1: float) -> float:
    """Seconds of [t0, t1] in which no run of the backfill was in progress."""
    busy, end = 0.0, t0
    for r in sorted(rows, key=lambda r: r["start"]):
        s, e = max(r["start"], end), r["end"]
        if e > s:
            busy += e - s
            end = e
    return (t1 - t0) - busy


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", choices=["demo", "demo-300s"], default="demo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="work in DIR and keep it (default: a temp dir)")
    ap.add_argument("--analyse", action="store_true",
                    help="only print the figures of a backfill already run in --keep DIR")
    ap.add_argument("--dagster-yaml", type=Path, default=ROOT / "dagster.yaml",
                    help="the instance configuration to run with (default: the project's)")
    ap.add_argument("--startup", type=int, metavar="N",
                    help="only time the run worker's start-up phases, over N processes")
    ap.add_argument("--tree", type=Path, help="with --startup: import dalek_assets from DIR")
    args = ap.parse_args()
    if args.startup:
        startup(args.startup, args.tree)
        return 0
    work = args.keep or Path(tempfile.mkdtemp(prefix="dalek-backfill-"))
    project, archive, warehouse = work / "project", work / "archive", work / "warehouse"
    backfill_s = t_submit = t_done = None
    if not args.analyse:
        project.mkdir(parents=True, exist_ok=True)
        shutil.copy(args.dagster_yaml, project / "dagster.yaml")
        preset = PRESET_300S if args.preset == "demo-300s" else args.preset
        manifest = simulate_archive(archive, preset, seed=args.seed, overwrite=True)
        keys = [f"{c}|{d}" for c in manifest.cameras for d in manifest.days]
        env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)}
        t0 = time.monotonic()
        with dagster_dev(project, env) as dev:
            t_submit = time.time()
            dev.wait_for_backfill(dev.launch_backfill(keys, ASSETS))
            t_done = time.time()
        backfill_s = time.monotonic() - t0
    rows = run_stats(project)
    ok = sum(r["status"] == "SUCCESS" for r in rows)
    frames = ""
    with contextlib.suppress(Exception):
        import pyarrow.dataset as ds
        n = ds.dataset(warehouse / "detection_segments").to_table(
            columns=["frames_read"]).column("frames_read").to_numpy().sum()
        frames = f", {n:,} frames read"
    print(f"UI backfill of the '{args.preset}' camera-days ({ok}/{len(rows)} runs succeeded"
          f"{frames})\n")
    print(f"{'run (partition)':<27} {'queue s':>8} {'launch s':>9} {'run wall s':>11} "
          f"{'compute s':>10} {'overhead s':>11} {'overhead':>9}")
    for r in rows:
        over = r["wall_s"] - r["compute_s"]
        print(f"{r['partition']:<27} {r['queue_s']:>8.1f} {r['launch_s']:>9.1f} "
              f"{r['wall_s']:>11.1f} {r['compute_s']:>10.1f} {over:>11.1f} "
              f"{over / r['wall_s']:>9.1%}")
    tot = {k: sum(r[k] for r in rows) for k in (
        "queue_s", "launch_s", "wall_s", "compute_s", "run_edges_s", "check_steps_s",
        "asset_steps_outside_compute_s", "events_in_run")}
    over = tot["wall_s"] - tot["compute_s"]
    print(f"{'all':<27} {tot['queue_s']:>8.1f} {tot['launch_s']:>9.1f} {tot['wall_s']:>11.1f} "
          f"{tot['compute_s']:>10.1f} {over:>11.1f} {over / tot['wall_s']:>9.1%}")
    print(f"\norchestration overhead (run wall - asset compute, all runs): "
          f"{over / tot['wall_s']:.1%} of run wall time (issue 13 target <= 10 %)")
    print(f"  of which: run start/end and between steps {tot['run_edges_s']:.1f} s; asset "
          f"steps outside the bodies (Dagster's output, materialization and check-result events) "
          f"{tot['asset_steps_outside_compute_s']:.1f} s; freshness-check steps (inputs_unchanged)"
          f" {tot['check_steps_s']:.1f} s; {tot['events_in_run']:.0f} events written in runs")
    dagster_only = over - tot["check_steps_s"]
    print(f"  Dagster alone (the check steps counted as work): {dagster_only / tot['wall_s']:.1%}")
    run_ms, mat_ms = event_write_ms()
    print(f"  SQLite event writes here: {run_ms:.1f} ms a run event, {mat_ms:.1f} ms an asset "
          "materialization (a new connection per event, the cross-run index too)")
    with_launch = (tot["wall_s"] + tot["launch_s"] - tot["compute_s"]) / (
        tot["wall_s"] + tot["launch_s"])
    print(f"\nlatency, not overhead: run worker launch {tot['launch_s']:.1f} s in all "
          f"({tot['launch_s'] / len(rows):.1f} s a run; counted as overhead too: "
          f"{with_launch:.1%}); queue waits {tot['queue_s']:.1f} s in all")
    if backfill_s is not None:
        print(f"backfill end to end (server up -> last run ended, 2 runs at a time): "
              f"{backfill_s:.0f} s; no run in progress for {idle_s(rows, t_submit, t_done):.0f} s"
              f" of it (daemon passes); physical limit: the assets' compute alone, "
              f"{tot['compute_s']:.0f} s serial / {tot['compute_s'] / 2:.0f} s on 2 cores")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
