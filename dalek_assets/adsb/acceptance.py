"""Acceptance and detection efficiency of ADS-B-equipped aircraft.

Paper, "Performance Evaluations Using ADS-B-Equipped Aircraft" ("Evaluation Methodology" and
"Performance Results"): nested sets of aircraft --

* **in range** (criterion 1): every CLEAN STATES record (the states are already cut to the site's
  10 km square);
* **viewable** (criteria 2 + 3): in the field of view and above the treeline of some camera;
* **recorded** (criteria 2-4 in the same PROJECTIONS row): viewable by a camera that was recording
  that frame (ok segment, not an FFC frame);
* **detected** (criterion 5): recorded and matched to a detection in at least one frame.

acceptance = recorded / viewable, efficiency = detected / recorded, and the frame-level
efficiency = matched / recorded aircraft-frames (ADSB MATCHES rows; the paper's 36 %).

**Unit: one aircraft per local day, (icao24, day).** The paper counts "airplanes"; an aircraft
passing on two days is two passes with two chances of being recorded, so it counts twice.

Binned: "For a given aircraft, we bin its ADS-B records according to their distance to the site,
before counting unique aircraft in each distance bin" -- for every variable, an aircraft counts in
a bin of a set when one of its records of that set falls in the bin. Detected records: each
matched aircraft-frame is assigned to the nearest *recorded* record of the same camera and
aircraft (within ``assign_tolerance_s``), so detected is a subset of recorded in every bin and
overall by construction; matched frames with no such record are counted in
``diagnostics["matched_frames_unassigned"]``, never silently.

Errors: the paper's Poisson propagation, sigma_r = r * sqrt(1/k + 1/n) (``*_sigma``, NaN when k or
n is 0). The sets are nested (k out of n, not two independent counts), so the binomial error
sqrt(r (1 - r) / n) (``*_sigma_binomial``) and the Clopper-Pearson interval (``*_cp_lo``,
``*_cp_hi``, central, ``cl`` = 68.27 % by default, i.e. 1 sigma) are the correct ones; the
Poisson column is there to compare with the paper. Bin edges are left-closed [lo, hi), the last
bin closed [lo, hi] (``numpy.histogram``'s convention).

In-range counts of the camera-dependent variables (apparent size, camera, image x and y) come
from the PROJECTIONS rows (x, y: the rows inside the image), the others' from CLEAN STATES. A
value that is NaN (unknown length, a position behind the camera) falls in no bin.

Departures: the paper does not say how it bins weather, size or position; the default edges
are in :data:`DEFAULT_BINS` (override with ``bins=``). Its own figures disagree with its
definitions (README): 8550 / 27467 = 31 % is recorded / in range, not acceptance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

__all__ = ["DEFAULT_BINS", "SETS", "VARIABLES", "AcceptanceResult", "acceptance_efficiency",
           "bin_index", "combine", "ratio_columns"]

SETS = ("in_range", "viewable", "recorded", "detected")

#: variable -> (column, scale): the binned value is ``column * scale``.
VARIABLES: dict[str, tuple[str, float]] = {
    "slant_range_km": ("slant_range_m", 1e-3),
    "apparent_size_px": ("apparent_size_px", 1.0),
    "length_m": ("length_m", 1.0),
    "precipitation_mm": ("precipitation", 1.0),
    "visibility_km": ("visibility", 1e-3),
    "relative_humidity_pct": ("relative_humidity_2m", 1.0),
    "temperature_c": ("temperature_2m", 1.0),
    "camera": ("camera", 1.0),
    "x_px": ("x", 1.0),
    "y_px": ("y", 1.0),
}
#: variables that depend on the camera: their in-range records are PROJECTIONS rows (x, y: only
#: the rows inside the image), the others' are CLEAN STATES records when states has the column.
_CAMERA_LEVEL = {"apparent_size_px", "camera", "x_px", "y_px"}
_INF = np.inf
#: Bin edges per variable (None = one bin per value, for cameras). 80 x 64 px position bins
#: (fig:adsb_mosaic) in the pixel-centre convention: the image spans -0.5 .. W - 0.5.
DEFAULT_BINS: dict[str, np.ndarray | None] = {
    "slant_range_km": np.arange(0.0, 21.0, 1.0),
    "apparent_size_px": np.array([*np.arange(0.0, 11.0, 1.0), _INF]),
    "length_m": np.array([*np.arange(0.0, 81.0, 10.0), _INF]),
    "precipitation_mm": np.array([0.0, 0.1, 0.5, 1.0, 2.0, 5.0, _INF]),
    "visibility_km": np.array([0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 50.0, _INF]),
    "relative_humidity_pct": np.arange(0.0, 101.0, 10.0),
    "temperature_c": np.arange(-30.0, 46.0, 5.0),
    "camera": None,
    "x_px": -0.5 + 80.0 * np.arange(9),
    "y_px": -0.5 + 64.0 * np.arange(9),
}
MOSAIC_BIN_PX = (80, 64)


@dataclass(frozen=True)
class AcceptanceResult:
    """Long-format tables, ready for the warehouse.

    ``summary``: quantity, numerator, denominator (set names), k, n, value, sigma,
    sigma_binomial, cp_lo, cp_hi -- rows acceptance, efficiency, frame_efficiency (k matched of n
    recorded aircraft-frames), viewable_over_in_range, recorded_over_in_range,
    detected_over_in_range.
    ``binned``: variable, bin, lo, hi, center, in_range, viewable, recorded, detected (unique
    aircraft-days), records_recorded (ADS-B records behind ``recorded``), frames, frames_matched,
    then for acceptance, efficiency and frame_efficiency: value, _sigma, _sigma_binomial, _cp_lo,
    _cp_hi.
    ``daily``: bin, lo_km, hi_km, set, aircraft, days, per_day -- the average daily count by
    slant range (fig:adsb_eff, upper left).
    ``mosaic``: camera, bin_x, bin_y, x_lo, x_hi, y_lo, y_hi, in_range, viewable, recorded,
    detected, fraction (= detected / in range, fig:adsb_mosaic) with _sigma, _sigma_binomial,
    _cp_lo, _cp_hi, mask_fraction (share of the bin inside the treeline mask; NaN without cameras).
    ``diagnostics``: counts of the edge cases (see the module docstring).
    """

    summary: pd.DataFrame
    binned: pd.DataFrame
    daily: pd.DataFrame
    mosaic: pd.DataFrame
    diagnostics: dict[str, int] = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers


def ratio_columns(prefix: str, k, n, cl: float = 0.6827) -> dict[str, np.ndarray]:
    """r = k / n with the paper's Poisson sigma, the binomial sigma and Clopper-Pearson."""
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(n > 0, k / n, np.nan)
        pois = np.where((k > 0) & (n > 0), r * np.sqrt(1.0 / k + 1.0 / n), np.nan)
        binom = np.where(n > 0, np.sqrt(r * (1.0 - r) / n), np.nan)
    a = (1.0 - cl) / 2.0
    from scipy.stats import beta  # lazily: ~1 s of every run worker's start

    lo = np.where(k > 0, beta.ppf(a, np.maximum(k, 1e-300), n - k + 1), 0.0)
    hi = np.where(k < n, beta.ppf(1.0 - a, k + 1, np.maximum(n - k, 1e-300)), 1.0)
    bad = ~(n > 0)
    lo, hi = np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)
    return {prefix: r, f"{prefix}_sigma": pois, f"{prefix}_sigma_binomial": binom,
            f"{prefix}_cp_lo": lo, f"{prefix}_cp_hi": hi}


def bin_index(values, edges: np.ndarray) -> np.ndarray:
    """Bin of each value for left-closed bins, the last one closed; -1 outside or NaN."""
    v = np.asarray(values, dtype=float)
    idx = np.searchsorted(edges, v, side="right") - 1
    nb = edges.size - 1
    idx = np.where(v == edges[-1], nb - 1, idx)
    return np.where(np.isfinite(v) & (idx >= 0) & (idx < nb), idx, -1)


class _Keys:
    """Shared integer codes of (icao24, day) over every input table."""

    def __init__(self, *frames: pd.DataFrame):
        self.icao = pd.Index(pd.unique(np.concatenate(
            [f["icao24"].astype(str).to_numpy() for f in frames if len(f)] or [np.array([])])))
        days = [pd.to_datetime(pd.Series(f["day"])).to_numpy() for f in frames if len(f)]
        self.day = pd.Index(pd.unique(np.concatenate(days))) if days else pd.Index([])

    def __call__(self, df: pd.DataFrame) -> np.ndarray:
        i = self.icao.get_indexer(df["icao24"].astype(str).to_numpy())
        d = self.day.get_indexer(pd.to_datetime(pd.Series(df["day"])).to_numpy())
        return i.astype(np.int64) * max(len(self.day), 1) + d


def _unique_per_bin(akey: np.ndarray, b: np.ndarray, nb: int) -> np.ndarray:
    ok = b >= 0
    pair = np.unique(akey[ok] * nb + b[ok])
    return np.bincount(pair % nb, minlength=nb)


def _values(df: pd.DataFrame, var: str) -> np.ndarray:
    col, scale = VARIABLES[var]
    if col not in df:
        return np.full(len(df), np.nan)
    return df[col].to_numpy(dtype=float) * scale


def _edges(var: str, bins: dict, proj: pd.DataFrame) -> tuple[np.ndarray, bool]:
    e = bins.get(var, DEFAULT_BINS.get(var))
    if e is None:  # categorical: one bin per camera id
        cams = np.sort(pd.unique(proj["camera"].astype(int))) if len(proj) else np.array([])
        return cams.astype(float), True
    return np.asarray(e, dtype=float), False


def _cat_index(values: np.ndarray, cats: np.ndarray) -> np.ndarray:
    idx = pd.Index(cats).get_indexer(values)
    return np.where(np.isfinite(values), idx, -1)


# --------------------------------------------------------------------------- main


def _assign_detected(proj: pd.DataFrame, recorded_row: np.ndarray, matches: pd.DataFrame,
                     tol_s: float) -> tuple[np.ndarray, int]:
    """Projection rows that are the nearest recorded record of a matched aircraft-frame."""
    hit = np.zeros(len(proj), dtype=bool)
    m = matches[matches["matched"].astype(bool)] if len(matches) else matches
    if len(m) == 0 or not recorded_row.any():
        return hit, int(len(m))

    def norm(df, tcol):
        return pd.DataFrame({
            "_t": pd.to_datetime(df[tcol], utc=True).astype("datetime64[us, UTC]"),
            "camera": df["camera"].astype(np.int64).to_numpy(),
            "day": pd.to_datetime(pd.Series(df["day"])).astype("datetime64[us]").to_numpy(),
            "icao24": df["icao24"].astype(str).to_numpy(),
        })

    right = norm(proj[recorded_row], "time")
    right["_row"] = np.flatnonzero(recorded_row)
    left = norm(m, "timestamp")
    j = pd.merge_asof(left.sort_values("_t"), right.sort_values("_t"), on="_t",
                      by=["camera", "day", "icao24"], direction="nearest",
                      tolerance=pd.Timedelta(seconds=tol_s))
    rows = j["_row"].dropna().astype(np.int64).to_numpy()
    hit[rows] = True
    return hit, int(j["_row"].isna().sum())


def _frame_values(matches: pd.DataFrame, proj: pd.DataFrame) -> pd.DataFrame:
    """Aircraft-frames with the weather columns of their nearest record (same camera)."""
    weather = [c for c in ("precipitation", "visibility", "relative_humidity_2m",
                           "temperature_2m") if c in proj]
    fr = matches.copy()
    if not weather or fr.empty:
        return fr
    left = pd.DataFrame({
        "_t": pd.to_datetime(fr["timestamp"], utc=True).astype("datetime64[us, UTC]"),
        "camera": fr["camera"].astype(np.int64).to_numpy(),
        "icao24": fr["icao24"].astype(str).to_numpy(), "_i": np.arange(len(fr)),
    })
    right = pd.DataFrame({
        "_t": pd.to_datetime(proj["time"], utc=True).astype("datetime64[us, UTC]"),
        "camera": proj["camera"].astype(np.int64).to_numpy(),
        "icao24": proj["icao24"].astype(str).to_numpy(),
        **{c: proj[c].to_numpy(dtype=float) for c in weather},
    })
    j = pd.merge_asof(left.sort_values("_t"), right.sort_values("_t"), on="_t",
                      by=["camera", "icao24"], direction="nearest").sort_values("_i")
    for c in weather:
        fr[c] = j[c].to_numpy()
    return fr


def acceptance_efficiency(states: pd.DataFrame, projections: pd.DataFrame,
                          matches: pd.DataFrame, *, bins: dict | None = None,
                          n_days: int | None = None, assign_tolerance_s: float = 5.0,
                          cameras: dict | None = None, cl: float = 0.6827) -> AcceptanceResult:
    """The paper's sets, acceptance and efficiencies, overall and binned.

    ``states``: CLEAN STATES + day; ``projections``: PROJECTIONS of all cameras and days with
    ``recorded``, ``day`` and the weather columns; ``matches``: ADSB MATCHES + camera, day.
    ``n_days`` (for ``daily``) defaults to the number of distinct days in states and
    projections. ``cameras`` ({id: CameraModel}) only fills the mosaic's ``mask_fraction``.
    """
    bins = dict(bins or {})
    keys = _Keys(states, projections, matches)
    s_key = keys(states) if len(states) else np.empty(0, dtype=np.int64)
    p_key = keys(projections) if len(projections) else np.empty(0, dtype=np.int64)

    def flag(col):
        return projections[col].fillna(False).to_numpy(dtype=bool) if len(projections) else \
            np.zeros(0, dtype=bool)

    viewable = flag("in_fov") & flag("above_treeline")
    recorded = viewable & flag("recorded")
    detected, unassigned = _assign_detected(projections, recorded, matches, assign_tolerance_s)
    in_fov = flag("in_fov")
    frames_matched = matches["matched"].to_numpy(dtype=bool) if len(matches) else np.zeros(0, bool)

    # ---- summary
    counts = {
        "in_range": np.unique(s_key).size,
        "viewable": np.unique(p_key[viewable]).size,
        "recorded": np.unique(p_key[recorded]).size,
        "detected": np.unique(p_key[detected]).size,
    }
    rows = [("acceptance", "recorded", "viewable"), ("efficiency", "detected", "recorded"),
            ("viewable_over_in_range", "viewable", "in_range"),
            ("recorded_over_in_range", "recorded", "in_range"),
            ("detected_over_in_range", "detected", "in_range")]
    k = [counts[a] for _, a, _ in rows] + [int(frames_matched.sum())]
    n = [counts[b] for _, _, b in rows] + [int(frames_matched.size)]
    r = ratio_columns("value", k, n, cl)
    summary = pd.DataFrame({
        "quantity": [q for q, _, _ in rows] + ["frame_efficiency"],
        "numerator": [a for _, a, _ in rows] + ["matched_aircraft_frames"],
        "denominator": [b for _, _, b in rows] + ["recorded_aircraft_frames"],
        "k": k, "n": n, "value": r["value"], "sigma": r["value_sigma"],
        "sigma_binomial": r["value_sigma_binomial"], "cp_lo": r["value_cp_lo"],
        "cp_hi": r["value_cp_hi"],
    })

    # ---- binned
    frames = _frame_values(matches, projections)
    tables = []
    for var in VARIABLES:
        edges, categorical = _edges(var, bins, projections)
        nb = edges.size if categorical else edges.size - 1
        if nb <= 0:
            continue

        def bidx(vals, edges=edges, categorical=categorical):
            return _cat_index(vals, edges) if categorical else bin_index(vals, edges)

        pv = bidx(_values(projections, var)) if len(projections) else np.empty(0, np.int64)
        if var in _CAMERA_LEVEL or VARIABLES[var][0] not in states:
            sel = in_fov if var in ("x_px", "y_px") else np.ones(len(pv), dtype=bool)
            n_in = _unique_per_bin(p_key[sel], pv[sel], nb)
        else:
            n_in = _unique_per_bin(s_key, bidx(_values(states, var)), nb)
        cnt = {"in_range": n_in}
        for name, m in (("viewable", viewable), ("recorded", recorded), ("detected", detected)):
            cnt[name] = _unique_per_bin(p_key[m], pv[m], nb)
        fb = bidx(_values(frames, var)) if len(frames) else np.empty(0, np.int64)
        ok = fb >= 0
        n_fr = np.bincount(fb[ok], minlength=nb)
        n_fm = np.bincount(fb[ok & frames_matched], minlength=nb)
        rb = pv[recorded]
        lo = edges if categorical else edges[:-1]
        hi = edges if categorical else edges[1:]
        t = pd.DataFrame({
            "variable": var, "bin": np.arange(nb), "lo": lo, "hi": hi,
            "center": lo if categorical else np.where(np.isfinite(hi), (lo + hi) / 2, lo),
            **cnt, "records_recorded": np.bincount(rb[rb >= 0], minlength=nb),
            "frames": n_fr, "frames_matched": n_fm,
            **ratio_columns("acceptance", cnt["recorded"], cnt["viewable"], cl),
            **ratio_columns("efficiency", cnt["detected"], cnt["recorded"], cl),
            **ratio_columns("frame_efficiency", n_fm, n_fr, cl),
        })
        tables.append(t)
    binned = pd.concat(tables, ignore_index=True)

    # ---- daily counts by distance
    if n_days is None:
        days = set(pd.to_datetime(pd.Series(states["day"])).tolist()) if len(states) else set()
        if len(projections):
            days |= set(pd.to_datetime(pd.Series(projections["day"])).tolist())
        n_days = len(days)
    dist = binned[binned["variable"] == "slant_range_km"]
    daily = pd.concat([pd.DataFrame({
        "bin": dist["bin"].to_numpy(), "lo_km": dist["lo"].to_numpy(),
        "hi_km": dist["hi"].to_numpy(), "set": s, "aircraft": dist[s].to_numpy(),
        "days": n_days,
        "per_day": dist[s].to_numpy() / n_days if n_days else np.nan,
    }) for s in SETS], ignore_index=True)

    # ---- mosaic
    mosaic = _mosaic(projections, p_key, in_fov, viewable, recorded, detected, cameras, cl)
    diagnostics = {
        "matched_frames_unassigned": unassigned,
        "matched_aircraft_raw": int(np.unique(keys(matches[frames_matched])).size)
        if frames_matched.any() else 0,
        "days": int(n_days),
    }
    return AcceptanceResult(summary, binned, daily, mosaic, diagnostics)


def _mosaic(proj, p_key, in_fov, viewable, recorded, detected, cameras, cl) -> pd.DataFrame:
    """Per camera, 80 x 64 px bins: unique aircraft whose records of each set fall in the bin."""
    bw, bh = MOSAIC_BIN_PX
    out = []
    cams = np.sort(pd.unique(proj["camera"].astype(int))) if len(proj) else []
    for cam in cams:
        c = proj["camera"].astype(int).to_numpy() == cam
        W = cameras[cam].width if cameras and cam in cameras else 640
        H = cameras[cam].height if cameras and cam in cameras else 512
        nx, ny = -(-W // bw), -(-H // bh)
        bx = bin_index(proj["x"].to_numpy(float), -0.5 + bw * np.arange(nx + 1))
        by = bin_index(proj["y"].to_numpy(float), -0.5 + bh * np.arange(ny + 1))
        cell = np.where((bx >= 0) & (by >= 0), by * nx + bx, -1)
        cnt = {s: _unique_per_bin(p_key[c & m], cell[c & m], nx * ny) for s, m in
               (("in_range", in_fov), ("viewable", viewable), ("recorded", recorded),
                ("detected", detected))}
        gx, gy = np.arange(nx * ny) % nx, np.arange(nx * ny) // nx
        mf = np.full(nx * ny, np.nan)
        if cameras and cam in cameras:
            mask = cameras[cam].mask
            for i in range(nx * ny):
                mf[i] = mask[gy[i] * bh:(gy[i] + 1) * bh, gx[i] * bw:(gx[i] + 1) * bw].mean()
        out.append(pd.DataFrame({
            "camera": cam, "bin_x": gx, "bin_y": gy, "x_lo": -0.5 + bw * gx,
            "x_hi": -0.5 + bw * (gx + 1), "y_lo": -0.5 + bh * gy, "y_hi": -0.5 + bh * (gy + 1),
            **cnt, **ratio_columns("fraction", cnt["detected"], cnt["in_range"], cl),
            "mask_fraction": mf,
        }))
    cols = ["camera", "bin_x", "bin_y", "x_lo", "x_hi", "y_lo", "y_hi", *SETS,
            *ratio_columns("fraction", [0], [1]).keys(), "mask_fraction"]
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=cols)


_RATIOS = {"acceptance": ("recorded", "viewable"), "efficiency": ("detected", "recorded"),
           "frame_efficiency": ("frames_matched", "frames")}


def combine(results: list[AcceptanceResult], cl: float = 0.6827) -> AcceptanceResult:
    """The archive's result from per-day results: counts add up, ratios are recomputed.

    Exact because the unit is an aircraft *per day*: no (icao24, day) is in two days' sets, so
    a five-month archive is computed one day at a time in a day's memory.
    """
    results = [r for r in results if r is not None]
    if not results:
        raise ValueError("combine: no results")
    summary = pd.concat([r.summary for r in results]).groupby(
        ["quantity", "numerator", "denominator"], sort=False, as_index=False)[["k", "n"]].sum()
    summary = summary.assign(**{name.removeprefix("value_"): col for name, col in
                                ratio_columns("value", summary["k"], summary["n"], cl).items()})
    counts = [*SETS, "records_recorded", "frames", "frames_matched"]
    binned = pd.concat([r.binned for r in results]).groupby(
        ["variable", "lo", "hi", "center"], sort=False, as_index=False)[counts].sum()
    binned["variable"] = pd.Categorical(binned["variable"], list(VARIABLES), ordered=True)
    binned = binned.sort_values(["variable", "lo"], kind="stable")
    binned["variable"] = binned["variable"].astype(str)
    binned.insert(1, "bin", binned.groupby("variable").cumcount())
    for name, (k, n) in _RATIOS.items():
        binned = binned.assign(**ratio_columns(name, binned[k], binned[n], cl))
    days = sum(int(r.diagnostics.get("days", 0)) for r in results)
    daily = pd.concat([r.daily for r in results]).groupby(
        ["bin", "lo_km", "hi_km", "set"], sort=False, as_index=False)["aircraft"].sum()
    daily["days"] = days
    daily["per_day"] = daily["aircraft"] / days if days else np.nan
    mosaic = pd.concat([r.mosaic for r in results])
    keys = ["camera", "bin_x", "bin_y", "x_lo", "x_hi", "y_lo", "y_hi"]
    mosaic = mosaic.groupby(keys, as_index=False).agg(
        **{s: (s, "sum") for s in SETS}, mask_fraction=("mask_fraction", "first"))
    mosaic = mosaic.assign(**ratio_columns("fraction", mosaic["detected"], mosaic["in_range"],
                                           cl))
    mosaic = mosaic[[*keys, *SETS, *ratio_columns("fraction", [0], [1]).keys(), "mask_fraction"]]
    diagnostics: dict[str, int] = {}
    for r in results:
        for k, v in r.diagnostics.items():
            diagnostics[k] = diagnostics.get(k, 0) + int(v)
    return AcceptanceResult(summary.reset_index(drop=True), binned.reset_index(drop=True),
                            daily.reset_index(drop=True), mosaic.reset_index(drop=True),
                            diagnostics)
