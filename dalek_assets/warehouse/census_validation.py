"""The ``keys`` and ``ranges`` problems of the census tables (see ``validation``)."""

from __future__ import annotations

from datetime import date

import numpy as np
import pandas as pd

from dalek_assets.ids import BLOCK, camera_day_id_base
from dalek_assets.warehouse.validation import _duplicates, _problem

__all__ = ["census_bands_problems", "census_density_problems", "flagged_trajectories_problems",
           "outlier_limit_problems", "trajectory_census_problems"]

DENSITY_MODELS = ("KDE (bw = Silverman)", "KDE (bw = Scott)", "KDE (bw = 0.1)", "Gaussian")


def _days(series: pd.Series) -> list[date]:
    return [d if isinstance(d, date) else date.fromisoformat(str(d)) for d in series]


def trajectory_census_problems(df: pd.DataFrame, camera: int, month: date
                               ) -> dict[str, list[str]]:
    """A trajectory once, its id inside its camera-day's block, its day inside the month; an
    included row has a reason of "" and a finite metric, an excluded one says why; a path is
    never shorter than its chord."""
    n = len(df)
    keys = _problem("trajectories listed twice", _duplicates(df["trajectory_id"]), n)
    days = _days(df["day"])
    outside = [d for d in days if (d.year, d.month) != (month.year, month.month)]
    keys += _problem("days outside the month", outside, n)
    ids = df["trajectory_id"].to_numpy(np.int64)
    by_day = {d: camera_day_id_base(camera, d) for d in set(days)}
    offset = ids - np.array([by_day[d] for d in days], dtype=np.int64)
    bad_ids = ids[(offset < 1) | (offset >= BLOCK)].tolist()
    keys += _problem("ids outside the camera-day's block", bad_ids, n)
    inc = df["included"].to_numpy(bool)
    reason = df["reason"].fillna("").astype(str).to_numpy()
    ranges = _problem("included with a reason", df.loc[inc & (reason != ""), "trajectory_id"], n)
    ranges += _problem("excluded without a reason",
                       df.loc[~inc & (reason == ""), "trajectory_id"], n)
    value = df["value"].to_numpy(np.float64)
    ranges += _problem("included without a finite metric",
                       df.loc[inc & ~np.isfinite(value), "trajectory_id"], n)
    sinuous = inc & (df["metric"].astype(str).to_numpy() == "sinuosity")
    ranges += _problem("sinuosity below 1", df.loc[sinuous & (value < 1 - 1e-9),
                                                   "trajectory_id"], n)
    ranges += _problem("more sky points than points",
                       df.loc[df["sky_points"] > df["points"], "trajectory_id"], n)
    for path, chord in (("raw_path_length_px", "raw_start_end_px"),
                        ("path_length_px", "start_end_px")):
        p, c = df[path].to_numpy(np.float64), df[chord].to_numpy(np.float64)
        with np.errstate(invalid="ignore"):
            short = inc & (p < c * (1 - 1e-9) - 1e-9)
        ranges += _problem(f"{path} shorter than {chord}", df.loc[short, "trajectory_id"], n)
    return {"keys": keys, "ranges": ranges}


def census_density_problems(df: pd.DataFrame) -> dict[str, list[str]]:
    """The four models once each, one best (the highest held-out log-likelihood), finite
    log-likelihoods, positive KDE bandwidths, a non-empty test split."""
    n = len(df)
    missing = [m for m in DENSITY_MODELS if m not in set(df["model"])]
    keys = _problem("models missing", missing, len(DENSITY_MODELS))
    keys += _problem("models listed twice", _duplicates(df["model"]), n)
    ll = df["log_likelihood"].to_numpy(np.float64)
    ranges = _problem("non-finite log-likelihoods", df.loc[~np.isfinite(ll), "model"], n)
    kde = df["model"].astype(str).str.startswith("KDE")
    ranges += _problem("KDE bandwidths not positive",
                       df.loc[kde & ~(df["bandwidth"] > 0), "model"], n)
    if df["best"].sum() != 1 or (np.isfinite(ll).any() and
                                 not df.loc[df["best"], "log_likelihood"].eq(np.nanmax(ll)).all()):
        ranges.append("exactly one model must be best, the one with the highest log-likelihood")
    ranges += _problem("empty test split", df.loc[df["n_test"] < 1, "model"], n)
    return {"keys": keys, "ranges": ranges}


def census_bands_problems(df: pd.DataFrame) -> dict[str, list[str]]:
    """Three bands, non-negative counts, fractions that sum to 1 (when any trajectory)."""
    keys = [] if len(df) == 3 else [f"{len(df)} bands (expected 3)"]
    ranges = _problem("negative counts", df.loc[df["trajectories"] < 0, "band"], len(df))
    total = df["trajectories"].sum()
    if total and abs(df["fraction"].sum() - 1.0) > 1e-9:
        ranges.append(f"fractions sum to {df['fraction'].sum():.6f}, not 1")
    return {"keys": keys, "ranges": ranges}


def flagged_trajectories_problems(df: pd.DataFrame, threshold: float) -> dict[str, list[str]]:
    """A trajectory once; every flagged value above the threshold the run used."""
    n = len(df)
    keys = _problem("trajectories flagged twice", _duplicates(df["trajectory_id"]), n)
    ranges = _problem("values not above the threshold",
                      df.loc[~(df["value"] > threshold), "trajectory_id"], n)
    ranges += _problem("rows with another threshold",
                       df.loc[(df["threshold"] - threshold).abs() > 1e-12, "trajectory_id"], n)
    return {"keys": keys, "ranges": ranges}


def outlier_limit_problems(df: pd.DataFrame) -> dict[str, list[str]]:
    """Every quantity once, finite, with a non-negative (or NaN: none) uncertainty."""
    n = len(df)
    keys = _problem("quantities listed twice", _duplicates(df["name"]), n)
    v, u = df["value"].to_numpy(np.float64), df["uncertainty"].to_numpy(np.float64)
    ranges = _problem("non-finite values", df.loc[~np.isfinite(v), "name"], n)
    with np.errstate(invalid="ignore"):
        ranges += _problem("negative uncertainties", df.loc[u < 0, "name"], n)
    return {"keys": keys, "ranges": ranges}
