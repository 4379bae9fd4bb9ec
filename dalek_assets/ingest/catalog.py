"""The ``video_segments`` table of one camera-day: a row per file found in the archive.

Every file the layout puts in that camera's day folder becomes a row, good or bad, so nothing in
the archive is silently dropped: bad files carry a non-ok ``status`` and a ``reason``
(see :mod:`dalek_assets.ingest.probe`). A day with no folder (camera down all day) is a valid,
empty partition; a missing archive root is a configuration error and raises.
"""

from __future__ import annotations

from datetime import date
from pathlib import Path

import pandas as pd

from dalek_assets.ingest.archive import list_segments
from dalek_assets.ingest.probe import probe_segment
from dalek_assets.site import SiteConfig
from dalek_assets.warehouse.tables import VIDEO_SEGMENTS


def catalog_segments(site: SiteConfig, root: Path, camera: int, day: date) -> pd.DataFrame:
    """Probe every segment file of ``camera`` on local ``day`` under archive ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"archive root {root} does not exist (set DALEK_ARCHIVE?)")
    cam = site.camera(camera)
    rows = []
    for found in list_segments(root, site.archive.pattern, camera, day, tz=site.tz):
        row = probe_segment(
            found.path,
            expected_width=cam.width,
            expected_height=cam.height,
            expected_fps=site.archive.fps,
            nominal_seconds=site.archive.segment_seconds,
            pattern=site.archive.pattern,
            tz=site.tz,
        )
        if found.error and row["status"] == "ok":  # e.g. another camera's file in this folder
            row["status"], row["reason"] = "bad_name", found.error
        row["checksum_sha256"] = row.pop("checksum")
        row["file_name"] = found.path.name
        row["source"] = found.path.relative_to(root).as_posix()
        rows.append(row)
    df = pd.DataFrame(rows, columns=VIDEO_SEGMENTS.names)
    for col in ("start_utc", "end_utc"):
        df[col] = pd.to_datetime(df[col], utc=True)
    return df
