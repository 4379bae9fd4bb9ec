"""Tracking a whole camera-day: SORT over every frame in time order, across segments.

Paper, "Reconstruction of Aerial Objects Using YOLOv5 and SORT". The recorder cuts a camera's
stream into 5-minute segments, but an aircraft does not stop at a file boundary: frames of
consecutive segments are numbered on one clock (frames since local midnight at the camera's fps),
frames without detections are still tracker steps, and a recording gap of ``g`` frames is bridged
by ``g`` empty steps while ``g <= max_age`` — a longer gap ends every track, as SORT itself would.

What is tracked, as the paper does it (section "Toy Outlier Search": the census "filter[s] out the
data points from reconstructed trajectories that intersect with the masked area" — the mask is
applied to trajectories, after tracking):

* every detection is a SORT input, treeline-masked ones too; each track point keeps the
  ``masked`` flag of the detection that updated it, so :mod:`.trajectories` can give both the
  full and the sky-only figures. An object skimming the treeline keeps feeding its filter,
  where dropping those detections first would leave SORT coasting blind (and, past the gap, its
  output rule hiding the track for min_hits frames);
* detections on FFC frames are not: a flat-field correction closes the shutter and "interrupts
  the recordings" (section "The Dalek Infrared Camera Array"), so the camera is blind and a frame
  under the FFC square is no new look at the sky (the simulator repeats the last live frame, and
  such still copies made a 4-point "trajectory" moving 0.002 px). An FFC frame is still a tracker
  step, with no detections: the sky moves on during it, and the constant-velocity prediction has
  to count those frames to meet the object where it is when the image returns, as for a short
  recording gap (the simulator's FFC lasts 5-10 frames, well under max_age).

Track ids are unique in the warehouse (:mod:`dalek_assets.ids`): e.g. 1202401150000042 is the
42nd track of camera 1 on 2024-01-15.
"""

from __future__ import annotations

from datetime import date, datetime

import numpy as np
import pandas as pd

from dalek_assets.ids import camera_day_id_base, require_in_block
from dalek_assets.reconstruction.sort import Sort, SortParams

TRACK_POINT_COLUMNS = [
    "track_id", "frame", "segment", "frame_index", "timestamp", "x1", "y1", "x2", "y2",
    "detection_id", "masked",
]
#: Columns :func:`track_camera_day` needs in its detections.
DETECTION_COLUMNS = ["segment", "frame_index", "timestamp", "x1", "y1", "x2", "y2",
                     "detection_id", "masked", "ffc"]


def global_frames(start_utc: pd.Series, frame_index: pd.Series, day_start: datetime,
                  fps: float) -> np.ndarray:
    """Frame number on the camera-day clock: frames since local midnight at ``fps``."""
    offset = (pd.to_datetime(start_utc, utc=True) - pd.Timestamp(day_start)).dt.total_seconds()
    return np.rint(offset.to_numpy() * fps).astype(np.int64) + frame_index.to_numpy(np.int64)


def track_camera_day(
    detections: pd.DataFrame,
    segments: pd.DataFrame,
    camera: int,
    day: date,
    day_start: datetime,
    fps: float,
    params: SortParams | None = None,
) -> pd.DataFrame:
    """Track points of one camera-day.

    ``segments``: the day's readable segments (``file_name``, ``start_utc``, ``frame_count``).
    ``detections``: all the day's detections, :data:`DETECTION_COLUMNS`: ``segment`` (file
    name), ``frame_index`` (0-based in the segment), ``timestamp``, ``x1, y1, x2, y2``,
    ``detection_id``, ``masked`` (kept on the track points) and ``ffc`` (those rows are not
    tracked; their frames are empty steps).
    """
    missing = [c for c in DETECTION_COLUMNS if c not in detections.columns]
    if missing:
        raise ValueError(f"detections lack columns {missing}")
    params = params or SortParams()
    segs = segments.sort_values("start_utc").reset_index(drop=True)
    segs = segs.assign(first=global_frames(segs["start_utc"], pd.Series(0, index=segs.index),
                                           day_start, fps))
    segs["last"] = segs["first"] + segs["frame_count"].astype(np.int64) - 1
    by_seg = {name: i for i, name in enumerate(segs["file_name"])}
    ffc = detections["ffc"].to_numpy(bool)
    dets = detections[detections["segment"].isin(by_seg) & ~ffc].copy()
    seg_idx = dets["segment"].map(by_seg).to_numpy(dtype=np.int64)
    dets["frame"] = segs["first"].to_numpy()[seg_idx] + dets["frame_index"].to_numpy(np.int64)
    dets = dets.sort_values(["frame", "detection_id"]).reset_index(drop=True)
    frame_rows = dets.groupby("frame").indices
    boxes = dets[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)

    base = camera_day_id_base(camera, day)
    out: list[np.ndarray] = []
    tracker, id_offset, last_frame = Sort(params), 0, None
    for seg in segs.itertuples():
        if last_frame is not None:
            gap = seg.first - last_frame - 1
            if gap > params.max_age or gap < 0:  # long gap (or overlap): tracks end here
                id_offset += tracker.tracks_created
                tracker = Sort(params)
            else:
                for _ in range(gap):
                    tracker.update(None)
        for frame in range(seg.first, seg.last + 1):
            rows = frame_rows.get(frame)
            res = tracker.update(boxes[rows] if rows is not None else None)
            if len(res):
                det_rows = rows[res[:, 5].astype(np.int64)]
                ids = base + id_offset + res[:, 4].astype(np.int64)
                out.append(np.column_stack([ids, det_rows, res[:, :4]]))
        last_frame = seg.last

    if not out:
        return pd.DataFrame(columns=TRACK_POINT_COLUMNS).astype({"masked": bool})
    arr = np.concatenate(out)
    numbers = arr[:, 0].astype(np.int64) - base
    require_in_block(camera, day, int(numbers.min()), int(numbers.max()))
    det_rows = arr[:, 1].astype(np.int64)
    points = pd.DataFrame({
        "track_id": arr[:, 0].astype(np.int64),
        "frame": dets["frame"].to_numpy()[det_rows],
        "segment": dets["segment"].to_numpy()[det_rows],
        "frame_index": dets["frame_index"].to_numpy()[det_rows],
        "timestamp": dets["timestamp"].to_numpy()[det_rows],
        "x1": arr[:, 2], "y1": arr[:, 3], "x2": arr[:, 4], "y2": arr[:, 5],
        "detection_id": dets["detection_id"].to_numpy()[det_rows],
        "masked": dets["masked"].to_numpy(bool)[det_rows],
    })
    return points.sort_values(["track_id", "frame"]).reset_index(drop=True)


def track_mot_detections(dets: pd.DataFrame, params: SortParams | None = None) -> pd.DataFrame:
    """SORT over a MOTChallenge detection table (``frame, x, y, w, h, conf``; frames 1-based).

    Returns hypotheses ``frame, id, x, y, w, h, conf, det_row`` where ``conf`` is the score of
    the detection that updated the track in that frame and ``det_row`` its row position in
    ``dets`` (lineage). Frames without detections are still tracker steps.
    """
    out = []
    if len(dets):
        tracker = Sort(params)
        frames = dets["frame"].to_numpy(np.int64)
        xyxy = np.column_stack([dets["x"], dets["y"], dets["x"] + dets["w"],
                                dets["y"] + dets["h"]]).astype(np.float64)
        conf = dets["conf"].to_numpy(np.float64)
        order = np.argsort(frames, kind="stable")
        frames, xyxy, conf = frames[order], xyxy[order], conf[order]
        starts = np.searchsorted(frames, np.arange(1, frames.max() + 2))
        for f in range(1, frames.max() + 1):
            lo, hi = starts[f - 1], starts[f]
            res = tracker.update(xyxy[lo:hi])
            for x1, y1, x2, y2, tid, d in res:
                row = lo + int(d)
                out.append((f, int(tid), x1, y1, x2 - x1, y2 - y1, conf[row], order[row]))
    return pd.DataFrame(out, columns=["frame", "id", "x", "y", "w", "h", "conf", "det_row"])
