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
        for asset in ("video_segments", "recording_efficiency", "adsb_projections",
                      "adsb_matches"):
            done = instance.get_materialized_partitions(dg.AssetKey(asset))
            assert len(done) == len(camera_days), (asset, done)
        for asset in ("adsb_states", "weather_hourly"):
            done = instance.get_materialized_partitions(dg.AssetKey(asset))
            assert sorted(done) == [d.isoformat() for d in manifest.days], (asset, done)
        assert instance.get_latest_materialization_event(dg.AssetKey("acceptance_efficiency"))
        # the weekly refit ran for each camera's week (2024-01-15 is a Monday)
        weeks = instance.get_materialized_partitions(dg.AssetKey("extrinsic_refit"))
        assert weeks == {f"{c}|2024-01-15" for c in manifest.cameras}, weeks
    # The ADS-B evaluation ran end to end and the report reads it back (items 6 and 9).
    quantities = dict(r.split(",", 1) for r in sql(
        "select quantity, k || '/' || n from acceptance_efficiency"))
    assert set(quantities) >= {"acceptance", "efficiency", "frame_efficiency"}
    report = subprocess.run([str(BIN / "dalek"), "report", "adsb", "--out", str(tmp_path / "r"),
                             "--warehouse", str(warehouse)], capture_output=True, text=True,
                            env=env)
    assert report.returncode == 0, report.stderr
    assert (tmp_path / "r" / "adsb_eff.png").stat().st_size > 10_000
    assert "slant_range_km" in demo.stdout or "km_from" in demo.stdout
