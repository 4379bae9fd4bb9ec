"""Archive layout: names round-trip, the day folder is the LOCAL date (DST included), bad names
are reported rather than dropped."""

from datetime import UTC, date, datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dalek_assets.ingest.archive import (
    DEFAULT_PATTERN,
    list_segments,
    parse_segment_name,
    segment_path,
)
from dalek_assets.site import load_site

TZ = ZoneInfo("America/New_York")


def utc(*args) -> datetime:
    return datetime(*args, tzinfo=UTC)


def test_default_pattern_is_the_site_pattern():
    assert load_site().archive.pattern == DEFAULT_PATTERN


def test_segment_path_layout():
    p = segment_path("/arch", DEFAULT_PATTERN, 3, utc(2024, 1, 15, 17, 5), TZ)
    assert p == Path("/arch/cam3/2024-01-15/cam3_20240115T170500Z.mp4")


@pytest.mark.parametrize(
    ("start", "day"),
    [
        # spring forward, 2024-03-10 02:00 EST -> 03:00 EDT
        (utc(2024, 3, 10, 4, 59), date(2024, 3, 9)),  # 23:59 EST on the 9th
        (utc(2024, 3, 10, 5, 0), date(2024, 3, 10)),  # 00:00 EST
        (utc(2024, 3, 10, 6, 30), date(2024, 3, 10)),  # 01:30 EST
        (utc(2024, 3, 10, 7, 30), date(2024, 3, 10)),  # 03:30 EDT
        (utc(2024, 3, 11, 3, 59), date(2024, 3, 10)),  # 23:59 EDT
        (utc(2024, 3, 11, 4, 0), date(2024, 3, 11)),  # 00:00 EDT
        # fall back, 2023-11-05 02:00 EDT -> 01:00 EST (local 01:xx happens twice)
        (utc(2023, 11, 5, 3, 59), date(2023, 11, 4)),  # 23:59 EDT on the 4th
        (utc(2023, 11, 5, 4, 0), date(2023, 11, 5)),  # 00:00 EDT
        (utc(2023, 11, 5, 5, 30), date(2023, 11, 5)),  # 01:30 EDT
        (utc(2023, 11, 5, 6, 30), date(2023, 11, 5)),  # 01:30 EST
        (utc(2023, 11, 6, 4, 59), date(2023, 11, 5)),  # 23:59 EST, the 25th hour
        (utc(2023, 11, 6, 5, 0), date(2023, 11, 6)),  # 00:00 EST
    ],
)
def test_day_folder_is_local_date_across_dst(start, day):
    p = segment_path("root", DEFAULT_PATTERN, 1, start, TZ)
    assert p.parent.name == day.isoformat()
    assert p.name == f"cam1_{start:%Y%m%dT%H%M%S}Z.mp4"
    assert parse_segment_name(p, DEFAULT_PATTERN, tz=TZ) == (1, start)


def test_fall_back_twice_same_local_hour_gets_distinct_names():
    a = segment_path("r", DEFAULT_PATTERN, 2, utc(2023, 11, 5, 5, 30), TZ)
    b = segment_path("r", DEFAULT_PATTERN, 2, utc(2023, 11, 5, 6, 30), TZ)
    assert a.parent == b.parent and a.name != b.name


@settings(max_examples=200, deadline=None)
@given(
    camera=st.integers(1, 8),
    start=st.datetimes(datetime(2020, 1, 1), datetime(2030, 1, 1), timezones=st.just(UTC)),
)
def test_round_trip(camera, start):
    start = start.replace(microsecond=0)
    p = segment_path("/a", DEFAULT_PATTERN, camera, start, TZ)
    assert parse_segment_name(p, DEFAULT_PATTERN, tz=TZ) == (camera, start)
    assert p.parent.name == start.astimezone(TZ).date().isoformat()


def test_aware_non_utc_start_is_converted():
    local = datetime(2024, 1, 15, 12, 5, tzinfo=TZ)
    p = segment_path("r", DEFAULT_PATTERN, 1, local, TZ)
    assert p.name == "cam1_20240115T170500Z.mp4"


def test_naive_start_is_refused():
    with pytest.raises(ValueError, match="timezone-aware"):
        segment_path("r", DEFAULT_PATTERN, 1, datetime(2024, 1, 1), TZ)


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("cam1/2024-01-15/recording.mp4", "does not match"),
        ("cam1/2024-01-15/cam1_20240115T170500Z.avi", "does not match"),
        ("cam1/2024-01-15/cam2_20240115T170500Z.mp4", "does not match"),  # camera mismatch
        ("cam1/2024-01-15/cam1_20241315T170500Z.mp4", "not a valid time"),  # month 13
        ("cam1/2024-02-30/cam1_20240115T170500Z.mp4", "not a valid date"),
        ("cam1_20240115T170500Z.mp4", "path component"),
    ],
)
def test_bad_names_raise_clear_value_error(name, match):
    with pytest.raises(ValueError, match=match):
        parse_segment_name(name, DEFAULT_PATTERN)


def test_wrong_day_folder_is_reported_with_tz():
    name = "cam1/2024-01-16/cam1_20240115T170500Z.mp4"
    assert parse_segment_name(name, DEFAULT_PATTERN) == (1, utc(2024, 1, 15, 17, 5))
    with pytest.raises(ValueError, match="local day 2024-01-15"):
        parse_segment_name(name, DEFAULT_PATTERN, tz=TZ)


def test_unknown_field_in_pattern():
    with pytest.raises(ValueError, match="unknown field"):
        parse_segment_name("x", "cam{camera}/{night}/{start:%Y}.mp4")


def test_start_must_carry_date_and_time():
    with pytest.raises(ValueError, match="full date and time"):
        segment_path("r", "{day}/cam{camera}_{start:%H%M%S}.mp4", 1, utc(2024, 1, 1), TZ)


def _touch(root: Path, rel: str) -> Path:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(b"")
    return p


def test_list_segments_sorted_with_bad_names_kept(tmp_path):
    day = date(2024, 3, 10)
    starts = [utc(2024, 3, 10, 7, 30), utc(2024, 3, 10, 5, 0), utc(2024, 3, 11, 3, 55)]
    for s in starts:
        _touch(tmp_path, str(segment_path(".", DEFAULT_PATTERN, 4, s, TZ)))
    _touch(tmp_path, "cam4/2024-03-10/notes.txt")
    _touch(tmp_path, "cam4/2024-03-10/cam5_20240310T070000Z.mp4")
    _touch(tmp_path, "cam4/2024-03-10/.cam4_20240310T080000Z.123.partial.mp4")  # writer temp
    _touch(tmp_path, "cam4/2024-03-10/cam4_20240311T120000Z.mp4")  # filed under wrong day
    _touch(tmp_path, str(segment_path(".", DEFAULT_PATTERN, 4, utc(2024, 3, 11, 5), TZ)))
    _touch(tmp_path, str(segment_path(".", DEFAULT_PATTERN, 3, utc(2024, 3, 10, 7), TZ)))

    found = list_segments(tmp_path, DEFAULT_PATTERN, 4, day, tz=TZ)
    good = [s for s in found if s.ok]
    bad = [s for s in found if not s.ok]
    assert [s.start_utc for s in good] == sorted(starts)
    assert all(s.camera == 4 for s in good)
    assert found[: len(good)] == good  # good ones first
    assert sorted(s.path.name for s in bad) == [
        "cam4_20240311T120000Z.mp4",
        "cam5_20240310T070000Z.mp4",
        "notes.txt",
    ]
    assert all(s.error for s in bad)
    # Without tz the folder's day is trusted: the misfiled file is then listed as good.
    assert len([s for s in list_segments(tmp_path, DEFAULT_PATTERN, 4, day) if s.ok]) == 4


def test_list_segments_missing_folder_is_empty(tmp_path):
    assert list_segments(tmp_path, DEFAULT_PATTERN, 1, date(2024, 1, 1)) == []


def test_flat_custom_pattern(tmp_path):
    pattern = "c{camera:02d}_{start:%Y%m%d_%H%M%S}.mp4"
    a = segment_path(tmp_path, pattern, 7, utc(2024, 1, 15, 4, 59), TZ)  # 23:59 local, 14th
    b = segment_path(tmp_path, pattern, 7, utc(2024, 1, 15, 5, 0), TZ)  # 00:00 local, 15th
    assert a.name == "c07_20240115_045900.mp4"
    for p in (a, b):
        p.write_bytes(b"")
    got = list_segments(tmp_path, pattern, 7, date(2024, 1, 15), tz=TZ)
    assert [s.path for s in got] == [b]
    with pytest.raises(ValueError, match="pass tz"):
        list_segments(tmp_path, pattern, 7, date(2024, 1, 15))
    assert parse_segment_name(b, pattern) == (7, utc(2024, 1, 15, 5))
