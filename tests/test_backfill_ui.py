"""A backfill launched the way the UI launches it: `dagster dev` with the project's dagster.yaml
(queued run coordinator, two runs at a time), a GraphQL `launchPartitionBackfill` over four
camera-day partitions, runs executed by the daemon in their own processes."""

import shutil
from pathlib import Path

import pytest

from dalek_assets.devserver import dagster_dev
from dalek_assets.warehouse.store import Warehouse
from tests.conftest import DAY, build_faulty_day

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_ui_backfill_of_four_camera_days(tmp_path):
    project = tmp_path / "project"
    project.mkdir()
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    archive, warehouse = tmp_path / "archive", tmp_path / "warehouse"
    for camera in (1, 2, 3, 4):
        build_faulty_day(archive, camera)
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)}
    with dagster_dev(project, env) as dev:
        info = dev.graphql("{ instance { runQueueConfig { maxConcurrentRuns } } }")
        assert info["instance"]["runQueueConfig"]["maxConcurrentRuns"] == 2
        backfill = dev.launch_backfill([f"{c}|{DAY}" for c in (1, 2, 3, 4)],
                                       ["video_segments", "recording_efficiency"])
        runs = dev.wait_for_backfill(backfill)
        # cheap assets backfill in chunks (defs/automation.py): the four camera-days, one run
        assert [r["status"] for r in runs] == ["SUCCESS"]
        # The checks ran in the runs and are visible per asset (the UI's Checks tab).
        checks = dev.graphql('{ assetNodes(assetKeys: [{path: ["video_segments"]}]) '
                             '{ assetChecksOrError { ... on AssetChecks { checks { name '
                             'executionForLatestMaterialization { status } } } } } }')
        found = {c["name"]: c["executionForLatestMaterialization"]["status"]
                 for c in checks["assetNodes"][0]["assetChecksOrError"]["checks"]}
        assert found == {"schema": "SUCCEEDED", "keys": "SUCCEEDED", "ranges": "SUCCEEDED",
                         "inputs_unchanged": "SUCCEEDED"}
    wh = Warehouse(warehouse)
    assert wh.query("select camera, count(*) from video_segments group by 1 order by 1")[1] == [
        (1, 7), (2, 7), (3, 7), (4, 7)]
    assert wh.query("select count(*) from recording_efficiency")[1] == [(4,)]
    # The project's dagster.yaml keeps the run history inside the project folder.
    assert (project / ".dagster" / "storage").is_dir()
