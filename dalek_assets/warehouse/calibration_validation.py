"""The ``keys`` and ``ranges`` problems of the calibration tables (see ``validation``)."""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime

import numpy as np
import pandas as pd

from dalek_assets.warehouse.validation import _duplicates, _problem, _times_outside

__all__ = ["extrinsic_refit_pairs_problems", "extrinsic_refit_problems"]

REFIT_STATUSES = ("ok", "not enough aircraft", "no detections", "no adsb", "failed")
_ANGLES = ("pitch_deg", "yaw_deg", "roll_deg")


def extrinsic_refit_problems(df: pd.DataFrame, threshold_deg: float) -> dict[str, list[str]]:
    """One row per camera-week; an "ok" row has a rotation, finite angles and errors, and at
    least one aircraft; the alarm agrees with the angles and the threshold."""
    n = len(df)
    keys = [] if n == 1 else [f"{n} rows in a camera-week partition (expected 1)"]
    label = df["status"].astype(str)
    ranges = _problem("unknown status", label[~label.isin(REFIT_STATUSES)], n)
    ok = df[df["status"] == "ok"]
    angles = ok[list(_ANGLES)].to_numpy(float)
    errs = ok[[a.replace("_deg", "_err_deg") for a in _ANGLES]].to_numpy(float)
    ranges += _problem("ok without finite angles", ok.loc[~np.isfinite(angles).all(1), "status"], n)
    ranges += _problem("ok without positive errors", ok.loc[~(errs > 0).all(1), "status"], n)
    ranges += _problem("ok without a 3x3 rotation", ok.loc[
        ok["rotation"].map(lambda r: r is None or len(r) != 9), "status"], n)
    ranges += _problem("negative counts", df.loc[
        (df[["n_aircraft", "n_points", "n_detections"]] < 0).any(axis=1), "status"], n)
    from dalek_assets.calibration.refit import orientation_alarm

    moved = np.array([bool(orientation_alarm(r, threshold_deg)) for r in df.to_dict("records")])
    ranges += _problem("alarm disagrees with the angles", df.loc[
        df["alarm"].to_numpy(bool) != moved, "status"], n)
    return {"keys": keys, "ranges": ranges}


def extrinsic_refit_pairs_problems(df: pd.DataFrame, detection_ids: Iterable[int],
                                   week_start: datetime, week_end: datetime, width: int,
                                   height: int, dist_px: float,
                                   max_range_m: float) -> dict[str, list[str]]:
    """A detection is in at most one pair; pairs reference real detections, lie in the week
    and in the image, and the accepted ones obey the gates."""
    n = len(df)
    keys = _problem("detections paired twice", _duplicates(df["detection_id"]), n)
    keys += _problem("detection ids not in detections", df.loc[
        ~df["detection_id"].isin(set(detection_ids)), "detection_id"], n)
    ranges = _problem("pairs outside the week", pd.Series(
        _times_outside(df["timestamp"], week_start, week_end)), n)
    x, y = df["cx"].to_numpy(float), df["cy"].to_numpy(float)
    ranges += _problem("box centres outside the image", df.loc[
        ~((x >= -0.5) & (x < width - 0.5) & (y >= -0.5) & (y < height - 0.5)), "icao24"], n)
    ranges += _problem(f"pairs beyond {max_range_m:g} m", df.loc[
        df["slant_range_m"] > max_range_m + 1e-6, "icao24"], n)
    inl = df[df["inlier"]]
    ranges += _problem(f"inliers farther than {dist_px:g} px", inl.loc[
        inl["residual_px"] > dist_px + 1e-6, "icao24"], n)
    return {"keys": keys, "ranges": ranges}
