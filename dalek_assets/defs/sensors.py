"""``archive_sensor``: request the camera-day partitions whose segment files changed.

The recorder (paper, "The Dalek Infrared Camera Array": one GStreamer pipeline per camera writing
5-minute segments) fills one folder per camera and local day (the site's ``archive.pattern``,
``cam{camera}/{day}/…``). Each tick the sensor finds every camera-day folder, computes a digest of
its files (relative names, sizes and mtimes) and requests, for ``camera_day_job``, exactly the
camera-days whose digest differs from the one in its cursor: files added, replaced (size or mtime
changed) or removed, and whole folders that disappeared (``video_segments`` then records the day
as ``no_folder``). The run key is ``<camera|day>@<digest>`` (``@gone-<digest>`` for a folder that
disappeared), so Dagster never launches one archive state twice, even from a tick whose cursor
was lost; the price: a camera-day that returns to exactly an earlier state (same names, sizes and
mtimes) after a different one was ingested is not re-requested.

Cheap on a 100,000-file archive: the scan uses ``os.scandir`` and lists only the day folders that
can have changed: a folder is listed when its own mtime is not older than the previous tick's scan
(minus the settle time), when its camera-day is new or still pending, and on every
``full_scan_every``-th tick. A folder's mtime changes when an entry is created, removed or renamed
in it (new segments, deletions, rsync-style replace-by-rename); it does NOT change when a file is
rewritten in place (``cp`` over an existing file, ``touch``): such a change is found by the next
full scan. ``full_scan_every=1`` lists every folder on every tick. Folder mtimes are compared with
the sensor host's clock: a file server whose clock lags by more than the settle time also leaves
changes to the next full scan.

An ``s3://`` archive (:mod:`dalek_assets.ingest.archive_store`) has no folder mtimes: every tick
lists its objects instead, one delimited listing of the root and then each camera's prefix
recursively (1,000 keys a request: ~100 requests for 100,000 segments), and digests each
camera-day's (key, size, LastModified) in the same cursor. An object replaced by one of the same
size within the same second of LastModified is not seen (pyarrow's listing gives no ETag).

A camera-day whose files or folder changed within the last ``settle_seconds`` waits for a later
tick (a segment still being recorded or copied is not ingested half-written). Camera-days that are
not partitions yet (the local day in progress, or a future day) or never will be (before the
archive's first day, a camera the site does not have) are counted, not requested, and looked at
again every tick.

First tick (no cursor, or one this code cannot read): the sensor compares each camera-day with
what ``video_segments`` catalogued in the warehouse (names and sizes, as its ``inputs_unchanged``
check does) and requests only the camera-days that differ or were never materialized; an archive
that is already ingested starts quietly, a new one is ingested. At most ``max_requests_per_tick``
camera-days are requested per tick (oldest day first); the rest stay pending for the next ticks.

The cursor (``v1:`` + base64 of zlib-compressed JSON) holds the scan time, a 48-bit digest per
camera-day and the pending camera-days: about 14 characters per camera-day (23 kB for the
five-month archive's 1,704), stored by Dagster with every tick.

Defaults, and why: ``minimum_interval_seconds`` 120 (segments arrive every 5 minutes and a day
is a partition only once it has ended, so a faster tick gains nothing, while every tick row keeps
a copy of the cursor: skipped ticks are kept 7 days); ``settle_seconds`` 120 (a recorder or a
copy that has not written for 2 minutes is done); ``full_scan_every`` 15 (in-place rewrites found
within 30 minutes); ``max_requests_per_tick`` 100 (the first ingest of a whole archive is a
backfill's job, which chunks the cheap assets; the sensor then follows it). Sensors take no run
config: :func:`build_archive_sensor` makes one with other settings.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import date, datetime, tzinfo
from pathlib import Path, PurePosixPath

import dagster as dg

from dalek_assets.defs.partitions import (
    camera_day_key,
    camera_partitions,
    day_partitions,
    split_camera_day,
)
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.defs.schedules import camera_day_job
from dalek_assets.ingest.archive import _compile, parse_segment_name, translate
from dalek_assets.ingest.archive_store import ArchiveRoot, ObjectStat, is_remote
from dalek_assets.warehouse.store import Warehouse

DEFAULT_SETTLE_SECONDS = 120
DEFAULT_FULL_SCAN_EVERY = 15
DEFAULT_MAX_REQUESTS = 100
DEFAULT_INTERVAL_SECONDS = 120
CHANGE_TAG = "dalek/archive_change"
_CURSOR_PREFIX = "v1:"
_DIGEST_BYTES = 6


# ----------------------------------------------------------------------------- the cursor
@dataclass
class ArchiveCursor:
    """What the previous tick saw: when it scanned (unix s), each camera-day's digest, the
    camera-days with a change not requested yet, and the ticks since the last full scan."""

    scanned_at: float
    days: dict[str, str] = field(default_factory=dict)
    pending: set[str] = field(default_factory=set)
    ticks_since_full: int = 0

    def encode(self) -> str:
        by_camera: dict[str, dict[str, str]] = {}
        for key in sorted(self.days):
            camera, day = key.split("|")
            by_camera.setdefault(camera, {})[day] = self.days[key]
        doc = {"t": round(self.scanned_at, 3), "n": self.ticks_since_full,
               "p": sorted(self.pending), "d": by_camera}
        raw = json.dumps(doc, separators=(",", ":")).encode()
        return _CURSOR_PREFIX + base64.b64encode(zlib.compress(raw, 9)).decode()

    @classmethod
    def decode(cls, text: str | None) -> ArchiveCursor | None:
        """The cursor ``text`` holds, or None when there is none or it is not one of ours."""
        if not text or not text.startswith(_CURSOR_PREFIX):
            return None
        try:
            doc = json.loads(zlib.decompress(base64.b64decode(text[len(_CURSOR_PREFIX):])))
            days = {f"{c}|{d}": v for c, per_day in doc["d"].items() for d, v in per_day.items()}
            return cls(float(doc["t"]), days, set(doc["p"]), int(doc["n"]))
        except (ValueError, KeyError, TypeError, AttributeError, zlib.error):
            return None


# ----------------------------------------------------------------------------- the layout
@dataclass(frozen=True)
class _Level:
    """One folder component of the archive pattern."""

    text: str
    regex: re.Pattern
    day_spec: str | None
    has_start: bool


def _levels(pattern: str) -> list[_Level]:
    """The folder components of ``pattern`` as full-match regular expressions."""
    _compile(pattern)  # validate the pattern as the ingest does
    levels = []
    for part in PurePosixPath(pattern).parts[:-1]:
        regex, seen, day_spec, _ = translate(part, pattern)
        levels.append(_Level(part, re.compile(regex), day_spec, "start" in seen))
    return levels


@dataclass
class _Folder:
    """A leaf folder of the layout; ``key`` is its camera-day when the path alone names it."""

    path: str
    rel: str  # relative to the root, posix, with a trailing "/" (or "" for the root)
    mtime_ns: int
    key: str | None


def _leaf_folders(root: Path, levels: list[_Level]) -> list[_Folder]:
    """Every folder the layout can hold segments in, found with ``os.scandir``. A folder is kept
    only if the ingest would read it: the pattern, filled with the camera and day it names, must
    give back its exact name (``cam01`` is not ``cam1``'s folder)."""
    if not levels:
        return [_Folder(str(root), "", os.stat(root).st_mtime_ns, None)]
    frontier: list[tuple[str, str, dict]] = [(str(root), "", {})]
    leaves: list[_Folder] = []
    for i, level in enumerate(levels):
        last, nxt = i == len(levels) - 1, []
        for path, rel, found in frontier:
            try:
                entries = os.scandir(path)
            except (FileNotFoundError, NotADirectoryError, PermissionError):
                continue
            with entries:
                for entry in entries:
                    m = level.regex.fullmatch(entry.name)
                    if m is None or not entry.is_dir():
                        continue
                    got = _captures(m, level, found)
                    if got is None:
                        continue
                    if not last:
                        nxt.append((entry.path, f"{rel}{entry.name}/", got))
                        continue
                    key = (str(camera_day_key(got["camera"], got["day"]))
                           if {"camera", "day"} <= got.keys() else None)
                    leaves.append(_Folder(entry.path, f"{rel}{entry.name}/",
                                          entry.stat().st_mtime_ns, key))
        frontier = nxt
    return leaves


def _captures(m: re.Match, level: _Level, found: dict) -> dict | None:
    """``found`` plus the camera and day this folder name gives, or None if it is not a folder
    of the layout (an invalid date, a name the ingest would not format, a camera that
    contradicts an outer folder's)."""
    got = dict(found)
    groups = m.groupdict()
    if groups.get("camera") is not None:
        camera = int(groups["camera"])
        if got.get("camera", camera) != camera:
            return None
        got["camera"] = camera
    if groups.get("day") is not None:
        try:
            day = datetime.strptime(groups["day"], level.day_spec).date()
        except ValueError:
            return None
        if got.get("day", day) != day:
            return None
        got["day"] = day
    if not level.has_start and level.text.format(camera=got.get("camera", 0),
                                                 day=got.get("day", date.min)) != m.group(0):
        return None
    return got


@dataclass
class _Listing:
    """The files of one camera-day, as listed this tick."""

    items: list[str] = field(default_factory=list)  # "rel\0size\0mtime_ns"
    newest_ns: int = 0

    def add(self, rel: str, st: os.stat_result) -> None:
        self.items.append(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}")
        self.newest_ns = max(self.newest_ns, st.st_mtime_ns)

    def digest(self) -> str:
        h = hashlib.blake2b("\n".join(sorted(self.items)).encode(), digest_size=_DIGEST_BYTES)
        return h.hexdigest()

    def sizes(self) -> dict[str, int]:
        """{relative path: size}, what ``video_segments`` stores as ``source``/``size_bytes``."""
        return {rel: int(size) for rel, size, _ in (i.split("\0") for i in self.items)}


def _files(folder: str) -> Iterable[tuple[str, os.stat_result]]:
    """(name, stat) of every non-hidden regular file in ``folder`` (what the ingest reads)."""
    try:
        entries = os.scandir(folder)
    except (FileNotFoundError, NotADirectoryError, PermissionError):
        return
    with entries:
        for entry in entries:
            if not entry.name.startswith(".") and entry.is_file():
                try:
                    yield entry.name, entry.stat()
                except FileNotFoundError:  # removed between listing and stat
                    continue


def _object_folders(store: ArchiveRoot, levels: list[_Level]
                    ) -> tuple[list[_Folder], Callable[[str], list[tuple[str, ObjectStat]]]]:
    """:func:`_leaf_folders` + :func:`_files` of an ``s3://`` archive, from listings: the root's
    prefixes (delimited), then every object under each one that names a camera's (or the
    layout's first) folder, recursively: 1,000 keys a request. A folder's "mtime" is its newest
    object's LastModified. Objects outside the layout's folders are not looked at."""
    by_folder: dict[str, list[tuple[str, ObjectStat]]] = {}
    if not levels:
        by_folder[store.base.as_posix()] = [(p.name, st) for p, st in store.files(store.base)]
        tops = []
    else:
        tops = [d for d in store.dirs(store.base)
                if (m := levels[0].regex.fullmatch(d.name)) and _captures(m, levels[0], {})
                is not None]
    for top in tops:
        for path, st in store.files(top, recursive=True):
            by_folder.setdefault(path.parent.as_posix(), []).append((path.name, st))
    folders = []
    for path, files in sorted(by_folder.items()):
        rel = PurePosixPath(path).relative_to(store.base).parts
        if len(rel) != len(levels):
            continue
        got: dict | None = {}
        for part, level in zip(rel, levels, strict=True):
            m = level.regex.fullmatch(part)
            got = _captures(m, level, got) if m else None
            if got is None:
                break
        if got is None:
            continue
        key = (str(camera_day_key(got["camera"], got["day"]))
               if {"camera", "day"} <= got.keys() else None)
        folders.append(_Folder(path, "".join(f"{p}/" for p in rel),
                               max((st.st_mtime_ns for _, st in files), default=0), key))
    return folders, lambda folder: by_folder.get(folder, [])


# ----------------------------------------------------------------------------- one tick
@dataclass
class SensorSettings:
    settle_seconds: float = DEFAULT_SETTLE_SECONDS
    full_scan_every: int = DEFAULT_FULL_SCAN_EVERY
    max_requests_per_tick: int = DEFAULT_MAX_REQUESTS


@dataclass(frozen=True)
class Change:
    key: str
    kind: str  # "added", "changed" or "removed"
    run_key: str


@dataclass
class TickResult:
    changes: list[Change]
    cursor: ArchiveCursor
    counts: dict[str, int]
    full_scan: bool

    def summary(self, settle_seconds: float) -> str:
        """One line: what was requested and why the rest was not (counts, zeros left out)."""
        c = self.counts
        kinds = ", ".join(f"{n} {k}" for k in ("added", "changed", "removed")
                          if (n := sum(ch.kind == k for ch in self.changes)))
        parts = [f"requested {len(self.changes)} camera-day(s) ({kinds})" if self.changes
                 else "no change", f"{c['unchanged']} camera-day(s) unchanged"]
        for name, text in (
                ("deferred_cap", "changed, left for the next tick (max_requests_per_tick)"),
                ("waiting", f"waiting: files or folder changed in the last {settle_seconds:g} s"),
                ("not_yet", "not a partition yet (the local day has not ended)"),
                ("outside", "outside the partitions (before the archive's first day, or an "
                            "unknown camera)"),
                ("unattributed", "file(s) whose name gives no camera-day")):
            if c[name]:
                parts.append(f"{c[name]} {text}")
        scan = "full" if self.full_scan else "folders whose mtime moved"
        return (f"{'; '.join(parts)}. Scan ({scan}): {c['folders']} day folder(s), "
                f"{c['listed']} listed, {c['files']} file(s)")


def _stored_sizes(wh: Warehouse, key: str) -> dict[str, int] | None:
    """{source: size} catalogued by ``video_segments`` for camera-day ``key``, None if never."""
    camera, day = split_camera_day(key)
    try:
        t = wh.read_arrow("video_segments", {"camera": camera, "day": day},
                          columns=["source", "size_bytes"]).to_pydict()
    except FileNotFoundError:
        return None
    return dict(zip(t["source"], (int(s) for s in t["size_bytes"]), strict=True))


def scan_tick(root: str | Path, pattern: str, tz: tzinfo, previous: ArchiveCursor | None,
              settings: SensorSettings, partition_of: Callable[[str], str],
              warehouse: Warehouse | None = None, now: float | None = None) -> TickResult:
    """One tick without Dagster: what changed since ``previous`` and the cursor to keep.

    ``partition_of(key)`` says whether a camera-day is a partition: ``"yes"``, ``"not_yet"`` (the
    day has not ended) or ``"outside"``. ``warehouse`` is read on the first tick only.
    """
    now = time.time() if now is None else now
    remote = is_remote(root)
    root = root if remote else Path(root)
    settle_ns = int(settings.settle_seconds * 1e9)
    now_ns = int(now * 1e9)
    full = (previous is None or settings.full_scan_every <= 1 or remote
            or previous.ticks_since_full + 1 >= settings.full_scan_every)
    watermark_ns = 0 if previous is None else int(previous.scanned_at * 1e9) - settle_ns - 10**9
    counts = dict.fromkeys(("unchanged", "waiting", "not_yet", "outside", "unattributed",
                            "deferred_cap", "folders", "listed", "files"), 0)

    if remote:  # no folder mtimes: every tick lists the objects (one listing per camera)
        folders, files_of = _object_folders(ArchiveRoot(root), _levels(pattern))
    else:
        folders = _leaf_folders(root, _levels(pattern)) if root.is_dir() else []
        files_of = _files
    counts["folders"] = len(folders)
    bound: dict[str, list[_Folder]] = {}
    for f in folders:
        if f.key is not None:
            bound.setdefault(f.key, []).append(f)
    listings: dict[str, _Listing] = {}
    trusted: dict[str, str] = {}
    for key, group in bound.items():
        old = previous.days.get(key) if previous else None
        if (not full and old is not None and key not in previous.pending
                and all(f.mtime_ns < watermark_ns for f in group)):
            trusted[key] = old
            continue
        listing = listings[key] = _Listing()
        for f in group:
            counts["listed"] += 1
            listing.newest_ns = max(listing.newest_ns, f.mtime_ns)
            for name, st in files_of(f.path):
                listing.add(f.rel + name, st)
    for f in folders:
        if f.key is not None:
            continue
        counts["listed"] += 1  # a folder holding several days: every file names its own
        for name, st in files_of(f.path):
            try:
                camera, start = parse_segment_name(f.rel + name, pattern, tz=tz)
            except ValueError:
                counts["unattributed"] += 1
                continue
            key = str(camera_day_key(camera, start.astimezone(tz).date()))
            listings.setdefault(key, _Listing()).add(f.rel + name, st)
    counts["files"] = sum(len(v.items) for v in listings.values())

    old_days = previous.days if previous else {}
    new = ArchiveCursor(now, {}, set(), 0 if full else previous.ticks_since_full + 1)
    candidates: list[tuple[str, str, str]] = []  # (key, kind, digest or "")
    for key, digest in trusted.items():
        new.days[key] = digest
        counts["unchanged"] += 1
    for key, listing in listings.items():
        where = partition_of(key)
        if where != "yes":
            counts[where] += 1
            continue
        if listing.newest_ns > now_ns - settle_ns:
            counts["waiting"] += 1
            new.pending.add(key)
            if key in old_days:
                new.days[key] = old_days[key]
            continue
        digest = listing.digest()
        if previous is None:
            stored = _stored_sizes(warehouse, key) if warehouse is not None else None
            if stored is not None and stored == listing.sizes():
                new.days[key] = digest
                counts["unchanged"] += 1
            else:
                candidates.append((key, "added" if stored is None else "changed", digest))
        elif old_days.get(key) == digest:
            new.days[key] = digest
            counts["unchanged"] += 1
        else:
            candidates.append((key, "added" if key not in old_days else "changed", digest))
    seen = listings.keys() | trusted.keys()
    for key in old_days.keys() - seen:
        candidates.append((key, "removed", old_days[key]))
    if previous is None and warehouse is not None:
        for p in warehouse.partitions("video_segments"):
            key = str(camera_day_key(p["camera"], p["day"]))
            if key in seen or partition_of(key) != "yes":
                continue
            info = warehouse.partition_info("video_segments", p)
            if info and info["rows"]:  # it catalogued files that are gone
                candidates.append((key, "removed", "warehouse"))

    candidates.sort(key=lambda c: (split_camera_day(c[0])[1], split_camera_day(c[0])[0]))
    changes = []
    for key, kind, digest in candidates:
        if len(changes) >= settings.max_requests_per_tick:
            counts["deferred_cap"] += 1
            new.pending.add(key)
            if key in old_days:
                new.days[key] = old_days[key]
            continue
        if kind == "removed":
            changes.append(Change(key, kind, f"{key}@gone-{digest}"))
        else:
            new.days[key] = digest
            changes.append(Change(key, kind, f"{key}@{digest}"))
    return TickResult(changes, new, counts, full)


# ----------------------------------------------------------------------------- the sensor
def partition_classifier() -> Callable[[str], str]:
    """``key -> "yes" | "not_yet" | "outside"`` for the camera-day partitions as of now."""
    cameras = set(camera_partitions.get_partition_keys())
    first = date.fromisoformat(day_partitions.get_first_partition_key())
    last_key = day_partitions.get_last_partition_key()
    last = date.fromisoformat(last_key) if last_key else date.min

    def classify(key: str) -> str:
        camera, day = split_camera_day(key)
        if str(camera) not in cameras or day < first:
            return "outside"
        return "yes" if day <= last else "not_yet"

    return classify


def build_archive_sensor(name: str = "archive_sensor", *,
                         settle_seconds: float = DEFAULT_SETTLE_SECONDS,
                         full_scan_every: int = DEFAULT_FULL_SCAN_EVERY,
                         max_requests_per_tick: int = DEFAULT_MAX_REQUESTS,
                         minimum_interval_seconds: int = DEFAULT_INTERVAL_SECONDS,
                         default_status: dg.DefaultSensorStatus = dg.DefaultSensorStatus.STOPPED,
                         ) -> dg.SensorDefinition:
    """The archive sensor with these settings (see the module docstring)."""
    settings = SensorSettings(settle_seconds, full_scan_every, max_requests_per_tick)

    @dg.sensor(
        name=name, job=camera_day_job, minimum_interval_seconds=minimum_interval_seconds,
        default_status=default_status,
        description=(f"Requests the camera-days whose segment files were added, replaced or "
                     f"removed (files quiet for {settle_seconds:g} s; folders listed when their "
                     f"mtime moved, all of them every {full_scan_every} ticks; at most "
                     f"{max_requests_per_tick} runs a tick)."),
    )
    def _sensor(context: dg.SensorEvaluationContext, site: SiteResource,
                archive: ArchiveResource, warehouse: WarehouseResource):
        cfg = site.load()
        previous = ArchiveCursor.decode(context.cursor)
        if context.cursor and previous is None:
            context.log.warning("the cursor is not one this sensor wrote: starting over, "
                                "against what the warehouse catalogued")
        store = ArchiveRoot(archive.root)
        if not store.is_dir():
            return dg.SkipReason(f"archive root {store.uri} does not exist")
        result = scan_tick(store.root, cfg.archive.pattern, cfg.tz, previous, settings,
                           partition_classifier(),
                           warehouse=warehouse.get() if previous is None else None)
        summary = result.summary(settle_seconds)
        cursor = result.cursor.encode()
        if not result.changes:
            return dg.SensorResult(skip_reason=dg.SkipReason(summary), cursor=cursor)
        context.log.info(summary)
        return dg.SensorResult(
            run_requests=[dg.RunRequest(run_key=c.run_key,
                                        partition_key=camera_day_key(*split_camera_day(c.key)),
                                        tags={CHANGE_TAG: c.kind}) for c in result.changes],
            cursor=cursor)

    return _sensor


archive_sensor = build_archive_sensor()
