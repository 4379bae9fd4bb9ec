"""Recording efficiency per camera per day (paper, section "The Dalek Infrared Camera Array",
figure ``fig:dalek_filecount``): recorded duration divided by the duration the sunshade schedule
expects. It may exceed 1 when recording was enabled by hand outside the schedule; the part of the
footage inside the schedule is reported too (``recorded_in_schedule_s``).

Only segments whose status is ``ok`` count as recorded: a corrupt, empty or truncated file holds
no usable footage, whatever time it was meant to cover.
"""

from __future__ import annotations

from datetime import date

import pandas as pd

from dalek_assets.ingest.schedule import expected_windows, season_of
from dalek_assets.site import SiteConfig

COLUMNS = [
    "season",
    "segments_total",
    "segments_ok",
    "segments_bad",
    "recorded_s",
    "recorded_in_schedule_s",
    "expected_s",
    "efficiency",
    "status",
    "reason",
    "source",
]


def _overlap_s(starts: pd.Series, ends: pd.Series, windows) -> float:
    total = 0.0
    for w_start, w_end in windows:
        lo = starts.clip(lower=pd.Timestamp(w_start))
        hi = ends.clip(upper=pd.Timestamp(w_end))
        total += float((hi - lo).dt.total_seconds().clip(lower=0).sum())
    return total


def recording_efficiency(
    segments: pd.DataFrame, site: SiteConfig, camera: int, day: date, source: str,
    status: tuple[str, str] = ("recorded", ""),
) -> pd.DataFrame:
    """One row: recorded / expected duration of ``camera`` on local ``day``.

    ``status``: (status, reason) of the day's footage (:func:`dalek_assets.ingest.catalog.
    day_status`), so a camera down all day reads efficiency 0 *with* the reason, not just 0.
    """
    windows = expected_windows(site, camera, day)
    expected = sum((b - a).total_seconds() for a, b in windows)
    ok = segments[segments["status"] == "ok"]
    recorded = float(ok["duration_s"].sum())
    in_schedule = _overlap_s(ok["start_utc"], ok["end_utc"], windows) if len(ok) else 0.0
    return pd.DataFrame(
        {
            "season": [season_of(day)],
            "segments_total": [len(segments)],
            "segments_ok": [len(ok)],
            "segments_bad": [len(segments) - len(ok)],
            "recorded_s": [recorded],
            "recorded_in_schedule_s": [in_schedule],
            "expected_s": [expected],
            "efficiency": [recorded / expected if expected > 0 else float("nan")],
            "status": [status[0]],
            "reason": [status[1]],
            "source": [source],
        },
        columns=COLUMNS,
    )
