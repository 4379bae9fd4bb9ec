"""``dalek backfill``: launch, follow and resume a partition backfill from a shell (issue 13).

Over GraphQL it *is* the UI's backfill: the ``launchPartitionBackfill`` mutation sent to a running
webserver (``dagster dev`` or any deployment), so the daemon, the run queue and its limits
(``dagster.yaml``), the backfill policies and retries all apply, and it shows under *Runs >
Backfills*. ``--resume ID`` is the UI's *Re-execute > From failure* (``reexecutePartitionBackfill``,
``FROM_FAILURE``): a new backfill of exactly the asset partitions ID did not materialize (failed,
downstream of a failure, or never launched); what ID materialized is not run again.

``--in-process`` needs no server: one ``dg.materialize`` per partition here, into the project's
instance (``$DAGSTER_HOME``, else the repository's ``dagster.yaml``, which ``dagster dev`` shows),
each run tagged ``dalek/backfill=ID``; ``--resume ID --in-process`` re-runs, for each partition
whose latest run of ID failed, the assets that run did not materialize (an asset whose blocking
check failed counts as not materialized). A run never started (the process was interrupted) is
not in the instance: launch the range again.

**A mixed selection is one backfill**: day keys for the site-wide ``day`` assets, camera-day keys
for the others, in one ``partitionsByAssets`` backfill. Dagster requests a camera-day's
``adsb_projections`` only once the same day's ``adsb_states`` of the backfill is materialized, so
Dagster orders them, and there is one id to follow and resume. Two backfills launched in order
would run side by side unless this command waited for the first (``--no-wait`` cannot), and a
resume would need two ids. In process the days' runs go first, then the camera-days'.

**Default assets: site-day + camera-day** (``SITE_DAY_ASSETS`` + ``CAMERA_DAY_ASSETS``), not the
camera-day job's alone: its ``adsb_projections`` reads the same day's ``adsb_states`` and fails on
a day never materialized. ``--assets camera-day`` is the job's selection.
"""

from __future__ import annotations

import json
import os
import sys
import time
import urllib.error
import urllib.request
import uuid
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from datetime import date, timedelta
from typing import TextIO

DEFAULT_URL = "http://127.0.0.1:3000"
URL_ENV_VAR = "DAGSTER_WEBSERVER_URL"
#: Tags of every in-process run of one backfill: ``--resume ID --in-process`` finds them by the
#: first and reads what each was to materialize from the second (a ``dg.materialize`` run does
#: not record its asset selection).
BACKFILL_TAG = "dalek/backfill"
ASSETS_TAG = "dalek/assets"
POLL_S = 2.0
#: Backfill statuses after which nothing more runs (Dagster's BulkActionStatus).
TERMINAL = {"COMPLETED", "COMPLETED_SUCCESS", "COMPLETED_FAILED", "FAILED", "CANCELED"}
#: Dagster's console logger at ERROR: the progress bar, not a log line per step.
QUIET = {"loggers": {"console": {"config": {"log_level": "ERROR"}}}}
#: The path settings the resources read; made absolute before the in-process instance is opened
#: in the repository root (dagster.yaml's paths are relative to it).
class BackfillError(RuntimeError):
    """Something the user must fix (a bad argument, no server, an unknown id): exit status 2."""


# ----------------------------------------------------------------------------- what to backfill
@dataclass
class Plan:
    """The asset partitions of one backfill: day assets x days, camera-day assets x cameras x
    days."""

    day_assets: list[str]
    camera_day_assets: list[str]
    cameras: list[int]
    days: list[date]

    def day_keys(self) -> list[str]:
        return [d.isoformat() for d in self.days]

    def camera_day_keys(self) -> list[str]:
        return [f"{c}|{d.isoformat()}" for c in self.cameras for d in self.days]

    def partitions_by_assets(self) -> list[dict]:
        """``LaunchBackfillParams.partitionsByAssets``: a day range, and one camera-day range per
        camera (a range of a camera x day key is a rectangle: "1|D1".."1|D2" is camera 1's days)."""
        first, last = self.days[0].isoformat(), self.days[-1].isoformat()
        out = [{"assetKey": {"path": [a]}, "partitions": {"ranges": [
            {"start": first, "end": last}]}} for a in self.day_assets]
        ranges = [{"start": f"{c}|{first}", "end": f"{c}|{last}"} for c in self.cameras]
        out += [{"assetKey": {"path": [a]}, "partitions": {"ranges": ranges}}
                for a in self.camera_day_assets]
        return out

    def runs(self) -> list[tuple[list[str], str]]:
        """In-process: (assets, partition key) per run, the days' before the camera-days'."""
        runs = [(self.day_assets, k) for k in self.day_keys()] if self.day_assets else []
        if self.camera_day_assets:
            runs += [(self.camera_day_assets, k) for k in self.camera_day_keys()]
        return runs


def _days(first: str, last: str | None) -> list[date]:
    from dalek_assets.defs.partitions import day_partitions

    try:
        start = date.fromisoformat(first)
        end = date.fromisoformat(last) if last else start
    except ValueError as exc:
        raise BackfillError(f"a day is YYYY-MM-DD: {exc}") from None
    if end < start:
        raise BackfillError(f"--to {end} is before --from {start}")
    days = [start + timedelta(days=k) for k in range((end - start).days + 1)]
    known = day_partitions.get_partition_keys()
    outside = [d for d in days if not known[0] <= d.isoformat() <= known[-1]]  # contiguous
    if outside:
        raise BackfillError(f"{outside[0]} is not a day partition (they run {known[0]} .. "
                            f"{known[-1]}, the last one being the last ended local day)")
    return days


def _cameras(text: str | None) -> list[int]:
    from dalek_assets.defs.partitions import camera_partitions

    known = [int(c) for c in camera_partitions.get_partition_keys()]
    if not text:
        return known
    try:
        cameras = sorted({int(c) for c in text.split(",") if c.strip()})
    except ValueError:
        raise BackfillError(f"--cameras is a comma-separated list of ids, not {text!r}") from None
    unknown = [c for c in cameras if c not in known]
    if unknown or not cameras:
        raise BackfillError(f"cameras {unknown or text!r} are not the site's {known}")
    return cameras


def _assets(text: str | None) -> tuple[list[str], list[str]]:
    """(day assets, camera-day assets) of ``--assets``, each completed with the other outputs of
    its multi-asset (``detections`` brings ``detection_segments``: they are computed together)."""
    import dagster as dg

    from dalek_assets.definitions import defs
    from dalek_assets.defs.partitions import camera_day_partitions, day_partitions
    from dalek_assets.defs.schedules import CAMERA_DAY_ASSETS, SITE_DAY_ASSETS

    aliases = {"camera-day": CAMERA_DAY_ASSETS, "day": SITE_DAY_ASSETS}
    names = [n.strip() for n in (text or "day,camera-day").split(",") if n.strip()]
    wanted = [a for n in names for a in aliases.get(n, (n,))]
    graph = defs.resolve_asset_graph()
    known = {k.to_user_string() for k in graph.get_all_asset_keys()}
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise BackfillError(f"unknown assets {unknown}; known: {sorted(known)} "
                            "(or 'day', 'camera-day')")
    selected: set[str] = set()
    for name in wanted:
        assets_def = defs.resolve_assets_def(name)
        keys = [name] if assets_def.can_subset else [k.to_user_string() for k in assets_def.keys]
        selected.update(keys)
    day, camera_day, other = [], [], []
    for name in sorted(selected):
        partitions_def = graph.get(dg.AssetKey(name)).partitions_def
        (day if partitions_def == day_partitions else
         camera_day if partitions_def == camera_day_partitions else other).append(name)
    if other:
        raise BackfillError(f"{other}: not day or camera-day assets; backfill them from the UI or "
                            "`dagster asset materialize`")
    return day, camera_day


def plan_of(args) -> Plan:
    day_assets, camera_day_assets = _assets(args.assets)
    return Plan(day_assets, camera_day_assets, _cameras(args.cameras),
                _days(args.day_from, args.day_to))


# ----------------------------------------------------------------------------- progress
@dataclass
class Counts:
    """Asset partitions of a backfill: targeted, materialized, failed (Dagster counts those
    downstream of a failure as failed too) and in progress."""

    targeted: int = 0
    materialized: int = 0
    failed: int = 0
    in_progress: int = 0


def total(per_asset: dict[str, Counts]) -> Counts:
    return Counts(*(sum(getattr(c, f.name) for c in per_asset.values()) for f in fields(Counts)))


def render(counts: Counts, status: str, elapsed_s: float, width: int = 30) -> str:
    """``[#####x~~.....] 5/12 materialized, 1 failed, 2 in progress  REQUESTED  0:42``:
    ``#`` materialized, ``x`` failed, ``~`` in progress, ``.`` to do."""
    n = max(counts.targeted, 1)
    cells = [int(width * v / n) for v in (counts.materialized, counts.failed, counts.in_progress)]
    bar = "#" * cells[0] + "x" * cells[1] + "~" * cells[2]
    minutes, seconds = divmod(int(elapsed_s), 60)
    return (f"[{bar.ljust(width, '.')}] {counts.materialized}/{counts.targeted} materialized, "
            f"{counts.failed} failed, {counts.in_progress} in progress  {status}  "
            f"{minutes}:{seconds:02d}")


class ProgressBar:
    """One line rewritten with ``\\r`` on a terminal; elsewhere (a log, CI) a line per change."""

    def __init__(self, stream: TextIO | None = None, tty: bool | None = None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.t0 = time.monotonic()
        self._last: tuple | None = None
        self._width = 0

    def update(self, counts: Counts, status: str) -> None:
        line = render(counts, status, time.monotonic() - self.t0)
        if self.tty:
            self.stream.write("\r" + line.ljust(self._width))
            self._width = len(line)
        elif (state := (asdict(counts), status)) != self._last:
            self._last = state
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


# ----------------------------------------------------------------------------- GraphQL
class GraphQL:
    """The webserver's GraphQL endpoint (``URL/graphql``), as the UI calls it."""

    def __init__(self, url: str):
        self.url = url.rstrip("/")

    def __call__(self, query: str, **variables) -> dict:
        req = urllib.request.Request(
            f"{self.url}/graphql", data=json.dumps({"query": query, "variables": variables})
            .encode(), headers={"content-type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=120) as resp:
                body = json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            raise BackfillError(f"{self.url}/graphql: HTTP {exc.code} {exc.reason}") from None
        except OSError as exc:
            raise BackfillError(
                f"no Dagster webserver at {self.url} ({exc}): start `dagster dev` in the "
                f"repository, or pass --url / set {URL_ENV_VAR}, or use --in-process") from None
        if body.get("errors"):
            raise BackfillError(f"GraphQL errors: {body['errors']}")
        return body["data"]

    def page(self, backfill_id: str) -> str:
        return f"{self.url}/runs/b/{backfill_id}"


LAUNCHED = """__typename ... on LaunchBackfillSuccess { backfillId } ... on Error { message }"""
LAUNCH = ("mutation($p: LaunchBackfillParams!) { launchPartitionBackfill(backfillParams: $p) { "
          + LAUNCHED + " } }")
REEXECUTE = ("mutation($p: ReexecutionParams) { reexecutePartitionBackfill(reexecutionParams: $p)"
             " { " + LAUNCHED + " } }")
BACKFILL = """query($id: String!) { partitionBackfillOrError(backfillId: $id) { __typename
  ... on PartitionBackfill { id status error { message } assetBackfillData { assetBackfillStatuses {
      ... on AssetPartitionsStatusCounts { assetKey { path } numPartitionsTargeted
          numPartitionsInProgress numPartitionsMaterialized numPartitionsFailed }
      ... on UnpartitionedAssetStatus { assetKey { path } inProgress materialized failed } } }
  }
  ... on Error { message } } }"""
#: The backfill's failed and cancelled runs only (a long backfill has thousands of runs).
FAILED_RUNS = """query($id: String!) { runsOrError(filter: {statuses: [FAILURE, CANCELED],
  tags: [{key: "dagster/backfill", value: $id}]}) { __typename
  ... on Runs { results { runId status tags { key value } stepStats { stepKey status } } }
  ... on Error { message } } }"""


BACKFILLS = """query { partitionBackfillsOrError(limit: 1000) { __typename
  ... on PartitionBackfills { results { id tags { key value } } } ... on Error { message } } }"""


def newest_resume(client: GraphQL, backfill_id: str) -> str:
    """The last backfill of the chain of resumes that starts at ``backfill_id`` (itself if it
    was never resumed), among the latest 1,000. Resuming an already resumed backfill again would
    re-run what its resume materialized: Dagster's ``FROM_FAILURE`` subtracts only the
    parent's own materializations."""
    found = client(BACKFILLS)["partitionBackfillsOrError"]
    children: dict[str, str] = {}
    for b in found.get("results", []):  # newest first: the first child seen is the newest
        parent = {t["key"]: t["value"] for t in b["tags"]}.get("dagster/parent_backfill_id")
        if parent:
            children.setdefault(parent, b["id"])
    while backfill_id in children:
        backfill_id = children[backfill_id]
    return backfill_id


def _launched(result: dict) -> str:
    if result["__typename"] != "LaunchBackfillSuccess":
        raise BackfillError(f"backfill not launched: {result['__typename']}: "
                            f"{result.get('message', '')}")
    return result["backfillId"]


def launch(client: GraphQL, plan: Plan, title: str | None = None) -> str:
    """``launchPartitionBackfill``: partition names + asset selection when every asset shares
    one partitioning (what the UI sends), else ``partitionsByAssets``. The backfill id."""
    if plan.day_assets and plan.camera_day_assets:
        params: dict = {"partitionsByAssets": plan.partitions_by_assets()}
    else:
        assets = plan.day_assets or plan.camera_day_assets
        keys = plan.day_keys() if plan.day_assets else plan.camera_day_keys()
        params = {"partitionNames": keys, "assetSelection": [{"path": [a]} for a in assets]}
    params["tags"] = [{"key": "dalek/source", "value": "dalek backfill"}]
    if title:
        params["title"] = title
    return _launched(client(LAUNCH, p=params)["launchPartitionBackfill"])


def reexecute(client: GraphQL, backfill_id: str) -> str:
    """The UI's *Re-execute > From failure* of a finished backfill: the new backfill's id."""
    params = {"parentRunId": backfill_id, "strategy": "FROM_FAILURE"}
    try:
        result = client(REEXECUTE, p=params)["reexecutePartitionBackfill"]
    except BackfillError as exc:
        raise BackfillError(f"cannot resume {backfill_id}: {exc}") from None
    return _launched(result)


def poll(client: GraphQL, backfill_id: str) -> tuple[str, dict, str | None]:
    """(status, {asset: Counts}, the daemon's error if any) of ``partitionBackfillOrError``."""
    backfill = client(BACKFILL, id=backfill_id)["partitionBackfillOrError"]
    if backfill["__typename"] != "PartitionBackfill":
        raise BackfillError(f"backfill {backfill_id}: {backfill.get('message', '')}")
    per_asset = {}
    for s in (backfill.get("assetBackfillData") or {}).get("assetBackfillStatuses", []):
        name = "/".join(s["assetKey"]["path"])
        if "numPartitionsTargeted" in s:
            per_asset[name] = Counts(s["numPartitionsTargeted"], s["numPartitionsMaterialized"],
                                     s["numPartitionsFailed"], s["numPartitionsInProgress"])
        else:
            per_asset[name] = Counts(1, int(s["materialized"]), int(s["failed"]),
                                     int(s["inProgress"]))
    return backfill["status"], per_asset, (backfill.get("error") or {}).get("message")


def _partition_of(tags: dict[str, str]) -> str:
    if "dagster/partition" in tags:
        return tags["dagster/partition"]
    start = tags.get("dagster/asset_partition_range_start")
    end = tags.get("dagster/asset_partition_range_end")
    return f"{start}..{end}" if start else "(no partition)"


def failed_runs(client: GraphQL, backfill_id: str) -> list[dict]:
    """The backfill's failed or cancelled runs (not those the run-retry daemon re-launches):
    partition, run id, the steps that failed."""
    runs = client(FAILED_RUNS, id=backfill_id)["runsOrError"]
    out = []
    for run in runs.get("results", []):
        tags = {t["key"]: t["value"] for t in run["tags"]}
        if tags.get("dagster/will_retry") == "true":
            continue
        out.append({"partition": _partition_of(tags), "run_id": run["runId"],
                    "status": run["status"],
                    "failed_steps": sorted(s["stepKey"] for s in run["stepStats"]
                                           if s["status"] == "FAILURE")})
    return sorted(out, key=lambda r: r["partition"])


def follow(client: GraphQL, backfill_id: str, bar: ProgressBar) -> tuple[str, dict, list]:
    """Poll until the backfill ends: (status, {asset: Counts}, failed runs)."""
    try:
        while True:
            status, per_asset, error = poll(client, backfill_id)
            bar.update(total(per_asset), status)
            if status in TERMINAL:
                break
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        bar.close()
        print(f"\nstopped following; backfill {backfill_id} goes on: {client.page(backfill_id)}",
              file=sys.stderr)
        raise
    bar.close()
    if error:
        print(f"backfill {backfill_id}: {error}", file=sys.stderr)
    return status, per_asset, failed_runs(client, backfill_id)


# ----------------------------------------------------------------------------- in process
def done_assets(instance, run_id: str) -> set[str]:
    """Assets a run materialized, less those whose blocking (ERROR) check failed in it."""
    import dagster as dg

    mats = {e.asset_materialization.asset_key.to_user_string() for e in
            instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_MATERIALIZATION)}
    for entry in instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_CHECK_EVALUATION):
        check = entry.dagster_event.asset_check_evaluation_data
        if not check.passed and check.severity == dg.AssetCheckSeverity.ERROR:
            mats.discard(check.asset_key.to_user_string())
    return mats


def run_in_process(runs: Sequence[tuple[Sequence[str], str]], backfill_id: str, instance,
                   bar: ProgressBar, extra_tags: dict | None = None) -> tuple[dict, list]:
    """One ``dg.materialize`` per (assets, partition key): ({asset: Counts}, failed runs)."""
    import dagster as dg

    from dalek_assets.definitions import build_definitions

    defs = build_definitions()  # now: the resources follow this process's environment
    graph = [*defs.assets, *defs.asset_checks]
    per_asset: dict[str, Counts] = {}
    for assets, _ in runs:
        for a in assets:
            per_asset.setdefault(a, Counts()).targeted += 1
    failed = []
    for assets, key in runs:
        for a in assets:
            per_asset[a].in_progress += 1
        bar.update(total(per_asset), "RUNNING")
        with warnings.catch_warnings():
            # An ad-hoc run of assets with several backfill policies warns that it found them:
            # one partition per run here, the policies do not apply.
            warnings.filterwarnings("ignore", message=r"Asset job .* varying BackfillPolicies")
            result = dg.materialize(
                graph, selection=dg.AssetSelection.assets(*assets), partition_key=key,
                instance=instance, resources=defs.resources, run_config=QUIET,
                raise_on_error=False, tags={BACKFILL_TAG: backfill_id, ASSETS_TAG: ",".join(assets),
                                            "dalek/source": "dalek backfill", **(extra_tags or {})})
        done = done_assets(instance, result.run_id)
        for a in assets:
            per_asset[a].in_progress -= 1
            if a in done:
                per_asset[a].materialized += 1
            else:
                per_asset[a].failed += 1
        if not result.success or not done.issuperset(assets):
            steps = sorted(e.step_key for e in result.all_events if e.is_step_failure)
            failed.append({"partition": key, "run_id": result.run_id, "status": "FAILURE",
                           "failed_steps": steps})
        bar.update(total(per_asset), "RUNNING")
    counts = total(per_asset)
    bar.update(counts, "COMPLETED_FAILED" if counts.failed else "COMPLETED_SUCCESS")
    bar.close()
    return per_asset, failed


def resume_runs(instance, backfill_id: str) -> list[tuple[list[str], str]]:
    """For each partition whose latest run of ``backfill_id`` failed: (the assets it did not
    materialize, the partition), the days' before the camera-days'."""
    import dagster as dg

    records = instance.get_run_records(filters=dg.RunsFilter(tags={BACKFILL_TAG: backfill_id}))
    if not records:
        raise BackfillError(f"no run of an in-process backfill {backfill_id} in this instance")
    latest: dict[str, object] = {}
    for record in sorted(records, key=lambda r: r.create_timestamp):
        latest[record.dagster_run.tags.get("dagster/partition", "")] = record.dagster_run
    runs = []
    for key, run in latest.items():
        if run.status != dg.DagsterRunStatus.SUCCESS:
            todo = set(run.tags.get(ASSETS_TAG, "").split(",")) - {""}
            todo -= done_assets(instance, run.run_id)
            if todo:
                runs.append((sorted(todo), key))
    return sorted(runs, key=lambda r: ("|" in r[1], r[1]))


# ----------------------------------------------------------------------------- the command
@dataclass
class Outcome:
    backfill_id: str
    mode: str
    status: str
    assets: dict[str, dict] = field(default_factory=dict)
    failed_runs: list[dict] = field(default_factory=list)
    resumed_from: str | None = None
    url: str | None = None
    resume: str | None = None


def _resume_command(args, backfill_id: str) -> str:
    where = " --in-process" if args.in_process else (
        f" --url {args.url}" if args.url != (os.environ.get(URL_ENV_VAR) or DEFAULT_URL) else "")
    return f"dalek backfill --resume {backfill_id}{where}"


def _report(outcome: Outcome, as_json: bool) -> int:
    counts = total({a: Counts(**c) for a, c in outcome.assets.items()})
    ok = outcome.status in ("COMPLETED_SUCCESS", "COMPLETED") and counts.failed == 0 \
        and counts.materialized == counts.targeted
    if as_json:
        print(json.dumps({**asdict(outcome), **{k: v for k, v in asdict(counts).items()
                                                if k != "in_progress"}}, indent=2))
        return 0 if ok else 1
    head = f"backfill {outcome.backfill_id}"
    if outcome.resumed_from:
        head += f" (resumes {outcome.resumed_from})"
    print(f"{head}: {outcome.status}: {counts.materialized}/{counts.targeted} asset partitions "
          f"materialized, {counts.failed} failed")
    for name, c in outcome.assets.items():
        if c["failed"]:
            print(f"  {name}: {c['failed']} of {c['targeted']} failed")
    for run in outcome.failed_runs:
        steps = ", ".join(run["failed_steps"]) or run["status"].lower()
        print(f"  failed: {run['partition']}  {steps}  (run {run['run_id']})")
    if outcome.url:
        print(f"  {outcome.url}")
    if not ok:
        print(f"fix the cause, then re-run only what failed: {outcome.resume}")
    return 0 if ok else 1


def _graphql(args) -> int:
    client, resumed_from = GraphQL(args.url), None
    if args.resume:
        parent = newest_resume(client, args.resume)
        if parent != args.resume:
            print(f"backfill {args.resume} was resumed as {parent}: resuming {parent}",
                  file=sys.stderr)
        status, per_asset, _ = poll(client, parent)
        if status not in TERMINAL:
            raise BackfillError(f"backfill {parent} is still {status}: wait for it to end "
                                "(or cancel it in the UI) before resuming")
        counts = total(per_asset)
        if counts.materialized == counts.targeted:
            print(f"backfill {parent}: nothing failed, nothing to re-run", file=sys.stderr)
            return _report(Outcome(parent, "graphql", status, url=client.page(parent)), args.json)
        backfill_id, resumed_from = reexecute(client, parent), parent
        print(f"backfill {backfill_id} re-runs what {parent} did not materialize",
              file=sys.stderr)
    else:
        plan = plan_of(args)
        title = f"dalek backfill {plan.days[0]}..{plan.days[-1]}"
        backfill_id = launch(client, plan, title)
        print(f"launched backfill {backfill_id}: {client.page(backfill_id)}", file=sys.stderr)
    if args.no_wait:
        if args.json:
            print(json.dumps({"backfill_id": backfill_id, "url": client.page(backfill_id)}))
        else:
            print(backfill_id)
        return 0
    status, per_asset, failed = follow(client, backfill_id, ProgressBar())
    return _report(Outcome(backfill_id, "graphql", status,
                           {a: asdict(c) for a, c in per_asset.items()}, failed,
                           resumed_from, client.page(backfill_id),
                           _resume_command(args, backfill_id)), args.json)


def _in_process(args) -> int:
    if args.no_wait:
        raise BackfillError("--no-wait needs a server: an in-process backfill runs here")
    from dalek_assets.instance import project_instance

    with project_instance() as instance:
        if args.resume:
            backfill_id = args.resume
            runs = resume_runs(instance, backfill_id)
            if not runs:
                print(f"backfill {backfill_id}: nothing failed, nothing to re-run",
                      file=sys.stderr)
            tags = {"dalek/resumed": "true"}
        else:
            runs, backfill_id, tags = plan_of(args).runs(), uuid.uuid4().hex[:8], {}
            print(f"in-process backfill {backfill_id}: {len(runs)} runs", file=sys.stderr)
        per_asset, failed = run_in_process(runs, backfill_id, instance, ProgressBar(), tags)
    counts = total(per_asset)
    status = "COMPLETED_FAILED" if counts.failed else "COMPLETED_SUCCESS"
    return _report(Outcome(backfill_id, "in-process", status,
                           {a: asdict(c) for a, c in per_asset.items()}, failed,
                           args.resume, None, _resume_command(args, backfill_id)), args.json)


def add_arguments(parser) -> None:
    parser.description = ("Backfill day and camera-day partitions as the UI does (GraphQL "
                          "launchPartitionBackfill against a running webserver) or in this "
                          "process, with a progress bar; --resume ID re-runs only what failed.")
    parser.add_argument("--from", dest="day_from", metavar="DAY", help="first local day")
    parser.add_argument("--to", dest="day_to", metavar="DAY",
                        help="last local day, included (default: --from)")
    parser.add_argument("--cameras", help="comma-separated camera ids (default: every camera)")
    parser.add_argument("--assets", help="comma-separated assets, or 'day' (site-wide: "
                        "adsb_states, adsb_rejected, weather_hourly) and 'camera-day' (the camera-"
                        "day job's); default: day,camera-day")
    parser.add_argument("--url", default=None, help=f"the webserver (default: ${URL_ENV_VAR} or "
                        f"{DEFAULT_URL})")
    parser.add_argument("--in-process", action="store_true",
                        help="no server: one dg.materialize per partition here, into the "
                             "project's instance")
    parser.add_argument("--resume", metavar="ID",
                        help="re-run only the failed partitions of backfill ID")
    parser.add_argument("--no-wait", action="store_true", help="launch, print the id, return")
    parser.add_argument("--json", action="store_true", help="the outcome as JSON on stdout")


def run(args) -> int:
    """0: every asset partition materialized; 1: some failed (listed, with the --resume
    command); 2: nothing could be launched (bad arguments, no server, unknown id)."""
    args.url = args.url or os.environ.get(URL_ENV_VAR) or DEFAULT_URL
    try:
        if args.resume and (args.day_from or args.day_to or args.cameras or args.assets):
            raise BackfillError("--resume ID re-runs ID's own partitions: no --from/--to/"
                                "--cameras/--assets with it")
        if not args.resume and not args.day_from:
            raise BackfillError("give --from DAY [--to DAY], or --resume ID")
        return _in_process(args) if args.in_process else _graphql(args)
    except BackfillError as exc:
        print(f"dalek backfill: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
