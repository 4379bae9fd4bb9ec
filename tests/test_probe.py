"""probe_segment on real files written by OpenCV: every status, a reason, never an exception."""

import hashlib
import shutil
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from dalek_assets.ingest.archive import DEFAULT_PATTERN, segment_path
from dalek_assets.ingest.probe import STATUSES, iter_frames, probe_segment
from dalek_assets.site import load_site
from dalek_assets.synthetic.writer import SegmentWriter

START = datetime(2024, 1, 15, 17, 5, tzinfo=UTC)
N = 20
FIELDS = {
    "path",
    "size_bytes",
    "checksum",
    "start_utc",
    "end_utc",
    "frame_count",
    "fps",
    "width",
    "height",
    "codec",
    "duration_s",
    "status",
    "reason",
}


def _frames(n, h=512, w=640):
    ramp = np.linspace(40, 200, w, dtype=np.float32)[None, :].repeat(h, 0)
    for i in range(n):
        yield np.clip(ramp + 2 * i, 0, 255).astype(np.uint8)


def _write(path, n=N, w=640, h=512, fps=10.0):
    with SegmentWriter(path, fps=fps, width=w, height=h) as wr:
        for f in _frames(n, h, w):
            wr.write(f)
    return path


def _name(root, camera=1, start=START):
    return segment_path(root, DEFAULT_PATTERN, camera, start, load_site().tz)


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    return _write(_name(tmp_path_factory.mktemp("arch")))


def _probe(path, **kw):
    row = probe_segment(path, **kw)
    assert set(row) >= FIELDS
    assert row["status"] in STATUSES
    if row["status"] == "ok":
        assert row["reason"] == ""
    else:
        assert isinstance(row["reason"], str) and len(row["reason"]) > 10
    return row


def test_ok_segment(good):
    row = _probe(good, tz=load_site().tz)
    assert row["status"] == "ok", row["reason"]
    assert row["frame_count"] == N and row["fps"] == 10.0
    assert (row["width"], row["height"]) == (640, 512)
    assert row["codec"]  # the fourcc OpenCV reports for mp4v (e.g. "FMP4")
    assert row["size_bytes"] == good.stat().st_size
    assert row["checksum"] == hashlib.sha256(good.read_bytes()).hexdigest()
    assert row["start_utc"] == START
    assert row["end_utc"] == START + timedelta(seconds=N / 10)
    assert row["duration_s"] == pytest.approx(2.0)
    assert row["short"] is True  # 2 s of a nominal 300 s segment


def test_empty_file(tmp_path):
    p = _name(tmp_path)
    p.parent.mkdir(parents=True)
    p.write_bytes(b"")
    row = _probe(p)
    assert row["status"] == "empty" and row["size_bytes"] == 0
    assert "0 bytes" in row["reason"]


@pytest.mark.parametrize("keep", [0.5, 0.05])
def test_truncated_file_without_moov(good, tmp_path, keep):
    p = _name(tmp_path)
    p.parent.mkdir(parents=True)
    data = good.read_bytes()
    p.write_bytes(data[: int(len(data) * keep)])
    row = _probe(p)
    assert row["status"] == "truncated"
    assert "moov" in row["reason"] or "cut short" in row["reason"]
    assert row["start_utc"] == START and row["checksum"]


def test_truncated_inside_the_index(good, tmp_path):
    p = _name(tmp_path)
    p.parent.mkdir(parents=True)
    p.write_bytes(good.read_bytes()[:-50])  # moov box is last: its tail is lost
    row = _probe(p)
    assert row["status"] == "truncated"
    assert "moov" in row["reason"]


def test_garbage_file(tmp_path):
    p = _name(tmp_path)
    p.parent.mkdir(parents=True)
    p.write_bytes(np.random.default_rng(3).bytes(50_000))
    row = _probe(p)
    assert row["status"] == "corrupt"
    assert "ftyp" in row["reason"]


def test_mp4_header_then_garbage(good, tmp_path):
    p = _name(tmp_path)
    p.parent.mkdir(parents=True)
    data = good.read_bytes()
    p.write_bytes(data[:28] + b"\x00\x00\x00\x10moov" + np.random.default_rng(1).bytes(8))
    row = _probe(p)
    assert row["status"] in ("corrupt", "truncated")


def test_wrong_resolution(tmp_path):
    p = _write(_name(tmp_path), w=320, h=256)
    row = _probe(p)
    assert row["status"] == "wrong_resolution"
    assert "320x256" in row["reason"] and "640x512" in row["reason"]


def test_wrong_fps(tmp_path):
    p = _write(_name(tmp_path), fps=30.0)
    row = _probe(p)
    assert row["status"] == "wrong_fps"
    assert "30" in row["reason"]
    assert row["end_utc"] == START + timedelta(seconds=N / 30)


def test_bad_name(good, tmp_path):
    p = tmp_path / "cam1" / "2024-01-15" / "recording_final(2).mp4"
    p.parent.mkdir(parents=True)
    shutil.copy(good, p)
    row = _probe(p)
    assert row["status"] == "bad_name"
    assert "archive layout" in row["reason"]
    assert row["start_utc"] is None and row["frame_count"] == N  # the content is still probed


def test_bad_name_and_empty_reports_both(tmp_path):
    p = tmp_path / "junk.mp4"
    p.write_bytes(b"")
    row = _probe(p)
    assert row["status"] == "empty"
    assert "archive layout" in row["reason"]


def test_missing_file_is_recorded_not_raised(tmp_path):
    row = _probe(_name(tmp_path))
    assert row["status"] == "corrupt"
    assert "FileNotFoundError" in row["reason"]


def test_iter_frames_streams_grey_frames(good):
    expected = list(_frames(N))
    got = list(iter_frames(good))
    assert [i for i, _ in got] == list(range(N))
    for (_, frame), ref in zip(got, expected, strict=True):
        assert frame.shape == (512, 640) and frame.dtype == np.uint8
        assert np.abs(frame.astype(int) - ref).mean() < 2.0


def test_iter_frames_from_start(good):
    got = list(iter_frames(good, start=15))
    assert [i for i, _ in got] == list(range(15, N))
    ref = list(_frames(N))[15]
    assert np.abs(got[0][1].astype(int) - ref).mean() < 2.0


def test_iter_frames_on_garbage_raises_clearly(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"not a video" * 100)
    with pytest.raises(ValueError, match="cannot be opened"):
        list(iter_frames(p))


def test_fewer_decodable_frames_than_declared(good, tmp_path):
    """Index intact but the second half of the frame data is lost (zeroed on disk)."""
    data = bytearray(good.read_bytes())
    i = data.find(b"mdat") - 4
    size = int.from_bytes(data[i : i + 4], "big")
    cut = i + 8 + (size - 8) // 2
    data[cut : i + size] = bytes(i + size - cut)
    p = _name(tmp_path)
    p.parent.mkdir(parents=True)
    p.write_bytes(bytes(data))
    row = _probe(p)
    assert row["status"] == "truncated"
    assert f"declares {N} frames" in row["reason"]
