"""The ``video_segments`` table of one camera-day: a row per file found in the archive.

Every file the layout puts in that camera's day folder becomes a row, good or bad, so nothing in
the archive is silently dropped: bad files carry a non-ok ``status`` and a ``reason``
(see :mod:`dalek_assets.ingest.probe`). A day with no folder (camera down all day, or a wrong
root for one camera) is a valid, empty partition, but never a silent one: :func:`day_status` says
which case it is, and the assets put it in their metadata, their log and ``recording_efficiency``.
A missing archive root is a configuration error and raises.
"""

from __future__ import annotations

from datetime import date
from pathlib import Path

import pandas as pd

from dalek_assets.ingest.archive import day_folders, list_segments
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


def day_status(site: SiteConfig, root: Path, camera: int, day: date,
               segments: pd.DataFrame) -> tuple[str, str]:
    """(status, reason) of a camera-day's footage, from its folder and its catalogued segments.

    ``recorded``: at least one ok segment. ``no_folder``: the layout's folder for that camera
    and day does not exist. ``empty_folder``: it exists and holds no segment files.
    ``no_usable_segments``: files exist but none is ok (their reasons are in video_segments).
    """
    if (segments["status"] == "ok").any():
        return "recorded", ""
    folders = day_folders(root, site.archive.pattern, camera, day)
    if not folders:
        where = Path(root) / site.archive.pattern.split("/")[0].format(camera=camera, day=day)
        return "no_folder", (f"no folder for camera {camera} on {day} under {root} (looked for "
                             f"{site.archive.pattern!r}; {where} "
                             f"{'exists' if where.is_dir() else 'does not exist'}): the camera "
                             "was down all day, or the archive root is wrong for this camera")
    if segments.empty:
        return "empty_folder", f"{', '.join(map(str, folders))} holds no segment files"
    return "no_usable_segments", (f"{len(segments)} file(s), none readable: "
                                  + "; ".join(sorted(set(segments["status"]))))
