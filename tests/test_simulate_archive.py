"""The archive simulator: reproducible, on schedule, faulty as planned, FFC visible, and only
segment files in the camera folders (the rendered sky and its truth: test_render, test_truth)."""

import dataclasses
import hashlib
from collections import Counter
from datetime import date, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from dalek_assets.ingest.archive import list_segments, parse_segment_name
from dalek_assets.ingest.probe import iter_frames, probe_segment
from dalek_assets.ingest.schedule import expected_windows
from dalek_assets.site import load_site
from dalek_assets.synthetic import (
    MANIFEST_FILE,
    PRESETS,
    FaultRates,
    FFCParams,
    SegmentWriter,
    load_manifest,
    plan_archive,
    simulate_archive,
)
from dalek_assets.synthetic.presets import SceneParams

SITE = load_site()
NO_FAULTS = FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0)
TINY = dict(cameras=[1], days=1, hours=(0,), segments_per_hour=2, segment_seconds=10,
            slot_choice="random")
# The archive's files alone: no ADS-B / weather files, a bare sky (no traffic to simulate);
# the rendered sky and those files are covered by test_render and test_truth.
QUICK = dict(pipeline_inputs=False, scene=SceneParams(enabled=False))


def _files(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _archive_files(root: Path) -> list[str]:
    """What the pipeline sees: the camera folders and the manifest (not truth/, opensky/...)."""
    return sorted(n for n in _files(root) if n.startswith("cam") or n == MANIFEST_FILE)


def test_tiny_archive_layout_and_manifest(tmp_path):
    m = simulate_archive(tmp_path, "demo", seed=5, faults=NO_FAULTS, **TINY)
    assert [r.camera for r in m.records] == [1, 1]
    assert (tmp_path / MANIFEST_FILE).is_file()
    assert load_manifest(tmp_path) == m
    assert m.preset_config() == dataclasses.replace(
        PRESETS["demo"],
        cameras=(1,),
        n_days=1,
        hours=(0,),
        segments_per_hour=2,
        segment_seconds=10,
        faults=NO_FAULTS,
        slot_choice="random",
    )
    assert _archive_files(tmp_path) == sorted([r.path for r in m.records] + [MANIFEST_FILE])
    assert {p.name for p in tmp_path.iterdir()} == {
        "cam1", MANIFEST_FILE, "truth", "opensky", "weather"
    }
    for r in m.records:
        assert r.fault is None and r.frames == 100 and r.day == date(2024, 1, 15)
        assert parse_segment_name(r.path, SITE.archive.pattern, tz=SITE.tz) == (1, r.start_utc)
        assert r.start_utc.astimezone(SITE.tz).hour == 0
        row = probe_segment(tmp_path / r.path, tz=SITE.tz)
        assert row["status"] == "ok", row["reason"]
        assert row["frame_count"] == r.frames and row["end_utc"] == r.end_utc
    listed = list_segments(tmp_path, SITE.archive.pattern, 1, date(2024, 1, 15), tz=SITE.tz)
    assert [s.path for s in listed] == [tmp_path / r.path for r in m.records]
    assert not list((tmp_path / "cam1" / "2024-01-15").glob(".*"))  # no temporaries left


def test_same_seed_same_archive_different_seed_differs(tmp_path):
    a = simulate_archive(tmp_path / "a", "demo", seed=11, **TINY, **QUICK)
    b = simulate_archive(tmp_path / "b", "demo", seed=11, **TINY, **QUICK)
    c = simulate_archive(tmp_path / "c", "demo", seed=12, **TINY, **QUICK)
    assert a == b
    text = [(tmp_path / d / MANIFEST_FILE).read_text() for d in "ab"]
    assert text[0] == text[1]
    assert _files(tmp_path / "a") == _files(tmp_path / "b")  # names and bytes
    assert a.records != c.records
    assert _files(tmp_path / "a") != _files(tmp_path / "c")


def test_plan_is_reproducible_and_seed_dependent():
    assert plan_archive("demo", 3) == plan_archive("demo", 3)
    assert plan_archive("demo", 3).records != plan_archive("demo", 4).records


def test_dropping_a_camera_leaves_the_others_unchanged():
    both = plan_archive("demo", 9)
    only2 = plan_archive(dataclasses.replace(PRESETS["demo"], cameras=(2,)), 9)
    assert [r for r in both.records if r.camera == 2] == list(only2.records)


def test_faults_written_as_planned_and_probed_as_such(tmp_path):
    faults = FaultRates(gap_per_day=0.0, missing=0.15, empty=0.15, truncated=0.2, corrupt=0.15)
    m = simulate_archive(
        tmp_path,
        "demo",
        seed=2,
        **QUICK,
        cameras=[2],
        days=1,
        hours=(3,),
        segments_per_hour=16,
        segment_seconds=5,
        faults=faults,
    )
    kinds = Counter(r.fault for r in m.records)
    assert {None, "missing", "empty", "truncated", "corrupt"} <= set(kinds), kinds
    for r in m.records:
        path = tmp_path / r.path
        if not r.has_file:
            assert not path.exists()
            continue
        row = probe_segment(path, tz=SITE.tz)
        assert row["status"] == r.expected_status, (r, row["reason"])
        assert row["reason"] if r.fault else row["reason"] == ""
        if r.fault == "truncated":
            assert 0.2 <= r.cut_fraction <= 0.9


def test_gaps_remove_and_clip_segments():
    preset = dataclasses.replace(
        PRESETS["demo"],
        cameras=(2,),
        n_days=1,
        hours=None,
        segments_per_hour=None,
        segment_seconds=300,
        faults=dataclasses.replace(NO_FAULTS, gap_per_day=1.0, gap_hours=(2.0, 3.0)),
    )
    m = plan_archive(preset, seed=1)
    (gap,) = m.gaps
    assert timedelta(hours=2) <= gap.end_utc - gap.start_utc <= timedelta(hours=3)
    live = [r for r in m.records if r.fault is None]
    assert all(r.end_utc <= gap.start_utc or r.start_utc >= gap.end_utc for r in live)
    in_gap = [r for r in m.records if r.fault == "gap"]
    assert len(in_gap) >= 20  # ~2-3 h of 5-minute slots
    # The segments around the gap are clipped to it (gaps start/end off the 5-minute grid).
    before = max((r for r in live if r.end_utc <= gap.start_utc), key=lambda r: r.end_utc)
    after = min((r for r in live if r.start_utc >= gap.end_utc), key=lambda r: r.start_utc)
    assert before.end_utc == gap.start_utc and before.frames < 3000
    assert after.start_utc == gap.end_utc and after.frames < 3000
    assert after.start_utc.second == gap.end_utc.second


@pytest.mark.parametrize(
    "day",
    [date(2024, 1, 15), date(2024, 3, 10), date(2024, 6, 21), date(2023, 11, 5)],
)
def test_schedule_is_obeyed_camera1(day):
    preset = dataclasses.replace(
        PRESETS["demo"],
        cameras=(1,),
        first_day=day,
        n_days=1,
        hours=None,
        segments_per_hour=None,
        segment_seconds=300,
        faults=NO_FAULTS,
    )
    m = plan_archive(preset, seed=0)
    windows = expected_windows(SITE, 1, day)
    local_hours = {r.start_utc.astimezone(SITE.tz).hour for r in m.records}
    assert not local_hours & set(range(13, 21))  # recording_off 13:00-20:59 local
    assert {0, 12, 21, 23} <= local_hours
    for r in m.records:
        assert any(a <= r.start_utc and r.end_utc <= b for a, b in windows)
        assert r.start_utc.timestamp() % 300 == 0  # the UTC 5-minute grid
        assert r.frames == 3000
    recorded = sum((r.end_utc - r.start_utc).total_seconds() for r in m.records)
    assert recorded == sum((b - a).total_seconds() for a, b in windows)


def test_demo_archive_on_schedule_and_matches_manifest(tmp_path):
    # The demo's plan, with short files (the full demo runs in test_demo.py).
    m = simulate_archive(tmp_path, "demo", seed=0, segment_seconds=3, **QUICK)
    assert set(m.cameras) == {1, 2} and len(m.days) == 2
    cam1_hours = {r.start_utc.astimezone(SITE.tz).hour for r in m.records if r.camera == 1}
    cam2_hours = {r.start_utc.astimezone(SITE.tz).hour for r in m.records if r.camera == 2}
    assert 18 not in cam1_hours and 18 in cam2_hours  # camera 1 is off 13-20 local
    for cam in m.cameras:
        for day in m.days:
            listed = list_segments(tmp_path, m.pattern, cam, day, tz=SITE.tz)
            expect = [r for r in m.records if r.camera == cam and r.day == day and r.has_file]
            assert [s.path for s in listed] == [tmp_path / r.path for r in expect]
            for s, r in zip(listed, expect, strict=True):
                assert probe_segment(s.path, tz=SITE.tz)["status"] == r.expected_status


def test_ffc_pause_freezes_frame_with_bright_square_top_right(tmp_path):
    ffc = FFCParams(interval_s=3.0, frames=(5, 10))
    m = simulate_archive(tmp_path, "demo", seed=4, faults=NO_FAULTS, ffc=ffc, **TINY, **QUICK)
    rec = m.records[0]
    assert len(rec.ffc) >= 2
    paused = np.zeros(rec.frames, bool)
    for first, n in rec.ffc:
        assert 5 <= n <= 10 or first + n == rec.frames
        paused[first : first + n] = True
    sq = (slice(10, 50), slice(640 - 50, 640 - 10))
    prev = None
    for i, frame in iter_frames(tmp_path / rec.path):
        square = frame[sq].astype(float)
        sky = frame[60:200, 200:400].astype(float)
        if paused[i]:
            assert square.mean() > 230 and square.std() < 3, i
            if paused[i - 1]:
                assert np.abs(frame.astype(int) - prev).mean() < 0.5  # frozen
        else:
            assert square.mean() < 180 and abs(square.mean() - sky.mean()) < 30
            assert sky.std() > 0.5  # live noise
        prev = frame.astype(int)


def test_sky_is_noise_with_per_camera_level(tmp_path):
    # The bare sky and treeline (no objects): level, vignetting, temporal noise.
    m = simulate_archive(
        tmp_path,
        "demo",
        seed=8,
        **QUICK,
        cameras=[1, 2],
        days=1,
        hours=(0,),
        segments_per_hour=1,
        segment_seconds=2,
        faults=NO_FAULTS,
        ffc=FFCParams(interval_s=1e6),
    )
    sky = {s.camera: s for s in m.sky}
    for r in m.records:
        frames = np.stack([f for _, f in iter_frames(tmp_path / r.path)]).astype(float)
        centre = frames[:, 200:312, 260:380]
        assert abs(centre.mean() - sky[r.camera].level) < 4
        # mp4v at OpenCV's default bit rate keeps only part of low-amplitude temporal noise
        # (1-2 DN in, ~0.3-0.6 DN out), but the sky is not static.
        temporal = centre.std(axis=0).mean()
        assert 0.1 < temporal < sky[r.camera].noise_std
        corner = frames[:, :40, :40].mean()
        assert corner < centre.mean()  # vignetting darkens the corners
        trees = frames[:, 500:, 280:360].mean()
        assert trees > centre.mean() + 10  # the treeline at the bottom is warmer than the sky


def test_overwrite_guard(tmp_path):
    simulate_archive(tmp_path, "demo", seed=1, faults=NO_FAULTS, **{**TINY, "segment_seconds": 1})
    with pytest.raises(FileExistsError):
        simulate_archive(tmp_path, "demo", seed=1, **TINY)
    m = simulate_archive(
        tmp_path,
        "demo",
        seed=2,
        **QUICK,
        overwrite=True,
        faults=NO_FAULTS,
        **{**TINY, "segment_seconds": 1},
    )
    assert _archive_files(tmp_path) == sorted([r.path for r in m.records] + [MANIFEST_FILE])
    assert len(list((tmp_path / "truth").rglob("*.gt.txt"))) == len(m.files())  # no leftovers
    assert not (tmp_path / "opensky").exists()  # the earlier run's ADS-B went with it
    real = tmp_path / "real"
    (real / "cam1").mkdir(parents=True)
    with pytest.raises(FileExistsError, match="not a simulated archive"):
        simulate_archive(real, "demo", seed=1, overwrite=True, **TINY)
    assert (real / "cam1").is_dir()


def test_writer_is_atomic(tmp_path):
    final = tmp_path / "cam1" / "x.mp4"
    with pytest.raises(RuntimeError), SegmentWriter(final) as w:
        w.write(np.zeros((512, 640), np.uint8))
        assert not final.exists()  # only the hidden temporary exists while writing
        assert [p.name.startswith(".") for p in final.parent.iterdir()] == [True]
        raise RuntimeError("crash")
    assert not final.exists() and not list(final.parent.iterdir())
    with SegmentWriter(final) as w:
        w.write(np.zeros((512, 640), np.uint8))
    assert final.is_file() and [p.name for p in final.parent.iterdir()] == ["x.mp4"]


def test_writer_rejects_wrong_frames(tmp_path):
    with pytest.raises(ValueError, match="512x640 uint8"), SegmentWriter(tmp_path / "y.mp4") as w:
        w.write(np.zeros((512, 640, 3), np.uint8))
    assert not (tmp_path / "y.mp4").exists()


def test_unknown_preset_and_camera():
    with pytest.raises(ValueError, match="unknown preset"):
        plan_archive("year", 0)
    with pytest.raises(KeyError):
        plan_archive(dataclasses.replace(PRESETS["demo"], cameras=(9,)), 0)


def test_big_presets_are_defined_not_run():
    five = PRESETS["five-months"]
    assert five.cameras == (1, 2, 3, 4, 5, 6, 7, 8) and five.segment_seconds == 300
    assert five.days[0] == date(2023, 11, 1) and five.days[-1] == date(2024, 5, 31)
    for name in ("week", "month"):
        assert len(PRESETS[name].cameras) == 8 and PRESETS[name].segment_seconds == 300
    # A plan is cheap even for a long preset (no pixels): one camera-week. Camera 6 records
    # 14 h a day (off 10:00-19:59 local); every sampled slot gets a record (gaps included).
    week6 = plan_archive(dataclasses.replace(PRESETS["week"], cameras=(6,)), 0)
    assert all(isinstance(r.start_utc, datetime) for r in week6.records)
    slots = 7 * 14 * PRESETS["week"].segments_per_hour
    assert slots <= len(week6.records) <= slots + 7


def test_site_pattern_is_used(tmp_path):
    pattern = "{day:%Y%m%d}/c{camera:02d}-{start:%Y%m%d%H%M%S}.mp4"
    site = dataclasses.replace(SITE, archive=dataclasses.replace(SITE.archive, pattern=pattern))
    m = simulate_archive(tmp_path, "demo", seed=3, site=site, faults=NO_FAULTS, **TINY, **QUICK)
    assert m.pattern == pattern
    assert all(r.path.startswith("20240115/c01-2024011505") for r in m.records)
    listed = list_segments(tmp_path, pattern, 1, date(2024, 1, 15), tz=SITE.tz)
    assert [s.path for s in listed] == [tmp_path / r.path for r in m.records]
    assert [s.start_utc for s in listed] == [r.start_utc for r in m.records]
    for r in m.records:
        assert probe_segment(tmp_path / r.path, pattern=pattern)["status"] == "ok"


def test_summary_and_site_given_as_a_file():
    m = plan_archive("demo", 0, site=str(SITE.source))
    assert m == plan_archive("demo", 0)
    text = m.summary()
    assert "demo" in text and "seed 0" in text and "faults:" in text
