"""A local ``dagster dev`` (webserver + daemon) driven over GraphQL, as the UI drives it.

Used where a backfill must run exactly as a person launches it from the UI (the backfill test,
the orchestration-overhead benchmark): the daemon picks up the backfill, the queued run
coordinator of ``dagster.yaml`` launches one run per camera-day, each in its own process.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

#: How long to wait for the server to answer or a backfill to end before calling it hung. Not a
#: speed requirement: a loaded 2-core machine is slow, a hang is forever.
HANG_S = 1800


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DagsterDev:
    """A running ``dagster dev`` on 127.0.0.1:``port``."""

    def __init__(self, port: int):
        self.port = port

    @property
    def url(self) -> str:
        """The webserver's address (``dalek backfill --url``)."""
        return f"http://127.0.0.1:{self.port}"

    def graphql(self, query: str) -> dict:
        req = urllib.request.Request(
            f"http://127.0.0.1:{self.port}/graphql", data=json.dumps({"query": query}).encode(),
            headers={"content-type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=120) as resp:
            body = json.loads(resp.read())
        if body.get("errors"):
            raise RuntimeError(f"GraphQL errors: {body['errors']}")
        return body["data"]

    def wait_until_up(self) -> dict:
        deadline = time.monotonic() + HANG_S
        while True:
            try:
                return self.graphql("{ instance { runQueueConfig { maxConcurrentRuns } } }")
            except OSError:
                if time.monotonic() > deadline:
                    raise TimeoutError("dagster dev did not come up") from None
                time.sleep(1)

    def launch_backfill(self, partitions: Sequence[str], assets: Sequence[str]) -> str:
        """``launchPartitionBackfill`` over ``partitions`` of ``assets``: the backfill id."""
        selection = ", ".join(f'{{path: ["{a}"]}}' for a in assets)
        launched = self.graphql(f"""mutation {{ launchPartitionBackfill(backfillParams: {{
            partitionNames: {json.dumps(list(partitions))}, assetSelection: [{selection}]
            }}) {{ __typename ... on LaunchBackfillSuccess {{ backfillId }}
                   ... on PythonError {{ message }} }} }}""")["launchPartitionBackfill"]
        if launched["__typename"] != "LaunchBackfillSuccess":
            raise RuntimeError(f"backfill not launched: {launched}")
        return launched["backfillId"]

    def wait_for_backfill(self, backfill_id: str) -> list[dict]:
        """Wait until the backfill has ended (the daemon launched every run it needs: chunked
        runs and one-partition runs alike) and its runs have ended; their ids and statuses."""
        deadline = time.monotonic() + HANG_S
        while True:
            status = self.graphql(
                f'{{ partitionBackfillOrError(backfillId: "{backfill_id}") '
                '{ ... on PartitionBackfill { status } } }')["partitionBackfillOrError"]["status"]
            if status not in ("REQUESTED", "CANCELING", "FAILING"):
                return self.wait_for_runs(1)
            if time.monotonic() > deadline:
                raise TimeoutError(f"backfill {backfill_id} did not end: {status}")
            time.sleep(2)

    def wait_for_runs(self, count: int) -> list[dict]:
        """Wait until ``count`` runs exist and all have ended; their ids and statuses."""
        deadline = time.monotonic() + HANG_S
        while True:
            runs = self.graphql("{ runsOrError { ... on Runs { results { runId status } } } }")
            results = runs["runsOrError"]["results"]
            if len(results) >= count and all(
                    r["status"] in ("SUCCESS", "FAILURE", "CANCELED") for r in results):
                return results
            if time.monotonic() > deadline:
                raise TimeoutError(f"runs did not end: {results}")
            time.sleep(2)


@contextlib.contextmanager
def dagster_dev(project: Path, env: Mapping[str, str], module: str = "dalek_assets.definitions",
                log: Path | None = None, wait: bool = True) -> Iterator[DagsterDev]:
    """``dagster dev -m MODULE`` in folder ``project`` (its dagster.yaml); ``module`` another code
    location (a test's), ``log`` a file for the server's and daemon's output (else discarded).
    ``wait=False`` yields at once: do other work while it starts, then ``dev.wait_until_up()``."""
    port = free_port()
    full_env = {k: v for k, v in os.environ.items() if k != "DAGSTER_HOME"}
    full_env.update(env)
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115 (closed below)
    server = subprocess.Popen(
        [str(Path(sys.executable).parent / "dagster"), "dev", "-m", module, "-p", str(port)],
        cwd=project, env=full_env, stdout=out, stderr=subprocess.STDOUT if log else out,
        start_new_session=True,
    )
    try:
        dev = DagsterDev(port)
        if wait:
            dev.wait_until_up()
        yield dev
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
        if log:
            out.close()
