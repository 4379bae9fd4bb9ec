"""Orchestration overhead of a UI backfill: what Dagster costs on top of the assets' own work.

The demo archive (cameras 1-2 x 2 days = 4 camera-days, seed 0) is backfilled exactly as a
person does it from the UI: ``dagster dev`` with the project's dagster.yaml (queued coordinator,
two runs at a time), a GraphQL ``launchPartitionBackfill`` of every camera-day asset, one run per
camera-day executed by the daemon in its own process (``in_process_executor`` inside it).

Per run it reads from the instance the run's wall time (RUN_START to its end) and the assets'
compute time (``compute_s`` in each materialization's metadata: the asset body's wall time), and
prints the overhead = wall − compute, absolute and as a fraction of the wall time. It also prints
the launch latency (dequeued and launched → RUN_START: the run worker's process start and code
load; the time a run waits in the queue for a free slot is not overhead and is left out), which
the run queue overlaps with the other running run. The physical limit: zero overhead, i.e. the
assets' compute time alone.

    python benchmarks/backfill_overhead.py [--seed 0] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import tempfile
import time
from pathlib import Path

import dagster as dg

from dalek_assets.devserver import dagster_dev
from dalek_assets.synthetic.archive import simulate_archive

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ["video_segments", "recording_efficiency", "detections", "detection_segments",
          "tracks", "trajectories"]


def run_stats(project: Path) -> list[dict]:
    rows = []
    # dagster.yaml's storage paths are relative to the folder dagster dev ran in.
    with contextlib.chdir(project), dg.DagsterInstance.from_config(str(project)) as instance:
        for record in instance.get_run_records():
            run_id = record.dagster_run.run_id
            stats = instance.get_run_stats(run_id)
            compute = 0.0
            mats = instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_MATERIALIZATION)
            for event in mats:
                mat = event.asset_materialization
                # detection_segments shares the body of detections (one multi-asset): once.
                if "compute_s" in mat.metadata and mat.asset_key.path[0] != "detection_segments":
                    compute += float(mat.metadata["compute_s"].value)
            rows.append({
                # a chunked run (defs/automation.py) carries a partition range, not a key
                "partition": record.dagster_run.tags.get("dagster/partition") or "{}..{}".format(
                    record.dagster_run.tags.get("dagster/asset_partition_range_start"),
                    record.dagster_run.tags.get("dagster/asset_partition_range_end")),
                "status": record.dagster_run.status.value,
                "launch_s": stats.start_time - stats.launch_time,
                "wall_s": stats.end_time - stats.start_time,
                "compute_s": compute,
            })
    return sorted(rows, key=lambda r: r["partition"] or "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="work in DIR and keep it (default: a temp dir)")
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="dalek-backfill-"))
    project, archive, warehouse = work / "project", work / "archive", work / "warehouse"
    project.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    manifest = simulate_archive(archive, "demo", seed=args.seed, overwrite=True)
    keys = [f"{c}|{d}" for c in manifest.cameras for d in manifest.days]
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)}
    t0 = time.monotonic()
    with dagster_dev(project, env) as dev:
        runs = dev.wait_for_backfill(dev.launch_backfill(keys, ASSETS))
    backfill_s = time.monotonic() - t0
    rows = run_stats(project)
    print(f"UI backfill of {len(keys)} demo camera-days, all camera-day assets "
          f"({sum(r['status'] == 'SUCCESS' for r in runs)}/{len(runs)} runs succeeded)\n")
    print(f"{'partition':<14} {'launch s':>9} {'run wall s':>11} {'compute s':>10} "
          f"{'overhead s':>11} {'overhead':>9}")
    for r in rows:
        over = r["wall_s"] - r["compute_s"]
        print(f"{r['partition']:<14} {r['launch_s']:>9.1f} {r['wall_s']:>11.1f} "
              f"{r['compute_s']:>10.1f} {over:>11.1f} {over / r['wall_s']:>9.1%}")
    wall = sum(r["wall_s"] for r in rows)
    compute = sum(r["compute_s"] for r in rows)
    launch = sum(r["launch_s"] for r in rows)
    print(f"{'all':<14} {launch:>9.1f} {wall:>11.1f} {compute:>10.1f} {wall - compute:>11.1f} "
          f"{(wall - compute) / wall:>9.1%}")
    print(f"\norchestration overhead (run wall - asset compute): {(wall - compute) / wall:.1%} "
          "of run wall time (target <= 20 %)")
    with_launch = (wall + launch - compute) / (wall + launch)
    print(f"with the run worker's launch counted too: {with_launch:.1%}")
    print(f"backfill end to end (server up -> last run ended, 2 runs at a time): "
          f"{backfill_s:.0f} s; physical limit: the assets' compute alone, "
          f"{compute:.0f} s serial / {compute / 2:.0f} s on 2 cores")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
