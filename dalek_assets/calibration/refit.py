"""The weekly extrinsic refit of one camera from ADS-B aircraft, and the orientation alarm.

Paper, "Monitoring Camera Orientation Changes": "The ADS-B predicted positions are interpolated
in a time interval of +-5 seconds ... and matched to the closest center of the detection bounding
boxes ... a distance threshold ... of 20 pixels and a range threshold of 2 km ... a minimum of 20
airplanes before computing a new orientation matrix. This procedure is repeated on a weekly
basis"; the alarm: "if the orientation ... changes ... by more than one degree in any Euler angle".

:func:`refit_orientation` (pure; the ``extrinsic_refit`` asset, the simulator's truth test and
the benchmarks call it):

1. ADS-B records: finite ENU, slant range from the camera centre <= ``max_range_m``, and with
   ``geo_only`` only GNSS altitudes (``altitude_source == "geo"``): a barometric altitude is
   pressure altitude, off the geometric height by the day's QNH and temperature anomaly and the
   geoid undulation (tens to hundreds of metres; ``adsb/states.py``), and at 1-2 km a 30 m height
   error alone is 1-2 deg of elevation, more than the alarm threshold. "baro+offset" rows
   (barometric plus the aircraft's own GNSS - baro offset) are dropped too.
2. Matching with the current model: :func:`dalek_assets.adsb.matching.match_detections` (reused,
   not re-implemented): the distance from a box centre to the aircraft's pixel polyline through
   its records within +-``dt_s`` of the frame time (the time tolerance absorbs clock offsets of
   either side), gate ``dist_px``, one detection per aircraft per frame and one aircraft per
   detection. The world point of a pair is the aircraft's ENU track at the matched time,
   refined by 3 Gauss-Newton steps in time to the point whose projection is nearest the box
   centre (the pixel polyline is a chord of the projected track: up to ~10 px off for 5 s
   between records at 1 km). Between two records the track is the cubic Hermite curve through
   both positions with both reported velocities (``velocity_ms``, ``heading_deg``,
   ``vertrate_ms``; a straight chord where either lacks one, or with ``hermite=False``): the
   chord of a turning aircraft across a 5-10 s record gap is L^2/8R, metres off its path.
   Measured on the simulated ``month`` (camera 3, week of 2024-01-15, 33 aircraft): with
   chords the fit ended 0.106 deg from the truth (yaw +0.105, cluster error 0.043) from the
   site file AND from the true orientation alike (so not the start, the 20 px gate -- 40 px
   gave 0.128 -- nor the iteration stopping -- 30 passes, tol 1e-6 gave the same): the ADS-B
   points of the few aircraft whose tracks cross the image vertically (most run horizontally
   and fix only pitch/roll across-track) were 2-11 m off the true path, which explained their
   residuals at the truth (-2.9 and -4.0 px predicted vs -2.9 and -4.3 px seen). With Hermite:
   0.011 deg, residual RMS 2.07 -> 1.39 px.
3. At least ``min_aircraft`` distinct aircraft with a pair, else status "not enough aircraft"
   with the counts ("no detections", "no adsb" when there is nothing to match; "failed" when
   the geometry is degenerate). Departure from the paper: a FIRST pass short of aircraft is
   retried once with a ``wide_gate_factor`` x ``dist_px`` gate (10 x 20 = 200 px, ~15.8 deg
   at f = 725 px) and the RANSAC-Kabsch solution of all its pairs, then the passes go on with the
   paper's gate from there ("found with a ... wide first gate"; also for the days after a
   step, 5.). Why: 20 px is 1.58 deg, and a camera knocked by more in pitch (its mostly
   horizontal tracks move across themselves) matched too few aircraft and raised no alarm,
   exactly when it had moved most. Measured (simulated ``month``, seed 0, camera 2, week of
   2024-01-15, continuous, model in force turned by 3 / 5 / 10 / 15 / 20 deg of pitch): 18 /
   13 / 9 / 3 / 6 aircraft and no alarm before; now ok, 45 aircraft, pitch alarm, the fit of the
   unturned week (0.015 deg from the truth); a 6 x gate missed 15 deg. A first pass with
   enough aircraft is never retried (cameras 2, 3, 8 of that month: all 15 weeks the same).
4. Fit: :func:`.extrinsic.solve_rotation` (RANSAC-Kabsch start on the first pass, then the robust
   L-BFGS-B refinement over the camera-frame angles from the calibration in force, errors from
   the exact Hessian and per-aircraft sandwich) of the residual ACROSS the projected track at the
   matched point (point-to-line). Departure from a plain point-to-point fit, measured on the
   synthetic week of ``tests/test_refit.py``: with the world points fixed at the nearest track
   points, each re-match recovered only ~1/3 of the remaining change (still 0.02 deg off after 10
   passes, for a 1.5 deg step); across-track, 3-4 passes. Re-match with the refined model and
   refit until stable: the same (detection, aircraft) pairs as the previous pass and every angle
   within ``angle_tol_deg`` of it; at most ``max_iterations`` passes (``converged`` says which).
5. Within-week change detection (:mod:`.refit_change`; a departure from the paper, which fits
   one orientation a week): per-day fits and a one-step model over the local days (the site's
   ``timezone``) of the week's pairs. On a step, the result is the orientation AFTER it, refitted
   with re-matching (steps 2-4) on the detections of the days from the step on, starting from
   the split fit (``change_day``, ``pre_change_angles_deg``, ``week_angles_deg`` the mixture).
   When those days have < ``min_aircraft`` aircraft the week fit is kept, the message says so,
   ``post_change_angles_deg`` holds the split fit of those days, and :func:`orientation_alarm`
   tests it (where the camera points now) instead of the mixture. A knock beyond the gate
   mid-week is seen only through the few tracks it slid along (the jump is underestimated, the
   refit of the days after it then needs the wide retry of step 3); with none, no step is found.

Loss: soft_l1, scale 3 px (default), measured (``benchmarks/refit_change.py``, simulated month,
seed 0): cauchy 3 px, soft_l1 1.5 / 6 px gave the same accuracy (median 0.013 deg at 2 km, 0.009
at 10 km; step week 0.013-0.015 deg) and pulls; soft_l1 is convex (one minimum), so it stays.

Departure from the paper: with ``geo_only`` (default) a week of OpenSky rows without GNSS altitude
(the real sample in ``shared/data/opensky`` has none) reports "no adsb" or "not enough
aircraft", with the count of barometric rows dropped, rather than a fit biased by them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from datetime import date

import numpy as np
import pandas as pd

from dalek_assets.adsb.matching import FRAME_COLUMNS, MARGIN_PX, match_detections

from .camera import CameraModel
from .extrinsic import (
    ANGLE_NAMES,
    RotationFit,
    solve_rotation,
)
from .refit_change import (
    DAILY_COLUMNS,
    daily_fits,
    daily_json,
    find_step,
    local_days,
    with_splits,
)
from .rotation import orientation_from_rotation

__all__ = [
    "PAIR_COLUMNS",
    "RefitConfig",
    "RefitResult",
    "orientation_alarm",
    "refit_orientation",
]

_US = 1_000_000
PAIR_COLUMNS = [
    "detection_id", "icao24", "timestamp", "cx", "cy", "match_time", "match_dt_s",
    "match_distance_px", "east_m", "north_m", "up_m", "dir_e", "dir_n", "dir_u", "slant_range_m",
    "normal_x", "normal_y", "x_pred", "y_pred", "residual_px", "inlier",
]


@dataclass(frozen=True)
class RefitConfig:
    """Parameters of :func:`refit_orientation` (defaults: the paper's where it gives them)."""

    dt_s: float = 5.0            # ADS-B positions within +-dt_s of each detection's frame time
    dist_px: float = 20.0        # box centre to the ADS-B pixel track
    max_range_m: float = 2000.0  # slant range camera -> aircraft (paper: "range threshold of 2 km")
    min_aircraft: int = 20       # distinct icao24 with >= 1 accepted pair
    geo_only: bool = True        # drop barometric-altitude records (module docstring)
    max_iterations: int = 10     # re-match with the refined orientation until stable
    angle_tol_deg: float = 1e-4  # stable: every angle moved less than this since the last pass
    loss: str = "soft_l1"        # robust loss of the pixel residual (extrinsic.LOSSES)
    loss_scale_px: float = 3.0   # its scale: quadratic below, linear above
    inlier_px: float = 10.0      # residual at the fit for a pair to count as inlier (reporting)
    assignment: str = "hungarian"  # one-to-one per frame (matching.match_detections)
    seed: int = 0                # RANSAC of the first solution
    hermite: bool = True         # ADS-B path between records: cubic Hermite with the reported
                                 # velocity (False: straight chords)
    timezone: str = "UTC"        # the site's tz: the local days of the change detection
    change_detection: bool = True  # within-week step model (refit_change)
    day_min_aircraft: int = 3    # a local day is fitted alone (the daily table) with >= this
    day_min_points: int = 50     # many aircraft and pairs
    change_min_aircraft: int = 5  # a split needs >= this many aircraft each side
    change_sigma: float = 5.0    # a step: jump >= this many sigma along its direction ...
    change_min_deg: float = 0.2  # ... and a rotation of >= this many degrees
    wide_gate_factor: float = 10.0  # a first pass short of aircraft is retried with this many
                                   # x dist_px as its gate (step 3; 0 or 1: no retry)


@dataclass(frozen=True, eq=False)
class RefitResult:
    """One camera-week's refit. Angles in degrees: camera-frame (pitch, yaw, roll) change from
    ``R_ref`` (the calibration in force) and absolute (az, el, roll) of ``R``."""

    status: str
    message: str
    R: np.ndarray | None
    R_ref: np.ndarray
    angles_deg: np.ndarray
    errors_deg: np.ndarray
    errors_cluster_deg: np.ndarray
    errors_lbfgs_deg: np.ndarray
    az_deg: float
    el_deg: float
    roll_abs_deg: float
    abs_errors_deg: np.ndarray
    abs_errors_cluster_deg: np.ndarray
    n_aircraft: int
    n_points: int
    n_inliers: int
    residual_rms_px: float
    iterations: int
    converged: bool
    pairs: pd.DataFrame
    counts: dict = field(default_factory=dict)
    config: RefitConfig = field(default_factory=RefitConfig)
    history: list = field(default_factory=list)  # angles_deg of every pass
    # within-week change detection (refit_change): the day the orientation stepped (None: no
    # step), the orientation before it, the whole-week (mixture) fit, the per-day fits
    change_day: date | None = None
    pre_change_angles_deg: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    pre_change_errors_cluster_deg: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    post_change_angles_deg: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    week_angles_deg: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    change_sigma: float = np.nan
    change_jump_deg: float = np.nan
    daily: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=DAILY_COLUMNS))

    def to_row(self) -> dict:
        """The ``extrinsic_refit`` table row (floats NaN and R None when not ok)."""
        ref = orientation_from_rotation(self.R_ref)
        row = {"status": self.status, "message": self.message}
        for i, name in enumerate(ANGLE_NAMES):
            row[f"{name}_deg"] = float(self.angles_deg[i])
            row[f"{name}_err_deg"] = float(self.errors_deg[i])
            row[f"{name}_err_cluster_deg"] = float(self.errors_cluster_deg[i])
        for i, name in enumerate(("az", "el", "roll_abs")):
            row[f"{name}_deg"] = float((self.az_deg, self.el_deg, self.roll_abs_deg)[i])
            row[f"{name}_err_deg"] = float(self.abs_errors_deg[i])
            row[f"{name}_err_cluster_deg"] = float(self.abs_errors_cluster_deg[i])
        row.update(ref_az_deg=float(ref[0]), ref_el_deg=float(ref[1]), ref_roll_deg=float(ref[2]))
        row.update(
            n_aircraft=int(self.n_aircraft), n_points=int(self.n_points),
            n_inliers=int(self.n_inliers), residual_rms_px=float(self.residual_rms_px),
            iterations=int(self.iterations), converged=bool(self.converged),
        )
        for k in ("n_states", "n_states_used", "n_baro_dropped", "n_far_dropped",
                  "n_detections", "n_detections_used"):
            row[k] = int(self.counts.get(k, 0))
        row["change_day"] = "" if self.change_day is None else self.change_day.isoformat()
        for i, name in enumerate(ANGLE_NAMES):
            row[f"pre_change_{name}_deg"] = float(self.pre_change_angles_deg[i])
            row[f"pre_change_{name}_err_cluster_deg"] = float(self.pre_change_errors_cluster_deg[i])
            row[f"post_change_{name}_deg"] = float(self.post_change_angles_deg[i])
            row[f"week_{name}_deg"] = float(self.week_angles_deg[i])
        row["change_sigma"] = float(self.change_sigma)
        row["change_jump_deg"] = float(self.change_jump_deg)
        row["daily"] = daily_json(self.daily)
        row["rotation"] = None if self.R is None else [float(x) for x in np.ravel(self.R)]
        row["rotation_ref"] = [float(x) for x in np.ravel(self.R_ref)]
        cfg = asdict(self.config)
        for k in ("dt_s", "dist_px", "max_range_m", "min_aircraft", "geo_only", "loss",
                  "loss_scale_px"):
            row[k] = cfg[k]
        return row


def orientation_alarm(result, threshold_deg: float = 1.0) -> list[tuple[str, float]]:
    """[(angle name, change deg)] of the camera-frame angles whose |change| exceeds the threshold.

    ``result`` is a :class:`RefitResult` or its :meth:`~RefitResult.to_row` (a dict or a
    DataFrame row), so the asset check can run on the stored partition. Empty unless status ok.
    When a within-week step was found but the days after it had too few aircraft for their own
    refit (the week's mixture fit kept), the post-step angles of the split fit are tested.
    """
    get = (lambda k: getattr(result, k)) if isinstance(result, RefitResult) else result.get
    if get("status") != "ok":
        return []
    if isinstance(result, RefitResult):
        values, post = result.angles_deg, result.post_change_angles_deg
    else:
        values = [result.get(f"{n}_deg") for n in ANGLE_NAMES]
        post = [result.get(f"post_change_{n}_deg", np.nan) for n in ANGLE_NAMES]
    post = np.array([np.nan if v is None else float(v) for v in post])
    if np.all(np.isfinite(post)):  # a step the days after it could not refit: where it points now
        values = post
    return [(n, float(v)) for n, v in zip(ANGLE_NAMES, values, strict=True)
            if v is not None and np.isfinite(v) and abs(float(v)) > threshold_deg]


# --------------------------------------------------------------------------- inputs


def _us(ts) -> np.ndarray:
    s = pd.to_datetime(pd.Series(ts), utc=True)
    return s.astype("datetime64[us, UTC]").astype("int64").to_numpy()


def _usable_states(states: pd.DataFrame, model: CameraModel, cfg: RefitConfig):
    """Records sorted by (icao24, time), deduplicated, filtered; and the counts."""
    counts = {"n_states": int(len(states))}
    st = states
    enu = st[["east_m", "north_m", "up_m"]].to_numpy(dtype=float) if len(st) else np.empty((0, 3))
    keep = np.all(np.isfinite(enu), axis=1) & st["icao24"].notna().to_numpy()
    if cfg.geo_only and "altitude_source" in st:
        geo = (st["altitude_source"] == "geo").to_numpy(dtype=bool)
        counts["n_baro_dropped"] = int((keep & ~geo).sum())
        keep &= geo
    rng = np.linalg.norm(enu - model.center_enu, axis=1)
    far = ~(rng <= cfg.max_range_m)
    counts["n_far_dropped"] = int((keep & far).sum())
    keep &= ~far
    cols = ["time", "icao24", "east_m", "north_m", "up_m"]
    cols += [c for c in ("velocity_ms", "heading_deg", "vertrate_ms") if c in st]
    st = st.loc[keep, cols].copy()
    st["_t"] = _us(st["time"])
    st = st.sort_values(["icao24", "_t"], kind="stable")
    st = st.drop_duplicates(["icao24", "_t"]).reset_index(drop=True)
    counts["n_states_used"] = int(len(st))
    return st, counts


def _usable_detections(detections: pd.DataFrame):
    d = detections
    use = np.ones(len(d), dtype=bool)
    for flag in ("masked", "ffc"):
        if flag in d:
            use &= ~d[flag].fillna(False).to_numpy(dtype=bool)
    use &= np.isfinite(d["cx"].to_numpy(dtype=float)) & np.isfinite(d["cy"].to_numpy(dtype=float))
    d = d.loc[use, ["detection_id", "segment", "frame_index", "timestamp", "cx", "cy"]].copy()
    d["frame_index"] = d["frame_index"].astype(np.int64)
    d["cx"] = d["cx"].astype(float)
    d["cy"] = d["cy"].astype(float)
    d["_t"] = _us(d["timestamp"])
    return d.reset_index(drop=True)


class _Tracks:
    """The usable records as arrays, for ENU interpolation at arbitrary times per aircraft."""

    def __init__(self, st: pd.DataFrame, max_gap_s: float, hermite: bool = True):
        self.icao = st["icao24"].to_numpy(dtype=object)
        self.a = pd.factorize(self.icao)[0].astype(np.int64)  # increasing: sorted by icao24
        self.t = st["_t"].to_numpy(dtype=np.int64)
        self.enu = st[["east_m", "north_m", "up_m"]].to_numpy(dtype=float)
        self.codes = pd.Index(pd.unique(self.icao))
        self.t0 = int(self.t.min()) if self.t.size else 0
        self.span = (int(self.t.max()) - self.t0 + 1 + 2 * 10**9) if self.t.size else 1
        self.key = self.a * self.span + (self.t - self.t0 + 10**9)
        self.max_gap = int(round(max_gap_s * _US))
        # ENU velocity of each record (m/us) for the cubic Hermite path; NaN where not reported
        self.vel = np.full_like(self.enu, np.nan)
        if hermite and {"velocity_ms", "heading_deg", "vertrate_ms"} <= set(st.columns):
            v = st["velocity_ms"].to_numpy(dtype=float)
            h = np.radians(st["heading_deg"].to_numpy(dtype=float))
            vz = st["vertrate_ms"].to_numpy(dtype=float)
            self.vel = np.stack([v * np.sin(h), v * np.cos(h), vz], axis=1) / _US

    def at(self, a: np.ndarray, tau_us: np.ndarray):
        """ENU at times ``tau_us`` of aircraft codes ``a`` (linear between bracketing records no
        more than ``max_gap`` apart); NaN where there is no such bracket."""
        q = a * self.span + (np.rint(tau_us).astype(np.int64) - self.t0 + 10**9)
        k1 = np.clip(np.searchsorted(self.key, q, "left"), 0, len(self.key) - 1)
        exact = self.key[k1] == q
        k0 = np.maximum(k1 - 1, 0)
        ok = exact | ((self.a[k0] == a) & (self.a[k1] == a) & (k1 > k0)
                      & (self.t[k1] - self.t[k0] <= self.max_gap) & (self.key[k1] > q))
        k0 = np.where(exact, k1, k0)
        dt = (self.t[k1] - self.t[k0]).astype(float)
        s = np.divide(tau_us - self.t[k0], dt, out=np.zeros(a.size), where=dt > 0)
        p = self.enu[k0] + s[:, None] * (self.enu[k1] - self.enu[k0])
        # cubic Hermite with the reported velocities where both records have one: the chord of
        # a turning aircraft across a record gap is metres off its path (module docstring)
        v0, v1 = self.vel[k0], self.vel[k1]
        herm = np.all(np.isfinite(v0), axis=1) & np.all(np.isfinite(v1), axis=1) & (dt > 0)
        if herm.any():
            sh, dth = s[herm, None], dt[herm, None]
            p0, p1 = self.enu[k0[herm]], self.enu[k1[herm]]
            h10 = sh * (1 - sh) ** 2
            h11 = sh * sh * (sh - 1)
            p[herm] = (p0 + (3 * sh * sh - 2 * sh ** 3) * (p1 - p0)
                       + dth * (h10 * v0[herm] + h11 * v1[herm]))
        p[~ok] = np.nan
        return p


def _candidate_frames(tracks: _Tracks, u, v, det: pd.DataFrame, model: CameraModel,
                      dt_us: int) -> pd.DataFrame:
    """(frame, aircraft) rows for match_detections: the detection frames within +-dt of a run of
    the aircraft's records that project near the image (runs split at gaps > 2 dt)."""
    W, H = model.width, model.height
    near = (np.isfinite(u) & np.isfinite(v) & (u > -0.5 - MARGIN_PX) & (u < W - 0.5 + MARGIN_PX)
            & (v > -0.5 - MARGIN_PX) & (v < H - 0.5 + MARGIN_PX))
    idx = np.flatnonzero(near)
    fr = det.drop_duplicates(["segment", "frame_index"])[["segment", "frame_index"]]
    fr = fr.assign(_t=det.loc[fr.index, "_t"].to_numpy()).sort_values("_t", kind="stable")
    ft = fr["_t"].to_numpy()
    if idx.size == 0 or ft.size == 0:
        return pd.DataFrame(columns=FRAME_COLUMNS)
    a, t = tracks.a[idx], tracks.t[idx]
    new = np.ones(idx.size, dtype=bool)
    new[1:] = (a[1:] != a[:-1]) | (t[1:] - t[:-1] > 2 * dt_us)
    start = np.flatnonzero(new)
    end = np.r_[start[1:], idx.size] - 1
    lo = np.searchsorted(ft, t[start] - dt_us, "left")
    hi = np.searchsorted(ft, t[end] + dt_us, "right")
    cnt = np.maximum(hi - lo, 0)
    run = np.repeat(np.arange(start.size), cnt)
    f = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) + lo[run]
    out = pd.DataFrame({
        "segment": fr["segment"].to_numpy(dtype=object)[f],
        "frame_index": fr["frame_index"].to_numpy(dtype=np.int64)[f],
        "timestamp": pd.to_datetime(ft[f], unit="us", utc=True),
        "icao24": tracks.icao[idx[start]][run],
    })
    for c in FRAME_COLUMNS:
        if c not in out:
            out[c] = None if c in ("callsign", "typecode") else np.nan
    return out[FRAME_COLUMNS]


def _match(st, tracks: _Tracks, det, model: CameraModel, cfg: RefitConfig) -> pd.DataFrame:
    """Pairs (detection, aircraft, world point) under ``model`` (module docstring, step 2)."""
    u, v, _ = model.enu_to_pixel(tracks.enu)
    dt_us = int(round(cfg.dt_s * _US))
    frames = _candidate_frames(tracks, u, v, det, model, dt_us)
    if frames.empty:
        return pd.DataFrame(columns=PAIR_COLUMNS)
    proj = pd.DataFrame({"time": st["time"].to_numpy(), "icao24": tracks.icao, "x": u, "y": v})
    m = match_detections(frames, proj, det, dt_s=cfg.dt_s, dist_px=cfg.dist_px,
                         assignment=cfg.assignment, image_size=(model.width, model.height))
    m = m[m["matched"].to_numpy(dtype=bool)].reset_index(drop=True)
    if m.empty:
        return pd.DataFrame(columns=PAIR_COLUMNS)
    m = m[["detection_id", "icao24", "timestamp", "match_dt_s", "match_distance_px"]]
    m = m.assign(detection_id=m["detection_id"].astype(np.int64))
    m = m.merge(det[["detection_id", "cx", "cy"]], on="detection_id", how="left")
    a = tracks.codes.get_indexer(m["icao24"].to_numpy(dtype=object)).astype(np.int64)
    tf = m["timestamp"].astype("datetime64[us, UTC]").astype("int64").to_numpy().astype(float)
    tau = tf + m["match_dt_s"].to_numpy(dtype=float) * _US
    target = m[["cx", "cy"]].to_numpy(dtype=float)
    p = tracks.at(a, tau)
    h = 0.05 * _US
    for _ in range(3):  # Gauss-Newton in time on the projected ENU track (docstring, step 2)
        q0 = np.stack(model.enu_to_pixel(tracks.at(a, tau))[:2], axis=1)
        q1 = np.stack(model.enu_to_pixel(tracks.at(a, tau + h))[:2], axis=1)
        dq = (q1 - q0) / h
        n2 = np.sum(dq * dq, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.sum((target - q0) * dq, axis=1) / n2
        step = np.clip(np.where(np.isfinite(step), step, 0.0), -_US, _US)
        new = np.clip(tau + step, tf - dt_us, tf + dt_us)
        pn = tracks.at(a, new)
        ok = np.all(np.isfinite(pn), axis=1)
        tau = np.where(ok, new, tau)
        p = np.where(ok[:, None], pn, p)
    # the track's direction in the image at the matched point; the fit uses the residual
    # across it only (the time along it is what dt_s leaves free)
    qa = np.stack(model.enu_to_pixel(tracks.at(a, tau - h))[:2], axis=1)
    qb = np.stack(model.enu_to_pixel(tracks.at(a, tau + h))[:2], axis=1)
    tan = qb - qa
    tl = np.hypot(tan[:, 0], tan[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1) / tl[:, None]
    rel = p - model.center_enu
    rng = np.linalg.norm(rel, axis=1)
    # a track that does not move in the image (< 0.5 px/s) has no defined across-track direction
    keep = np.isfinite(rng) & (rng <= cfg.max_range_m) & (tl / (2 * h / _US) > 0.5)
    dirs = rel / rng[:, None]
    out = pd.DataFrame({
        "detection_id": m["detection_id"].to_numpy(), "icao24": m["icao24"].to_numpy(),
        "timestamp": m["timestamp"].to_numpy(),
        "cx": target[:, 0], "cy": target[:, 1],
        "match_time": pd.to_datetime(np.rint(tau).astype(np.int64), unit="us", utc=True),
        "match_dt_s": (tau - tf) / _US,
        "match_distance_px": m["match_distance_px"].to_numpy(dtype=float),
        "east_m": p[:, 0], "north_m": p[:, 1], "up_m": p[:, 2],
        "dir_e": dirs[:, 0], "dir_n": dirs[:, 1], "dir_u": dirs[:, 2], "slant_range_m": rng,
        "normal_x": nrm[:, 0], "normal_y": nrm[:, 1],
        "x_pred": np.nan, "y_pred": np.nan, "residual_px": np.nan, "inlier": False,
    })
    return out[keep].sort_values(["timestamp", "icao24"], kind="stable").reset_index(drop=True)


# --------------------------------------------------------------------------- the refit


def _nan3():
    return np.full(3, np.nan)


def _result(status, message, model, cfg, counts, pairs=None, fit: RotationFit | None = None,
            iterations=0, converged=False, history=None, inlier_px=10.0) -> RefitResult:
    pairs = pd.DataFrame(columns=PAIR_COLUMNS) if pairs is None else pairs
    n_ac = int(pairs["icao24"].nunique()) if len(pairs) else 0
    if len(pairs):  # the pixel each pair's world point projects to, fitted model or reference
        R = model.R if fit is None else fit.R
        dirs = pairs[["dir_e", "dir_n", "dir_u"]].to_numpy(dtype=float)
        pred = model.ray_to_pixel(dirs @ R.T)
        pairs = pairs.assign(x_pred=pred[:, 0], y_pred=pred[:, 1])
    if fit is None:
        return RefitResult(
            status=status, message=message, R=None, R_ref=model.R, angles_deg=_nan3(),
            errors_deg=_nan3(), errors_cluster_deg=_nan3(), errors_lbfgs_deg=_nan3(),
            az_deg=np.nan, el_deg=np.nan, roll_abs_deg=np.nan, abs_errors_deg=_nan3(),
            abs_errors_cluster_deg=_nan3(), n_aircraft=n_ac, n_points=len(pairs), n_inliers=0,
            residual_rms_px=np.nan, iterations=iterations, converged=False, pairs=pairs,
            counts=counts, config=cfg, history=history or [])
    res = fit.residual_norm_px
    pairs = pairs.assign(residual_px=res, inlier=res <= inlier_px)
    ecl = fit.errors_cluster_deg if fit.errors_cluster_deg is not None else _nan3()
    acl = fit.abs_errors_cluster_deg if fit.abs_errors_cluster_deg is not None else _nan3()
    return RefitResult(
        status=status, message=message, R=fit.R, R_ref=fit.R_ref, angles_deg=fit.angles_deg,
        errors_deg=fit.errors_deg, errors_cluster_deg=ecl, errors_lbfgs_deg=fit.errors_lbfgs_deg,
        az_deg=float(fit.abs_deg[0]), el_deg=float(fit.abs_deg[1]),
        roll_abs_deg=float(fit.abs_deg[2]), abs_errors_deg=fit.abs_errors_deg,
        abs_errors_cluster_deg=acl, n_aircraft=n_ac, n_points=len(pairs),
        n_inliers=int((res <= inlier_px).sum()), residual_rms_px=fit.residual_rms_px,
        iterations=iterations, converged=converged, pairs=pairs, counts=counts, config=cfg,
        history=history or [])


def _iterate(st, tracks, det, model: CameraModel, cfg: RefitConfig, counts: dict,
             R_start=None, first_gate_px: float | None = None) -> RefitResult:
    """Match, fit, re-match until stable (module docstring, steps 2-4), from ``model`` (or
    ``R_start``: the first pass matches and starts the fit there, no RANSAC); the first pass
    with the gate ``first_gate_px`` when given (step 3's wide retry), the others ``dist_px``."""
    current = model if R_start is None else model.with_rotation(R_start)
    # the wide retry's first solution is RANSAC-Kabsch (its pairs are off by the whole move)
    fit, prev_key, history = None, None, []
    start = None if first_gate_px is not None else R_start
    converged, it = False, 0
    pairs = None
    first = cfg if first_gate_px is None else replace(cfg, dist_px=float(first_gate_px))
    for it in range(1, cfg.max_iterations + 1):
        pairs = _match(st, tracks, det, current, first if it == 1 else cfg)
        n_ac = int(pairs["icao24"].nunique()) if len(pairs) else 0
        if n_ac < cfg.min_aircraft:
            msg = (f"{n_ac} aircraft (< {cfg.min_aircraft}) with {len(pairs)} pairs on pass {it}; "
                   f"{counts['n_states_used']} of {counts['n_states']} ADS-B records used "
                   f"({counts.get('n_baro_dropped', 0)} barometric dropped, "
                   f"{counts['n_far_dropped']} beyond {cfg.max_range_m:g} m), "
                   f"{len(det)} detections")
            return _result("not enough aircraft", msg, model, cfg, counts, pairs=pairs,
                           iterations=it, history=history)
        w = pairs[["dir_e", "dir_n", "dir_u"]].to_numpy(dtype=float)
        d = pairs[["cx", "cy"]].to_numpy(dtype=float)
        try:
            new = solve_rotation(w, d, model, R_ref=model.R, R0=start if fit is None else fit.R,
                                 clusters=pairs["icao24"].to_numpy(dtype=object), loss=cfg.loss,
                                 loss_scale_px=cfg.loss_scale_px, drop_outliers=False,
                                 normals=pairs[["normal_x", "normal_y"]].to_numpy(dtype=float),
                                 seed=cfg.seed)
        except (ValueError, np.linalg.LinAlgError) as exc:  # degenerate geometry
            return _result("failed", f"pass {it}: {exc}", model, cfg, counts, pairs=pairs,
                           iterations=it, history=history)
        key = set(zip(pairs["detection_id"].tolist(), pairs["icao24"].tolist(), strict=True))
        moved = np.inf if fit is None else float(np.max(np.abs(new.angles_deg - fit.angles_deg)))
        fit = new
        history.append(fit.angles_deg.copy())
        if key == prev_key and moved < cfg.angle_tol_deg:
            converged = True
            break
        prev_key = key
        current = model.with_rotation(fit.R)
    msg = (f"{pairs['icao24'].nunique()} aircraft, {len(pairs)} pairs, {it} passes"
           + ("" if converged else f" (not stable after {cfg.max_iterations})"))
    return _result("ok", msg, model, cfg, counts, pairs=pairs, fit=fit, iterations=it,
                   converged=converged, history=history, inlier_px=cfg.inlier_px)


def _iterate_wide(st, tracks, det, model: CameraModel, cfg: RefitConfig, counts: dict,
                  R_start=None) -> tuple[RefitResult, str]:
    """:func:`_iterate`, retried once with the wide first gate when its first pass is short of
    aircraft (module docstring, step 3); and "found with a ... wide first gate" when the retry
    gave the (ok) result, else ""."""
    res = _iterate(st, tracks, det, model, cfg, counts, R_start=R_start)
    if not (res.status == "not enough aircraft" and res.iterations == 1
            and cfg.wide_gate_factor > 1):
        return res, ""
    gate = cfg.wide_gate_factor * cfg.dist_px
    wide = _iterate(st, tracks, det, model, cfg, counts, R_start=R_start, first_gate_px=gate)
    what = (f"{gate:g} px wide first gate (the {cfg.dist_px:g} px gate matched "
            f"{res.n_aircraft} aircraft)")
    if wide.status != "ok":
        return replace(res, message=f"{res.message}; {what}: {wide.status} ({wide.message})"), ""
    note = f"found with a {what}"
    return replace(wide, message=f"{wide.message}; {note}"), note


def _within_week(week: RefitResult, st, tracks, det, model: CameraModel, cfg: RefitConfig,
                 counts: dict) -> RefitResult:
    """Within-week change detection (:mod:`.refit_change`); on a step, the refit of the days
    from it on, with re-matching, from the post-step mean of the daily fits."""
    tz = cfg.timezone
    pairs = week.pairs
    pday = local_days(pairs["timestamp"], tz)
    daily = daily_fits(pairs, pday, model, week.R, loss=cfg.loss,
                       loss_scale_px=cfg.loss_scale_px, min_aircraft=cfg.day_min_aircraft,
                       min_points=cfg.day_min_points)
    step = find_step(pairs, pday, model, week.R, loss=cfg.loss,
                     loss_scale_px=cfg.loss_scale_px, min_aircraft=cfg.change_min_aircraft,
                     min_sigma=cfg.change_sigma, min_jump_deg=cfg.change_min_deg)
    base = dict(daily=with_splits(daily, step.splits), week_angles_deg=week.angles_deg.copy(),
                change_sigma=step.sigma, change_jump_deg=step.jump_angle_deg)
    n_fitted = int(daily["fitted"].sum())
    if step.day is None:
        extra = (f"; no within-week step (best split {step.best_day} at {step.sigma:.1f} sigma, "
                 f"{step.jump_angle_deg:.2f} deg)" if step.best_day is not None
                 else "; no within-week split with enough aircraft each side")
        return replace(week, message=week.message + extra + f"; {n_fitted} days fitted alone",
                       **base)
    ecl = step.pre.errors_cluster_deg
    base.update(change_day=step.day, pre_change_angles_deg=step.pre.angles_deg,
                pre_change_errors_cluster_deg=np.full(3, np.nan) if ecl is None else ecl)
    what = (f"orientation stepped on {step.day.isoformat()} ({tz}) by {step.jump_angle_deg:.2f}"
            f" deg at {step.sigma:.1f} sigma")
    post_det = det[local_days(det["timestamp"], tz) >= step.day].reset_index(drop=True)
    post, note = _iterate_wide(st, tracks, post_det, model, cfg, counts, R_start=step.post.R)
    if post.status != "ok":
        base["post_change_angles_deg"] = step.post.angles_deg
        return replace(week, message=(f"{what}; the days from it: {post.status} "
                                      f"({post.message}); WEEK fit kept (a mixture): "
                                      + week.message), **base)
    return replace(post, message=f"{what}; fit of the days from it: {post.message}", **base)


def refit_orientation(states: pd.DataFrame, detections: pd.DataFrame, model: CameraModel,
                      config: RefitConfig = RefitConfig(), *,
                      timezone: str | None = None) -> RefitResult:
    """One camera-week's refit (module docstring). ``states``: ``adsb_states`` rows (time,
    icao24, east_m, north_m, up_m, altitude_source); ``detections``: the camera-week's
    ``detections`` rows; ``model``: the calibration in force (its R is the reference);
    ``timezone``: the site's (overrides ``config.timezone``), whose local days the within-week
    change detection splits at. With a step found, the result is the orientation AFTER it."""
    cfg = config if timezone is None else replace(config, timezone=str(timezone))
    st, counts = _usable_states(states, model, cfg)
    det = _usable_detections(detections) if len(detections) else detections
    counts["n_detections"] = int(len(detections))
    counts["n_detections_used"] = int(len(det))
    if len(det) == 0:
        return _result("no detections", "no unmasked, non-FFC detections", model, cfg, counts)
    if len(st) == 0:
        why = (f"{counts['n_states']} records, {counts.get('n_baro_dropped', 0)} barometric "
               f"dropped (geo_only), {counts['n_far_dropped']} beyond {cfg.max_range_m:g} m")
        return _result("no adsb", f"no usable ADS-B records: {why}", model, cfg, counts)
    tracks = _Tracks(st, 2.0 * cfg.dt_s, hermite=cfg.hermite)
    week, note = _iterate_wide(st, tracks, det, model, cfg, counts)
    if week.status != "ok" or not cfg.change_detection:
        return week
    res = _within_week(week, st, tracks, det, model, cfg, counts)
    if note and note not in res.message:  # the refit after a step replaced the week's message
        res = replace(res, message=f"{res.message}; week fit {note}")
    return res
