"""One row per reconstructed trajectory: the quantities of the paper's census (section
"Reconstruction of Aerial Objects Using YOLOv5 and SORT" and the sinuosity census), in pixels and,
through the camera model, in degrees on the sky."""

from __future__ import annotations

import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import CameraModel

TRAJECTORY_COLUMNS = [
    "track_id", "points", "start_utc", "end_utc", "duration_s", "path_length_px",
    "start_end_px", "mean_speed_px_s", "path_length_deg", "start_end_deg", "mean_speed_deg_s",
    "mean_area_px2", "mean_area_deg2",
]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit rays, accurate for tiny angles (atan2 of cross and dot)."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, (a * b).sum(-1)))


def summarize_tracks(points: pd.DataFrame, model: CameraModel) -> pd.DataFrame:
    """Per-track summary of track points (``track_id, frame, timestamp, x1, y1, x2, y2``)."""
    if points.empty:
        return pd.DataFrame(columns=TRAJECTORY_COLUMNS)
    p = points.sort_values(["track_id", "frame"]).reset_index(drop=True)
    cx = ((p["x1"] + p["x2"]) / 2).to_numpy()
    cy = ((p["y1"] + p["y2"]) / 2).to_numpy()
    rays = model.pixel_to_ray(cx, cy)
    same = (p["track_id"].to_numpy()[1:] == p["track_id"].to_numpy()[:-1])
    step_px = np.where(same, np.hypot(np.diff(cx), np.diff(cy)), 0.0)
    step_deg = np.where(same, _angle_deg(rays[1:], rays[:-1]), 0.0)
    p["step_px"] = np.concatenate([[0.0], step_px])
    p["step_deg"] = np.concatenate([[0.0], step_deg])
    w_deg = _angle_deg(model.pixel_to_ray(p["x1"].to_numpy(), cy),
                       model.pixel_to_ray(p["x2"].to_numpy(), cy))
    h_deg = _angle_deg(model.pixel_to_ray(cx, p["y1"].to_numpy()),
                       model.pixel_to_ray(cx, p["y2"].to_numpy()))
    p["area_px2"] = (p["x2"] - p["x1"]) * (p["y2"] - p["y1"])
    p["area_deg2"] = w_deg * h_deg
    p["cx"], p["cy"] = cx, cy
    g = p.groupby("track_id", sort=True)
    first, last = g.head(1).set_index("track_id"), g.tail(1).set_index("track_id")
    out = pd.DataFrame({
        "points": g.size(),
        "start_utc": g["timestamp"].min(),
        "end_utc": g["timestamp"].max(),
        "path_length_px": g["step_px"].sum(),
        "path_length_deg": g["step_deg"].sum(),
        "mean_area_px2": g["area_px2"].mean(),
        "mean_area_deg2": g["area_deg2"].mean(),
    })
    out["duration_s"] = (out["end_utc"] - out["start_utc"]).dt.total_seconds()
    out["start_end_px"] = np.hypot(last["cx"] - first["cx"], last["cy"] - first["cy"])
    r0 = model.pixel_to_ray(first["cx"].to_numpy(), first["cy"].to_numpy())
    r1 = model.pixel_to_ray(last["cx"].to_numpy(), last["cy"].to_numpy())
    out["start_end_deg"] = _angle_deg(r0, r1)
    with np.errstate(divide="ignore", invalid="ignore"):
        dur = out["duration_s"].where(out["duration_s"] > 0)
        out["mean_speed_px_s"] = out["path_length_px"] / dur
        out["mean_speed_deg_s"] = out["path_length_deg"] / dur
    return out.reset_index()[TRAJECTORY_COLUMNS]
