"""The warehouse's census as the counting experiment's inputs (paper, "Likelihood Analysis").

* N^obs: the trajectories the census keeps (``trajectory_census.included``, cameras 1-7);
* N_flag: the rows of ``flagged_trajectories`` (above the census threshold);
* N_s^obs: the flagged trajectories whose label in force (``review``) is "ambiguous";
* Delta N_flag: measured, as the paper reasons it: the trajectories above the threshold lowered
  by the sinuosity's fractional uncertainty (3 -> 1.14 for the paper's), minus N_flag.

A flagged trajectory nobody has labelled yet counts as not ambiguous, so N_s^obs (and the limit)
is a lower bound until the queue is reviewed: :func:`review_progress` says how far it is.
"""

from __future__ import annotations

from datetime import date

import numpy as np
import pandas as pd

from dalek_assets.census.limits import (
    LimitInputs,
    lowered_threshold,
    sinuosity_fractional_uncertainty,
)
from dalek_assets.warehouse.store import Warehouse

__all__ = ["census_values", "flagged", "review_progress", "warehouse_inputs"]

_COLUMNS = ["camera", "day", "trajectory_id", "metric", "value"]


def census_values(wh: Warehouse) -> pd.DataFrame:
    """The included census rows of every materialized camera-month (``_COLUMNS``)."""
    frames = []
    for p in wh.partitions("trajectory_census"):
        df = wh.read_partition("trajectory_census", p)
        frames.append(df.loc[df["included"], _COLUMNS])
    if not frames:
        return pd.DataFrame(columns=_COLUMNS)
    out = pd.concat(frames, ignore_index=True)
    out["day"] = [d if isinstance(d, date) else date.fromisoformat(str(d)) for d in out["day"]]
    return out


def flagged(wh: Warehouse) -> pd.DataFrame:
    try:
        return wh.read_partition("flagged_trajectories", {})
    except FileNotFoundError:
        raise FileNotFoundError("flagged_trajectories has not been materialized: run the "
                                "census_models asset first") from None


def review_progress(wh: Warehouse, flagged_ids) -> dict[str, int]:
    """How many flagged trajectories have a label in force by a person (``reviewed``), an
    automatic ADS-B airplane label, none yet (``unlabelled``), and how many are "ambiguous"."""
    from dalek_assets.census.review import labels_in_force

    labels = labels_in_force(wh)
    ids = set(int(i) for i in flagged_ids)
    mine = labels[labels["trajectory_id"].isin(ids)] if len(labels) else labels
    if mine.empty:
        return {"flagged": len(ids), "reviewed": 0, "automatic": 0, "unlabelled": len(ids),
                "ambiguous": 0}
    reviewed, automatic = int((~mine["automatic"]).sum()), int(mine["automatic"].sum())
    return {"flagged": len(ids), "reviewed": reviewed, "automatic": automatic,
            "unlabelled": len(ids) - reviewed - automatic,
            "ambiguous": int((mine["category"] == "ambiguous").sum())}


def warehouse_inputs(wh: Warehouse, systematics=None) -> LimitInputs:
    """The counting experiment of the warehouse's census and review. ``systematics``: any
    object with ``recall, length_err, alpha_err, efficiency, efficiency_err`` (the
    ``LimitResource``); None: the paper's values."""
    values = census_values(wh)
    flags = flagged(wh)
    if flags.empty:
        raise ValueError("no flagged trajectory: the census threshold flags nothing, so there "
                         "is no counting experiment to run")
    defaults = LimitInputs(n_obs=1, n_flag=1, n_s_obs=0)
    syst = {k: getattr(systematics, k, getattr(defaults, k))
            for k in ("recall", "length_err", "alpha_err", "efficiency", "efficiency_err")}
    threshold = float(flags["threshold"].iloc[0])
    frac = sinuosity_fractional_uncertainty(syst["recall"], syst["length_err"])
    lowered = lowered_threshold(threshold, frac)
    v = values["value"].to_numpy(np.float64)
    n_flag = len(flags)
    n_lowered = int((v > lowered).sum())
    progress = review_progress(wh, flags["trajectory_id"])
    return LimitInputs(n_obs=len(values), n_flag=n_flag, n_s_obs=progress["ambiguous"],
                       threshold=threshold, n_flag_err=float(max(n_lowered - n_flag, 0)),
                       source="warehouse", **syst)
