"""Ground truth of the simulated archive, written beside it in ``<out>/truth/``.

The pipeline reads only the ``cam*/`` folders of an archive; everything it must not see, but an
evaluation needs, lives here (paper, "Benchmark for SORT on the Synthetic Video Dataset" scores
with MOTChallenge metrics; "Monitoring Camera Orientation Changes" needs the true pointing;
"Performance Evaluations Using ADS-B-Equipped Aircraft" the true aircraft positions)::

    truth/classes.csv                      class_id,name  (airplane=1 bird=2 flock=3 cloud=4
                                           leaf=5 moon=6 rotorcraft=7, from :mod:`.mot`)
    truth/objects.csv                      one row per object id (an object = one trajectory in
                                           one segment of one camera): id, trajectory_id, class,
                                           parent (flock of a bird), camera, day, segment,
                                           first/last frame, frames, max visibility, size_m,
                                           icao24/callsign/typecode for aircraft
    truth/segments.csv                     every planned segment: nominal start (the file name),
                                           clock error, true start of frame 1, fault, FFC and
                                           sunshade-closed frame counts, its gt file
    truth/orientation.csv                  true (az, el, roll) of each camera per local day, the
                                           site file's, the difference and the rotation angle
    truth/aircraft_positions.csv.gz        trajectory_id, icao24, time (Unix s), lat, lon, h
                                           (WGS 84 ellipsoidal m): the whole 1 s truth track of
                                           every aircraft that appears in at least one rendered
                                           segment, by (day the flight started, trajectory id),
                                           then time (interpolate linearly, as the renderer does)
    truth/cam<N>/<YYYY-MM-DD>/<stem>.gt.txt  MOTChallenge ground truth of one segment

gt rows are ``frame,id,x,y,w,h,conf,class,visibility``, sorted by (frame, id), 3 decimals (the
conventions of :mod:`.mot`, so :func:`~.mot.read_mot` reads them). The simulator writes
``conf = 1`` for every object in view; ``dalek dataset labeled-frames`` then sets it to what a
human labeler would box (:mod:`.labeling`: visible aerial objects, 0 = ignore):

* ``frame`` is 1-based (frame 1 = the file's first frame, shown at true start = nominal start +
  clock error); ``id`` is unique within the whole archive, ``trajectory_id`` (objects.csv) ties
  the appearances of one world object across cameras and segments together;
* the box convention: (x, y) is the top-left corner in the camera model's pixel convention
  (OpenCV: pixel centres at integer coordinates, so column 0 spans [-0.5, 0.5)), hence the box
  centre (x + w/2, y + h/2) is exactly the projection of the object's truth position at the
  frame's true time through the TRUE camera model. Point objects (aircraft, birds, leaves, the
  Moon) have w = h = max(apparent size, 2 px), the apparent size being what the renderer draws
  (aircraft: max of projected length and wingspan); clouds w = apparent width, h = w / aspect;
  a flock the bounding box of its members' boxes that are in the image. Boxes are not clipped
  to the image; a row exists for every frame where the box overlaps the image;
* ``visibility`` is the fraction of the (in-image part of the) box over clear sky, i.e. not
  hidden by the TRUE treeline; it is 0 in frames that do not show the sky at all: FFC freezes
  and closed-sunshade frames (the object is there, the image does not show it).

A truncated segment keeps the gt of every frame it was rendered with (segments.csv says which
files are truncated); empty and corrupt files have none (an empty ``gt`` in segments.csv), and
a segment without objects in view has an empty gt file.

Every file is byte-identical for the same seed (fixed decimals, sorted rows, gzip with mtime 0
and no file name) and written atomically.
"""

from __future__ import annotations

import gzip
import io
import math
import os
from collections.abc import Iterable, Sequence
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.mot import CLASS_IDS, CLASS_NAMES
from dalek_assets.site import SiteConfig
from dalek_assets.synthetic.orientation import true_camera_model, true_orientation
from dalek_assets.synthetic.presets import Preset
from dalek_assets.synthetic.render import AircraftTrack, TruthChunk
from dalek_assets.synthetic.scene import SkyScene, Track

__all__ = [
    "AIRCRAFT_FILE",
    "CLASSES_FILE",
    "OBJECTS_FILE",
    "ORIENTATION_FILE",
    "SEGMENTS_FILE",
    "TRUTH_DIR",
    "SegmentTruth",
    "TruthWriter",
    "gt_relpath",
    "object_census",
    "orientation_table",
]

TRUTH_DIR = "truth"
CLASSES_FILE = "classes.csv"
OBJECTS_FILE = "objects.csv"
SEGMENTS_FILE = "segments.csv"
ORIENTATION_FILE = "orientation.csv"
AIRCRAFT_FILE = "aircraft_positions.csv.gz"

OBJECT_COLUMNS = (
    "id", "trajectory_id", "class_id", "class", "parent_trajectory_id", "camera", "day",
    "segment", "first_frame", "last_frame", "frames", "max_visibility", "size_m", "icao24",
    "callsign", "typecode",
)
SEGMENT_COLUMNS = (
    "camera", "day", "path", "start_utc", "end_utc", "frames", "fault", "time_error_s",
    "true_start_utc", "ffc_frames", "closed_frames", "gt",
)


def _f(x: float, d: int) -> str:
    """Fixed decimals, never "-0.000" (byte-stable text)."""
    return f"{round(float(x), d) + 0.0:.{d}f}"


def _iso(t: datetime) -> str:
    return t.astimezone(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


def _csv(columns: Sequence[str], rows: Iterable[Sequence]) -> str:
    return ",".join(columns) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows)


def _block_then_id(tid: int) -> tuple[int, int]:
    """(start day ordinal, trajectory id) of an aircraft trajectory id (see .render)."""
    return (int(tid) % 10**12) // 10**5, int(tid)


def gt_relpath(camera: int, day: date, segment_path: str) -> str:
    """``truth/cam<N>/<YYYY-MM-DD>/<segment stem>.gt.txt`` (posix, relative to the archive)."""
    return f"{TRUTH_DIR}/cam{int(camera)}/{day.isoformat()}/{Path(segment_path).stem}.gt.txt"


# ------------------------------------------------------------------------------ per segment


class SegmentTruth:
    """The truth sink of one rendered segment: streams gt rows to ``path`` chunk by chunk (each
    chunk sorted by (frame, id), chunks in frame order, so the file is sorted) and gives object
    ids in order of first appearance (ties: trajectory id)."""

    def __init__(self, writer: TruthWriter, camera: int, day: date, segment: str, path: Path):
        self.writer, self.camera, self.day, self.segment = writer, camera, day, segment
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
        self._fh = open(self._tmp, "w")  # noqa: SIM115 - closed in close()/abort()
        self._ids: dict[int, int] = {}  # id(track) -> object id
        self._stats: dict[int, list] = {}  # object id -> [track, first, last, n, max_vis]
        self.rows = 0

    def __call__(self, chunk: TruthChunk) -> None:
        proj = chunk.projection
        k, col = proj.track, proj.frame
        if k.size == 0:
            return
        tracks = proj.tracks
        new = [i for i in np.unique(k).tolist() if id(tracks[i]) not in self._ids]
        if new:
            first_col = {i: int(col[k == i].min()) for i in new}
            for i in sorted(new, key=lambda i: (first_col[i], tracks[i].trajectory_id)):
                oid = self.writer.next_object_id()
                self._ids[id(tracks[i])] = oid
                self._stats[oid] = [tracks[i], math.inf, -math.inf, 0, 0.0]
        lut = np.array([self._ids.get(id(tr), 0) for tr in tracks], dtype=np.int64)
        cls_lut = np.array([CLASS_IDS[tr.cls] for tr in tracks], dtype=np.int64)
        oid = lut[k]
        frame = chunk.first + col + 1
        order = np.lexsort((oid, frame))
        k, col, oid, frame = k[order], col[order], oid[order], frame[order]
        w, h = proj.w[order], proj.h[order]
        x, y = proj.u[order] - w / 2, proj.v[order] - h / 2
        dark = chunk.paused[col] | chunk.closed[col]
        vis = np.where(dark, 0.0, proj.visibility[order])
        cls = cls_lut[k]
        vals = [np.round(a, 3) + 0.0 for a in (x, y, w, h, vis)]
        lines = [
            f"{f},{o},{a:.3f},{b:.3f},{c:.3f},{d:.3f},1,{c_},{e:.3f}\n"
            for f, o, a, b, c, d, c_, e in zip(
                frame.tolist(), oid.tolist(), *(v.tolist() for v in vals[:4]), cls.tolist(),
                vals[4].tolist(), strict=True,
            )
        ]
        self._fh.write("".join(lines))
        self.rows += len(lines)
        uniq, inv = np.unique(oid, return_inverse=True)
        fmin = np.full(uniq.size, np.iinfo(np.int64).max)
        fmax = np.full(uniq.size, -1)
        vmax = np.zeros(uniq.size)
        np.minimum.at(fmin, inv, frame)
        np.maximum.at(fmax, inv, frame)
        np.maximum.at(vmax, inv, vis)
        cnt = np.bincount(inv)
        for j, o in enumerate(uniq.tolist()):
            st = self._stats[o]
            st[1] = min(st[1], int(fmin[j]))
            st[2] = max(st[2], int(fmax[j]))
            st[3] += int(cnt[j])
            st[4] = max(st[4], float(vmax[j]))

    def close(self) -> None:
        self._fh.close()
        os.replace(self._tmp, self.path)
        for oid, (tr, first, last, n, vmax) in sorted(self._stats.items()):
            self.writer.add_object(oid, tr, self.camera, self.day, self.segment, first, last, n,
                                   vmax)

    def abort(self) -> None:
        self._fh.close()
        self._tmp.unlink(missing_ok=True)


# ------------------------------------------------------------------------------ archive-wide


class TruthWriter:
    """Collects the truth of a simulation run and writes the files of ``<out>/truth/``.

    Aircraft tracks of local day D can only appear in segments of days D and D + 1, so the
    positions of the aircraft seen are streamed to the gzip file once day D + 1 is rendered
    (:meth:`finish_day`), in trajectory-id order: memory stays bounded for long archives.
    """

    def __init__(self, out: str | os.PathLike) -> None:
        self.root = Path(out) / TRUTH_DIR
        self.root.mkdir(parents=True, exist_ok=True)
        self._next_id = 1
        self._objects: list[str] = []
        self._segments: list[tuple] = []
        self._pending: dict[int, AircraftTrack] = {}
        self._written: set[int] = set()
        self._gz_tmp = self.root / f".{AIRCRAFT_FILE}.{os.getpid()}.partial"
        self._raw = open(self._gz_tmp, "wb")  # noqa: SIM115 - closed in close()
        self._gz = gzip.GzipFile(filename="", mode="wb", fileobj=self._raw, mtime=0)
        self._gz.write(b"trajectory_id,icao24,time,lat,lon,h\n")

    def next_object_id(self) -> int:
        oid = self._next_id
        self._next_id += 1
        return oid

    def segment(self, camera: int, day: date, segment_path: str) -> SegmentTruth:
        """A sink for one segment's :class:`~.render.TruthChunk` (close or abort it)."""
        rel = gt_relpath(camera, day, segment_path)
        return SegmentTruth(self, camera, day, Path(segment_path).stem, self.root.parent / rel)

    def add_object(self, oid, tr: Track, camera, day, segment, first, last, n, vmax) -> None:
        ac = isinstance(tr, AircraftTrack)
        if ac and tr.trajectory_id not in self._written:
            self._pending[tr.trajectory_id] = tr
        row = (
            oid, tr.trajectory_id, CLASS_IDS[tr.cls], tr.cls,
            "" if tr.parent is None else tr.parent, camera, day.isoformat(), segment,
            first, last, n, _f(vmax, 3), _f(tr.size_m, 3),
            tr.icao24 if ac else "", tr.callsign if ac else "", tr.typecode if ac else "",
        )
        self._objects.append(",".join(map(str, row)))

    def add_segment(self, rec, time_error_s: float, closed_frames: int, gt: str | None) -> None:
        """One row of segments.csv for a planned segment (``gt`` None: no file rendered)."""
        self._segments.append(
            (
                rec.camera, rec.day.isoformat(), rec.path, _iso(rec.start_utc),
                _iso(rec.end_utc), rec.frames, rec.fault or "", _f(time_error_s, 3),
                _iso(rec.start_utc + timedelta(seconds=time_error_s)),
                sum(n for _, n in rec.ffc), closed_frames, gt or "",
            )
        )

    def finish_day(self, day: date) -> None:
        """Stream the positions of aircraft of days before ``day`` seen so far."""
        self._flush(lambda tid: _block_then_id(tid)[0] < day.toordinal())

    def _flush(self, which) -> None:
        for tid in sorted((t for t in self._pending if which(t)), key=_block_then_id):
            tr = self._pending.pop(tid)
            fl = tr.flight
            t = np.asarray(fl.t, dtype=float)
            lat, lon, h = (np.asarray(a, dtype=float) for a in (fl.lat, fl.lon, fl.alt_geo_m))
            ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
            buf = io.StringIO()
            for ti, a, b, c in zip(t[ok].tolist(), lat[ok].tolist(), lon[ok].tolist(),
                                   h[ok].tolist(), strict=True):
                buf.write(f"{tid},{tr.icao24},{ti:.1f},{a:.7f},{b:.7f},{c:.2f}\n")
            self._gz.write(buf.getvalue().encode())
            self._written.add(tid)

    def close(self, site: SiteConfig, preset: Preset, seed: int, cameras: Sequence[int]) -> None:
        """Write the tables and finish the aircraft file."""
        self._flush(lambda tid: True)
        self._gz.close()
        self._raw.close()
        os.replace(self._gz_tmp, self.root / AIRCRAFT_FILE)
        _write_text_atomic(
            self.root / CLASSES_FILE,
            _csv(("class_id", "name"), sorted(CLASS_NAMES.items())),
        )
        self._objects.sort(key=lambda line: int(line.split(",", 1)[0]))
        _write_text_atomic(
            self.root / OBJECTS_FILE,
            ",".join(OBJECT_COLUMNS) + "\n" + "".join(r + "\n" for r in self._objects),
        )
        self._segments.sort(key=lambda r: (r[0], r[3], r[2]))
        _write_text_atomic(self.root / SEGMENTS_FILE, _csv(SEGMENT_COLUMNS, self._segments))
        table = orientation_table(site, preset, seed, cameras)
        _write_text_atomic(self.root / ORIENTATION_FILE, table)

    def abort(self) -> None:
        self._gz.close()
        self._raw.close()
        self._gz_tmp.unlink(missing_ok=True)


def orientation_table(
    site: SiteConfig, preset: Preset, seed: int, cameras: Sequence[int] | None = None
) -> str:
    """orientation.csv text: true vs site-file pointing of every camera on every preset day."""
    cols = (
        "camera", "day", "az_deg", "el_deg", "roll_deg", "nominal_az_deg", "nominal_el_deg",
        "nominal_roll_deg", "d_az_deg", "d_el_deg", "d_roll_deg", "rotation_deg",
    )
    rows = []
    for cam in sorted(cameras or preset.cameras):
        cfg = site.camera(cam)
        nominal = CameraModel.from_config(cfg, site)
        for day in preset.days:
            az, el, roll = true_orientation(site, cam, day, seed, preset)
            true = nominal.with_orientation(az, el, roll)
            d = [
                (az - cfg.azimuth_deg + 180) % 360 - 180,
                el - cfg.elevation_deg,
                (roll - cfg.roll_deg + 180) % 360 - 180,
            ]
            rows.append(
                (cam, day.isoformat(), _f(az, 6), _f(el, 6), _f(roll, 6),
                 _f(cfg.azimuth_deg, 6), _f(cfg.elevation_deg, 6), _f(cfg.roll_deg, 6),
                 *(_f(x, 6) for x in d), _f(rotation_angle_deg(true.R, nominal.R), 6))
            )
    return _csv(cols, rows)


# ------------------------------------------------------------------------------ census


def object_census(
    site: SiteConfig,
    day: date,
    seed: int,
    preset: Preset,
    *,
    cameras: Sequence[int] | None = None,
    step_s: float = 1.0,
    scene: SkyScene | None = None,
    aircraft: Sequence[Track] = (),
) -> pd.DataFrame:
    """Which objects each camera has in view on a local day, without rendering a pixel.

    Every track (the scene's, plus ``aircraft``) is sampled every ``step_s`` seconds over its
    life within the day and projected through each camera's TRUE model; an object counts for
    (camera, local hour) when its centre is in the image above the treeline at some sample
    (flocks by their centre; the Moon only for the scene's ``moon_cameras``). Returns one row
    per (camera, hour, trajectory_id) with its ``class``, the ``samples`` in view and the first
    and last of their times (``t_first``, ``t_last``, Unix s): what the gt files of a
    continuous recording would hold, at ``step_s`` resolution.
    """
    from dalek_assets.ingest.schedule import local_day_bounds

    t0, t1 = (x.timestamp() for x in local_day_bounds(day, site.tz))
    scene = scene or SkyScene(site, seed, preset.scene)
    tracks = [tr for tr in scene.objects(t0, t1) if tr.parent is None]
    tracks += [tr for tr in aircraft if tr.overlaps(t0, t1)]
    moon_cams = {int(c) for c in preset.scene.moon_cameras}
    per_class: dict[str, list] = {}
    for tr in tracks:
        a = math.ceil(max(t0, tr.t0) / step_s) * step_s
        b = min(t1, tr.t1)
        if b < a:
            continue
        t = np.arange(a, b + 1e-9, step_s)
        per_class.setdefault(tr.cls, []).append((tr, t))
    frames = []
    for cls, items in sorted(per_class.items()):
        T = np.concatenate([t for _, t in items])
        P = np.concatenate([tr.positions(t) for tr, t in items])
        idx = np.concatenate([np.full(t.size, j) for j, (_, t) in enumerate(items)])
        tid = np.array([tr.trajectory_id for tr, _ in items], dtype=np.int64)
        hours = pd.to_datetime(T, unit="s", utc=True).tz_convert(site.tz).hour.to_numpy()
        for cam in sorted(cameras or preset.cameras):
            if cls == "moon" and cam not in moon_cams:
                continue
            model = true_camera_model(site, cam, day, seed, preset)
            u, v, _ = model.enu_to_pixel(P)
            ok = model.above_treeline(u, v)
            if not ok.any():
                continue
            df = pd.DataFrame({"hour": hours[ok], "trajectory_id": tid[idx[ok]], "t": T[ok]})
            g = df.groupby(["hour", "trajectory_id"]).t.agg(["size", "min", "max"])
            g = g.rename(columns={"size": "samples", "min": "t_first", "max": "t_last"})
            g = g.reset_index()
            g.insert(0, "camera", cam)
            g["class"] = cls
            frames.append(g)
    if not frames:
        return pd.DataFrame(
            columns=["camera", "hour", "trajectory_id", "samples", "t_first", "t_last", "class"]
        )
    out = pd.concat(frames, ignore_index=True)
    return out.sort_values(["camera", "hour", "trajectory_id"], ignore_index=True)

