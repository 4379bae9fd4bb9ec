"""ADS-B aircraft-frames and their match to detections (criterion 5).

Paper, "Performance Evaluations Using ADS-B-Equipped Aircraft" (Evaluation Methodology): the
recorded ADS-B aircraft are compared with the YOLOv5 detections of the same frames, "using a
temporal threshold of 5 seconds and a spatial threshold of 30 pixels"; "Extrinsic Calibration
with ADS-B-Equipped Airplanes": the predicted positions "are interpolated in a time interval of
±5 seconds ... and matched to the closest center of the detection bounding boxes".

Two steps, pure functions over the agreed layouts (``notes/i10/schemas.md``):

* :func:`aircraft_frames` -- every recorded, non-FFC frame of a camera-day in which an aircraft's
  ADS-B position, linearly interpolated in time between the bracketing records (both within
  ``max_gap_s`` of the frame time), is in the field of view and above the treeline.
* :func:`match_detections` -- criterion 5. Distance of a detection to an aircraft = the distance
  from the box centre to the aircraft's ADS-B pixel trajectory restricted to [t - dt, t + dt]: the
  polyline through the aircraft's records whose times lie in that window (an isolated record is a
  point). ``match_dt_s`` is the time of the closest trajectory point minus the frame time. This is
  the paper's "interpolated in ±5 s, matched to the closest centre" made exact: the time tolerance
  absorbs clock offsets of either side. Gate: distance <= ``dist_px``; then one-to-one per frame.

Implementation: numpy (``np.searchsorted`` over one global sort) -- measured faster than the same
joins in DuckDB (ASOF + range joins), see ``benchmarks/adsb_match.py`` and the README.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = [
    "FRAME_COLUMNS",
    "MATCH_COLUMNS",
    "aircraft_frames",
    "match_detections",
    "recorded_frame_times",
    "trajectory_labels",
]

#: Columns of :func:`aircraft_frames` (the ADSB MATCHES layout without the match columns).
FRAME_COLUMNS = [
    "segment", "frame_index", "timestamp", "icao24", "callsign", "typecode", "x", "y",
    "slant_range_m", "horizontal_range_m", "apparent_size_px", "length_m",
]
#: Columns of :func:`match_detections` (the ADSB MATCHES layout).
MATCH_COLUMNS = [
    *FRAME_COLUMNS, "detection_id", "track_id", "match_distance_px", "match_dt_s", "matched",
]
_INTERP = ["x", "y", "slant_range_m", "horizontal_range_m", "apparent_size_px"]
#: Pixel positions farther than this outside the image are not used (see _sorted_records).
MARGIN_PX = 640.0
_US = 1_000_000


def _to_us(ts) -> np.ndarray:
    """UTC timestamps (Series/Index/array) -> int64 microseconds since the Unix epoch."""
    s = pd.to_datetime(pd.Series(ts), utc=True)
    return s.dt.tz_convert("UTC").astype("datetime64[us, UTC]").astype("int64").to_numpy()


def _from_us(us: np.ndarray) -> pd.Series:
    return pd.Series(pd.to_datetime(np.asarray(us, dtype="int64"), unit="us", utc=True))


def _nullable(values: np.ndarray, valid: np.ndarray) -> pd.arrays.IntegerArray:
    """Int64 (nullable) array: ``values`` where ``valid``, null elsewhere (exact, no floats)."""
    return pd.arrays.IntegerArray(np.where(valid, values, 0).astype(np.int64), ~valid)


# --------------------------------------------------------------------------- frames


def recorded_frame_times(segments: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time_us, segment_code, frame_index) of every recorded non-FFC frame, sorted by time.

    Frame time = ``start_utc + frame_index / fps``: the segment clock as recorded (criterion 4's
    clock). ``segment_code`` indexes ``segments.segment`` in the given order.
    """
    if segments is None or len(segments) == 0:
        empty = np.empty(0, dtype=np.int64)
        return empty, empty.copy(), empty.copy()
    n = segments["frames"].to_numpy(dtype=np.int64)
    code = np.repeat(np.arange(len(segments), dtype=np.int64), n)
    first = np.repeat(np.cumsum(n) - n, n)
    idx = np.arange(int(n.sum()), dtype=np.int64) - first
    start = np.repeat(_to_us(segments["start_utc"]), n)
    fps = np.repeat(segments["fps"].to_numpy(dtype=float), n)
    t = start + np.rint(idx * (_US / fps)).astype(np.int64)
    keep = np.ones(t.size, dtype=bool)
    ffc_col = segments.get("ffc_frame_indices")
    if ffc_col is not None:
        offs = np.cumsum(n) - n
        for i, ffc in enumerate(ffc_col):  # one small list per segment, not per frame
            if ffc is None or len(ffc) == 0:
                continue
            f = np.asarray(ffc, dtype=np.int64)
            f = f[(f >= 0) & (f < n[i])]
            keep[offs[i] + f] = False
    t, code, idx = t[keep], code[keep], idx[keep]
    if t.size > 1 and not (t[1:] >= t[:-1]).all():  # segments out of order or overlapping
        order = np.argsort(t, kind="stable")
        t, code, idx = t[order], code[order], idx[order]
    return t, code, idx


_REC_COLUMNS = ["time", "icao24", "callsign", "typecode", "length_m", *_INTERP]


def _sorted_records(projections: pd.DataFrame, image_size=None,
                    margin_px: float = MARGIN_PX) -> pd.DataFrame:
    """One camera's records sorted by (aircraft, time), duplicate (icao24, time) dropped.

    Adds ``_a`` (aircraft code, increasing in the sort) and ``_t`` (int64 us). With
    ``image_size`` (W, H), pixel positions farther than ``margin_px`` outside the image become
    NaN: far off-axis the projection diverges (1e23 px at 89.9 deg), pixel interpolation there is
    meaningless and the distance arithmetic loses every digit, so such a record breaks the
    trajectory like a record behind the camera."""
    if "camera" in projections and projections["camera"].nunique() > 1:
        raise ValueError("projections of one camera expected, got cameras "
                         f"{sorted(projections['camera'].unique().tolist())}")
    cols = [c for c in _REC_COLUMNS if c in projections]
    if len(projections) == 0:
        return projections[cols].assign(_a=np.empty(0, np.int64), _t=np.empty(0, np.int64))
    a = pd.factorize(projections["icao24"])[0]
    t = _to_us(projections["time"])
    order = np.lexsort((t, a))
    a, t = a[order], t[order]
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = (a[1:] != a[:-1]) | (t[1:] != t[:-1])
    rec = projections[cols].iloc[order[keep]].reset_index(drop=True)
    rec["_a"] = pd.factorize(a[keep])[0]
    rec["_t"] = t[keep]
    if image_size is not None:
        W, H = image_size
        x, y = rec["x"].to_numpy(dtype=float), rec["y"].to_numpy(dtype=float)
        far = ~((x >= -0.5 - margin_px) & (x < W - 0.5 + margin_px)
                & (y >= -0.5 - margin_px) & (y < H - 0.5 + margin_px))
        rec["x"] = np.where(far, np.nan, x)
        rec["y"] = np.where(far, np.nan, y)
    return rec


def _empty_frames() -> pd.DataFrame:
    df = pd.DataFrame({c: pd.Series(dtype=float) for c in FRAME_COLUMNS})
    df["segment"] = df["segment"].astype(object)
    df["frame_index"] = df["frame_index"].astype(np.int64)
    df["timestamp"] = pd.Series(dtype="datetime64[us, UTC]")
    for c in ("icao24", "callsign", "typecode"):
        df[c] = df[c].astype(object)
    return df


def aircraft_frames(projections: pd.DataFrame, segments: pd.DataFrame, camera,
                    *, max_gap_s: float = 5.0, margin_px: float = MARGIN_PX) -> pd.DataFrame:
    """Recorded aircraft-frames of one camera-day (the rows of ADSB MATCHES).

    For each aircraft and each recorded non-FFC frame (time t), the bracketing records are the
    last with time <= t and the first with time >= t; when both are within ``max_gap_s`` of t and
    both project (finite x, y), x, y, slant/horizontal range and apparent size are interpolated
    linearly in time (a record exactly at t is used as is). The row is kept when that position is
    in the field of view and above the treeline (``camera.in_fov`` / ``camera.above_treeline``:
    criteria 2-4 at the frame). Interpolation is in pixels, as agreed: over <= 2 * max_gap_s the
    distortion's curvature is far below the 30 px gate.

    Vectorised per record interval: each pair of consecutive records of an aircraft selects its
    frames with two ``np.searchsorted`` on the sorted frame times; intervals whose pixel segment
    misses the image are pruned before any frame is expanded.
    """
    ft, fseg, fidx = recorded_frame_times(segments)
    if projections is None or len(projections) == 0 or ft.size == 0:
        return _empty_frames()
    rec = _sorted_records(projections, (camera.width, camera.height), margin_px)
    t = rec["_t"].to_numpy()
    a = rec["_a"].to_numpy()
    x = rec["x"].to_numpy(dtype=float)
    y = rec["y"].to_numpy(dtype=float)
    gap = int(round(max_gap_s * _US))
    n = len(rec)
    same = np.zeros(n, dtype=bool)
    same[:-1] = a[1:] == a[:-1]
    # Two kinds of bracket: (k, k) for frames exactly at a record's time, and (k, k+1) for the
    # frames strictly between consecutive records of one aircraft with tf - t_k <= gap and
    # t_{k+1} - tf <= gap.
    reg = np.flatnonzero(same)
    k0 = np.concatenate([np.arange(n), reg])
    k1 = np.concatenate([np.arange(n), reg + 1])
    lo = np.concatenate([
        np.searchsorted(ft, t, "left"),
        np.maximum(np.searchsorted(ft, t[reg], "right"),
                   np.searchsorted(ft, t[reg + 1] - gap, "left")),
    ])
    hi = np.concatenate([
        np.searchsorted(ft, t, "right"),
        np.minimum(np.searchsorted(ft, t[reg + 1], "left"),
                   np.searchsorted(ft, t[reg] + gap, "right")),
    ])
    xa, xb, ya, yb = x[k0], x[k1], y[k0], y[k1]
    W, H = camera.width, camera.height
    ok = (  # both ends project, and the pixel segment can touch the image
        np.isfinite(xa) & np.isfinite(xb) & np.isfinite(ya) & np.isfinite(yb)
        & (np.fmax(xa, xb) >= -0.5) & (np.fmin(xa, xb) < W - 0.5)
        & (np.fmax(ya, yb) >= -0.5) & (np.fmin(ya, yb) < H - 0.5)
    )
    cnt = np.where(ok, np.maximum(hi - lo, 0), 0)
    b = np.repeat(np.arange(k0.size), cnt)
    if b.size == 0:
        return _empty_frames()
    f = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) + lo[b]
    k, kn = k0[b], k1[b]
    tf = ft[f]
    dt = (t[kn] - t[k]).astype(float)
    u = np.divide((tf - t[k]).astype(float), dt, out=np.zeros(k.size), where=dt > 0)
    out = {}
    for col in _INTERP:
        v0 = rec[col].to_numpy(dtype=float)
        out[col] = v0[k] + u * (v0[kn] - v0[k])
    keep = camera.above_treeline(out["x"], out["y"])  # implies in_fov
    k, f = k[keep], f[keep]
    seg_names = segments["segment"].to_numpy(dtype=object)
    frame = pd.DataFrame({
        "segment": seg_names[fseg[f]],
        "frame_index": fidx[f],
        "timestamp": _from_us(ft[f]),
        "icao24": rec["icao24"].to_numpy(dtype=object)[k],
    })
    for col in ("callsign", "typecode"):
        frame[col] = rec[col].to_numpy(dtype=object)[k] if col in rec else None
    for col in _INTERP:
        frame[col] = out[col][keep]
    frame["length_m"] = rec["length_m"].to_numpy(dtype=float)[k] if "length_m" in rec else np.nan
    frame = frame[FRAME_COLUMNS].sort_values(["timestamp", "icao24"], kind="stable")
    return frame.reset_index(drop=True)


# --------------------------------------------------------------------------- matching


def _window_distances(frames: pd.DataFrame, rec: pd.DataFrame, pi: np.ndarray,
                      cx: np.ndarray, cy: np.ndarray, dt_us: int):
    """For candidate pairs (frame row pi[j], centre cx[j], cy[j]): the distance to the
    aircraft's record polyline inside [t - dt, t + dt] and the dt of its closest point."""
    codes = pd.Index(rec["icao24"].drop_duplicates()).get_indexer(frames["icao24"].to_numpy())
    tf = _to_us(frames["timestamp"])
    t = rec["_t"].to_numpy()
    a = rec["_a"].to_numpy()
    x = rec["x"].to_numpy(dtype=float)
    y = rec["y"].to_numpy(dtype=float)
    t0 = min(int(t.min()), int(tf.min())) - 2 * dt_us
    span = max(int(t.max()), int(tf.max())) + 2 * dt_us - t0 + 1
    if span * (int(a.max()) + 2) >= 2**62:
        raise ValueError("time span x aircraft too large for one composite key: split the day")
    key = a * span + (t - t0)
    fkey = codes[pi].astype(np.int64) * span + (tf[pi] - t0)
    lo = np.searchsorted(key, fkey - dt_us, "left")
    hi = np.searchsorted(key, fkey + dt_us, "right")
    lo = np.where(codes[pi] < 0, 0, lo)
    hi = np.where(codes[pi] < 0, 0, hi)
    cnt = hi - lo
    j = np.repeat(np.arange(pi.size), cnt)
    k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) + lo[j]
    px, py = cx[j], cy[j]
    d_pt = np.hypot(px - x[k], py - y[k])
    tau = t[k].astype(float)
    # segment k -> k+1, when k+1 is inside the same window
    has_next = (k + 1) < hi[j]
    kn = np.where(has_next, k + 1, k)
    ex, ey = x[kn] - x[k], y[kn] - y[k]
    L2 = ex * ex + ey * ey
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(((px - x[k]) * ex + (py - y[k]) * ey) / L2, 0.0, 1.0)
    s = np.where(has_next & (L2 > 0), s, 0.0)
    d_seg = np.hypot(px - (x[k] + s * ex), py - (y[k] + s * ey))
    d_seg = np.where(has_next, d_seg, np.nan)
    use_seg = d_seg < d_pt
    d = np.where(use_seg, d_seg, d_pt)
    tau = np.where(use_seg, tau + s * (t[kn] - t[k]), tau)
    d = np.where(np.isfinite(d), d, np.inf)
    best_d = np.full(pi.size, np.inf)
    best_dt = np.full(pi.size, np.nan)
    if j.size:
        order = np.lexsort((d, j))
        first = np.ones(order.size, dtype=bool)
        first[1:] = j[order][1:] != j[order][:-1]
        sel = order[first]
        best_d[j[sel]] = d[sel]
        best_dt[j[sel]] = (tau[sel] - tf[pi][j[sel]]) / _US
    return best_d, best_dt


def _assign(fr: np.ndarray, det: np.ndarray, frame_key: np.ndarray, cost: np.ndarray,
            assignment: str) -> np.ndarray:
    """Indices of the accepted gated pairs, one-to-one per frame.

    Frames without a conflict keep their pairs as they are; only conflicting frames go to the
    solver. "hungarian": maximum number of matches, then the least total distance
    (``linear_sum_assignment`` with a prohibitive cost on un-gated cells); "greedy": nearest
    pair first.
    """
    n = fr.size
    if n == 0:
        return np.empty(0, dtype=np.int64)
    fr_dup = pd.Series(fr).duplicated(keep=False).to_numpy()
    det_dup = pd.Series(det).duplicated(keep=False).to_numpy()
    conflict = fr_dup | det_dup
    conflict_frames = np.unique(frame_key[conflict])
    in_conflict = np.isin(frame_key, conflict_frames)
    keep = list(np.flatnonzero(~in_conflict))
    idx = np.flatnonzero(in_conflict)
    if idx.size:
        order = idx[np.argsort(frame_key[idx], kind="stable")]
        bounds = np.flatnonzero(np.diff(frame_key[order])) + 1
        for grp in np.split(order, bounds):
            if assignment == "greedy":
                used_f, used_d = set(), set()
                for g in grp[np.argsort(cost[grp], kind="stable")]:
                    if fr[g] not in used_f and det[g] not in used_d:
                        used_f.add(fr[g])
                        used_d.add(det[g])
                        keep.append(g)
                continue
            rows, ri = np.unique(fr[grp], return_inverse=True)
            cols, ci = np.unique(det[grp], return_inverse=True)
            big = 1e6 + cost[grp].sum()
            m = np.full((rows.size, cols.size), big)
            m[ri, ci] = cost[grp]
            cell = np.full((rows.size, cols.size), -1)
            cell[ri, ci] = grp
            from scipy.optimize import linear_sum_assignment  # lazily (start-up cost)
            r, c = linear_sum_assignment(m)
            chosen = cell[r, c]
            keep.extend(int(g) for g in chosen[chosen >= 0])
    return np.sort(np.asarray(keep, dtype=np.int64))


def match_detections(frames: pd.DataFrame, projections: pd.DataFrame,
                     detections: pd.DataFrame, tracks: pd.DataFrame | None = None, *,
                     dt_s: float = 5.0, dist_px: float = 30.0,
                     assignment: str = "hungarian", image_size: tuple[int, int] = (640, 512),
                     margin_px: float = MARGIN_PX) -> pd.DataFrame:
    """Criterion 5: ADSB MATCHES rows, one per aircraft-frame of ``frames``.

    ``projections`` are the same camera's records (the trajectory); ``detections`` the
    camera-day's. Candidates are the detections of the same (segment, frame_index); distance and
    ``match_dt_s`` as in the module docstring; gate ``distance <= dist_px``.

    Detections with ``masked`` or ``ffc`` true take no part: the paper removes boxes that overlap
    the treeline mask from this analysis ("Since detection bounding boxes which overlap with masks
    are removed from this analysis"), and an FFC frame shows the shutter, not the sky (criterion 4
    already drops FFC frames; a box flagged ffc on a frame not listed as FFC is dropped too).

    One-to-one per frame: ``assignment="hungarian"`` (default) maximises the number of matches and
    then minimises the summed distance, so a nearer aircraft cannot steal the only detection of
    another when a second detection is free for it, which greedy nearest-first can do; only frames
    with a conflict reach the solver. ``"greedy"``: nearest pair first.
    ``track_id`` comes from ``tracks.detection_id`` when ``tracks`` is given. Records more than
    ``margin_px`` outside the ``image_size`` (W, H) image are not part of the trajectory.
    """
    if assignment not in ("hungarian", "greedy"):
        raise ValueError(f"assignment must be 'hungarian' or 'greedy', not {assignment!r}")
    out = frames.reset_index(drop=True).copy()
    nf = len(out)
    det_id = np.full(nf, -1, dtype=np.int64)
    dist = np.full(nf, np.nan)
    mdt = np.full(nf, np.nan)
    if nf and detections is not None and len(detections) and len(projections):
        d = detections
        use = np.ones(len(d), dtype=bool)
        for flag in ("masked", "ffc"):
            if flag in d:
                use &= ~d[flag].fillna(False).to_numpy(dtype=bool)
        d = d.loc[use, ["detection_id", "segment", "frame_index", "cx", "cy"]]
        fk = pd.DataFrame({"segment": out["segment"].to_numpy(),
                           "frame_index": out["frame_index"].to_numpy(dtype=np.int64),
                           "_i": np.arange(nf)})
        d = d.assign(frame_index=d["frame_index"].astype(np.int64))
        pairs = fk.merge(d, on=["segment", "frame_index"], how="inner")
        if len(pairs):
            pi = pairs["_i"].to_numpy()
            rec = _sorted_records(projections, image_size, margin_px)
            rec = rec[np.isfinite(rec["x"].to_numpy(float)) & np.isfinite(rec["y"].to_numpy(float))]
            rec = rec.reset_index(drop=True)
            rec["_a"] = pd.factorize(rec["_a"].to_numpy())[0]
            cost, pdt = _window_distances(
                out, rec, pi, pairs["cx"].to_numpy(float), pairs["cy"].to_numpy(float),
                int(round(dt_s * _US)),
            ) if len(rec) else (np.full(pi.size, np.inf), np.full(pi.size, np.nan))
            gated = cost <= dist_px
            gi = np.flatnonzero(gated)
            fkey = pairs.groupby(["segment", "frame_index"], sort=False).ngroup().to_numpy()
            did = pairs["detection_id"].to_numpy(dtype=np.int64)
            acc = gi[_assign(pi[gi], did[gi], fkey[gi], cost[gi], assignment)]
            det_id[pi[acc]] = did[acc]
            dist[pi[acc]] = cost[acc]
            mdt[pi[acc]] = pdt[acc]
    matched = det_id >= 0
    out["detection_id"] = _nullable(det_id, matched)
    track = np.full(nf, -1, dtype=np.int64)
    if tracks is not None and len(tracks) and matched.any():
        tmap = tracks.dropna(subset=["detection_id"]).drop_duplicates("detection_id")
        pos = pd.Index(tmap["detection_id"].to_numpy(dtype=np.int64)).get_indexer(det_id)
        pos = np.where(matched, pos, -1)
        track = np.where(pos >= 0, tmap["track_id"].to_numpy(dtype=np.int64)[pos], -1)
    out["track_id"] = _nullable(track, track >= 0)
    out["match_distance_px"] = np.where(matched, dist, np.nan)
    out["match_dt_s"] = np.where(matched, mdt, np.nan)
    out["matched"] = matched
    return out[MATCH_COLUMNS]


def trajectory_labels(matches: pd.DataFrame) -> pd.DataFrame:
    """track_id -> the ADS-B aircraft it follows, for labelling a trajectory.

    Columns: track_id, icao24, callsign, typecode, median_range_m (median slant range over the
    matched frames), matched_frames, track_frames_matched_other (frames of the same track matched
    to another aircraft: a track that jumped between two aircraft shows here), first_utc,
    last_utc, label ("ADS-B aircraft <callsign>, <type>, <range km>"). The aircraft of a track
    is the one with most matched frames on it.
    """
    cols = ["track_id", "icao24", "callsign", "typecode", "median_range_m", "matched_frames",
            "track_frames_matched_other", "first_utc", "last_utc", "label"]
    m = matches[matches["matched"].astype(bool) & matches["track_id"].notna()]
    if m.empty:
        return pd.DataFrame(columns=cols)
    g = m.groupby(["track_id", "icao24"], sort=True)
    per = g.agg(
        callsign=("callsign", "first"), typecode=("typecode", "first"),
        median_range_m=("slant_range_m", "median"), matched_frames=("frame_index", "size"),
        first_utc=("timestamp", "min"), last_utc=("timestamp", "max"),
    ).reset_index()
    total = per.groupby("track_id")["matched_frames"].transform("sum")
    per["track_frames_matched_other"] = total - per["matched_frames"]
    per = per.sort_values(["track_id", "matched_frames", "icao24"],
                          ascending=[True, False, True], kind="stable")
    per = per.drop_duplicates("track_id").reset_index(drop=True)

    def label(r) -> str:
        name = (r.callsign or "").strip() or r.icao24
        typ = r.typecode if isinstance(r.typecode, str) and r.typecode else "unknown type"
        rng = f"{r.median_range_m / 1000:.1f} km" if pd.notna(r.median_range_m) else "range n/a"
        return f"ADS-B aircraft {name}, {typ}, {rng}"

    per["label"] = [label(r) for r in per.itertuples(index=False)]
    per["track_id"] = per["track_id"].astype("Int64")
    return per[cols]
