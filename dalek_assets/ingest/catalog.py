"""The ``video_segments`` table of one camera-day: a row per file found in the archive.

Every file the layout puts in that camera's day folder becomes a row, good or bad, so nothing in
the archive is silently dropped: bad files carry a non-ok ``status`` and a ``reason``
(see :mod:`dalek_assets.ingest.probe`). A day with no folder (camera down all day, or a wrong
root for one camera) is a valid, empty partition, but never a silent one: :func:`day_status` says
which case it is, and the assets put it in their metadata, their log and ``recording_efficiency``.
A missing archive root is a configuration error and raises.

An ``s3://`` root (:mod:`dalek_assets.ingest.archive_store`) is listed by prefix and each object
probed from a temporary local copy; ``path`` is then the object's URI, ``source`` the same
relative key as in a local archive. An object that cannot be fetched (gone since the listing,
or the server refused it) is a ``corrupt`` row whose reason says so, like an unreadable file.
"""

from __future__ import annotations

from datetime import date
from pathlib import Path

import pandas as pd

from dalek_assets.ingest.archive import SegmentFile, day_folders, list_segments
from dalek_assets.ingest.archive_store import ArchiveRoot, open_local
from dalek_assets.ingest.probe import _row, probe_segment
from dalek_assets.site import SiteConfig
from dalek_assets.warehouse.tables import VIDEO_SEGMENTS


def _unfetched(found: SegmentFile, uri: str, exc: OSError) -> dict:
    """The row of an object that cannot be copied here: ``corrupt``, as an unreadable file."""
    row = _row(found.path)
    row.update(size_bytes=found.size, start_utc=found.start_utc, status="corrupt",
               reason=f"cannot be read: {type(exc).__name__}: {exc}")
    return row


def catalog_segments(site: SiteConfig, root: str | Path, camera: int, day: date
                     ) -> pd.DataFrame:
    """Probe every segment file of ``camera`` on local ``day`` under archive ``root``."""
    store = ArchiveRoot(root)
    if not store.is_dir():
        raise FileNotFoundError(f"archive root {store.uri} does not exist (set DALEK_ARCHIVE?)")
    cam = site.camera(camera)
    rows = []
    for found in list_segments(store.root, site.archive.pattern, camera, day, tz=site.tz):
        uri = store.uri_of(found.path)
        try:
            with open_local(uri) as local:
                row = probe_segment(
                    local,
                    expected_width=cam.width,
                    expected_height=cam.height,
                    expected_fps=site.archive.fps,
                    nominal_seconds=site.archive.segment_seconds,
                    pattern=site.archive.pattern,
                    tz=site.tz,
                )
                if store.remote:
                    row["reason"] = row["reason"].replace(str(local), uri)
        except OSError as exc:  # an object gone since the listing, or refused by the server
            row = _unfetched(found, uri, exc)
        row["path"] = uri
        if found.error and row["status"] == "ok":  # e.g. another camera's file in this folder
            row["status"], row["reason"] = "bad_name", found.error
        row["checksum_sha256"] = row.pop("checksum")
        row["file_name"] = found.path.name
        row["source"] = store.relative(found.path)
        rows.append(row)
    df = pd.DataFrame(rows, columns=VIDEO_SEGMENTS.names)
    for col in ("start_utc", "end_utc"):
        df[col] = pd.to_datetime(df[col], utc=True)
    return df


def day_status(site: SiteConfig, root: str | Path, camera: int, day: date,
               segments: pd.DataFrame) -> tuple[str, str]:
    """(status, reason) of a camera-day's footage, from its folder and its catalogued segments.

    ``recorded``: at least one ok segment. ``no_folder``: the layout's folder for that camera
    and day does not exist. ``empty_folder``: it exists and holds no segment files.
    ``no_usable_segments``: files exist but none is ok (their reasons are in video_segments).
    """
    if (segments["status"] == "ok").any():
        return "recorded", ""
    store = ArchiveRoot(root)
    folders = day_folders(store.root, site.archive.pattern, camera, day)
    if not folders:
        where = store.join(site.archive.pattern.split("/")[0].format(camera=camera, day=day))
        return "no_folder", (f"no folder for camera {camera} on {day} under {store.uri} (looked "
                             f"for {site.archive.pattern!r}; {store.uri_of(where)} "
                             f"{'exists' if store.is_dir(where) else 'does not exist'}): the "
                             "camera was down all day, or the archive root is wrong for this "
                             "camera")
    if segments.empty:
        return "empty_folder", (f"{', '.join(store.uri_of(f) for f in folders)} holds no "
                                "segment files")
    return "no_usable_segments", (f"{len(segments)} file(s), none readable: "
                                  + "; ".join(sorted(set(segments["status"]))))
