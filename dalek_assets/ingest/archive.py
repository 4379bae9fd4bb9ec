"""Layout of the raw video archive: where each 5-minute segment of each camera lives.

The recorder (paper, section "The Dalek Infrared Camera Array": a GStreamer pipeline per camera
writing 5-minute segments) names every file after its start instant. The site file's
``archive.pattern`` (a :meth:`str.format` pattern) gives the layout; the default is::

    cam{camera}/{day}/cam{camera}_{start:%Y%m%dT%H%M%SZ}.mp4

``start`` is the segment start in **UTC**; ``day`` is the **local** (site timezone) calendar date
of that start, so a night's recording is split at local midnight like the sunshade schedule, and
daylight-saving days hold 23 h or 25 h of segments. Fields: ``camera`` (int, optional format
spec such as ``02d``), ``day`` (a :class:`datetime.date`, optional strftime spec, default ISO
``YYYY-MM-DD``) and ``start`` (an aware UTC :class:`datetime`, strftime spec required).

Names that do not follow the pattern are not dropped: :func:`list_segments` returns them with a
parse error so the ingest can record each one as ``bad_name`` instead of silently losing data.

The root may be object storage (``s3://bucket/prefix``, :mod:`dalek_assets.ingest.archive_store`):
the same pattern then gives the prefix of a camera's day, listed alone (never the bucket), and
the same regular expressions parse the keys.
"""

from __future__ import annotations

import re
import string
from dataclasses import dataclass
from datetime import UTC, date, datetime, tzinfo
from fnmatch import fnmatchcase
from functools import lru_cache
from pathlib import Path, PurePath, PurePosixPath

from dalek_assets.ingest.archive_store import ArchiveRoot, is_remote

DEFAULT_PATTERN = "cam{camera}/{day}/cam{camera}_{start:%Y%m%dT%H%M%SZ}.mp4"
FIELDS = ("camera", "day", "start")
_DEFAULT_DAY_SPEC = "%Y-%m-%d"

# strftime directives a name may use, as regular expressions (fixed width where strftime is).
_DIRECTIVES = {
    "Y": r"\d{4}",
    "m": r"\d{2}",
    "d": r"\d{2}",
    "H": r"\d{2}",
    "M": r"\d{2}",
    "S": r"\d{2}",
    "j": r"\d{3}",
    "f": r"\d{6}",
    "y": r"\d{2}",
    "z": r"[+-]\d{4}",
    "%": "%",
}


@dataclass(frozen=True)
class SegmentFile:
    """One file found in a camera's day folder.

    ``error`` is ``None`` when the name parsed (then ``camera`` and ``start_utc`` are set), else a
    sentence saying why the name is not a segment name; such files are kept so that the ingest can
    record them as ``bad_name`` rather than lose them.
    """

    path: PurePath  # a local Path; in an s3 archive the PurePosixPath ``bucket/key``
    camera: int | None
    start_utc: datetime | None
    error: str | None
    size: int | None = None  # from the listing (s3); None: ask the file

    @property
    def ok(self) -> bool:
        return self.error is None


def _spec_regex(spec: str, where: str) -> str:
    """Regular expression for the text a strftime spec produces."""
    out, i = [], 0
    while i < len(spec):
        ch = spec[i]
        if ch != "%":
            out.append(re.escape(ch))
            i += 1
            continue
        if i + 1 >= len(spec) or spec[i + 1] not in _DIRECTIVES:
            raise ValueError(f"archive pattern: unsupported strftime directive in {where} {spec!r}")
        out.append(_DIRECTIVES[spec[i + 1]])
        i += 2
    return "".join(out)


@dataclass(frozen=True)
class _Compiled:
    regex: re.Pattern
    day_spec: str | None
    start_spec: str
    depth: int  # number of path components the pattern spans


def translate(text: str, pattern: str) -> tuple[str, set[str], str | None, str | None]:
    """``text`` (the whole archive ``pattern`` or one of its path components) as a regular
    expression: (regex, fields seen, day spec, start spec). Unknown fields and a {start} spec
    without the full date and time are errors naming ``pattern``."""
    parts: list[str] = []
    seen: set[str] = set()
    day_spec: str | None = None
    start_spec: str | None = None
    for literal, field, spec, conversion in string.Formatter().parse(text):
        parts.append(re.escape(literal))
        if field is None:
            continue
        if field not in FIELDS or conversion:
            raise ValueError(
                f"archive pattern {pattern!r}: unknown field {{{field}}}; allowed: {FIELDS}"
            )
        if field in seen:
            parts.append(f"(?P={field})")
            continue
        seen.add(field)
        if field == "camera":
            parts.append(r"(?P<camera>\d+)")
        elif field == "day":
            day_spec = spec or _DEFAULT_DAY_SPEC
            parts.append(f"(?P<day>{_spec_regex(day_spec, '{day}')})")
        else:
            if not spec:
                raise ValueError(f"archive pattern {pattern!r}: {{start}} needs a strftime spec")
            directives = set(re.findall(r"%(.)", spec))
            if not (
                {"Y", "y"} & directives
                and ({"m", "d"} <= directives or "j" in directives)
                and {"H", "M"} <= directives
            ):
                raise ValueError(
                    f"archive pattern {pattern!r}: {{start:{spec}}} must give the full date and "
                    "time (year, month and day or day of year, hour, minute)"
                )
            start_spec = spec
            parts.append(f"(?P<start>{_spec_regex(spec, '{start}')})")
    return "".join(parts), seen, day_spec, start_spec


@lru_cache(maxsize=32)
def _compile(pattern: str) -> _Compiled:
    """Turn a str.format archive pattern into a full-match regular expression."""
    regex, seen, day_spec, start_spec = translate(pattern, pattern)
    if "camera" not in seen or start_spec is None:
        raise ValueError(f"archive pattern {pattern!r} must contain {{camera}} and {{start:...}}")
    depth = len(PurePosixPath(pattern).parts)
    return _Compiled(re.compile(regex), day_spec, start_spec, depth)


def segment_path(
    root: str | Path, pattern: str, camera: int, start_utc: datetime, tz: tzinfo
) -> Path:
    """Path of the segment of ``camera`` starting at ``start_utc`` (aware) under ``root``.

    The ``day`` folder is the local date of the start in ``tz`` (the site timezone).
    """
    if start_utc.tzinfo is None or start_utc.utcoffset() is None:
        raise ValueError(f"start_utc must be timezone-aware, got naive {start_utc!r}")
    _compile(pattern)  # validate the pattern before formatting
    start = start_utc.astimezone(UTC)
    day = start.astimezone(tz).date()
    return Path(root) / pattern.format(camera=int(camera), day=day, start=start)


def parse_segment_name(
    path: str | PurePath, pattern: str, tz: tzinfo | None = None
) -> tuple[int, datetime]:
    """``(camera, start_utc)`` encoded in a segment's path (its last components) by ``pattern``.

    Raises :class:`ValueError` with a sentence saying what is wrong when the name does not match.
    With ``tz`` given and a ``{day}`` field in the pattern, the day folder must also be the local
    date of the start (a file filed under the wrong day is reported, not silently re-dated).
    """
    comp = _compile(pattern)
    p = PurePath(path)
    if len(p.parts) < comp.depth:
        raise ValueError(
            f"{p}: has {len(p.parts)} path component(s), pattern {pattern!r} needs {comp.depth}"
        )
    tail = "/".join(p.parts[-comp.depth :])
    m = comp.regex.fullmatch(tail)
    if m is None:
        raise ValueError(f"{tail!r} does not match the archive pattern {pattern!r}")
    try:
        start = datetime.strptime(m["start"], comp.start_spec)
    except ValueError as exc:
        raise ValueError(f"{tail!r}: start {m['start']!r} is not a valid time ({exc})") from exc
    start = start.replace(tzinfo=UTC) if start.tzinfo is None else start.astimezone(UTC)
    camera = int(m["camera"])
    if comp.day_spec is not None:
        try:
            day = datetime.strptime(m["day"], comp.day_spec).date()
        except ValueError as exc:
            raise ValueError(f"{tail!r}: day {m['day']!r} is not a valid date ({exc})") from exc
        if tz is not None and start.astimezone(tz).date() != day:
            local = start.astimezone(tz).date()
            raise ValueError(
                f"{tail!r}: filed under day {day} but its start {start:%Y-%m-%dT%H:%M:%SZ} "
                f"is on local day {local}"
            )
    return camera, start


def _day_parts(pattern: str, camera: int, day: date) -> list[str]:
    """The pattern's folder components with camera and day filled in; a ``{start}``-dependent
    component becomes the wildcard ``*``."""
    filled: list[str] = []
    for part in PurePosixPath(pattern).parts[:-1]:
        fields = {f for _, f, _, _ in string.Formatter().parse(part) if f}
        filled.append("*" if "start" in fields else part.format(camera=int(camera), day=day))
    return filled


def _day_dirs(root: Path, pattern: str, camera: int, day: date) -> list[Path]:
    """Folders that can hold ``camera``'s segments of local ``day``: the pattern's folder part
    with camera and day filled in and any ``{start}``-dependent component as a wildcard."""
    filled = _day_parts(pattern, camera, day)
    if not filled:
        return [root]
    rel = "/".join(filled)
    if "*" in rel:
        return sorted(p for p in root.glob(rel) if p.is_dir())
    d = root / rel
    return [d] if d.is_dir() else []


def _object_day_dirs(store: ArchiveRoot, pattern: str, camera: int, day: date,
                     check: bool = True) -> list[PurePath]:
    """:func:`_day_dirs` on object storage: a wildcard component costs one delimited listing
    per prefix above it; without one, the day's prefix is the answer (``check``: only if
    objects are under it)."""
    frontier = [store.base]
    for part in _day_parts(pattern, camera, day):
        if "*" in part:
            frontier = [d for f in frontier for d in store.dirs(f) if fnmatchcase(d.name, part)]
        else:
            frontier = [f / part for f in frontier]
    if check and not any("*" in p for p in _day_parts(pattern, camera, day)):
        frontier = [f for f in frontier if store.is_dir(f)]
    return frontier


def day_folders(root: str | Path, pattern: str, camera: int, day: date) -> list[PurePath]:
    """The existing folders that hold ``camera``'s segments of local ``day`` (may be none)."""
    if is_remote(root):
        return _object_day_dirs(ArchiveRoot(root), pattern, camera, day)
    return _day_dirs(Path(root), pattern, camera, day)


def list_segments(
    root: str | Path, pattern: str, camera: int, day: date, tz: tzinfo | None = None
) -> list[SegmentFile]:
    """Every file of ``camera`` for local ``day``, parsed, sorted by start time.

    Files are taken from the folder(s) the pattern puts that camera's day in; every regular,
    non-hidden file there is returned (hidden files are the writers' in-progress temporaries).
    Files whose name does not parse, that belong to another camera, or (with ``tz`` given) are
    filed under the wrong day come back after the good ones, sorted by name, with ``error`` set.
    A pattern without a ``{day}`` folder needs ``tz`` to pick the day's files out of the flat
    folder; there, unparseable names are returned for every day asked about.
    On an ``s3://`` root the paths are ``bucket/key`` (:class:`PurePosixPath`) with ``size`` set,
    from one delimited listing of the day's prefix.
    """
    comp = _compile(pattern)
    if comp.day_spec is None and tz is None:
        raise ValueError(f"pattern {pattern!r} has no {{day}} field: pass tz to select a day")
    if is_remote(root):
        store = ArchiveRoot(root)
        found = [(p, st.st_size) for folder in
                 _object_day_dirs(store, pattern, camera, day, check=False)
                 for p, st in store.files(folder)]
    else:
        found = [(path, None) for folder in _day_dirs(Path(root), pattern, camera, day)
                 for path in folder.iterdir()
                 if not path.name.startswith(".") and path.is_file()]
    good: list[SegmentFile] = []
    bad: list[SegmentFile] = []
    for path, size in found:
        try:
            cam, start = parse_segment_name(path, pattern, tz=tz)
        except ValueError as exc:
            bad.append(SegmentFile(path, None, None, str(exc), size))
            continue
        if cam != int(camera):
            bad.append(SegmentFile(path, cam, start,
                                   f"{path.name}: camera {cam} file in camera {camera}'s folder",
                                   size))
            continue
        if comp.day_spec is None and start.astimezone(tz).date() != day:
            continue  # flat layout: another day's segment, not ours
        good.append(SegmentFile(path, cam, start, None, size))
    good.sort(key=lambda s: (s.start_utc, s.path.name))
    bad.sort(key=lambda s: s.path.name)
    return good + bad
