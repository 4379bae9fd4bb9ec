"""A backfill launched the way the UI launches it: `dagster dev` with the project's dagster.yaml
(queued run coordinator, two runs at a time), a GraphQL `launchPartitionBackfill` over four
camera-day partitions, runs executed by the daemon in their own processes."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from dalek_assets.warehouse.store import Warehouse
from tests.conftest import DAY, build_faulty_day

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _graphql(port: int, query: str) -> dict:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}/graphql", data=json.dumps({"query": query}).encode(),
        headers={"content-type": "application/json"},
    )
    with urllib.request.urlopen(req, timeout=30) as resp:
        return json.loads(resp.read())["data"]


@pytest.mark.slow
def test_ui_backfill_of_four_camera_days(tmp_path):
    project = tmp_path / "project"
    project.mkdir()
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    archive, warehouse = tmp_path / "archive", tmp_path / "warehouse"
    for camera in (1, 2, 3, 4):
        build_faulty_day(archive, camera)
    env = {k: v for k, v in os.environ.items() if k != "DAGSTER_HOME"}
    env.update(DALEK_ARCHIVE=str(archive), DALEK_WAREHOUSE=str(warehouse))
    port = _free_port()
    server = subprocess.Popen(
        [str(BIN / "dagster"), "dev", "-m", "dalek_assets.definitions", "-p", str(port)],
        cwd=project, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                info = _graphql(port, "{ instance { runQueueConfig { maxConcurrentRuns } } }")
                break
            except OSError:
                assert time.monotonic() < deadline, "dagster dev did not come up"
                time.sleep(1)
        assert info["instance"]["runQueueConfig"]["maxConcurrentRuns"] == 2
        keys = json.dumps([f"{c}|{DAY}" for c in (1, 2, 3, 4)])
        launched = _graphql(port, f"""mutation {{ launchPartitionBackfill(backfillParams: {{
            partitionNames: {keys},
            assetSelection: [{{path: ["video_segments"]}}, {{path: ["recording_efficiency"]}}]
            }}) {{ __typename ... on LaunchBackfillSuccess {{ backfillId }}
                   ... on PythonError {{ message }} }} }}""")["launchPartitionBackfill"]
        assert launched["__typename"] == "LaunchBackfillSuccess", launched
        deadline = time.monotonic() + 300
        while True:
            runs = _graphql(port, "{ runsOrError { ... on Runs { results { status } } } }")
            statuses = [r["status"] for r in runs["runsOrError"]["results"]]
            if len(statuses) == 4 and all(s in ("SUCCESS", "FAILURE", "CANCELED")
                                          for s in statuses):
                break
            assert time.monotonic() < deadline, statuses
            time.sleep(2)
        assert statuses == ["SUCCESS"] * 4
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
    wh = Warehouse(warehouse)
    assert wh.query("select camera, count(*) from video_segments group by 1 order by 1")[1] == [
        (1, 7), (2, 7), (3, 7), (4, 7)]
    assert wh.query("select count(*) from recording_efficiency")[1] == [(4,)]
    # The project's dagster.yaml keeps the run history inside the project folder.
    assert (project / ".dagster" / "storage").is_dir()
