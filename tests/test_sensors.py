"""``archive_sensor`` over a real archive on disk (real mp4 segments), evaluated by Dagster
(``build_sensor_context`` + ``evaluate_tick``, which also resolves each requested partition of
``camera_day_job``): it requests exactly the camera-days whose files were added, replaced or
removed, never the same state twice, and lets files still being written wait."""

from __future__ import annotations

import os
import shutil
import time
from datetime import UTC, datetime, timedelta

import dagster as dg
import pytest

from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.defs.sensors import (
    CHANGE_TAG,
    DEFAULT_SETTLE_SECONDS,
    ArchiveCursor,
    SensorSettings,
    archive_sensor,
    build_archive_sensor,
    scan_tick,
)
from dalek_assets.ingest.archive import segment_path
from tests.conftest import DAY, SITE, write_segment

T0 = datetime(DAY.year, DAY.month, DAY.day, 6, 0, tzinfo=UTC)
STEP = timedelta(minutes=5)
NEXT = DAY + timedelta(days=1)
K1, K1N, K2, K2N = f"1|{DAY}", f"1|{NEXT}", f"2|{DAY}", f"2|{NEXT}"


def _age(*paths, seconds: float) -> None:
    """Set mtimes ``seconds`` in the past: a change that happened after the previous tick's
    scan (the sensor's clock is the real one) but is older than the settle time."""
    t = time.time() - seconds
    for p in paths:
        os.utime(p, (t, t))


def _settled(*paths) -> None:
    _age(*paths, *{p.parent for p in paths}, seconds=DEFAULT_SETTLE_SECONDS + 0.5)


@pytest.fixture
def setup(tmp_path):
    """Three camera-days (1|DAY: two segments, 2|DAY and 1|NEXT: one each), all old."""
    from dalek_assets.definitions import build_definitions

    root = tmp_path / "archive"
    files = [write_segment(root, 1, T0, seed=1), write_segment(root, 1, T0 + STEP, seed=2),
             write_segment(root, 2, T0, seed=3),
             write_segment(root, 1, T0 + timedelta(days=1), seed=4)]
    _age(*files, *{f.parent for f in files}, seconds=3600)
    resources = {**default_resources(), "archive": ArchiveResource(root=str(root)),
                 "warehouse": WarehouseResource(root=str(tmp_path / "warehouse"))}
    with dg.instance_for_test() as instance:
        yield root, files, build_definitions(resources), resources, instance


def _tick(setup, cursor, sensor=archive_sensor):
    _, _, defs, resources, instance = setup
    ctx = dg.build_sensor_context(instance=instance, cursor=cursor, definitions=defs,
                                  resources=resources)
    data = sensor.evaluate_tick(ctx)
    return {str(r.partition_key): r for r in data.run_requests}, data


def test_first_tick_requests_every_camera_day_then_nothing(setup):
    got, data = _tick(setup, None)
    assert sorted(got) == [K1, K1N, K2]
    for key, req in got.items():
        assert req.run_key.startswith(f"{key}@") and req.tags[CHANGE_TAG] == "added"
        assert req.tags["dagster/partition"] == key  # resolved against camera_day_job
    assert archive_sensor.job_name == "camera_day_job"
    again, repeat = _tick(setup, None)  # the same state: the same run keys (deduplicated)
    assert {k: r.run_key for k, r in again.items()} == {k: r.run_key for k, r in got.items()}
    none, quiet = _tick(setup, data.cursor)
    assert none == {} and quiet.run_requests == []
    assert quiet.skip_message.startswith("no change; 3 camera-day(s) unchanged")
    assert "0 listed" in quiet.skip_message  # folder mtimes unchanged: nothing listed


def test_added_replaced_removed_request_only_their_camera_days(setup):
    root, files, *_ = setup
    _, data = _tick(setup, None)
    cursor = data.cursor

    added = [write_segment(root, 1, T0 + 2 * STEP, seed=5),  # a new segment of 1|DAY
             write_segment(root, 2, T0 + timedelta(days=1), seed=6)]  # a new camera-day
    _settled(*added)
    got, data = _tick(setup, cursor)
    assert {k: r.tags[CHANGE_TAG] for k, r in got.items()} == {K1: "changed", K2N: "added"}
    cursor = data.cursor

    size = files[3].stat().st_size  # replaced (the writer renames a new file onto it)
    replaced = write_segment(root, 1, T0 + timedelta(days=1), frames=40, seed=7)
    assert replaced == files[3] and replaced.stat().st_size != size
    _settled(replaced)
    got, data = _tick(setup, cursor)
    assert {k: r.tags[CHANGE_TAG] for k, r in got.items()} == {K1N: "changed"}
    cursor = data.cursor

    files[1].unlink()  # a removed file
    _age(files[1].parent, seconds=DEFAULT_SETTLE_SECONDS + 0.5)
    got, data = _tick(setup, cursor)
    assert {k: r.tags[CHANGE_TAG] for k, r in got.items()} == {K1: "changed"}
    cursor = data.cursor

    shutil.rmtree(files[2].parent)  # a whole camera-day folder gone
    got, data = _tick(setup, cursor)
    assert {k: r.tags[CHANGE_TAG] for k, r in got.items()} == {K2: "removed"}
    assert got[K2].run_key.startswith(f"{K2}@gone-")
    assert K2 not in ArchiveCursor.decode(data.cursor).days
    none, quiet = _tick(setup, data.cursor)
    assert none == {} and "3 camera-day(s) unchanged" in quiet.skip_message


def test_an_in_place_rewrite_is_found_by_the_full_scan(setup):
    """Rewriting a file in place changes its size and mtime, not its folder's mtime: the ticks
    that list only folders whose mtime moved miss it, the next full scan requests it."""
    root, files, *_ = setup
    sensor = build_archive_sensor("every_other", full_scan_every=2)
    _, data = _tick(setup, None, sensor)  # tick 0: full
    folder_mtime = files[2].parent.stat().st_mtime_ns
    files[2].write_bytes(files[0].read_bytes())  # in place: same inode, other content and size
    _age(files[2], seconds=DEFAULT_SETTLE_SECONDS + 0.5)
    assert files[2].parent.stat().st_mtime_ns == folder_mtime
    missed, data = _tick(setup, data.cursor, sensor)  # tick 1: changed folders only
    assert missed == {} and "(folders whose mtime moved)" in data.skip_message
    got, data = _tick(setup, data.cursor, sensor)  # tick 2: full
    assert sorted(got) == [K2] and got[K2].tags[CHANGE_TAG] == "changed"
    every, _ = _tick(setup, None, build_archive_sensor("always", full_scan_every=1))
    assert len(every) == 3


def test_a_file_still_being_written_waits(setup):
    root, *_ = setup
    _, data = _tick(setup, None)
    fresh = write_segment(root, 1, T0 + 3 * STEP, seed=8)  # mtime now
    for _ in range(2):
        got, data = _tick(setup, data.cursor)
        assert got == {}
        assert (f"1 waiting: files or folder changed in the last {DEFAULT_SETTLE_SECONDS} s"
                in data.skip_message)
        assert ArchiveCursor.decode(data.cursor).pending == {K1}
    _settled(fresh)
    got, data = _tick(setup, data.cursor)
    assert sorted(got) == [K1]
    # a writer's hidden temporary is not a segment: once the folder is quiet, nothing to do
    hidden = fresh.parent / f".{fresh.name}.partial"
    hidden.write_bytes(b"half a segment")
    got, waiting = _tick(setup, data.cursor)
    assert got == {} and "1 waiting" in waiting.skip_message
    _age(fresh.parent, seconds=DEFAULT_SETTLE_SECONDS + 0.5)
    got, quiet = _tick(setup, waiting.cursor)
    assert got == {} and quiet.skip_message.startswith("no change; 3 camera-day(s) unchanged")


def test_cursor_round_trips_and_a_foreign_cursor_starts_over(setup):
    c = ArchiveCursor(1765880000.125, {K1: "0a1b2c3d4e5f", K2N: "ffffffffffff"}, {K2N}, 4)
    text = c.encode()
    assert text.startswith("v1:") and ArchiveCursor.decode(text) == c
    assert ArchiveCursor.decode(None) is None and ArchiveCursor.decode("v1:garbage") is None
    assert ArchiveCursor.decode("2024-01-10") is None
    _, data = _tick(setup, None)
    decoded = ArchiveCursor.decode(data.cursor)
    assert sorted(decoded.days) == [K1, K1N, K2] and decoded.pending == set()
    assert ArchiveCursor.decode(decoded.encode()) == decoded
    got, _ = _tick(setup, "an old cursor")  # not ours: a first tick again
    assert sorted(got) == [K1, K1N, K2]


def test_first_tick_on_a_materialized_archive_requests_only_the_rest(setup):
    root, files, defs, resources, instance = setup
    for key in (K1, K2):
        result = dg.materialize([*defs.assets, *defs.asset_checks], selection="video_segments",
                                partition_key=key, instance=instance, resources=resources)
        assert result.success
    got, data = _tick(setup, None)
    assert sorted(got) == [K1N]  # 1|DAY and 2|DAY catalogue exactly these files
    none, _ = _tick(setup, data.cursor)
    assert none == {}
    shutil.rmtree(files[2].parent)  # catalogued, then gone: a first tick requests it too
    files[0].write_bytes(files[0].read_bytes()[:-10])  # and a catalogued file that shrank
    _age(files[0], seconds=DEFAULT_SETTLE_SECONDS + 0.5)
    got, _ = _tick(setup, None)
    assert {k: r.tags[CHANGE_TAG] for k, r in got.items()} == {
        K1: "changed", K1N: "added", K2: "removed"}


def test_days_that_are_not_partitions_are_counted_not_requested(setup):
    root, *_ = setup
    _, data = _tick(setup, None)
    today = write_segment(root, 1, datetime.now(UTC), seed=9)  # the local day in progress
    before = segment_path(root, SITE.archive.pattern, 3, datetime(2023, 10, 1, 12, tzinfo=UTC),
                          SITE.tz)
    unknown = segment_path(root, SITE.archive.pattern, 9, T0, SITE.tz)  # no camera 9
    stray = [root / "cam01" / str(DAY) / "x.mp4", root / "cam1" / "notes" / "x.mp4",
             root / "cam1" / "2024-02-30" / "x.mp4"]  # folders the ingest never reads
    for p in (before, unknown, *stray):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
    _settled(before, unknown, *stray)
    got, data = _tick(setup, data.cursor)
    assert got == {}
    assert "1 not a partition yet" in data.skip_message, data.skip_message
    assert "2 outside the partitions" in data.skip_message
    assert ArchiveCursor.decode(data.cursor).days.keys() == {K1, K1N, K2}
    assert today.parent.name == datetime.now(SITE.tz).date().isoformat()


def test_at_most_max_requests_per_tick_oldest_day_first(setup):
    sensor = build_archive_sensor("two_at_a_time", max_requests_per_tick=2)
    got, data = _tick(setup, None, sensor)
    assert sorted(got) == [K1, K2]
    assert ArchiveCursor.decode(data.cursor).pending == {K1N}
    got, data = _tick(setup, data.cursor, sensor)
    assert sorted(got) == [K1N]
    got, data = _tick(setup, data.cursor, sensor)
    assert got == {}


def test_a_flat_layout_attributes_each_file_by_its_name(tmp_path):
    """A site whose pattern has no day folder: the files name their camera and start."""
    pattern = "c{camera:02d}_{start:%Y%m%d_%H%M%S}.mp4"
    a = segment_path(tmp_path, pattern, 7, datetime(2024, 1, 15, 4, 59, tzinfo=UTC), SITE.tz)
    b = segment_path(tmp_path, pattern, 7, datetime(2024, 1, 15, 5, 0, tzinfo=UTC), SITE.tz)
    bad = tmp_path / "readme.mp4"
    for p in (a, b, bad):
        p.write_bytes(b"x")
    _age(a, b, bad, tmp_path, seconds=3600)
    settings = SensorSettings()
    first = scan_tick(tmp_path, pattern, SITE.tz, None, settings, lambda key: "yes")
    assert sorted(c.key for c in first.changes) == ["7|2024-01-14", "7|2024-01-15"]
    assert first.counts["unattributed"] == 1
    b.write_bytes(b"xy")
    _age(b, seconds=DEFAULT_SETTLE_SECONDS + 0.5)
    second = scan_tick(tmp_path, pattern, SITE.tz, first.cursor, settings, lambda key: "yes")
    assert [c.key for c in second.changes] == ["7|2024-01-15"]
