"""Within-week change detection for the weekly refit (:mod:`.refit`).

Paper, "Monitoring Camera Orientation Changes": the orientation is refitted once a week and the
alarm compares that fit with the calibration in force. Departure from the paper (which fits
one orientation per week): a camera knocked mid-week points two ways within the week, and one
fit of the whole week is a MIXTURE of both (measured on the simulator's ``month`` preset, camera 3
stepped 1.5 deg in azimuth on Wednesday 2024-01-10: soft_l1 yaw -0.96 +- 0.22 deg against a
post-step -1.30, so the 1-deg alarm did not fire). So, after the week fit:

1. **Daily fits** (the ``daily`` table, for the operator and the plots): the week's matched
   pairs (not re-matched) of each local day with >= ``min_aircraft`` (3) aircraft and
   ``min_points`` (50) pairs, refitted alone from the week rotation with the week's loss: daily
   camera-frame angles with inverse-Hessian and per-aircraft (cluster) errors. At the paper's
   2 km range a camera sees only 1-7 aircraft a day (``month`` preset, measured), too few for a
   day's cluster errors to be trusted, so the step test does not use the daily fits.
2. **Step model** over the local-day boundaries: for each boundary with >= ``min_aircraft``
   (5) aircraft on each side, the days before and the days from it are fitted separately (the
   week's pairs, from the week rotation); the jump J = angles(after) - angles(before) is tested
   against a constant orientation by its Wald chi^2 = J^T (C_before + C_after)^-1 J with the
   per-aircraft cluster covariances (the chi^2 improvement of the two-orientation model over
   the constant one, robust to the ADS-B errors shared along each aircraft's track). The best
   boundary is a change when sqrt(chi^2) >= ``min_sigma`` (5: the jump is 5 standard deviations
   along its own direction) AND the jump's rotation angle >= ``min_jump_deg`` (0.2 deg). The
   angle floor: the preset's drift is <= 0.2 deg a month (<= 0.05 deg within a week), the alarm
   is at 1 deg, and on the simulated no-step weeks the cluster errors of the split fits are
   optimistic enough for a 0.1 deg drift-sized "jump" to reach 4.5 sigma (measured), so the
   sigma cut alone would false-alarm. One step per week (the best split); a second step within
   the week is not modelled.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import date
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd

from .camera import CameraModel
from .extrinsic import ANGLE_NAMES, RotationFit, refine_rotation
from .rotation import rotation_angle_deg

__all__ = ["DAILY_COLUMNS", "StepFit", "daily_fits", "daily_json", "find_step", "local_days",
           "with_splits"]

DAILY_COLUMNS = [
    "day", "n_aircraft", "n_points", "fitted",
    *(f"{a}_deg" for a in ANGLE_NAMES), *(f"{a}_err_deg" for a in ANGLE_NAMES),
    *(f"{a}_err_cluster_deg" for a in ANGLE_NAMES), "cov_deg2",
]


def local_days(timestamps, tz: str | ZoneInfo) -> np.ndarray:
    """The local calendar day (``datetime.date``) of each tz-aware UTC timestamp in ``tz``."""
    zone = ZoneInfo(tz) if isinstance(tz, str) else tz
    s = pd.to_datetime(pd.Series(timestamps), utc=True).dt.tz_convert(zone)
    if not len(s):
        return np.empty(0, dtype=object)
    codes, uniq = pd.factorize(s.dt.tz_localize(None).dt.floor("D"))
    return np.array([d.date() for d in uniq], dtype=object)[codes]


def daily_fits(pairs: pd.DataFrame, days: np.ndarray, model: CameraModel, R_start, *,
               loss: str, loss_scale_px: float, min_aircraft: int = 3,
               min_points: int = 50) -> pd.DataFrame:
    """One row per local day of ``days`` (the pairs' days): counts, and for a day with at
    least ``min_aircraft`` aircraft and ``min_points`` pairs, its camera-frame angles from
    ``model.R`` (deg), inverse-Hessian and cluster errors and the cluster covariance (inverse
    Hessian with < 2 aircraft) in deg^2."""
    rows = []
    w = pairs[["dir_e", "dir_n", "dir_u"]].to_numpy(dtype=float)
    d = pairs[["cx", "cy"]].to_numpy(dtype=float)
    nrm = pairs[["normal_x", "normal_y"]].to_numpy(dtype=float)
    icao = pairs["icao24"].to_numpy(dtype=object)
    for day in sorted(set(days)):
        sel = days == day
        n_ac, n_pt = int(pd.unique(icao[sel]).size), int(sel.sum())
        row = {"day": day, "n_aircraft": n_ac, "n_points": n_pt, "fitted": False}
        for a in ANGLE_NAMES:
            row[f"{a}_deg"] = row[f"{a}_err_deg"] = row[f"{a}_err_cluster_deg"] = np.nan
        row["cov_deg2"] = None
        if n_ac >= min_aircraft and n_pt >= min_points:
            try:
                fit = refine_rotation(w[sel], d[sel], model, R_start, R_ref=model.R,
                                      clusters=icao[sel], loss=loss, loss_scale_px=loss_scale_px,
                                      normals=nrm[sel])
            except (ValueError, np.linalg.LinAlgError):
                fit = None
            if fit is not None:
                cov = fit.cov_cluster_rad if fit.cov_cluster_rad is not None else fit.cov_rad
                cov = np.degrees(np.degrees(cov))
                ecl = (fit.errors_cluster_deg if fit.errors_cluster_deg is not None
                       else np.full(3, np.nan))
                row.update(fitted=bool(np.all(np.isfinite(cov))), cov_deg2=cov)
                for i, a in enumerate(ANGLE_NAMES):
                    row[f"{a}_deg"] = float(fit.angles_deg[i])
                    row[f"{a}_err_deg"] = float(fit.errors_deg[i])
                    row[f"{a}_err_cluster_deg"] = float(ecl[i])
        rows.append(row)
    return pd.DataFrame(rows, columns=DAILY_COLUMNS)


@dataclass(frozen=True, eq=False)
class StepFit:
    """The best one-step split of a week (degrees). ``day``: the first local day after the step
    (None when no split passes both thresholds); ``sigma``: the jump's length in standard
    deviations along its own direction (the Wald chi^2 of the jump, square-rooted)."""

    day: date | None
    sigma: float = np.nan
    jump_deg: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    jump_angle_deg: float = np.nan
    pre: RotationFit | None = None
    post: RotationFit | None = None
    best_day: date | None = None  # the best split even when it failed a threshold
    splits: pd.DataFrame | None = None  # every split tried: day, aircraft, sigma, jump


def _fit(pairs, sel, model, R_start, loss, scale):
    p = pairs[sel]
    return refine_rotation(p[["dir_e", "dir_n", "dir_u"]].to_numpy(float),
                           p[["cx", "cy"]].to_numpy(float), model, R_start, R_ref=model.R,
                           clusters=p["icao24"].to_numpy(dtype=object), loss=loss,
                           loss_scale_px=scale, normals=p[["normal_x", "normal_y"]].to_numpy(float))


def find_step(pairs: pd.DataFrame, days: np.ndarray, model: CameraModel, R_start, *, loss: str,
              loss_scale_px: float, min_aircraft: int = 5, min_sigma: float = 5.0,
              min_jump_deg: float = 0.2) -> StepFit:
    """The step model of the module docstring over the local-day boundaries of the pairs."""
    icao = pairs["icao24"].to_numpy(dtype=object)
    rows, best = [], None
    for b in sorted(set(days))[1:]:
        pre = days < b
        n0, n1 = int(pd.unique(icao[pre]).size), int(pd.unique(icao[~pre]).size)
        row = {"day": b, "n_aircraft_pre": n0, "n_aircraft_post": n1, "sigma": np.nan,
               "jump_angle_deg": np.nan}
        if n0 >= min_aircraft and n1 >= min_aircraft:
            try:
                f0 = _fit(pairs, pre, model, R_start, loss, loss_scale_px)
                f1 = _fit(pairs, ~pre, model, R_start, loss, loss_scale_px)
                C = f0.cov_cluster_rad + f1.cov_cluster_rad
                J = np.radians(f1.angles_deg - f0.angles_deg)
                sig = float(np.sqrt(J @ np.linalg.solve(C, J)))
            except (ValueError, TypeError, np.linalg.LinAlgError):
                sig = np.nan
            if np.isfinite(sig):
                row.update(sigma=sig, jump_angle_deg=rotation_angle_deg(f1.R, f0.R))
                if best is None or sig > best[0]:
                    best = (sig, b, f0, f1, row["jump_angle_deg"])
        rows.append(row)
    splits = pd.DataFrame(rows, columns=["day", "n_aircraft_pre", "n_aircraft_post", "sigma",
                                         "jump_angle_deg"])
    if best is None:
        return StepFit(None, splits=splits)
    sig, b, f0, f1, ang = best
    found = sig >= min_sigma and ang >= min_jump_deg
    return StepFit(b if found else None, sig, f1.angles_deg - f0.angles_deg, ang, f0, f1, b,
                   splits)


def daily_json(daily: pd.DataFrame) -> str:
    """The per-day fits as a JSON list (day ISO, counts, angles and cluster errors)."""
    keep = [c for c in daily.columns if c != "cov_deg2"]
    recs = []
    for r in daily[keep].to_dict("records"):
        recs.append({k: (v.isoformat() if isinstance(v, date) else
                         None if isinstance(v, float) and not np.isfinite(v) else
                         round(v, 5) if isinstance(v, float) else
                         bool(v) if isinstance(v, (bool, np.bool_)) else
                         int(v) if isinstance(v, (int, np.integer)) else v)
                     for k, v in r.items()})
    return json.dumps(recs)


def with_splits(daily: pd.DataFrame, splits: pd.DataFrame | None) -> pd.DataFrame:
    """The daily table plus each day's split statistic (the step before that day)."""
    if splits is None or splits.empty:
        return daily.assign(split_sigma=np.nan, split_jump_deg=np.nan)
    sp = splits.set_index("day")
    return daily.assign(split_sigma=daily["day"].map(sp["sigma"]).astype(float),
                        split_jump_deg=daily["day"].map(sp["jump_angle_deg"]).astype(float))
