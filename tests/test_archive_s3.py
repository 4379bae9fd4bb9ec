"""The archive on object storage: a real S3 server (moto's server mode, on loopback, started
here) holding a copy of a real archive (real mp4 segments). Listing by prefix gives what the
local archive gives; a real Dagster materialization of ``video_segments`` and ``detections`` from
``s3://`` gives the local run's data; bad and missing objects are recorded, never fatal; the
archive sensor requests only the camera-days whose objects changed."""

from __future__ import annotations

import logging
import tempfile
import time
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import dagster as dg
import pyarrow as pa
import pyarrow.fs as pafs
import pytest

from dalek_assets.defs.checks import video_segments_inputs_unchanged
from dalek_assets.defs.detection_assets import detections
from dalek_assets.defs.ingest_assets import video_segments
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.defs.sensors import CHANGE_TAG, SensorSettings, build_archive_sensor, scan_tick
from dalek_assets.ingest.archive import day_folders, list_segments
from dalek_assets.ingest.archive_store import ArchiveRoot, open_local
from dalek_assets.ingest.probe import iter_frames
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.warehouse.store import VOLATILE, Warehouse, data_version_of
from tests.conftest import DAY, SITE, build_faulty_day, write_segment
from tests.s3server import s3_server  # noqa: F401  (the fixture, found by name)

T0 = datetime(DAY.year, DAY.month, DAY.day, 6, 0, tzinfo=UTC)
NEXT = DAY + timedelta(days=1)
SIM_DAY = date(2024, 1, 15)  # the demo preset's first day


@pytest.fixture
def s3(request):
    """The loopback S3 server of tests/s3server.py, its AWS variables set for the test."""
    server = request.getfixturevalue("s3_server")
    with server.environ():
        yield server


def _key(uri: str) -> str:
    return uri.removeprefix("s3://")


def _upload(s3, local: Path, name: str) -> str:
    """A copy of the local archive under a fresh prefix; its URI."""
    uri = s3.uri(name)
    pafs.copy_files(str(local), _key(uri), source_filesystem=pafs.LocalFileSystem(),
                    destination_filesystem=s3.filesystem())
    return uri


def _view(found, root) -> list[tuple]:
    """A listing as root-independent tuples (relative path, camera, start, error, size)."""
    store = ArchiveRoot(root)
    return [(store.relative(f.path), f.camera, f.start_utc, f.error,
             store.size(f.path, f.size)) for f in found]


def test_uri_forms(s3):
    # what Path() makes of a URI still names the same root
    assert ArchiveRoot(str(Path("s3://b/p/"))).uri == ArchiveRoot("s3://b/p").uri == "s3://b/p"
    assert ArchiveRoot(Path("/data/archive")).root == Path("/data/archive")
    with pytest.raises(ValueError, match="names a bucket"):
        ArchiveRoot("s3://")


def test_listing_by_prefix_equals_the_local_listing(s3, tmp_path, caplog):
    local = tmp_path / "archive"
    build_faulty_day(local, camera=1)
    write_segment(local, 2, T0, seed=3)
    write_segment(local, 1, T0 + timedelta(days=1), seed=4)
    day1 = local / "cam1" / str(DAY)
    (day1 / ".cam1_partial.mp4").write_bytes(b"in progress")  # hidden: skipped
    (day1 / "notes.txt").write_text("not a segment")  # bad name: kept, with its error
    (day1 / "cam2_20240110T060000Z.mp4").write_bytes(b"x")  # another camera's file
    root = _upload(s3, local, "listing")
    caplog.set_level(logging.INFO, logger="werkzeug")
    for camera, day in [(1, DAY), (2, DAY), (1, NEXT), (2, NEXT), (3, DAY)]:
        caplog.clear()
        got = list_segments(root, SITE.archive.pattern, camera, day, tz=SITE.tz)
        want = list_segments(local, SITE.archive.pattern, camera, day, tz=SITE.tz)
        assert _view(got, root) == _view(want, local), (camera, day)
        assert all(f.size is not None for f in got)
        # one delimited listing of the camera-day's prefix, nothing above it
        lists = [r.getMessage() for r in caplog.records if "list-type=2" in r.getMessage()]
        prefix = _key(root).split("/", 1)[1]
        assert len(lists) == 1 and f"prefix={prefix}/cam{camera}/{day}/" in lists[0], lists
        assert "delimiter=/" in lists[0]
        assert ([ArchiveRoot(root).relative(p) for p in
                 day_folders(root, SITE.archive.pattern, camera, day)]
                == [p.relative_to(local).as_posix() for p in
                    day_folders(local, SITE.archive.pattern, camera, day)])
    assert len(list_segments(root, SITE.archive.pattern, 1, DAY, tz=SITE.tz)) == 9


def test_a_start_dependent_folder_is_listed_by_its_parent_prefix(s3, tmp_path):
    pattern = "cam{camera}/{day}/{start:%Y%m%dT%H%M%SZ}/segment.mp4"  # a folder per segment
    local = tmp_path / "hours"
    for minutes in (0, 65, 130, 24 * 60):
        start = T0 + timedelta(minutes=minutes)
        day = start.astimezone(SITE.tz).date()
        path = local / pattern.format(camera=1, day=day, start=start)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"y" * (minutes + 1))
    root = _upload(s3, local, "hours")
    for day in (DAY, NEXT):
        got = list_segments(root, pattern, 1, day, tz=SITE.tz)
        want = list_segments(local, pattern, 1, day, tz=SITE.tz)
        assert _view(got, root) == _view(want, local) and got
    assert len(day_folders(root, pattern, 1, DAY)) == 3


def _materialize(instance, root: str | Path, warehouse: Path, key: str):
    resources = {**default_resources(), "archive": ArchiveResource(root=str(root)),
                 "warehouse": WarehouseResource(root=str(warehouse))}
    return dg.materialize([video_segments, detections], partition_key=key, instance=instance,
                          resources=resources, selection=["video_segments", "detections",
                                                          "detection_segments"])


def _content_version(wh: Warehouse, table: str, partition: dict, drop=()) -> str:
    t = pa.Table.from_pandas(wh.read_partition(table, partition), preserve_index=False)
    return data_version_of(t.drop_columns([c for c in drop if c in t.column_names]))


@pytest.mark.slow
def test_materialized_from_s3_equals_from_the_local_archive(s3, tmp_path, monkeypatch):
    """A simulated camera-day (4 rendered 10-s segments, aircraft in view) plus a faulty set
    (3 noise segments, an empty, a truncated, a garbage and a 320x256 file), through the
    packaged detector from the local folder and from its copy on S3."""
    local = tmp_path / "archive"
    simulate_archive(local, "demo", seed=3, cameras=[1], days=1, hours=(0, 12),
                     segments_per_hour=2, segment_seconds=10, pipeline_inputs=False)
    build_faulty_day(local, camera=1, day=SIM_DAY)
    root = _upload(s3, local, "materialize")
    spool = tmp_path / "spool"
    spool.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(spool))  # where open_local copies objects
    key, part = f"1|{SIM_DAY}", {"camera": 1, "day": SIM_DAY}
    with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
        assert _materialize(instance, local, tmp_path / "wh_local", key).success
        assert list(spool.iterdir()) == []
        result = _materialize(instance, root, tmp_path / "wh_s3", key)
        assert result.success
    assert list(spool.iterdir()) == []  # every temporary copy deleted
    a, b = Warehouse(tmp_path / "wh_local"), Warehouse(tmp_path / "wh_s3")
    for table in ("detections", "detection_segments"):
        assert (a.partition_info(table, part)["data_version"]
                == b.partition_info(table, part)["data_version"]), table
    assert b.partition_info("detections", part)["rows"] > 0
    segs_a, segs_b = (w.read_partition("video_segments", part) for w in (a, b))
    # the same rows but `path`, which says where the file is: the archive root, then `source`
    assert (segs_b["path"] == root + "/" + segs_b["source"]).all()
    assert (segs_a["path"] == [str(local / s) for s in segs_a["source"]]).all()
    assert (_content_version(a, "video_segments", part, {"path", *VOLATILE})
            == _content_version(b, "video_segments", part, {"path", *VOLATILE}))
    statuses = segs_b["status"].value_counts().to_dict()
    assert statuses.pop("ok") >= 3 + 3 and {"empty", "truncated", "corrupt",
                                            "wrong_resolution"} <= set(statuses)
    bad = segs_b[segs_b["status"] != "ok"]
    assert (bad["reason"].str.len() > 10).all() and not bad["reason"].str.contains(
        str(spool)).any()  # reasons name no temporary copy


@pytest.mark.slow
def test_a_missing_object_is_recorded_not_fatal(s3, tmp_path):
    local = tmp_path / "archive"
    files = build_faulty_day(local, camera=1)
    root = _upload(s3, local, "missing")
    gone = f"{_key(root)}/{files['ok1'].relative_to(local).as_posix()}"
    with pytest.raises(FileNotFoundError, match="no such object"), open_local(
            "s3://" + gone + ".nope"):
        pass
    local_frames = [f for _, f in iter_frames(files["ok0"])]
    s3_frames = [f for _, f in iter_frames(f"{root}/{files['ok0'].relative_to(local)}")]
    assert len(s3_frames) == 20 and all((x == y).all() for x, y in
                                        zip(local_frames, s3_frames, strict=True))
    key, part = f"1|{DAY}", {"camera": 1, "day": DAY}
    with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
        resources = {**default_resources(), "archive": ArchiveResource(root=root),
                     "warehouse": WarehouseResource(root=str(tmp_path / "wh"))}
        assert dg.materialize([video_segments], partition_key=key, instance=instance,
                              resources=resources).success
        assert _archive_unchanged(instance, resources).passed
        s3.filesystem().delete_file(gone)  # catalogued, then gone before detection
        check = _archive_unchanged(instance, resources)
        assert not check.passed
        assert check.metadata["stale_partitions"].value[0]["files_changed"] == [
            files["ok1"].relative_to(local).as_posix()]
        result = dg.materialize([video_segments, detections], partition_key=key,
                                instance=instance, resources=resources,
                                selection=["detections", "detection_segments"])
        assert result.success
    summary = Warehouse(tmp_path / "wh").read_partition("detection_segments", part)
    errors = dict(zip(summary["segment"], summary["error"], strict=True))
    assert errors[files["ok1"].name].startswith("ValueError: s3://" + gone)
    assert "no such object" in errors[files["ok1"].name]
    assert [e for n, e in errors.items() if n != files["ok1"].name] == ["", ""]
    assert int(summary.loc[summary["segment"] == files["ok0"].name, "frames_read"].iloc[0]) == 20


def _archive_unchanged(instance, resources):
    """The ``video_segments`` ``inputs_unchanged`` check (it lists the archive again)."""
    check = dg.AssetCheckKey(dg.AssetKey("video_segments"), "inputs_unchanged")
    result = dg.materialize([video_segments, video_segments_inputs_unchanged], instance=instance,
                            resources=resources, selection=dg.AssetSelection.checks(check))
    (evaluation,) = result.get_asset_check_evaluations()
    return evaluation


def _put(fs, key: str, size: int) -> None:
    with fs.open_output_stream(key) as out:
        out.write(b"s" * size)


def _name(camera: int, start: datetime) -> str:
    day = start.astimezone(SITE.tz).date()
    return SITE.archive.pattern.format(camera=camera, day=day, start=start)


def test_the_sensor_requests_only_the_camera_days_whose_objects_changed(s3, tmp_path):
    root = s3.uri("sensor")
    prefix, fs = _key(root), s3.filesystem()
    step = timedelta(minutes=5)
    k = {n: f"{c}|{d}" for n, (c, d) in
         {"a": (1, DAY), "b": (2, DAY), "c": (1, NEXT), "d": (2, NEXT), "e": (3, DAY)}.items()}
    names = {"a": [_name(1, T0)], "b": [_name(2, T0), _name(2, T0 + step)],
             "c": [_name(1, T0 + timedelta(days=1))],
             "d": [_name(2, T0 + timedelta(days=1)), _name(2, T0 + timedelta(days=1) + step)],
             "e": [_name(3, T0)]}
    for files in names.values():
        for n in files:
            _put(fs, f"{prefix}/{n}", 100)
    _put(fs, f"{prefix}/opensky/states_2024-01-10-06.csv.gz", 10)  # not the camera layout
    resources = {**default_resources(), "archive": ArchiveResource(root=root),
                 "warehouse": WarehouseResource(root=str(tmp_path / "warehouse"))}
    sensor = build_archive_sensor("s3_archive_sensor", settle_seconds=0)
    from dalek_assets.definitions import build_definitions

    defs = build_definitions(resources)
    with dg.instance_for_test() as instance:
        def tick(cursor):
            ctx = dg.build_sensor_context(instance=instance, cursor=cursor, definitions=defs,
                                          resources=resources)
            data = sensor.evaluate_tick(ctx)
            return {str(r.partition_key): r.tags[CHANGE_TAG] for r in data.run_requests}, data

        got, data = tick(None)
        assert got == dict.fromkeys(k.values(), "added")
        none, quiet = tick(data.cursor)
        assert none == {} and quiet.skip_message.startswith("no change; 5 camera-day(s)")

        time.sleep(1.1)  # LastModified has 1-s resolution
        _put(fs, f"{prefix}/{_name(1, T0 + step)}", 100)  # a: added object
        _put(fs, f"{prefix}/{names['b'][0]}", 100)  # b: replaced, same size (newer)
        fs.delete_file(f"{prefix}/{names['c'][0]}")  # c: its only object removed
        fs.delete_file(f"{prefix}/{names['d'][1]}")  # d: one of two removed
        _put(fs, f"{prefix}/cam1/{DAY}/.cam1_partial.mp4", 5)  # hidden: ignored
        got, data = tick(quiet.cursor)
        assert got == {k["a"]: "changed", k["b"]: "changed", k["c"]: "removed",
                       k["d"]: "changed"}
        none, quiet = tick(data.cursor)
        assert none == {} and "4 camera-day(s) unchanged" in quiet.skip_message


def test_a_flat_s3_layout_attributes_each_object_by_its_name(s3):
    pattern = "cam{camera}_{start:%Y%m%dT%H%M%SZ}.mp4"
    root = s3.uri("flat")
    fs = s3.filesystem()
    for camera, start in [(1, T0), (1, T0 + timedelta(days=1)), (2, T0)]:
        _put(fs, f"{_key(root)}/{pattern.format(camera=camera, start=start)}", 10)
    _put(fs, f"{_key(root)}/readme.txt", 3)
    res = scan_tick(root, pattern, SITE.tz, None, SensorSettings(settle_seconds=0),
                    lambda key: "yes", now=time.time() + 5)
    assert sorted(c.key for c in res.changes) == [f"1|{DAY}", f"1|{NEXT}", f"2|{DAY}"]
    assert res.counts["unattributed"] == 1
    found = list_segments(root, pattern, 1, DAY, tz=SITE.tz)  # as locally: the others' errors
    assert [f.start_utc for f in found if f.ok] == [T0] and len(found) == 3
