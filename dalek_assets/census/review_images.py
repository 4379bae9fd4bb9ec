"""The two daily summary images of the review queue, per camera and local day.

Paper, "Toy Outlier Criteria Based on Sinuosity" (the daily summaries of fig:straigth) and
"Manual Examination of High-Sinuosity Trajectories" (fig:trajectory_summary):

- ``points``: every flagged trajectory of the camera-day as coloured points (its box centres) on
  the 640x512 image frame, with its id next to it (fig:straigth left, fig:trajectory_comparison).
- ``summary``: a background that is the mean of 100 empty frames of the camera-day, with each
  trajectory's detection crops at its start, middle and end inset in green circles at the
  positions where they were taken, and the ids in red (fig:straigth right,
  fig:trajectory_summary).

Ids on the images are the trajectory's number within its camera-day (``track_id % 10**7``,
:func:`short_id`); the full id is ``camera * 10**15 + YYYYMMDD * 10**7 + short id`` (the header
says so) and the review CSV lists both.

Departures from the paper, for legibility: the images are drawn at twice the sensor's size; the
background is contrast-stretched for display (1st-99.5th percentile; the mean itself is returned
unstretched) and each inset is stretched on its own and enlarged (pixels kept square, nearest
neighbour) so that a 5-px object fills a visible part of its circle; a thin line joins each
trajectory's box centres under its insets; a middle or end inset that sits on an earlier one of
the same trajectory carries no second id; a dark margin keeps insets at the image edges whole.

"Empty" (the paper: a frame "which does not contain any detected objects") means a frame of a
readable segment that the detector read (``detection_segments`` without error, when that table
exists) with no detection, masked ones included, and no flat-field correction. The 100 are
spread over the day: one per segment, evenly chosen, when the day has 100 segments or more
(its first empty frame, so that little is decoded); otherwise evenly over all the day's empty
frames. With fewer empty frames the mean is over those, and the header says how many.

Frames are streamed (:func:`dalek_assets.ingest.probe.iter_frames`), each needed segment once,
from the first frame needed from it (a seek) to the last; at most one decoded frame is held
besides the crops.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from dalek_assets.ids import BLOCK
from dalek_assets.ingest.probe import iter_frames

__all__ = ["N_BACKGROUND", "SCALE", "DaySummary", "background_frames", "image_names",
           "render_camera_day", "short_id"]

WIDTH, HEIGHT = 640, 512
#: Frames averaged into the background (the paper's 100 empty frames).
N_BACKGROUND = 100
#: Output images are drawn at this multiple of the sensor's size.
SCALE = 2
#: Inset circle diameter on the output image (px) at least; a crop covers >= 17 sensor px.
INSET_MIN_D = 72
CROP_MIN_HALF = 8
GREEN, RED, BLACK, WHITE = (0, 255, 0), (0, 0, 255), (0, 0, 0), (255, 255, 255)
HEADER_H = 64
#: Drawing order of the insets (the start on top).
ORDER = {"end": 0, "middle": 1, "start": 2}
#: Dark margin around the frame, so that insets at the image edges are drawn whole.
MARGIN = 44


def short_id(trajectory_id) -> int:
    """The trajectory's number within its camera-day (what the images print)."""
    return int(trajectory_id) % BLOCK


def image_names(camera: int, day: date) -> tuple[str, str]:
    """File names of the camera-day's (points, summary) images."""
    stem = f"cam{int(camera)}_{day.isoformat()}"
    return f"{stem}_points.png", f"{stem}_summary.png"


@dataclass
class Crop:
    """One inset: the detection box of a trajectory point and the pixels around it."""

    trajectory_id: int
    which: str  # start | middle | end
    segment: str
    frame_index: int
    cx: float
    cy: float
    box: tuple[float, float, float, float]
    half: int
    pixels: np.ndarray | None = None  # (2*half+1) square, grey uint8


@dataclass
class DaySummary:
    """What was drawn for one camera-day (the images' paths and the data behind them)."""

    camera: int
    day: date
    trajectories: int
    points_png: Path
    summary_png: Path
    background: np.ndarray | None  # float64 mean of the empty frames, HxW; None if none
    background_frames: list[tuple[str, int]] = field(default_factory=list)
    crops: list[Crop] = field(default_factory=list)


def _partition(wh, table: str, camera: int, day: date, columns=None) -> pd.DataFrame | None:
    part = {"camera": camera, "day": day}
    if not wh.has_partition(table, part):
        return None
    return wh.read_partition(table, part, columns=columns)


def background_frames(segments: pd.DataFrame, busy: set[tuple[str, int]],
                      n: int = N_BACKGROUND) -> list[tuple[str, int]]:
    """``n`` empty frames (segment file name, frame index) spread over the day.

    ``segments``: readable segments (``file_name``, ``frame_count``, ``start_utc``); ``busy``:
    the frames that are not empty. With ``n`` segments or more, one frame per chosen segment
    (its first empty one, so that reading it decodes little); otherwise evenly over all the
    day's empty frames.
    """
    segs = segments.sort_values("start_utc")
    one_each = len(segs) >= n
    candidates: list[tuple[str, int]] = []
    for s in segs.itertuples():
        for i in range(int(s.frame_count)):
            if (s.file_name, i) not in busy:
                candidates.append((s.file_name, i))
                if one_each:
                    break
    if len(candidates) <= n:
        return candidates
    picks = np.unique(np.linspace(0, len(candidates) - 1, n).round().astype(int))
    return [candidates[i] for i in picks]


def _end_points(points: pd.DataFrame) -> list[tuple[str, pd.Series]]:
    p = points.sort_values("frame")
    rows = [p.iloc[0], p.iloc[len(p) // 2], p.iloc[-1]]
    return list(zip(("start", "middle", "end"), rows, strict=True))


def _crop_for(tid: int, which: str, row) -> Crop:
    w, h = float(row.x2 - row.x1), float(row.y2 - row.y1)
    half = max(CROP_MIN_HALF, int(math.ceil(0.75 * max(w, h))) + 3)
    return Crop(int(tid), which, str(row.segment), int(row.frame_index),
                float(row.x1 + row.x2) / 2, float(row.y1 + row.y2) / 2,
                (float(row.x1), float(row.y1), float(row.x2), float(row.y2)), half)


def _read_frames(paths: dict[str, str], wanted: dict[str, set[int]], on_frame) -> int:
    """Stream each segment once, from its first wanted frame (a seek) to its last;
    ``on_frame(seg, index, frame)``."""
    read = 0
    for seg, indices in wanted.items():
        last = max(indices)
        for index, frame in iter_frames(paths[seg], start=min(indices)):
            if index in indices:
                on_frame(seg, index, frame)
                read += 1
            if index >= last:
                break
    return read


def _n(k: int) -> str:
    return f"{k} flagged trajector{'y' if k == 1 else 'ies'}"


def _stretch(img: np.ndarray, lo_pct: float, hi_pct: float, min_range: float) -> np.ndarray:
    lo, hi = np.percentile(img, [lo_pct, hi_pct])
    if hi - lo < min_range:
        mid = (hi + lo) / 2
        lo, hi = mid - min_range / 2, mid + min_range / 2
    return np.clip((img.astype(np.float64) - lo) * 255.0 / (hi - lo), 0, 255).astype(np.uint8)


def _text(img, text, org, scale, colour, thickness=1):
    """Text with a dark outline, readable on any background."""
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, BLACK, thickness + 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thickness, cv2.LINE_AA)


def _inset(canvas: np.ndarray, crop: Crop, label: str, x0: int, y0: int) -> None:
    """Paste ``crop`` enlarged in a green circle centred where it was taken; the id in red."""
    side = 2 * crop.half + 1
    zoom = max(SCALE, int(math.ceil(INSET_MIN_D / side)))
    d = side * zoom
    tile = cv2.resize(_stretch(crop.pixels, 1, 99.9, 24), (d, d), interpolation=cv2.INTER_NEAREST)
    tile = cv2.cvtColor(tile, cv2.COLOR_GRAY2BGR)
    x1, y1, x2, y2 = crop.box  # the detection box, 1 px outside it, in tile pixels
    to_tile = lambda v, c: int(round((v - c + crop.half + 0.5) * zoom))  # noqa: E731
    cv2.rectangle(tile, (to_tile(x1 - 1.5, crop.cx), to_tile(y1 - 1.5, crop.cy)),
                  (to_tile(x2 + 1.5, crop.cx), to_tile(y2 + 1.5, crop.cy)), (0, 200, 255), 1)
    cx, cy = int(round(crop.cx * SCALE)) + x0, int(round(crop.cy * SCALE)) + y0
    r = d // 2
    mask = np.zeros((d, d), np.uint8)
    cv2.circle(mask, (r, r), r - 1, 255, -1)
    top, left = cy - r, cx - r
    ys, xs = slice(max(top, HEADER_H), min(top + d, canvas.shape[0])), \
        slice(max(left, 0), min(left + d, canvas.shape[1]))
    sub_y = slice(ys.start - top, ys.stop - top)
    sub_x = slice(xs.start - left, xs.stop - left)
    keep = mask[sub_y, sub_x] > 0
    canvas[ys, xs][keep] = tile[sub_y, sub_x][keep]
    cv2.circle(canvas, (cx, cy), r, GREEN, 2, cv2.LINE_AA)
    if label:
        _text(canvas, label, (cx + int(0.72 * r), cy - int(0.72 * r)),
              0.8 if crop.which == "start" else 0.6, RED, 2)


def _labelled(crops: list[Crop]) -> set[int]:
    """Which crops carry their id: the start always, the middle and end only when they do not
    sit on an earlier inset of the same trajectory (three ids in one spot do not read)."""
    keep, placed = set(), defaultdict(list)
    for k, c in sorted(enumerate(crops), key=lambda kc: ORDER[kc[1].which], reverse=True):
        near = any(math.hypot(c.cx - x, c.cy - y) * SCALE < INSET_MIN_D
                   for x, y in placed[c.trajectory_id])
        if c.which == "start" or not near:
            keep.add(k)
        placed[c.trajectory_id].append((c.cx, c.cy))
    return keep


def _summary_image(background, n_bg: int, crops: list[Crop], paths_px, camera, day,
                   n_traj: int) -> np.ndarray:
    w, h = WIDTH * SCALE, HEIGHT * SCALE
    x0, y0 = MARGIN, HEADER_H + MARGIN
    canvas = np.full((h + y0 + MARGIN, w + 2 * MARGIN, 3), 40, np.uint8)
    canvas[:HEADER_H] = 0
    frame = canvas[y0:y0 + h, x0:x0 + w]
    if background is not None:
        bg = cv2.resize(_stretch(background, 1, 99.5, 16), (w, h), interpolation=cv2.INTER_LINEAR)
        frame[:] = cv2.cvtColor(bg, cv2.COLOR_GRAY2BGR)
    else:
        frame[:] = 96
    cv2.rectangle(canvas, (x0 - 1, y0 - 1), (x0 + w, y0 + h), (90, 90, 90), 1)
    for pts in paths_px:  # the path under the insets, thin, so the three insets read as one
        p = np.round(np.asarray(pts) * SCALE + [x0, y0]).astype(np.int32)
        cv2.polylines(canvas, [p.reshape(-1, 1, 2)], False, (0, 160, 0), 1, cv2.LINE_AA)
    labelled = _labelled(crops)
    for k, crop in sorted(enumerate(crops), key=lambda kc: ORDER[kc[1].which]):
        if crop.pixels is not None:
            _inset(canvas, crop, str(short_id(crop.trajectory_id)) if k in labelled else "",
                   x0, y0)
    if n_bg >= N_BACKGROUND:
        bg_text = f"background: mean of {n_bg} empty frames"
    elif n_bg:
        bg_text = (f"background: mean of only {n_bg} empty frames "
                   f"(the day has fewer than {N_BACKGROUND})")
    else:
        bg_text = "background: none (no empty frame this day)"
    _text(canvas, f"camera {camera}   {day.isoformat()} (local day)   "
          f"{_n(n_traj)}   {bg_text}", (10, 26), 0.62, WHITE, 1)
    _text(canvas, "insets: detection at start (large id) / middle / end, orange box = detection; "
          f"id = trajectory_id - {camera}{day:%Y%m%d}0000000", (10, 52), 0.55, WHITE, 1)
    return canvas


def _points_image(points: pd.DataFrame, out: Path, camera: int, day: date) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patheffects as pe
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12.8, 10.9), dpi=100)
    cmap = plt.get_cmap("tab10")
    groups = list(points.sort_values("frame").groupby("track_id", sort=True))
    for k, (tid, p) in enumerate(groups):
        colour = cmap(k % 10)
        cx, cy = (p["x1"] + p["x2"]) / 2, (p["y1"] + p["y2"]) / 2
        ax.scatter(cx, cy, s=9, color=colour, linewidths=0)
        x, y = cx.iloc[-1], cy.iloc[-1]  # the label beside the last point, inside the frame
        offset = (5 if x < WIDTH - 40 else -28, -16 if y < 30 else 5)
        ax.annotate(str(short_id(tid)), (x, y), xytext=offset, textcoords="offset points",
                    color=colour, fontsize=13, weight="bold",
                    path_effects=[pe.withStroke(linewidth=3, foreground="white")])
    ax.set_xlim(0, WIDTH)
    ax.set_ylim(HEIGHT, 0)
    ax.set_aspect("equal")
    ax.set_facecolor("#e8e8e8")
    ax.grid(True, color="white")
    ax.set_xlabel("x (px)", fontsize=12)
    ax.set_ylabel("y (px)", fontsize=12)
    ax.set_title(f"camera {camera}, {day.isoformat()} (local day): {_n(len(groups))}, "
                 f"box centres\nid = trajectory_id - {camera}{day:%Y%m%d}0000000 "
                 "(label at the last point; full ids in the review CSV)", fontsize=13, pad=12)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def render_camera_day(wh, camera: int, day: date, trajectory_ids, out_dir: Path,
                      n_background: int = N_BACKGROUND) -> DaySummary:
    """Draw the camera-day's two images for ``trajectory_ids`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ids = {int(t) for t in trajectory_ids}
    tracks = _partition(wh, "tracks", camera, day)
    if tracks is None:
        raise FileNotFoundError(f"tracks of camera {camera} on {day} are not in the warehouse")
    points = tracks[tracks["track_id"].isin(ids)]
    segs = _partition(wh, "video_segments", camera, day)
    segs = segs[segs["status"] == "ok"] if segs is not None else pd.DataFrame(
        columns=["file_name", "path", "frame_count", "start_utc"])
    busy: set[tuple[str, int]] = set()
    dets = _partition(wh, "detections", camera, day, ["segment", "frame_index"])
    if dets is not None:
        busy |= set(zip(dets["segment"], dets["frame_index"].astype(int), strict=True))
    dseg = _partition(wh, "detection_segments", camera, day)
    if dseg is not None:  # only frames the detector read can be called empty
        read_ok = dseg[dseg["error"].fillna("") == ""]
        segs = segs[segs["file_name"].isin(set(read_ok["segment"]))]
        for s in read_ok.itertuples():
            busy |= {(s.segment, int(i)) for i in s.ffc_frame_indices}
    bg_frames = background_frames(segs, busy, n_background)

    crops = [_crop_for(tid, which, row) for tid, p in points.groupby("track_id")
             for which, row in _end_points(p)]
    wanted: dict[str, set[int]] = defaultdict(set)
    for seg, i in bg_frames:
        wanted[seg].add(i)
    by_frame: dict[tuple[str, int], list[Crop]] = defaultdict(list)
    for c in crops:
        wanted[c.segment].add(c.frame_index)
        by_frame[(c.segment, c.frame_index)].append(c)
    bg_set = set(bg_frames)
    acc = {"sum": None, "n": 0, "used": []}

    def on_frame(seg, index, frame):
        if (seg, index) in bg_set:
            acc["sum"] = frame.astype(np.float64) if acc["sum"] is None else acc["sum"] + frame
            acc["n"] += 1
            acc["used"].append((seg, index))
        for c in by_frame.get((seg, index), ()):
            c.pixels = cv2.getRectSubPix(frame, (2 * c.half + 1,) * 2, (c.cx, c.cy))

    # every catalogued segment: a crop's segment may have been left out of the background
    all_segs = _partition(wh, "video_segments", camera, day)
    paths = {} if all_segs is None else dict(
        zip(all_segs["file_name"], all_segs["path"], strict=True))
    _read_frames(paths, {s: wanted[s] for s in sorted(wanted)}, on_frame)
    background = acc["sum"] / acc["n"] if acc["n"] else None

    paths_px = [np.column_stack([(p["x1"] + p["x2"]) / 2, (p["y1"] + p["y2"]) / 2])
                for _, p in points.sort_values("frame").groupby("track_id")]
    points_name, summary_name = image_names(camera, day)
    _points_image(points, out_dir / points_name, camera, day)
    img = _summary_image(background, acc["n"], crops, paths_px, camera, day,
                         points["track_id"].nunique())
    cv2.imwrite(str(out_dir / summary_name), img)
    return DaySummary(camera, day, int(points["track_id"].nunique()), out_dir / points_name,
                      out_dir / summary_name, background, acc["used"], crops)
