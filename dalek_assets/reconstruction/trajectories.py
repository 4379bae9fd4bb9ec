"""One row per reconstructed trajectory: the quantities of the paper's census (section
"Reconstruction of Aerial Objects Using YOLOv5 and SORT" and the sinuosity census), in pixels and,
through the camera model, in degrees on the sky.

SORT tracks every detection, treeline-masked ones too; the census (section "Toy Outlier Search")
then excludes trajectories under four points and removes the points inside the mask. So each
track gets its figures twice: over all its points, and over its *sky points* (``masked`` false),
what the census keeps of it:

* ``points`` / ``sky_points``: track points, all / not masked;
* ``path_length_px``, ``path_length_deg``: sum of the steps between consecutive points (box
  centres; degrees: the angle between their rays through the camera model);
* ``sky_path_length_px``, ``sky_path_length_deg``: the same along the sky points alone, so a
  masked stretch is crossed by one straight step from the last sky point before it to the first
  after it (what remains once the masked points are removed); 0 for one sky point;
* ``start_end_px``, ``start_end_deg``: first to last point; ``sky_start_end_px``,
  ``sky_start_end_deg``: first to last sky point;
* sky-only figures are NaN for a track with no sky point.

Start/end times, duration, mean speed and mean box area are over all points.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import CameraModel

TRAJECTORY_COLUMNS = [
    "track_id", "points", "sky_points", "start_utc", "end_utc", "duration_s",
    "path_length_px", "sky_path_length_px", "start_end_px", "sky_start_end_px",
    "mean_speed_px_s", "path_length_deg", "sky_path_length_deg", "start_end_deg",
    "sky_start_end_deg", "mean_speed_deg_s", "mean_area_px2", "mean_area_deg2",
]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit rays, accurate for tiny angles (atan2 of cross and dot)."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, (a * b).sum(-1)))


def _lengths(track: np.ndarray, cx: np.ndarray, cy: np.ndarray, rays: np.ndarray):
    """Per track (sorted ids): path length and start-to-end distance, px and deg, of the points
    given (in track, frame order)."""
    if len(track) == 0:
        return pd.DataFrame(columns=["path_px", "path_deg", "se_px", "se_deg"],
                            index=pd.Index([], name="track_id"), dtype=np.float64)
    same = track[1:] == track[:-1]
    step_px = np.where(same, np.hypot(np.diff(cx), np.diff(cy)), 0.0)
    step_deg = np.where(same, _angle_deg(rays[1:], rays[:-1]), 0.0)
    ids, first = np.unique(track, return_index=True)
    last = np.r_[first[1:], len(track)] - 1
    path_px = np.add.reduceat(np.r_[0.0, step_px], first)
    path_deg = np.add.reduceat(np.r_[0.0, step_deg], first)
    se_px = np.hypot(cx[last] - cx[first], cy[last] - cy[first])
    se_deg = _angle_deg(rays[first], rays[last])
    return pd.DataFrame({"path_px": path_px, "path_deg": path_deg, "se_px": se_px,
                         "se_deg": se_deg}, index=pd.Index(ids, name="track_id"))


def summarize_tracks(points: pd.DataFrame, model: CameraModel) -> pd.DataFrame:
    """Per-track summary of track points (``track_id, frame, timestamp, x1, y1, x2, y2,
    masked``); the columns are defined in the module docstring."""
    if points.empty:
        return pd.DataFrame(columns=TRAJECTORY_COLUMNS)
    p = points.sort_values(["track_id", "frame"]).reset_index(drop=True)
    cx = ((p["x1"] + p["x2"]) / 2).to_numpy(np.float64)
    cy = ((p["y1"] + p["y2"]) / 2).to_numpy(np.float64)
    rays = model.pixel_to_ray(cx, cy)
    track = p["track_id"].to_numpy()
    sky = ~p["masked"].to_numpy(bool)
    full = _lengths(track, cx, cy, rays)
    sky_len = _lengths(track[sky], cx[sky], cy[sky], rays[sky]).reindex(full.index)
    w_deg = _angle_deg(model.pixel_to_ray(p["x1"].to_numpy(), cy),
                       model.pixel_to_ray(p["x2"].to_numpy(), cy))
    h_deg = _angle_deg(model.pixel_to_ray(cx, p["y1"].to_numpy()),
                       model.pixel_to_ray(cx, p["y2"].to_numpy()))
    p["area_px2"] = (p["x2"] - p["x1"]) * (p["y2"] - p["y1"])
    p["area_deg2"] = w_deg * h_deg
    p["sky"] = sky
    g = p.groupby("track_id", sort=True)
    out = pd.DataFrame({
        "points": g.size(),
        "sky_points": g["sky"].sum(),
        "start_utc": g["timestamp"].min(),
        "end_utc": g["timestamp"].max(),
        "path_length_px": full["path_px"],
        "sky_path_length_px": sky_len["path_px"],
        "start_end_px": full["se_px"],
        "sky_start_end_px": sky_len["se_px"],
        "path_length_deg": full["path_deg"],
        "sky_path_length_deg": sky_len["path_deg"],
        "start_end_deg": full["se_deg"],
        "sky_start_end_deg": sky_len["se_deg"],
        "mean_area_px2": g["area_px2"].mean(),
        "mean_area_deg2": g["area_deg2"].mean(),
    })
    out["duration_s"] = (out["end_utc"] - out["start_utc"]).dt.total_seconds()
    with np.errstate(divide="ignore", invalid="ignore"):
        dur = out["duration_s"].where(out["duration_s"] > 0)
        out["mean_speed_px_s"] = out["path_length_px"] / dur
        out["mean_speed_deg_s"] = out["path_length_deg"] / dur
    return out.reset_index()[TRAJECTORY_COLUMNS]
