"""``dalek backfill`` (issue 13, item 1): in process and over GraphQL against a real `dagster dev`,
and ``--resume`` after a real failure: one camera-day's ``detections`` partition path is taken by
a file (a blocked disk path; the tests run as root, so a chmod would not stop a write), the
backfill fails there only, the file is removed, and the resume re-runs only what did not
materialize. Nothing lost (every partition's data version equals that of a backfill without the
failure), nothing duplicated (one materialization per asset partition; what the first backfill
wrote is not rewritten)."""

import argparse
import contextlib
import io
import json
import shutil
from collections import Counter
from datetime import date
from pathlib import Path

import dagster as dg
import pytest

from dalek_assets import backfill
from dalek_assets.defs.schedules import CAMERA_DAY_ASSETS, SITE_DAY_ASSETS
from dalek_assets.devserver import dagster_dev
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.warehouse.store import Warehouse

ROOT = Path(__file__).resolve().parents[1]
DAY = date(2024, 1, 15)
CAMERAS = (1, 2)
KEYS = {**{a: [DAY.isoformat()] for a in SITE_DAY_ASSETS},
        **{a: [f"{c}|{DAY}" for c in CAMERAS] for a in CAMERA_DAY_ASSETS}}
#: What camera 2 still needs once its detections failed: detections and everything after them.
AFTER_DETECTIONS = {"detections", "detection_segments", "tracks", "trajectories",
                    "adsb_projections", "adsb_matches"}


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("backfill-cli") / "archive"
    simulate_archive(root, "demo", seed=3, cameras=list(CAMERAS), days=1, hours=(0,),
                     segments_per_hour=1, segment_seconds=2)
    return root


def _cli(capsys, *argv: str) -> tuple[int, dict, str]:
    """``dalek backfill ARGV --json``: exit status, the JSON outcome, the progress (stderr)."""
    parser = argparse.ArgumentParser()
    backfill.add_arguments(parser)
    rc = backfill.run(parser.parse_args([*argv, "--json"]))
    out = capsys.readouterr()
    return rc, json.loads(out.out), out.err


def _setting(monkeypatch, tmp_path: Path, name: str, archive: Path) -> Path:
    """A fresh instance and warehouse for an in-process backfill: the warehouse root."""
    home = tmp_path / name / "home"
    home.mkdir(parents=True)
    (home / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    monkeypatch.setenv("DALEK_ARCHIVE", str(archive))
    monkeypatch.setenv("DALEK_WAREHOUSE", str(tmp_path / name / "warehouse"))
    return tmp_path / name / "warehouse"


def _block(warehouse: Path, camera: int) -> Path:
    """A file where camera ``camera``'s detections partition folder must go: its write fails."""
    path = Warehouse(warehouse).partition_dir("detections", {"camera": camera, "day": DAY})
    path.parent.mkdir(parents=True)
    path.write_text("not a partition folder\n")
    return path


def _lineage(warehouse: Path) -> dict[tuple[str, str], dict]:
    """(asset, partition key) -> the partition file's footer (data version, run id, rows)."""
    wh, out = Warehouse(warehouse), {}
    for asset, keys in KEYS.items():
        for key in keys:
            camera, _, day = key.rpartition("|")
            partition = {"day": date.fromisoformat(day), **({"camera": int(camera)}
                                                             if camera else {})}
            out[asset, key] = wh.partition_info(asset, partition)
    return out


def _materializations(instance: dg.DagsterInstance) -> Counter:
    return Counter((asset, r.partition_key) for asset in KEYS for r in
                   instance.fetch_materializations(dg.AssetKey(asset), limit=100).records)


ONCE = Counter({(a, k): 1 for a, keys in KEYS.items() for k in keys})


def _reference(capsys, monkeypatch, tmp_path, archive) -> dict:
    """Data versions of a backfill of the same partitions without the failure."""
    warehouse = _setting(monkeypatch, tmp_path, "clean", archive)
    rc, out, err = _cli(capsys, "--from", DAY.isoformat(), "--cameras", "1,2", "--in-process")
    assert rc == 0 and out["status"] == "COMPLETED_SUCCESS", out
    assert out["targeted"] == out["materialized"] == len(ONCE) and out["failed"] == 0
    # the progress bar, one line per change off a terminal, ends at every partition done
    assert f"{len(ONCE)}/{len(ONCE)} materialized, 0 failed, 0 in progress" in err
    with dg.DagsterInstance.get() as instance:
        assert _materializations(instance) == ONCE
        runs = instance.get_run_records(
            filters=dg.RunsFilter(tags={backfill.BACKFILL_TAG: out["backfill_id"]}))
        assert len(runs) == 1 + len(CAMERAS)  # the day, then one run per camera-day
    versions = {k: v["data_version"] for k, v in _lineage(warehouse).items()}
    assert all(versions.values())
    return versions


def _check_resumed(warehouse: Path, before: dict, reference: dict) -> None:
    after = _lineage(warehouse)
    # nothing lost: the same content as the backfill that never failed
    assert {k: v["data_version"] for k, v in after.items()} == reference
    # nothing redone: what the failed backfill wrote is the file it wrote
    written = {k: v for k, v in before.items() if v is not None}
    assert set(before) - set(written) == {(a, f"2|{DAY}") for a in AFTER_DETECTIONS}
    assert all(after[k]["run_id"] == v["run_id"] for k, v in written.items())


def test_in_process_backfill_and_resume(archive, tmp_path, monkeypatch, capsys):
    reference = _reference(capsys, monkeypatch, tmp_path, archive)
    warehouse = _setting(monkeypatch, tmp_path, "resumed", archive)
    blocked = _block(warehouse, camera=2)
    rc, first, _ = _cli(capsys, "--from", DAY.isoformat(), "--cameras", "1,2", "--in-process")
    assert rc == 1 and first["status"] == "COMPLETED_FAILED"
    assert [(r["partition"], r["failed_steps"]) for r in first["failed_runs"]] == [
        (f"2|{DAY}", ["detections"])]
    assert first["resume"] == f"dalek backfill --resume {first['backfill_id']} --in-process"
    assert first["failed"] == len(AFTER_DETECTIONS)
    blocked.unlink()
    before = _lineage(warehouse)
    rc, second, _ = _cli(capsys, "--resume", first["backfill_id"], "--in-process")
    assert rc == 0 and second["status"] == "COMPLETED_SUCCESS", second
    assert set(second["assets"]) == AFTER_DETECTIONS
    assert second["targeted"] == second["materialized"] == len(AFTER_DETECTIONS)
    _check_resumed(warehouse, before, reference)
    with dg.DagsterInstance.get() as instance:
        assert _materializations(instance) == ONCE
    # resuming again finds nothing left to do
    rc, third, _ = _cli(capsys, "--resume", first["backfill_id"], "--in-process")
    assert rc == 0 and third["targeted"] == 0


@pytest.mark.slow
def test_graphql_backfill_of_two_camera_days_and_resume(archive, tmp_path, monkeypatch, capsys):
    reference = _reference(capsys, monkeypatch, tmp_path, archive)
    project, warehouse = tmp_path / "project", tmp_path / "warehouse"
    project.mkdir()
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    blocked = _block(warehouse, camera=2)
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)}
    with dagster_dev(project, env) as dev:
        rc, first, err = _cli(capsys, "--from", DAY.isoformat(), "--cameras", "1,2",
                              "--url", dev.url)
        assert rc == 1 and first["status"] == "COMPLETED_FAILED", first
        assert first["url"] == f"{dev.url}/runs/b/{first['backfill_id']}"
        assert {r["partition"] for r in first["failed_runs"]} == {f"2|{DAY}"}
        assert all("detections" in r["failed_steps"] for r in first["failed_runs"])
        assert first["assets"]["video_segments"] == {
            "targeted": 2, "materialized": 2, "failed": 0, "in_progress": 0}
        assert "in progress  REQUESTED" in err  # the bar followed it while it ran
        blocked.unlink()
        before = _lineage(warehouse)
        rc, second, _ = _cli(capsys, "--resume", first["backfill_id"], "--url", dev.url)
        assert rc == 0 and second["status"] == "COMPLETED_SUCCESS", second
        assert second["resumed_from"] == first["backfill_id"] != second["backfill_id"]
        assert {a for a, c in second["assets"].items() if c["targeted"]} == AFTER_DETECTIONS
        assert second["targeted"] == second["materialized"] == len(AFTER_DETECTIONS)
        # resuming the first again goes to its resume, which left nothing to do: no new runs
        # (Dagster's FROM_FAILURE of the first alone would re-run what the resume made)
        rc, third, err = _cli(capsys, "--resume", first["backfill_id"], "--url", dev.url)
        assert rc == 0 and third["backfill_id"] == second["backfill_id"], third
        assert third["targeted"] == 0 and "nothing to re-run" in err
    _check_resumed(warehouse, before, reference)
    with contextlib.chdir(project), dg.DagsterInstance.from_config(str(project)) as instance:
        assert _materializations(instance) == ONCE


def test_progress_bar_on_a_terminal_and_off_it():
    counts = backfill.Counts(targeted=10, materialized=5, failed=1, in_progress=2)
    line = backfill.render(counts, "REQUESTED", 75.0, width=10)
    assert line == ("[#####x~~..] 5/10 materialized, 1 failed, 2 in progress  REQUESTED  1:15")
    tty, log = io.StringIO(), io.StringIO()
    for stream, is_tty in ((tty, True), (log, False)):
        bar = backfill.ProgressBar(stream, tty=is_tty)
        for c in (counts, counts, backfill.Counts(10, 10, 0, 0)):
            bar.update(c, "REQUESTED")
        bar.close()
    assert tty.getvalue().count("\r") == 3 and tty.getvalue().endswith("\n")
    assert tty.getvalue().count("\n") == 1
    assert log.getvalue().count("\n") == 2 and "\r" not in log.getvalue()  # a line per change


def test_plan_splits_day_and_camera_day_assets(capsys):
    parser = argparse.ArgumentParser()
    backfill.add_arguments(parser)
    args = parser.parse_args(["--from", "2024-01-10", "--to", "2024-01-12", "--cameras", "3,1",
                              "--assets", "adsb_states,detections"])
    plan = backfill.plan_of(args)
    # multi-assets come whole: their outputs are computed together
    assert plan.day_assets == ["adsb_rejected", "adsb_states"]
    assert plan.camera_day_assets == ["detection_segments", "detections"]
    selectors = {s["assetKey"]["path"][0]: s["partitions"]["ranges"]
                 for s in plan.partitions_by_assets()}
    assert selectors["adsb_states"] == [{"start": "2024-01-10", "end": "2024-01-12"}]
    assert selectors["detections"] == [{"start": "1|2024-01-10", "end": "1|2024-01-12"},
                                       {"start": "3|2024-01-10", "end": "3|2024-01-12"}]
    assert [k for _, k in plan.runs()][:4] == ["2024-01-10", "2024-01-11", "2024-01-12",
                                               "1|2024-01-10"]
    default = backfill.plan_of(parser.parse_args(["--from", "2024-01-10"]))
    assert default.day_assets == sorted(SITE_DAY_ASSETS)
    assert default.camera_day_assets == sorted(CAMERA_DAY_ASSETS) and len(default.cameras) == 8
    for bad in (["--from", "2024-01-12", "--to", "2024-01-10"], ["--from", "2024-01-10",
                "--cameras", "9"], ["--from", "2024-01-10", "--assets", "census_density"],
                ["--from", "1999-01-01"], ["--resume", "abc", "--from", "2024-01-10"], []):
        assert backfill.run(parser.parse_args(bad)) == 2
    assert capsys.readouterr().err.count("dalek backfill: ") == 6
    # no server there: exit 2 with what to do, not a traceback
    assert backfill.run(parser.parse_args(["--from", "2024-01-10", "--url",
                                           "http://127.0.0.1:9"])) == 2
    assert "--in-process" in capsys.readouterr().err
