"""`dalek demo` end to end: simulate, materialize every asset, query the result."""

import os
import subprocess
import sys
from pathlib import Path

import dagster as dg
import pytest

from dalek_assets.synthetic.archive import load_manifest

BIN = Path(sys.executable).parent


@pytest.mark.slow
def test_demo_materializes_every_simulated_file(tmp_path):
    home, archive, warehouse = tmp_path / "home", tmp_path / "archive", tmp_path / "warehouse"
    home.mkdir()
    (home / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    env = {**os.environ, "DAGSTER_HOME": str(home)}
    demo = subprocess.run(
        [str(BIN / "dalek"), "demo", "--archive", str(archive), "--warehouse", str(warehouse)],
        capture_output=True, text=True, env=env,  # no timeout: a loaded machine is slow
    )
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert "dagster dev" in demo.stdout and "dalek sql" in demo.stdout

    manifest = load_manifest(archive)
    on_disk = sorted(p for p in archive.glob("cam*/*/*") if p.is_file())
    assert len(on_disk) == len(manifest.files()) > 0

    def sql(query):
        out = subprocess.run([str(BIN / "dalek"), "sql", query, "--warehouse", str(warehouse),
                              "--format", "csv"], capture_output=True, text=True, env=env)
        assert out.returncode == 0, out.stderr
        return out.stdout.splitlines()[1:]

    assert sql("select count(*) from video_segments") == [str(len(on_disk))]
    camera_days = {(r.camera, r.day) for r in manifest.records}
    assert len(sql("select * from recording_efficiency")) == len(camera_days)
    # Statuses the simulator planned are the statuses the ingest found.
    planned = sorted(f"{r.path.split('/')[-1]},{r.expected_status}" for r in manifest.files())
    assert sorted(sql("select file_name, status from video_segments")) == planned

    with dg.DagsterInstance.from_config(str(home)) as instance:
        for asset in ("video_segments", "recording_efficiency"):
            done = instance.get_materialized_partitions(dg.AssetKey(asset))
            assert len(done) == len(camera_days), (asset, done)
