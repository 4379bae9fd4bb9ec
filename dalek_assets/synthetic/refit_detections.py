"""A simulated month for the weekly extrinsic refit, without rendering a month of video.

Paper, "Monitoring Camera Orientation Changes" (the weekly ADS-B refit of each camera's Euler
angles, the 1-degree alarm) and issue 11, item 7: the ``month`` archive takes hours to render
and its detector pass longer, so the refit is proven on **detections drawn from the truth
through a stated noise model** instead (:class:`DetectionNoise`); one slow benchmark still goes
through the real detector (``benchmarks/extrinsic_refit_detector.py``).

What is simulated, per local day and camera (every draw ``default_rng([seed, stream, ...])``):

* **ADS-B**: the day's OpenSky state vectors of the simulator's traffic
  (:func:`~.archive.flights_of_day`, :func:`~.adsb.adsb_state_vectors`, default
  :class:`~.adsb.AdsbFaults`: latency, gaps, quantisation, 30 % of aircraft barometric only),
  cleaned by the pipeline (:func:`dalek_assets.adsb.states.clean_states`: the ``adsb_states``
  rows) and cut to the records whose position time lies in the local day (the partition's
  rule). Only flights that come within the 10 km square are generated, and only their rows
  within ``OFFSET_REACH_S`` + 100 s of the square: the same clean rows (each flight's rows come
  from its own stream; the GNSS-baro offset fill reaches 600 s), ~10x cheaper.
* **Recorded time**: the preset's plan (:func:`~.archive.plan_archive`: segment sampling, the
  recording schedule, gaps and file faults); only fault-free segments are read (the pipeline
  detects on ``ok`` segments only); frames whose true time falls in a sunshade-closed window
  are blank (no detection); an FFC frame freezes the sky of the last live frame before the
  pause and its detections carry ``ffc=True`` (the refit ignores them).
* **Detections** (the ``detections`` table layout): each frame shows the sky at its nominal
  time (file name + frame / fps) plus the segment's clock error
  (:func:`~.orientation.segment_time_error`); each aircraft's TRUE position
  (``Flight.positions_at``) at that time goes through the camera's TRUE rotation of the day
  (:func:`~.orientation.true_orientation`, as :func:`~.orientation.true_camera_model` builds
  it). It is kept when in the image, above the treeline and within ``detect_range_m`` of the
  site; then detected with probability ``p_detect``, its box centre the true pixel plus
  Gaussian noise (``sigma_px`` per axis, independent per frame), its box side
  max(``min_box_px``, focal length x max(length, wingspan) / range). False positives (birds,
  leaves): Poisson ``false_per_frame`` per frame, uniform over the image's sky pixels, boxes
  3-8 px. ``masked`` is the pipeline's flag (the box covers a pixel of the site file's mask).

Simplifications, each with why:

* Above the treeline is tested on the aircraft's world direction through the site file's
  mask (the trees do not move). That is what the true model's moved mask encodes
  (:func:`~.orientation._moved_mask` resamples the same mask through the change of rotation)
  without its 0.2 s per camera-day; the two can differ only on a mask edge pixel.
* ``frame_step`` (default 1: every frame at 10 fps) subsamples frames; the benchmark and the
  test say which they use. The noise is independent per frame, so a step of k only widens the
  pixel-noise part of the error by sqrt(k).
* The aircraft database is not consulted: ``length_m``/``wingspan_m`` of ``adsb_states`` stay
  empty (the refit does not use them); the box size uses the simulator's own types.
* Boxes are clipped to the image, as a detector's are: the centre of an aircraft within half a
  box of the edge moves inward (1.6 % of the aircraft detections, up to 2 px).

Cost, measured on this 2-core machine shared with other jobs (``benchmarks/extrinsic_refit.py``,
seed 0, every slot recorded, 1 fps): the month (8 cameras x 31 days) in 64 s -- plan 1.7 s,
traffic 14 s, ADS-B 34 s (579,082 ``adsb_states`` rows), detections 13 s (762,895 rows, 170,598
of aircraft). Rendered, the preset's own sample (2 of 12 slots an hour, 25 M frames) takes
~9-10 h (:mod:`.presets`) and ~34 h through the detector at its measured ~200 frames/s.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from datetime import date, timedelta

import numpy as np
import pandas as pd

from dalek_assets.adsb.states import OFFSET_REACH_S, clean_states
from dalek_assets.calibration.camera import CameraModel, site_cameras
from dalek_assets.calibration.geodesy import geodetic_to_ecef_xyz, site_frame
from dalek_assets.ids import camera_day_ids
from dalek_assets.ingest.schedule import local_day_bounds, sunshade_closed_windows
from dalek_assets.reconstruction.detect_segment import TreelineMask
from dalek_assets.site import SiteConfig, load_site
from dalek_assets.synthetic.adsb import AdsbFaults, adsb_state_vectors
from dalek_assets.synthetic.archive import SegmentRecord, flights_of_day, plan_archive
from dalek_assets.synthetic.orientation import segment_time_error, true_orientation
from dalek_assets.synthetic.presets import Preset, get_preset

__all__ = [
    "DETECTION_COLUMNS",
    "TRUTH_COLUMNS",
    "DetectionNoise",
    "SimulatedMonth",
    "camera_day_detections",
    "day_states",
    "iso_weeks",
    "mean_rotation",
    "pair_days",
    "pull_summary",
    "simulate_month",
    "true_rotation",
    "weekly_refits",
]

_MISS, _FALSE = 61, 62  # random streams: detection draws, false positives
_HALF_SIDE_M = 5000.0  # criterion 1: the 10 km square (the pipeline's default)
_TRIM_S = OFFSET_REACH_S + 100.0
DETECTION_COLUMNS = (
    "camera", "day", "detection_id", "segment", "frame_index", "timestamp", "x1", "y1", "x2",
    "y2", "cx", "cy", "w", "h", "area", "aspect", "score", "class_id", "class_name", "masked",
    "ffc", "source",
)
#: Diagnostic columns beside the table's (never in the warehouse): the aircraft a detection
#: was drawn from (None for a false positive) and its true slant range.
TRUTH_COLUMNS = ("truth_icao24", "truth_range_m")


@dataclass(frozen=True)
class DetectionNoise:
    """How the idealised detector sees the true sky (module docstring); defaults are ours."""

    sigma_px: float = 1.0  # box-centre noise per axis, per frame
    p_detect: float = 0.9  # per frame, for an aircraft in the image within range
    false_per_frame: float = 0.05  # Poisson mean of false positives per frame
    detect_range_m: float = 10_000.0  # slant range beyond which no aircraft is detected
    min_box_px: float = 3.0
    frame_step: int = 1  # every frame_step-th frame of each segment (1: all, 10 fps)

    def __post_init__(self) -> None:
        if not (self.sigma_px >= 0 and 0 <= self.p_detect <= 1 and self.false_per_frame >= 0
                and self.detect_range_m > 0 and self.frame_step >= 1):
            raise ValueError(f"invalid detection noise {self}")


# ------------------------------------------------------------------------------------ ADS-B


def _enu(frame, lat, lon, h) -> np.ndarray:
    return frame.geodetic_to_enu(lat, lon, h)


def _flight_enu(frame, flight) -> np.ndarray:
    return _enu(frame, flight.lat, flight.lon, flight.alt_geo_m)


def day_states(site: SiteConfig, day: date, seed: int, faults: AdsbFaults | None = None,
               *, half_side_m: float = _HALF_SIDE_M, flights=None) -> pd.DataFrame:
    """The ``adsb_states`` rows of a local day (see the module docstring for the trimming)."""
    frame = site_frame(site)
    flights = flights_of_day(site, day, seed) if flights is None else flights
    near, window = [], {}
    margin = half_side_m + 200.0  # the square in ENU, with room for the interpolation
    for f in flights:
        enu = _flight_enu(frame, f)
        inside = (np.abs(enu[:, 0]) <= margin) & (np.abs(enu[:, 1]) <= margin)
        if inside.any():
            near.append(f)
            t_in = f.t[inside]
            window[f.icao24] = (t_in[0] - _TRIM_S, t_in[-1] + _TRIM_S)
    raw = adsb_state_vectors(near, seed, faults)
    if len(raw):
        codes, names = pd.factorize(raw["icao24"])
        lo, hi = np.array([window[a] for a in names], dtype=float).T
        t = raw["lastposupdate"].to_numpy(dtype=float)
        raw = raw[(t >= lo[codes]) & (t <= hi[codes])].reset_index(drop=True)
    states, _ = clean_states(raw, site, half_side_m=half_side_m, source="simulated")
    a, b = local_day_bounds(day, site.tz)
    keep = (states["time"] >= pd.Timestamp(a)) & (states["time"] < pd.Timestamp(b))
    return states[keep.to_numpy()].reset_index(drop=True)


# ------------------------------------------------------------------------------- detections


def true_rotation(site: SiteConfig, camera: int, day: date, seed: int, preset: Preset):
    """World -> camera rotation of the TRUE model of ``camera`` on ``day``."""
    from dalek_assets.calibration.rotation import world_to_camera_rotation

    return world_to_camera_rotation(*true_orientation(site, camera, day, seed, preset))


@dataclass
class _Frames:
    """The frames a camera-day shows: which segment, index, nominal and sky (true) time."""

    seg: np.ndarray
    index: np.ndarray
    t_nominal: np.ndarray
    t_sky: np.ndarray
    ffc: np.ndarray


def _camera_day_frames(site, preset, seed, camera, day, records, fps, step) -> _Frames:
    closed = [(a.timestamp(), b.timestamp()) for a, b in sunshade_closed_windows(site, camera,
                                                                                day)]
    parts = []
    for s, rec in enumerate(records):
        err = segment_time_error(seed, camera, rec.start_utc, preset)
        k = np.arange(0, rec.frames, step)
        t0 = rec.start_utc.timestamp()
        live_k = k.copy()
        paused = np.zeros(k.size, dtype=bool)
        for first, count in rec.ffc:  # a pause shows the last live frame's sky
            sel = (k >= first) & (k < first + count)
            paused |= sel
            live_k[sel] = first - 1
        t_sky = t0 + err + live_k / fps
        blank = np.zeros(k.size, dtype=bool)
        for a, b in closed:
            blank |= (t_sky >= a) & (t_sky < b)
        keep = ~blank
        parts.append((np.full(keep.sum(), s), k[keep], t0 + k[keep] / fps, t_sky[keep],
                      paused[keep]))
    if not parts:
        z = np.zeros(0)
        return _Frames(z.astype(int), z.astype(int), z, z, z.astype(bool))
    return _Frames(*(np.concatenate([p[i] for p in parts]) for i in range(5)))


def _sky_lookup(nominal: CameraModel):
    """f(ENU directions (N, 3)) -> True where the site's treeline does not hide them (edge
    replicated outside the nominal image, as the moved mask is built)."""
    mask = nominal.mask

    def clear(d: np.ndarray) -> np.ndarray:
        u, v, front = nominal.enu_to_pixel(d)
        ok = front & np.isfinite(u) & np.isfinite(v)
        col = np.clip(np.floor(np.nan_to_num(u) + 0.5), 0, nominal.width - 1).astype(np.intp)
        row = np.clip(np.floor(np.nan_to_num(v) + 0.5), 0, nominal.height - 1).astype(np.intp)
        return ok & ~mask[row, col]

    return clear


@dataclass
class _DayTraffic:
    """A day's flights that come within ``detect_range_m``, with their in-range time spans."""

    flights: list
    spans: list[tuple[float, float]]
    size_m: list[float]


def _day_traffic(site, day, seed, detect_range_m: float, flights=None) -> _DayTraffic:
    frame = site_frame(site)
    out = _DayTraffic([], [], [])
    for f in flights_of_day(site, day, seed) if flights is None else flights:
        r = np.linalg.norm(_flight_enu(frame, f), axis=1)
        near = r <= detect_range_m + 500.0  # the 1 s grid: 500 m of slack
        if near.any():
            out.flights.append(f)
            out.spans.append((float(f.t[near][0]) - 1.0, float(f.t[near][-1]) + 1.0))
            out.size_m.append(float(f.size_m))
    return out


def camera_day_detections(site: SiteConfig, preset: Preset, seed: int, camera: int, day: date,
                          records: Sequence[SegmentRecord],
                          noise: DetectionNoise = DetectionNoise(), *,
                          traffic: _DayTraffic | None = None) -> pd.DataFrame:
    """The ``detections`` rows of one camera-day drawn from the truth (module docstring).

    ``records``: the camera-day's planned segments (those with ``fault`` None are read).
    Columns: :data:`DETECTION_COLUMNS` (the warehouse table's, with ``camera`` and ``day``).
    """
    fps = float(site.archive.fps)
    recs = [r for r in records if r.fault is None and r.camera == camera and r.day == day]
    frames = _camera_day_frames(site, preset, seed, camera, day, recs, fps, noise.frame_step)
    traffic = traffic or _day_traffic(site, day, seed, noise.detect_range_m)
    nominal = site_cameras(site)[camera]
    R = true_rotation(site, camera, day, seed, preset)
    clear = _sky_lookup(nominal)
    frame = site_frame(site)
    o, M = frame.origin_ecef, frame.ecef_to_enu
    fx = float(nominal.K[0, 0])
    rng = np.random.default_rng([int(seed), _MISS, int(camera), day.toordinal()])
    order = np.argsort(frames.t_sky, kind="stable")
    t_sorted = frames.t_sky[order]
    hits = []  # (frame row, u, v, size px)
    for f, (a, b), size in zip(traffic.flights, traffic.spans, traffic.size_m, strict=True):
        lo, hi = np.searchsorted(t_sorted, [max(a, f.t[0]), min(b, f.t[-1])], side="left")
        if hi <= lo:
            continue
        rows = order[lo:hi]
        lat, lon, h = f.positions_at(frames.t_sky[rows])
        x, y, z = geodetic_to_ecef_xyz(lat, lon, h)
        d = np.stack([x - o[0], y - o[1], z - o[2]], axis=-1) @ M.T  # ENU metres
        rng_m = np.linalg.norm(d, axis=1)
        cam = d @ R.T
        with np.errstate(invalid="ignore", divide="ignore"):
            uv = nominal.ray_to_pixel(cam)  # intrinsics are the site's: only R is perturbed
        u, v = uv[:, 0], uv[:, 1]
        ok = (rng_m <= noise.detect_range_m) & nominal.in_fov(u, v)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        idx = idx[clear(d[idx])]
        hits.append((rows[idx], u[idx], v[idx], fx * size / rng_m[idx], rng_m[idx],
                     np.full(idx.size, f.icao24, dtype=object)))
    cat = [np.concatenate(c) for c in zip(*hits, strict=True)] if hits else [np.zeros(0)] * 6
    row, u, v, size, true_range, icao = cat
    row = row.astype(np.int64)
    # Independent draws in a fixed order: which are detected, centre noise, box sizes, scores.
    det = rng.random(row.size) < noise.p_detect
    cx = u + rng.normal(0.0, noise.sigma_px, row.size)
    cy = v + rng.normal(0.0, noise.sigma_px, row.size)
    side = np.maximum(noise.min_box_px, size) * rng.uniform(0.9, 1.3, row.size)
    score = rng.uniform(0.4, 0.95, row.size)
    inside = det & nominal.in_fov(cx, cy)
    true_part = (row[inside], cx[inside], cy[inside], side[inside], side[inside], score[inside],
                 icao[inside].astype(object), true_range[inside])
    rng_false = np.random.default_rng([int(seed), _FALSE, int(camera), day.toordinal()])
    false_part = _false_positives(rng_false, frames, noise, nominal, R, clear)
    row, cx, cy, bw, bh, score, icao, true_range = (
        np.concatenate([a, b]) for a, b in zip(true_part, false_part, strict=True))
    df = _table(camera, day, recs, frames, nominal, row, cx, cy, bw, bh, score, icao,
                true_range)
    return df


def _false_positives(rng, frames: _Frames, noise: DetectionNoise, nominal: CameraModel, R,
                     clear):
    """Birds and leaves: Poisson per frame, uniform over the image where it shows sky."""
    n = rng.poisson(noise.false_per_frame, frames.t_sky.size)
    row = np.repeat(np.arange(frames.t_sky.size), n)
    cx = rng.uniform(-0.5, nominal.width - 0.5, row.size)
    cy = rng.uniform(-0.5, nominal.height - 0.5, row.size)
    side = rng.uniform(3.0, 8.0, row.size)
    score = rng.uniform(0.3, 0.8, row.size)
    if row.size:
        sky = clear(nominal.pixel_to_ray(cx, cy) @ R)  # the true camera's viewing directions
        row, cx, cy, side, score = row[sky], cx[sky], cy[sky], side[sky], score[sky]
    none = np.full(row.size, None, dtype=object)
    return row, cx, cy, side, side, score, none, np.full(row.size, np.nan)


def _table(camera, day, recs, frames, nominal, row, cx, cy, bw, bh, score, icao, true_range):
    """The detections table (+ the diagnostic ``truth_*`` columns, see :data:`TRUTH_COLUMNS`)."""
    w_img, h_img = nominal.width, nominal.height
    order = np.lexsort((cx, frames.index[row], frames.seg[row]))
    row, cx, cy, bw, bh, score, icao, true_range = (
        a[order] for a in (row, cx, cy, bw, bh, score, icao, true_range))
    x1 = np.clip(cx - bw / 2, -0.5, w_img - 0.5)
    x2 = np.clip(cx + bw / 2, -0.5, w_img - 0.5)
    y1 = np.clip(cy - bh / 2, -0.5, h_img - 0.5)
    y2 = np.clip(cy + bh / 2, -0.5, h_img - 0.5)
    boxes = np.stack([x1, y1, x2, y2], axis=-1) + 0.5  # TreelineMask works in pixel edges
    masked = TreelineMask(nominal.mask).overlaps(boxes)
    names = np.array([r.path.rsplit("/", 1)[-1] for r in recs] or [""], dtype=object)
    paths = np.array([r.path for r in recs] or [""], dtype=object)
    seg = frames.seg[row]
    us = np.round(frames.t_nominal[row] * 1e6).astype(np.int64)
    w, h = x2 - x1, y2 - y1
    f32 = np.float32
    df = pd.DataFrame({
        "camera": np.full(row.size, camera, dtype=np.int16),
        "day": [day] * row.size,
        "detection_id": camera_day_ids(camera, day, row.size),
        "segment": names[seg],
        "frame_index": frames.index[row].astype(np.int32),
        "timestamp": pd.to_datetime(us, unit="us", utc=True),
        "x1": x1.astype(f32), "y1": y1.astype(f32), "x2": x2.astype(f32), "y2": y2.astype(f32),
        "cx": ((x1 + x2) / 2).astype(f32), "cy": ((y1 + y2) / 2).astype(f32),
        "w": w.astype(f32), "h": h.astype(f32), "area": (w * h).astype(f32),
        "aspect": np.where(h > 0, w / np.where(h > 0, h, 1.0), np.nan).astype(f32),
        "score": score.astype(f32),
        "class_id": np.zeros(row.size, dtype=np.int16),
        "class_name": np.full(row.size, "airplane", dtype=object),
        "masked": masked,
        "ffc": frames.ffc[row],
        "source": paths[seg],
        "truth_icao24": icao,
        "truth_range_m": true_range,
    })
    return df


# ------------------------------------------------------------------------------------ month


def iso_weeks(days: Sequence[date]) -> list[tuple[date, tuple[date, ...]]]:
    """(Monday, the given days of that ISO week) in order: Monday-start local weeks."""
    weeks: dict[date, list[date]] = {}
    for d in sorted(days):
        weeks.setdefault(d - timedelta(days=d.weekday()), []).append(d)
    return [(m, tuple(ds)) for m, ds in weeks.items()]


def mean_rotation(Rs: Sequence[np.ndarray], weights: Sequence[float]) -> np.ndarray:
    """Weighted mean of nearby rotations: the weighted mean rotation vector about the first
    (exact to second order in the spread, ~1e-6 deg for the 1.5 deg step)."""
    import cv2

    Rs = [np.asarray(R, dtype=float) for R in Rs]
    w = np.asarray(weights, dtype=float)
    if not len(Rs) or w.sum() <= 0:
        raise ValueError("mean_rotation needs rotations with positive total weight")
    ref = Rs[0]
    for _ in range(3):  # re-centre on the mean: the tangent-space (Karcher) mean
        vs = np.array([cv2.Rodrigues(R @ ref.T)[0].ravel() for R in Rs])
        mean = (w[:, None] * vs).sum(axis=0) / w.sum()
        ref = cv2.Rodrigues(mean.reshape(3, 1))[0] @ ref
    return ref


@dataclass
class SimulatedMonth:
    """What :func:`simulate_month` drew: the ``adsb_states`` of each day, the ``detections`` of
    each camera-day, the true rotation of each camera-day, and how long it took."""

    preset: Preset
    seed: int
    site: SiteConfig
    noise: DetectionNoise
    states: dict[date, pd.DataFrame]
    detections: dict[tuple[int, date], pd.DataFrame]
    truth: dict[tuple[int, date], np.ndarray]
    timing_s: dict[str, float] = field(default_factory=dict)

    @property
    def days(self) -> list[date]:
        return sorted(self.states)

    @property
    def cameras(self) -> list[int]:
        return sorted({c for c, _ in self.detections})

    def week_states(self, days: Sequence[date]) -> pd.DataFrame:
        return pd.concat([self.states[d] for d in days], ignore_index=True)

    def week_detections(self, camera: int, days: Sequence[date], *,
                        truth_columns: bool = False) -> pd.DataFrame:
        """The camera's detections of ``days``, in the table's layout (``truth_columns``: keep
        the diagnostic :data:`TRUTH_COLUMNS`)."""
        df = pd.concat([self.detections[(camera, d)] for d in days], ignore_index=True)
        return df if truth_columns else df.drop(columns=list(TRUTH_COLUMNS))


def simulate_month(preset: str | Preset = "month", seed: int = 0,
                   site: SiteConfig | None = None, noise: DetectionNoise = DetectionNoise(),
                   *, cameras: Sequence[int] | None = None, n_days: int | None = None,
                   faults: AdsbFaults | None = None, continuous: bool = False,
                   days: Sequence[date] | None = None) -> SimulatedMonth:
    """ADS-B states and truth-drawn detections of a preset (default ``month``: 8 cameras,
    2024-01-01 + 31 days, the default drift and camera 3's 1.5 deg step from 2024-01-10).

    ``continuous``: record every slot of the schedule (``segments_per_hour=None``), as the real
    array does, instead of the preset's sample of slots (``month``: 2 of 12 an hour, a
    rendering economy); the schedule, gaps and file faults apply either way. ``days``: only
    these of the preset's days (the step stays where the preset puts it)."""
    p = get_preset(preset)
    if continuous:
        p = replace(p, segments_per_hour=None)
    if cameras is not None:
        p = replace(p, cameras=tuple(int(c) for c in cameras))
    if n_days is not None:
        p = replace(p, n_days=int(n_days))
    site = site or load_site()
    timing = {"plan": 0.0, "traffic": 0.0, "adsb": 0.0, "detections": 0.0}
    t = time.perf_counter()
    manifest = plan_archive(p, seed, site)
    timing["plan"] = time.perf_counter() - t
    by_cd: dict[tuple[int, date], list[SegmentRecord]] = {}
    for r in manifest.records:
        by_cd.setdefault((r.camera, r.day), []).append(r)
    states, dets, truth = {}, {}, {}
    wanted = p.days if days is None else [d for d in p.days if d in set(days)]
    for day in wanted:
        t = time.perf_counter()
        flights = flights_of_day(site, day, seed)
        traffic = _day_traffic(site, day, seed, noise.detect_range_m, flights)
        timing["traffic"] += time.perf_counter() - t
        t = time.perf_counter()
        states[day] = day_states(site, day, seed, faults, flights=flights)
        timing["adsb"] += time.perf_counter() - t
        t = time.perf_counter()
        for cam in p.cameras:
            dets[(cam, day)] = camera_day_detections(site, p, seed, cam, day,
                                                     by_cd.get((cam, day), []), noise,
                                                     traffic=traffic)
            truth[(cam, day)] = true_rotation(site, cam, day, seed, p)
        timing["detections"] += time.perf_counter() - t
    return SimulatedMonth(p, int(seed), site, noise, states, dets, truth, timing)


def recorded_seconds(month: SimulatedMonth) -> float:
    """Camera-seconds of fault-free segments in the month's plan (for the cost per hour)."""
    m = plan_archive(month.preset, month.seed, month.site)
    return float(sum(r.frames for r in m.records if r.fault is None) / month.site.archive.fps)


# --------------------------------------------------------------------------- weekly refits


def _camera_angles_deg(R, R_ref) -> np.ndarray:
    """Camera-frame (pitch, yaw, roll) deg of ``R`` from ``R_ref`` (R = Rot(omega) @ R_ref)."""
    import cv2

    return np.degrees(cv2.Rodrigues(np.asarray(R) @ np.asarray(R_ref).T)[0].ravel())


def pair_days(pairs: pd.DataFrame) -> np.ndarray:
    """The local day of each pair, read from its detection id's camera-day block."""
    ymd = (pairs["detection_id"].to_numpy(dtype=np.int64) // 10**7) % 10**8
    return np.array([date(int(v) // 10000, int(v) // 100 % 100, int(v) % 100) for v in ymd],
                    dtype=object)


def weekly_refits(month: SimulatedMonth, config=None, *, threshold_deg: float = 1.0,
                  adopt: bool = True, cameras: Sequence[int] | None = None) -> pd.DataFrame:
    """Every camera x ISO week of ``month`` through the pipeline's
    :func:`~dalek_assets.calibration.refit.refit_orientation`, with the operator's step: each
    camera starts from the site file's model; when the alarm fires for a camera-week, that refit
    is adopted (``adopt``) and is the model in force for the later weeks.

    A week partly outside the month is refitted on the days it has (``n_days`` says how many).
    The refit's within-week change detection splits at the site's local days; on a step the
    result is the orientation after it (``change_day``) and its pairs are of those days only.
    Truth of a camera-week: the mean of the true daily rotations weighted by the fit's pairs per
    day (:func:`mean_rotation`); ``truth_*_deg`` are its camera-frame angles from the model in
    force, ``error_deg`` the rotation angle between fit and truth."""
    from dalek_assets.calibration.extrinsic import rotation_from_camera_angles
    from dalek_assets.calibration.refit import RefitConfig, orientation_alarm, refit_orientation
    from dalek_assets.calibration.rotation import rotation_angle_deg

    config = config or RefitConfig()
    in_force = site_cameras(month.site)
    rows = []
    for cam in cameras or month.cameras:
        model = in_force[cam]
        for monday, days in iso_weeks(month.days):
            t = time.perf_counter()
            res = refit_orientation(month.week_states(days), month.week_detections(cam, days),
                                    model, config, timezone=str(month.site.tz))
            seconds = time.perf_counter() - t
            row = {"camera": cam, "week": monday, "n_days": len(days), "status": res.status,
                   "n_aircraft": res.n_aircraft, "n_points": res.n_points,
                   "residual_rms_px": res.residual_rms_px, "refit_s": seconds,
                   "iterations": res.iterations, "R": res.R, "R_ref": model.R,
                   "change_day": getattr(res, "change_day", None)}
            for i, name in enumerate(("pitch", "yaw", "roll")):
                row[f"{name}_deg"] = float(res.angles_deg[i])
                row[f"{name}_err_deg"] = float(res.errors_deg[i])
                row[f"{name}_err_cluster_deg"] = float(res.errors_cluster_deg[i])
            alarm = orientation_alarm(res, threshold_deg)
            row["alarm"] = bool(alarm)
            row["alarm_angles"] = ",".join(f"{n}={v:+.2f}" for n, v in alarm)
            truth_days = {d: 0 for d in days}
            if res.status == "ok" and len(res.pairs):
                for d in pair_days(res.pairs):
                    truth_days[d] += 1
                weights = [truth_days[d] for d in days]
                truth = mean_rotation([month.truth[(cam, d)] for d in days], weights)
                angles = _camera_angles_deg(truth, model.R)
                row["error_deg"] = float(rotation_angle_deg(res.R, truth))
            else:
                angles, row["error_deg"] = np.full(3, np.nan), np.nan
            for i, name in enumerate(("pitch", "yaw", "roll")):
                row[f"truth_{name}_deg"] = float(angles[i])
            row["points_per_day"] = ",".join(str(truth_days[d]) for d in days)
            rows.append(row)
            if alarm and adopt:  # as ``dalek calibration adopt``: after a change, its side
                R = res.R
                if np.all(np.isfinite(res.post_change_angles_deg)):  # the week fit was kept
                    R = rotation_from_camera_angles(res.post_change_angles_deg, model.R)
                model = model.with_rotation(R)
    return pd.DataFrame(rows)


def pull_summary(table: pd.DataFrame, errors: str = "err_cluster") -> dict:
    """Pulls (fit - truth) / error over the ok camera-weeks and the three angles: count,
    mean, std and the share inside +-1 (68 % for well-stated errors)."""
    ok = table[table["status"] == "ok"]
    pulls = []
    for name in ("pitch", "yaw", "roll"):
        e = ok[f"{name}_{errors}_deg"].to_numpy(dtype=float)
        d = ok[f"{name}_deg"].to_numpy(dtype=float) - ok[f"truth_{name}_deg"].to_numpy(dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            pulls.append(d / e)
    p = np.concatenate(pulls)
    p = p[np.isfinite(p)]
    if not p.size:
        return {"n": 0, "camera_weeks": int(len(ok)), "mean": np.nan, "std": np.nan,
                "coverage_1sigma": np.nan}
    return {"n": int(p.size), "camera_weeks": int(len(ok)), "mean": float(p.mean()),
            "std": float(p.std(ddof=1)) if p.size > 1 else np.nan,
            "coverage_1sigma": float(np.mean(np.abs(p) <= 1.0))}
