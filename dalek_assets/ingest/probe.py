"""Cheap integrity probe of one archive segment, and a streaming frame reader.

The archive holds 5-minute mp4 segments of 640x512 8-bit frames at 10 fps (paper, section "The
Dalek Infrared Camera Array"). Five months of eight cameras is tens of thousands of files, so the
probe never decodes a whole segment: it reads the container metadata (frame count, fps, size,
codec), walks the mp4's top-level boxes to tell a cut-off recording (``ftyp``/``mdat`` without a
``moov`` index) from garbage, and decodes only the first and the last frame (one seek) to prove
the stream is readable end to end. Probing a 5-minute segment costs ~20 ms plus the checksum.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from datetime import timedelta, tzinfo
from pathlib import Path

import cv2
import numpy as np

from dalek_assets.ingest.archive import DEFAULT_PATTERN, parse_segment_name
from dalek_assets.ingest.archive_store import open_video

STATUSES = ("ok", "empty", "corrupt", "truncated", "wrong_resolution", "wrong_fps", "bad_name")
# Which problem names a file that has several: integrity first, then naming, then format.
_PRECEDENCE = ("empty", "corrupt", "truncated", "bad_name", "wrong_resolution", "wrong_fps")
_CHUNK = 1 << 20
_FPS_TOLERANCE = 0.01  # relative


def _sha256(path: Path) -> str:
    """sha256 of a file, streamed (``hashlib.file_digest`` reads in chunks)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _fourcc(value: float) -> str:
    code = int(value)
    text = "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))
    return text if text.isprintable() and code else ""


def _mp4_structure(path: Path, size: int) -> tuple[bool, str | None]:
    """Walk the ISO-BMFF top-level boxes; ``(is_mp4, truncation reason or None)``.

    A recording killed mid-segment leaves ``ftyp`` + a partial ``mdat`` and no ``moov`` (the
    index is written last), or a last box that claims more bytes than the file has.
    """
    boxes: list[str] = []
    with open(path, "rb") as fh:
        head = fh.read(8)
        if len(head) < 8 or head[4:8] != b"ftyp":
            return False, None
        off = 0
        while off + 8 <= size:
            fh.seek(off)
            hdr = fh.read(16)
            box_size = int.from_bytes(hdr[:4], "big")
            kind = hdr[4:8].decode("latin-1")
            if box_size == 1 and len(hdr) >= 16:
                box_size = int.from_bytes(hdr[8:16], "big")
            elif box_size == 0:
                box_size = size - off
            if box_size < 8 or not kind.isprintable():
                return True, f"mp4 box at byte {off} is malformed ({kind!r}, size {box_size})"
            boxes.append(kind)
            if off + box_size > size:
                return True, (
                    f"mp4 '{kind}' box at byte {off} needs {box_size} bytes but only "
                    f"{size - off} remain: the file was cut short"
                )
            off += box_size
    if "moov" not in boxes:
        return True, (
            f"mp4 has {'/'.join(boxes)} but no 'moov' index: the recording was cut off before "
            "the index was written"
        )
    return True, None


def _row(path: Path) -> dict:
    return {
        "path": str(path),
        "size_bytes": None,
        "checksum": None,
        "start_utc": None,
        "end_utc": None,
        "frame_count": None,
        "fps": None,
        "width": None,
        "height": None,
        "codec": None,
        "duration_s": None,
        "short": None,
        "status": "ok",
        "reason": "",
    }


def probe_segment(
    path: str | os.PathLike,
    expected_width: int = 640,
    expected_height: int = 512,
    expected_fps: float = 10.0,
    nominal_seconds: float = 300,
    *,
    pattern: str = DEFAULT_PATTERN,
    tz: tzinfo | None = None,
) -> dict:
    """One ``video_segments`` row for a file: metadata, sha256 and a status with its reason.

    Cheap by design: container metadata plus the first and last frame only (one seek), never a
    full decode. Never raises for a bad file; the first problem found, in the order ``empty``,
    ``corrupt``, ``truncated``, ``bad_name``, ``wrong_resolution``, ``wrong_fps``, sets
    ``status`` and ``reason`` says why in a sentence (``reason`` is ``""`` when ``ok``).
    ``start_utc`` comes from the file name (``pattern``; ``tz`` also checks the day folder),
    ``end_utc`` is start + frames / fps. ``short`` flags a valid segment under
    ``nominal_seconds`` (cut at a schedule boundary or a restart): information, not a fault.
    """
    path = Path(path)
    row = _row(path)
    problems: dict[str, str] = {}

    try:
        _, start = parse_segment_name(path, pattern, tz=tz)
        row["start_utc"] = start
    except ValueError as exc:
        problems["bad_name"] = f"file name does not follow the archive layout: {exc}"

    try:
        _probe_content(path, row, problems, expected_width, expected_height, expected_fps)
    except (OSError, cv2.error, ValueError) as exc:  # unreadable file: record, never raise
        problems.setdefault("corrupt", f"cannot be read: {type(exc).__name__}: {exc}")

    if row["frame_count"] and row["fps"]:
        row["duration_s"] = row["frame_count"] / row["fps"]
        row["short"] = row["duration_s"] < nominal_seconds - 1.0 / row["fps"]
        if row["start_utc"] is not None:
            row["end_utc"] = row["start_utc"] + timedelta(seconds=row["duration_s"])

    for status in _PRECEDENCE:
        if status in problems:
            row["status"] = status
            others = [r for s, r in problems.items() if s != status]
            row["reason"] = " ".join([problems[status], *(f"Also: {r}" for r in others)])
            break
    return row


def _probe_content(
    path: Path, row: dict, problems: dict[str, str], width: int, height: int, fps: float
) -> None:
    size = path.stat().st_size
    row["size_bytes"] = size
    if size == 0:
        problems["empty"] = "file is empty (0 bytes): the recorder created it but wrote nothing"
        row["checksum"] = hashlib.sha256(b"").hexdigest()
        return
    row["checksum"] = _sha256(path)

    is_mp4, truncation = _mp4_structure(path, size)
    if not is_mp4:  # the recorder writes mp4 only: no need to ask the decoder about garbage
        problems["corrupt"] = (
            f"not an mp4: the {size}-byte file does not start with an 'ftyp' box "
            "(garbage or another format)."
        )
        return
    if truncation:
        problems["truncated"] = truncation + f" ({size} bytes on disk)."
        return

    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened():
            problems["corrupt"] = "an mp4 that the video decoder cannot open."
            return
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        row["frame_count"] = max(n, 0)
        row["fps"] = float(cap.get(cv2.CAP_PROP_FPS)) or None
        row["width"] = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        row["height"] = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        row["codec"] = _fourcc(cap.get(cv2.CAP_PROP_FOURCC))
        if n <= 0:
            problems["corrupt"] = "container declares no video frames."
            return
        ok, first = cap.read()
        if not ok or first is None:
            problems["corrupt"] = "container opens but its first frame cannot be decoded."
            return
        if n > 1:
            cap.set(cv2.CAP_PROP_POS_FRAMES, n - 1)
            ok, last = cap.read()
            if not ok or last is None:
                problems["truncated"] = (
                    f"container declares {n} frames but the last one (index {n - 1}) cannot "
                    "be decoded: fewer frames on disk than the index says."
                )
                return
        got_h, got_w = first.shape[:2]
        if (got_w, got_h) != (width, height) or (row["width"], row["height"]) != (got_w, got_h):
            problems["wrong_resolution"] = (
                f"frames are {got_w}x{got_h} (container says {row['width']}x{row['height']}), "
                f"expected {width}x{height}."
            )
        if row["fps"] is None or abs(row["fps"] - fps) > _FPS_TOLERANCE * fps:
            problems["wrong_fps"] = f"container frame rate is {row['fps']} fps, expected {fps}."
    finally:
        cap.release()


def iter_frames(path: str | os.PathLike, start: int = 0) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(index, grey HxW uint8)`` frames from ``start`` on, one decoded frame at a time.

    For the detector stage: memory stays at one frame whatever the segment length. Raises
    :class:`ValueError` if the file cannot be opened or ``start`` cannot be reached (probe the
    file first; only ``ok`` segments are meant to be streamed). An ``s3://`` path is read from a
    temporary local copy, deleted when the generator ends
    (:func:`~dalek_assets.ingest.archive_store.open_video`).
    """
    with open_video(path) as local:
        cap = cv2.VideoCapture(str(local), cv2.CAP_FFMPEG)
        try:
            if not cap.isOpened():
                raise ValueError(f"{path}: cannot be opened as a video")
            if start > 0 and not cap.set(cv2.CAP_PROP_POS_FRAMES, start):
                raise ValueError(f"{path}: cannot seek to frame {start}")
            index = int(start)
            while True:
                ok, frame = cap.read()
                if not ok:
                    return
                if frame.ndim == 3:
                    frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                yield index, frame
                index += 1
        finally:
            cap.release()
