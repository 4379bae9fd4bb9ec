"""Shared fixtures: small real archives on disk (real mp4 files written with OpenCV)."""

from __future__ import annotations

from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from dalek_assets.ingest.archive import segment_path
from dalek_assets.site import load_site
from dalek_assets.synthetic.writer import SegmentWriter

SITE = load_site()
DAY = date(2024, 1, 10)  # local day; 06:00 UTC is 01:00 EST, inside every camera's schedule


def write_segment(root: Path, camera: int, start: datetime, frames: int = 20,
                  size: tuple[int, int] = (640, 512), seed: int = 0) -> Path:
    """A real mp4 segment of noise at the archive's place for (camera, start)."""
    path = segment_path(root, SITE.archive.pattern, camera, start, SITE.tz)
    rng = np.random.default_rng(seed)
    base = rng.integers(90, 110, size=(size[1], size[0]), dtype=np.uint8)
    with SegmentWriter(path, fps=SITE.archive.fps, width=size[0], height=size[1]) as w:
        for i in range(frames):
            w.write(np.roll(base, i, axis=1))
    return path


def build_faulty_day(root: Path, camera: int, day: date = DAY) -> dict[str, Path]:
    """Three good 2-s segments plus one empty, one truncated, one garbage and one
    wrong-resolution file, all under their proper archive names."""
    t0 = datetime(day.year, day.month, day.day, 6, 0, tzinfo=UTC)
    step = timedelta(minutes=5)
    files = {f"ok{i}": write_segment(root, camera, t0 + i * step, seed=i) for i in range(3)}
    empty = segment_path(root, SITE.archive.pattern, camera, t0 + 3 * step, SITE.tz)
    empty.write_bytes(b"")
    files["empty"] = empty
    truncated = segment_path(root, SITE.archive.pattern, camera, t0 + 4 * step, SITE.tz)
    data = files["ok0"].read_bytes()
    truncated.write_bytes(data[: int(len(data) * 0.6)])
    files["truncated"] = truncated
    garbage = segment_path(root, SITE.archive.pattern, camera, t0 + 5 * step, SITE.tz)
    garbage.write_bytes(np.random.default_rng(7).bytes(50_000))
    files["corrupt"] = garbage
    files["wrong_resolution"] = write_segment(root, camera, t0 + 6 * step, size=(320, 256))
    return files


@pytest.fixture
def faulty_archive(tmp_path) -> Path:
    root = tmp_path / "archive"
    build_faulty_day(root, camera=1)
    return root
