"""video_segments and recording_efficiency materialized by a real Dagster instance into a real
warehouse: bad files are recorded, not fatal; re-runs replace; parallel runs never collide."""

import os
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import pytest

from dalek_assets.defs import versions
from dalek_assets.defs.ingest_assets import recording_efficiency, video_segments
from dalek_assets.defs.resources import (
    ArchiveResource,
    SiteResource,
    WarehouseResource,
    default_resources,
)
from dalek_assets.ingest.schedule import expected_seconds
from dalek_assets.warehouse.store import Warehouse
from tests.conftest import DAY, SITE, build_faulty_day

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _resources(archive: Path, warehouse: Path) -> dict:
    return {
        "site": SiteResource(),
        "archive": ArchiveResource(root=str(archive)),
        "warehouse": WarehouseResource(root=str(warehouse)),
    }


def _materialize(instance, archive, warehouse, key):
    return dg.materialize(
        [video_segments, recording_efficiency], partition_key=key, instance=instance,
        resources=_resources(archive, warehouse),
    )


def test_bad_files_are_recorded_and_the_partition_succeeds(faulty_archive, tmp_path):
    warehouse = tmp_path / "warehouse"
    key = f"1|{DAY}"
    with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
        result = _materialize(instance, faulty_archive, warehouse, key)
        assert result.success
        wh = Warehouse(warehouse)
        _, rows = wh.query("select file_name, status, reason, frame_count from video_segments "
                           "order by file_name")
        by_status = {}
        for name, status, reason, frames in rows:
            by_status.setdefault(status, []).append((name, reason, frames))
        assert len(by_status["ok"]) == 3 and all(f == 20 for _, _, f in by_status["ok"])
        for status in ("empty", "truncated", "corrupt", "wrong_resolution"):
            assert len(by_status[status]) == 1, (status, rows)
            assert by_status[status][0][1], f"{status} row has no reason"

        # Lineage on every row, metadata on every materialization.
        _, lin = wh.query("select distinct camera, day, dagster_run_id, code_version "
                          "from video_segments")
        version = versions.asset_code_versions(default_resources())["video_segments"]
        assert lin == [(1, DAY, result.run_id, version)] and len(version) == 12
        mat = instance.get_latest_materialization_event(
            dg.AssetKey("video_segments")).asset_materialization
        assert mat.partition == key
        assert mat.metadata["dagster/row_count"].value == 7
        assert {"dagster/column_schema", "path", "data_version", "code_version"} <= set(
            mat.metadata)
        assert mat.tags["dagster/data_version"] == mat.metadata["data_version"].value

        _, eff = wh.query("select segments_ok, segments_bad, recorded_s, expected_s, efficiency, "
                          "source from recording_efficiency")
        ok, bad, recorded, expected, efficiency, source = eff[0]
        assert (ok, bad, recorded) == (3, 4, 6.0)
        assert expected == expected_seconds(SITE, 1, DAY) == 16 * 3600
        assert efficiency == pytest.approx(6.0 / expected)
        assert source.endswith("video_segments/camera=1/day=2024-01-10/data.parquet")

        # Re-materializing replaces the partition: same rows, same data version.
        again = _materialize(instance, faulty_archive, warehouse, key)
        assert again.success
        assert wh.query("select count(*) from video_segments")[1] == [(7,)]
        assert wh.query("select count(*) from recording_efficiency")[1] == [(1,)]
        mat2 = instance.get_latest_materialization_event(
            dg.AssetKey("video_segments")).asset_materialization
        assert mat2.metadata["data_version"].value == mat.metadata["data_version"].value


def test_a_day_without_recordings_is_an_empty_partition(tmp_path):
    archive = tmp_path / "archive"
    archive.mkdir()
    with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
        assert _materialize(instance, archive, tmp_path / "wh", f"2|{DAY}").success
    wh = Warehouse(tmp_path / "wh")
    assert wh.query("select count(*) from video_segments")[1] == [(0,)]
    assert wh.query("select efficiency from recording_efficiency")[1] == [(0.0,)]


def test_four_partitions_in_parallel_processes_while_querying(tmp_path):
    archive, warehouse, home = tmp_path / "archive", tmp_path / "warehouse", tmp_path / "home"
    home.mkdir()
    (home / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    # The instance exists before a backfill starts (as after `dagster dev` or `dalek demo`):
    # create its SQLite storage once so four processes do not race to create the schema.
    dg.DagsterInstance.from_config(str(home)).dispose()
    for camera in (1, 2, 3, 4, 5):
        build_faulty_day(archive, camera)
    env = {**os.environ, "DAGSTER_HOME": str(home), "DALEK_ARCHIVE": str(archive),
           "DALEK_WAREHOUSE": str(warehouse)}

    def materialize(camera):
        return subprocess.Popen(
            [str(BIN / "dagster"), "asset", "materialize", "-m", "dalek_assets.definitions",
             "--select", "video_segments", "--partition", f"{camera}|{DAY}"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )

    def sql(query):
        return subprocess.run([str(BIN / "dalek"), "sql", query, "--warehouse", str(warehouse),
                               "--format", "csv"], capture_output=True, text=True, env=env)

    # Camera 5 first, so that the table's view exists; then four cameras at once.
    assert materialize(5).wait() == 0
    procs = [materialize(camera) for camera in (1, 2, 3, 4)]
    counts = []
    while any(p.poll() is None for p in procs):
        q = sql("select count(*) from video_segments")
        assert q.returncode == 0, q.stderr  # never a lock error while they write
        counts.append(int(q.stdout.split()[1]))
        time.sleep(0.1)
    outputs = [p.communicate()[0] for p in procs]
    for p, out in zip(procs, outputs, strict=True):
        assert p.returncode == 0, out
        assert "lock" not in out.lower(), out
    assert counts and all(c in (7, 14, 21, 28, 35) for c in counts), counts  # whole partitions
    q = sql("select camera, count(*) from video_segments group by 1 order by 1")
    assert q.returncode == 0, q.stderr
    assert q.stdout.split() == ["camera,count_star()", "1,7", "2,7", "3,7", "4,7", "5,7"]
