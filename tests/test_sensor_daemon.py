"""``archive_sensor`` end to end in a running daemon (issue 13, item 2): a real ``dagster dev``
(webserver + daemon, the project's ``dagster.yaml``), the sensor started over GraphQL as the UI's
toggle does, segment files added, replaced and removed on disk, and the ticks the daemon records
read back with the runs they created. The sensor must request exactly the changed camera-days,
each once: an extra or a missing partition, or one requested twice, fails.

The code location is ``tests/sensor_daemon_location.py``: the project's, with the sensor at test
speed (5 s ticks, 2 s settle). An in-place rewrite, which only a full scan finds, is left to
``tests/test_sensors.py`` (up to three more ticks here). The runs stay queued
(``max_concurrent_runs: 0`` in this test's copy of ``dagster.yaml``): what is tested is what the
sensor requested; running camera-day runs is the backfill tests' subject, and here it would only
cost minutes.
"""

import shutil
import time
from collections import Counter
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import dagster as dg
import pytest
import yaml

from dalek_assets.backfill import BackfillError, GraphQL
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.defs.sensors import CHANGE_TAG
from dalek_assets.devserver import dagster_dev
from tests.conftest import write_segment

ROOT = Path(__file__).resolve().parents[1]
LOCATION = "tests.sensor_daemon_location"
D1, D2, D3, D4 = (date(2024, 1, 10) + timedelta(days=k) for k in range(4))
#: Long enough for a loaded 2-core machine; the happy path takes a few ticks.
WAIT_S = 60
SELECTOR = {"repositoryName": "__repository__", "repositoryLocationName": LOCATION,
            "sensorName": "archive_sensor"}
START = """mutation($s: SensorSelector!) { startSensor(sensorSelector: $s) { __typename
  ... on Sensor { sensorState { status } } ... on PythonError { message } } }"""
TICKS = """query($s: SensorSelector!) { sensorOrError(sensorSelector: $s) { __typename
  ... on Sensor { sensorState { ticks(limit: 200) { status timestamp runKeys skipReason
  error { message } } } } } }"""
RUNS = """{ runsOrError(filter: {tags: [{key: "dagster/sensor_name", value: "archive_sensor"}]})
  { ... on Runs { results { status tags { key value } } } } }"""


def _at(day: date, k: int) -> datetime:
    """The k-th 5-minute slot from 06:00 UTC of local day ``day`` (01:00 local)."""
    return datetime(day.year, day.month, day.day, 6, 0, tzinfo=UTC) + k * timedelta(minutes=5)


def _ticks(client: GraphQL) -> list[dict]:
    """The ended ticks, oldest first (one in progress has status STARTED and no run keys)."""
    found = client(TICKS, s=SELECTOR)["sensorOrError"]
    return sorted((t for t in found["sensorState"]["ticks"] if t["status"] != "STARTED"),
                  key=lambda t: t["timestamp"])


def _requested(ticks: list[dict]) -> list[str]:
    """Camera-days the ticks requested, one entry per request (run key ``key@digest``)."""
    return [k.split("@", 1)[0] for t in ticks for k in t["runKeys"]]


def _wait_ticks(client: GraphQL, until, what: str) -> list[dict]:
    deadline = time.monotonic() + WAIT_S
    while True:
        ticks = _ticks(client)
        if until(ticks):
            return ticks
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} within {WAIT_S} s; ticks: {ticks}")
        time.sleep(1)


def _ingest(archive: Path, warehouse: Path, keys: list[str]) -> None:
    """``video_segments`` of ``keys``, materialized here (what the first tick compares with)."""
    from dalek_assets.definitions import build_definitions

    resources = {**default_resources(), "archive": ArchiveResource(root=str(archive)),
                 "warehouse": WarehouseResource(root=str(warehouse))}
    defs = build_definitions(resources)
    with dg.instance_for_test() as instance:
        for key in keys:
            assert dg.materialize([*defs.assets, *defs.asset_checks], selection="video_segments",
                                  partition_key=key, instance=instance,
                                  resources=resources).success


def _start_sensor(client: GraphQL) -> dict:
    deadline = time.monotonic() + WAIT_S
    while True:  # the code location may still be loading
        try:
            started = client(START, s=SELECTOR)["startSensor"]
        except BackfillError:
            started = {"__typename": "not answered"}
        if started["__typename"] == "Sensor":
            return started
        assert time.monotonic() < deadline, started
        time.sleep(1)


@pytest.mark.slow
def test_the_daemon_requests_exactly_the_changed_camera_days(tmp_path):
    archive, warehouse, project = tmp_path / "archive", tmp_path / "warehouse", tmp_path / "p"
    seg = {(c, d, k): write_segment(archive, c, _at(d, k), seed=10 * c + k)
           for c in (1, 2) for d in (D1, D2, D3) for k in (0, 1)}
    project.mkdir()
    config = yaml.safe_load((ROOT / "dagster.yaml").read_text())
    config["concurrency"]["runs"]["max_concurrent_runs"] = 0  # runs stay queued
    (project / "dagster.yaml").write_text(yaml.safe_dump(config))
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse),
           "PYTHONPATH": str(ROOT)}
    with dagster_dev(project, env, module=LOCATION, log=tmp_path / "dagster-dev.log",
                     wait=False) as dev:
        # while the server starts: every camera-day but 2|D3 catalogued, so the first tick
        # must request 2|D3 alone
        _ingest(archive, warehouse, ["1|2024-01-10", "2|2024-01-10", "1|2024-01-11",
                                     "2|2024-01-11", "1|2024-01-12"])
        dev.wait_until_up()
        client = GraphQL(dev.url)
        assert _start_sensor(client)["sensorState"]["status"] == "RUNNING"
        first = _wait_ticks(client, lambda t: t, "no first tick")
        assert _requested(first) == ["2|2024-01-12"], first

        write_segment(archive, 1, _at(D1, 2), seed=101)  # added to 1|D1
        replaced = write_segment(archive, 2, _at(D1, 0), frames=40, seed=102)  # renamed onto
        assert replaced == seg[2, D1, 0]
        seg[1, D2, 1].unlink()  # one of 1|D2's two files
        shutil.rmtree(seg[2, D2, 0].parent)  # all of 2|D2
        write_segment(archive, 1, _at(D4, 0), seed=104)  # a new camera-day, 1|D4
        write_segment(archive, 9, _at(D1, 0), seed=109)  # camera 9: not a partition
        expected = {"1|2024-01-10": "changed", "2|2024-01-10": "changed",
                    "1|2024-01-11": "changed", "2|2024-01-11": "removed",
                    "1|2024-01-13": "added"}
        ticks = _wait_ticks(client, lambda t: set(_requested(t)) >= expected.keys(),
                            "the changed camera-days were not all requested")
        n = len(ticks)  # then two more ticks, which request nothing
        ticks = _wait_ticks(client, lambda t: len(t) >= n + 2, "the sensor stopped ticking")
        runs = client(RUNS)["runsOrError"]["results"]
    assert not [t for t in ticks if t["status"] == "FAILURE"], ticks
    # every changed camera-day once, nothing else (2|D3: the first tick's)
    assert Counter(_requested(ticks)) == Counter([*expected, "2|2024-01-12"]), ticks
    # what the daemon launched: one queued run per request, the change kind in its tags
    launched = [{t["key"]: t["value"] for t in r["tags"]} for r in runs]
    assert sorted((t["dagster/partition"], t[CHANGE_TAG]) for t in launched) == sorted(
        [*expected.items(), ("2|2024-01-12", "added")])
    assert {r["status"] for r in runs} == {"QUEUED"}
    assert all(t["status"] == "SKIPPED" for t in ticks[n:]), ticks[n:]
    assert ticks[-1]["skipReason"].startswith("no change; 6 camera-day(s) unchanged"), ticks[-1]
    assert "1 outside the partitions" in ticks[-1]["skipReason"]  # camera 9
