"""A month backfilled through GraphQL while run workers are killed (issue 13, Must show 1).

The simulated archive is the ``month`` preset (8 cameras x 31 local days, 2024-01-01..31, its
faults and gaps), sampled down so that it runs on a shared 2-core machine: the local hours 0, 6,
12 and 18, two 2-second segments in each (the preset records two 5-minute segments of every
hour), seed 0. Its ADS-B state vectors and weather cover every day, as in the preset.

A real ``dagster dev`` (the project's ``dagster.yaml``: queued runs, two at a time, one detection
run at a time, ``run_retries`` twice for a crashed worker) gets one ``launchPartitionBackfill``
over GraphQL, as the UI sends it:

* the site-wide day assets (``adsb_states``, ``adsb_rejected``, ``weather_hourly``) and the cheap
  camera-day assets (``video_segments``, ``recording_efficiency``) over the whole month: chunked
  runs (one run for the site's month, one per camera's month: 9 runs for 589 asset partitions);
* the detection chain (``detections`` .. ``adsb_matches``, one camera-day per run) for the 8
  cameras on one day, 2024-01-15. Not the whole month: that is 248 runs one after the other
  (the ``detector`` pool), ~7 s of CPU each (a run worker's start alone is 3.5-4 s), i.e.
  ~30 min of this machine; the 8 runs show the kill and the retry of that policy.

While it runs, three run workers are SIGKILLed in the middle of a step: the site's month chunk
(in its first step for >= 2 s), the first camera month chunk to start, the first detection run. The
worker's pid is the one Dagster logs ("Started process for run (pid: N)"); it is checked to be a
child of the code server before the kill. The code server then marks the run failed (worker
crashed) and ``run_retries`` re-launches it from the failed step. Afterwards ``dalek backfill
--resume ID`` re-runs whatever the backfill did not materialize (nothing, when the retries did).

Checks (PASS/FAIL each; exit status 1 on any FAIL), from the instance and the warehouse:
every requested asset partition has exactly one materialization; its Parquet partition exists,
was written by the run that recorded that materialization (footer run id), with the data version
the materialization reports; no partition file outside the request; no duplicate rows (per table,
rows = distinct natural keys); each killed run failed and its retry succeeded; and nothing lost:
two camera-days (the killed detection run's and another) and their day, rebuilt in this process
from scratch into a clean warehouse, have the same data versions as the backfill's.

    nice .venv/bin/python benchmarks/month_backfill.py [--seed 0] [--keep DIR]
        [--out benchmarks/out/month_backfill.txt]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass
from datetime import date, timedelta
from pathlib import Path

from dalek_assets import backfill
from dalek_assets.devserver import dagster_dev

ROOT = Path(__file__).resolve().parents[1]
FIRST, DAYS = date(2024, 1, 1), 31
CAMERAS = list(range(1, 9))
DETECT_DAY = date(2024, 1, 15)  # or the last day, with --days (a quick trial) under 15
SAMPLE = {"hours": (0, 6, 12, 18), "segments_per_hour": 2, "segment_seconds": 2}
DAY_ASSETS = ["adsb_rejected", "adsb_states", "weather_hourly"]
CHUNK_ASSETS = ["recording_efficiency", "video_segments"]
CHAIN_ASSETS = ["adsb_matches", "adsb_projections", "detection_segments", "detections",
                "tracks", "trajectories"]
#: Natural key of each table's rows (with its partition columns): a duplicated row repeats one.
NATURAL_KEYS = {
    "video_segments": "camera, day, path", "recording_efficiency": "camera, day",
    "weather_hourly": "day, time", "adsb_states": "day, icao24, time",
    "adsb_rejected": "day, file, line", "detections": "camera, day, detection_id",
    "detection_segments": "camera, day, segment", "tracks": "camera, day, track_id, frame",
    "trajectories": "camera, day, track_id", "adsb_projections": "camera, day, icao24, time",
    "adsb_matches": "camera, day, icao24, segment, frame_index",
}
#: Which runs to kill, and how long their step must have been in progress first.
TARGETS = {"site-day chunk": 2.0, "camera-day chunk": 0.5, "detection run": 0.0}
STARTED_RUNS = """query($id: String!) { runsOrError(filter: {statuses: [STARTED],
  tags: [{key: "dagster/backfill", value: $id}]}) { ... on Runs { results { runId
  tags { key value } stepStats { stepKey status startTime } } } } }"""
RUN_LOG = """query($run: ID!) { logsForRun(runId: $run) { ... on EventConnection {
  events { __typename ... on EngineEvent { message } } } } }"""
PID_MESSAGE = re.compile(r"Started process for run \(pid: (\d+)\)")


def days(n: int) -> list[date]:
    return [FIRST + timedelta(days=k) for k in range(n)]


def detect_day(n: int) -> date:
    return min(DETECT_DAY, days(n)[-1])


def requested(n: int) -> dict[str, list[str]]:
    """Asset -> the partition keys the backfill of ``n`` days requests."""
    month = [d.isoformat() for d in days(n)]
    out = {a: list(month) for a in DAY_ASSETS}
    out.update({a: [f"{c}|{d}" for c in CAMERAS for d in month] for a in CHUNK_ASSETS})
    out.update({a: [f"{c}|{detect_day(n)}" for c in CAMERAS] for a in CHAIN_ASSETS})
    return out


def launch_params(n: int) -> dict:
    """``LaunchBackfillParams``: one ``partitionsByAssets`` entry per asset, ranges per camera."""
    plan = backfill.Plan(DAY_ASSETS, CHUNK_ASSETS, CAMERAS, days(n))
    by_assets = plan.partitions_by_assets()
    key = detect_day(n).isoformat()
    by_assets += [{"assetKey": {"path": [a]}, "partitions": {"ranges": [
        {"start": f"{c}|{key}", "end": f"{c}|{key}"} for c in CAMERAS]}} for a in CHAIN_ASSETS]
    return {"partitionsByAssets": by_assets, "title": "month backfill with killed workers",
            "tags": [{"key": "dalek/source", "value": "benchmarks/month_backfill.py"}]}


def partition_of(key: str) -> dict:
    camera, _, day = key.rpartition("|")
    return {"day": date.fromisoformat(day), **({"camera": int(camera)} if camera else {})}


# ----------------------------------------------------------------------------- the killer
@dataclass
class Kill:
    kind: str
    run_id: str
    partition: str
    step: str
    in_step_s: float
    pid: int
    at_s: float


def run_partition(tags: dict[str, str]) -> str:
    """A run's partition key, or its range ``first..last`` (a chunked run)."""
    if "dagster/partition" in tags:
        return tags["dagster/partition"]
    return "{}..{}".format(tags.get("dagster/asset_partition_range_start"),
                           tags.get("dagster/asset_partition_range_end"))


def kind_of(tags: dict[str, str]) -> str:
    if "dagster/partition" in tags:
        return "detection run"
    start = tags.get("dagster/asset_partition_range_start", "")
    return "camera-day chunk" if "|" in start else "site-day chunk"


def worker_pid(client: backfill.GraphQL, run_id: str) -> int | None:
    """The run worker's pid, as Dagster logged it, if that process is alive and a child of the
    code server (a ``dagster api grpc`` process)."""
    events = client(RUN_LOG, run=run_id)["logsForRun"].get("events", [])
    for event in events:
        m = PID_MESSAGE.search(event.get("message") or "")
        if not m:
            continue
        pid = int(m.group(1))
        try:
            ppid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
            parent = Path(f"/proc/{ppid}/cmdline").read_bytes().replace(b"\0", b" ")
        except (OSError, IndexError, ValueError):
            return None
        return pid if b"dagster" in parent and b"grpc" in parent else None
    return None


class Killer(threading.Thread):
    """SIGKILLs the worker of the first run of each kind in ``TARGETS`` (never a retry) once a
    step of it has been in progress for the kind's minimum."""

    def __init__(self, client: backfill.GraphQL, backfill_id: str, t0: float):
        super().__init__(daemon=True)
        self.client, self.backfill_id, self.t0 = client, backfill_id, t0
        self.kills: list[Kill] = []
        self.errors: list[str] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set() and len(self.kills) < len(TARGETS):
            try:
                self._pass()
            except Exception as exc:  # a busy webserver: try again; keep the last error
                self.errors.append(repr(exc))
            self.stop.wait(0.5)

    def _pass(self) -> None:
        runs = self.client(STARTED_RUNS, id=self.backfill_id)["runsOrError"].get("results", [])
        done = {k.kind for k in self.kills}
        for run in runs:
            tags = {t["key"]: t["value"] for t in run["tags"]}
            kind = kind_of(tags)
            if kind in done or "dagster/parent_run_id" in tags:
                continue
            steps = [s for s in run["stepStats"] if s["status"] == "IN_PROGRESS"]
            if not steps or time.time() - steps[0]["startTime"] < TARGETS[kind]:
                continue
            pid = worker_pid(self.client, run["runId"])
            if pid is None:
                continue
            in_step = time.time() - steps[0]["startTime"]
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                continue
            self.kills.append(Kill(kind, run["runId"], run_partition(tags),
                                   steps[0]["stepKey"], in_step, pid,
                                   time.monotonic() - self.t0))
            done.add(kind)


# ----------------------------------------------------------------------------- the checks
class Report:
    def __init__(self):
        self.lines: list[str] = []
        self.failed: list[str] = []

    def say(self, text: str = "") -> None:
        print(text, flush=True)
        self.lines.append(text)

    def check(self, ok: bool, text: str) -> None:
        self.say(f"  [{'PASS' if ok else 'FAIL'}] {text}")
        if not ok:
            self.failed.append(text)


def check_instance(project: Path, backfill_ids: list[str], kills: list[Kill], want: dict,
                   rep: Report) -> dict:
    """Runs and materializations: {(asset, key): (run id, data version)} of each one."""
    import dagster as dg

    with contextlib.chdir(project), dg.DagsterInstance.from_config(str(project)) as instance:
        runs = [r.dagster_run for b in backfill_ids for r in instance.get_run_records(
            filters=dg.RunsFilter(tags={"dagster/backfill": b}))]
        mats: dict[tuple[str, str], list] = {}
        for asset in want:
            for rec in instance.fetch_materializations(dg.AssetKey(asset), limit=5000).records:
                mat = rec.asset_materialization
                version = mat.metadata.get("data_version")
                mats.setdefault((asset, rec.partition_key), []).append(
                    (rec.run_id, getattr(version, "value", None)))
    statuses = Counter(r.status.value for r in runs)
    retries = [r for r in runs if "dagster/parent_run_id" in r.tags]
    rep.say(f"runs: {len(runs)} launched ({len(runs) - len(retries)} by the backfill, "
            f"{len(retries)} retries by run_retries), {len(kills)} killed; statuses "
            + ", ".join(f"{s} {n}" for s, n in sorted(statuses.items())))
    selections = Counter(", ".join(sorted(k.to_user_string() for k in r.asset_selection or ()))
                         for r in runs if "dagster/parent_run_id" not in r.tags)
    for assets, n in sorted(selections.items(), key=lambda x: -x[1]):
        rep.say(f"    {n:>3} runs of {assets}")
    by_id = {r.run_id: r for r in runs}
    for k in kills:
        retry = [r for r in retries if r.tags["dagster/parent_run_id"] == k.run_id]
        killed = by_id.get(k.run_id)
        rep.check(killed is not None and killed.status == dg.DagsterRunStatus.FAILURE
                  and len(retry) == 1 and retry[0].status == dg.DagsterRunStatus.SUCCESS,
                  f"killed {k.kind} {k.partition} ({k.run_id[:8]}) failed; its retry "
                  f"{retry[0].run_id[:8] if retry else '-'} "
                  f"{retry[0].status.value if retry else 'missing'}")
    expected = {(a, k) for a, keys in want.items() for k in keys}
    counts = Counter({key: len(v) for key, v in mats.items()})
    extra = set(counts) - expected
    twice = {k for k, n in counts.items() if n > 1}
    missing = expected - set(counts)
    rep.check(not extra and not twice and not missing,
              f"each of the {len(expected)} requested asset partitions materialized exactly "
              f"once (missing {len(missing)}, more than once {len(twice)}, not requested "
              f"{len(extra)})" + (f": e.g. {sorted(missing | twice | extra)[:3]}"
                                  if missing or twice or extra else ""))
    return {key: v[-1] for key, v in mats.items()}


def check_warehouse(warehouse: Path, want: dict, mats: dict, rep: Report) -> dict:
    """Partition files against the materializations, duplicates; {(asset, key): version}."""
    from dalek_assets.warehouse.store import Warehouse

    wh, versions = Warehouse(warehouse), {}
    absent, other_run, other_version, outside = [], [], [], []
    for asset, keys in want.items():
        for key in keys:
            info = wh.partition_info(asset, partition_of(key))
            if info is None:
                absent.append((asset, key))
                continue
            versions[asset, key] = info["data_version"]
            run_id, version = mats.get((asset, key), (None, None))
            if info["run_id"] != run_id:
                other_run.append((asset, key))
            if version is not None and version != info["data_version"]:
                other_version.append((asset, key))
        have = {"|".join(str(v) for v in (p.get("camera"), p["day"]) if v is not None)
                for p in wh.partitions(asset)}
        outside += [(asset, k) for k in sorted(have - set(keys))]
    n = sum(len(k) for k in want.values())
    rep.check(not absent, f"{n - len(absent)}/{n} requested asset partitions in the warehouse"
              + (f"; absent e.g. {absent[:3]}" if absent else ""))
    rep.check(not other_run and not other_version,
              "every partition file was written by the run whose materialization Dagster "
              f"recorded, with the data version it reports ({len(other_run)} by another run, "
              f"{len(other_version)} with another version)")
    rep.check(not outside, f"no partition file outside the request ({len(outside)})")
    dup = []
    for table, key in NATURAL_KEYS.items():
        rows, distinct = wh.query(f"select count(*), count(distinct ({key})) from {table}")[1][0]
        rep.say(f"    {table:<22} {rows:>8} rows, {distinct:>8} distinct ({key})")
        if rows != distinct:
            dup.append(table)
    rep.check(not dup, f"no duplicate rows in the {len(NATURAL_KEYS)} tables {dup or ''}")
    return versions


def reference_versions(archive: Path, work: Path, day: str, cameras: list[int]) -> dict:
    """Data versions of the detection day and ``cameras`` on it, built in this process from
    scratch (one ``dg.materialize`` per partition, no server, no kill) into a clean warehouse."""
    import dagster as dg

    from dalek_assets.defs.schedules import CAMERA_DAY_ASSETS, SITE_DAY_ASSETS
    from dalek_assets.warehouse.store import Warehouse

    warehouse = work / "reference-warehouse"
    os.environ.update({"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)})
    runs = [(sorted(SITE_DAY_ASSETS), day)] + [(sorted(CAMERA_DAY_ASSETS), f"{c}|{day}")
                                               for c in cameras]
    with dg.DagsterInstance.ephemeral() as instance:
        per_asset, failed = backfill.run_in_process(
            runs, "reference", instance, backfill.ProgressBar(io.StringIO(), tty=False))
    if failed:
        raise RuntimeError(f"the reference run failed: {failed}")
    wh = Warehouse(warehouse)
    return {(a, k): wh.partition_info(a, partition_of(k))["data_version"]
            for assets, k in runs for a in assets}


# ----------------------------------------------------------------------------- the run
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="work in DIR and keep it (default: a temp dir)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/out/month_backfill.txt")
    ap.add_argument("--days", type=int, default=DAYS, help="fewer days: a quick trial")
    args = ap.parse_args()
    from dalek_assets.synthetic.archive import simulate_archive

    work = args.keep or Path(tempfile.mkdtemp(prefix="dalek-month-"))
    project, archive, warehouse = work / "project", work / "archive", work / "warehouse"
    project.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    rep, want, n = Report(), requested(args.days), args.days
    t = start = time.monotonic()
    load = "load average {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())
    rep.say(f"machine: {os.cpu_count()} cores, {load} (1, 5, 15 min) at the start")
    manifest = simulate_archive(archive, "month", seed=args.seed, days=n, overwrite=True,
                                **SAMPLE)
    files = sum(1 for _ in archive.glob("cam*/**/*.mp4"))
    rep.say(f"archive: preset `month` sampled (8 cameras x {n} days {FIRST}..{days(n)[-1]}; "
            f"local hours {SAMPLE['hours']}, {SAMPLE['segments_per_hour']} segments of "
            f"{SAMPLE['segment_seconds']} s each; seed {args.seed}): {len(manifest.records)} "
            f"planned segments, {files} files; simulated in {time.monotonic() - t:.0f} s")
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)}
    t0 = time.monotonic()
    with dagster_dev(project, env, log=work / "dagster-dev.log") as dev:
        client = backfill.GraphQL(dev.url)
        up_s = time.monotonic() - t0
        launched = client(backfill.LAUNCH, p=launch_params(n))["launchPartitionBackfill"]
        if launched["__typename"] != "LaunchBackfillSuccess":
            raise SystemExit(f"backfill not launched: {launched}")
        first = launched["backfillId"]
        rep.say(f"backfill {first}: launchPartitionBackfill at {dev.url} (server up in "
                f"{up_s:.0f} s); {sum(len(k) for k in want.values())} asset partitions requested")
        killer = Killer(client, first, time.monotonic())
        killer.start()
        status, per_asset, failed = backfill.follow(client, first, backfill.ProgressBar())
        killer.stop.set()
        killer.join()
        backfill_s = time.monotonic() - t0 - up_s
        for k in killer.kills:
            rep.say(f"  killed at {k.at_s:.0f} s: {k.kind} {k.partition} (run {k.run_id[:8]}, "
                    f"pid {k.pid}), step {k.step} in progress for {k.in_step_s:.1f} s")
        if killer.errors:
            rep.say(f"  (killer: {len(killer.errors)} GraphQL errors, last {killer.errors[-1]})")
        c = backfill.total(per_asset)
        rep.say(f"backfill {first}: {status} in {backfill_s:.0f} s: requested {c.targeted}, "
                f"materialized {c.materialized}, failed {c.failed} asset partitions; "
                f"{len(failed)} failed runs left")
        # what Dagster did not finish, `dalek backfill --resume` does (nothing, if it did)
        parser = argparse.ArgumentParser()
        backfill.add_arguments(parser)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            rc = backfill.run(parser.parse_args(["--resume", first, "--url", dev.url]))
        resume = out.getvalue().strip().splitlines()
        rep.say(f"dalek backfill --resume {first}: exit {rc}: {resume[0] if resume else ''}")
        ids = [first]
        newest = backfill.newest_resume(client, first)
        if newest != first:
            ids.append(newest)
    rep.say(f"end to end: {time.monotonic() - t0:.0f} s (server start, backfill, resume)")
    rep.say("checks:")
    mats = check_instance(project, ids, killer.kills, want, rep)
    rep.check(len(killer.kills) == len(TARGETS),
              f"{len(killer.kills)}/{len(TARGETS)} run workers killed mid-step")
    rep.check(rc == 0, f"dalek backfill --resume: exit {rc} (0: everything materialized)")
    versions = check_warehouse(warehouse, want, mats, rep)
    killed = next((int(k.partition.split("|")[0]) for k in killer.kills
                   if k.kind == "detection run"), 1)
    cameras = sorted({killed, 8 if killed != 8 else 1})
    t = time.monotonic()
    ref = reference_versions(archive, work, detect_day(n).isoformat(), cameras)
    diff = [k for k, v in ref.items() if versions.get(k) != v]
    rep.check(not diff, f"nothing lost: the {len(ref)} asset partitions of {detect_day(n)} and "
              f"cameras {cameras} on it equal (data version) a clean in-process build "
              f"({time.monotonic() - t:.0f} s)" + (f"; differ: {diff[:4]}" if diff else ""))
    rep.say("script: {:.0f} s wall; load average {:.1f} {:.1f} {:.1f} at the end".format(
        time.monotonic() - start, *os.getloadavg()))
    rep.say(f"RESULT: {'FAIL' if rep.failed else 'PASS'}"
            + (f" ({len(rep.failed)} checks failed)" if rep.failed else ""))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(rep.lines) + "\n")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if rep.failed else 0


if __name__ == "__main__":
    sys.exit(main())
