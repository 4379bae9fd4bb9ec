"""Partitions of the asset graph: camera (static 1-8) x local day (site timezone)."""

from __future__ import annotations

import warnings
from datetime import date

import dagster as dg

from dalek_assets.site import load_site

ARCHIVE_START = "2023-11-01"

_site = load_site()

camera_partitions = dg.StaticPartitionsDefinition([str(c) for c in _site.camera_ids])
day_partitions = dg.DailyPartitionsDefinition(start_date=ARCHIVE_START, timezone=_site.timezone)
camera_day_partitions = dg.MultiPartitionsDefinition(
    {"camera": camera_partitions, "day": day_partitions}
)


def camera_day_key(camera: int | str, day: date | str) -> dg.MultiPartitionKey:
    """The Dagster key of a camera-day partition, printed as ``"<camera>|<YYYY-MM-DD>"``."""
    day_str = day.isoformat() if isinstance(day, date) else str(day)
    return dg.MultiPartitionKey({"camera": str(int(camera)), "day": day_str})


def _split(key: str | dg.MultiPartitionKey, time_dim: str) -> tuple[int, date]:
    """(camera, date) of a camera x ``time_dim`` key, a MultiPartitionKey or its string."""
    if isinstance(key, dg.MultiPartitionKey):
        dims = key.keys_by_dimension
    else:
        camera, when = str(key).split("|")
        dims = {"camera": camera, time_dim: when}
    return int(dims["camera"]), date.fromisoformat(dims[time_dim])


def split_camera_day(key: str | dg.MultiPartitionKey) -> tuple[int, date]:
    """``"3|2024-01-05"`` -> (3, date(2024, 1, 5))."""
    return _split(key, "day")


#: Weeks of the weekly extrinsic refit: Monday to Sunday in the site's timezone (ISO weeks);
#: the first one starts on the Monday before the archive's first day.
WEEK_START = "2023-10-30"
week_partitions = dg.WeeklyPartitionsDefinition(start_date=WEEK_START, day_offset=1,
                                                timezone=_site.timezone)
camera_week_partitions = dg.MultiPartitionsDefinition(
    {"camera": camera_partitions, "week": week_partitions}
)


def camera_week_key(camera: int | str, week: date | str) -> dg.MultiPartitionKey:
    """The Dagster key of a camera-week partition, ``"<camera>|<Monday>"``."""
    day = week if isinstance(week, date) else date.fromisoformat(str(week))
    if day.weekday() != 0:
        raise ValueError(f"a week is named by its Monday, not {day} ({day:%A})")
    return dg.MultiPartitionKey({"camera": str(int(camera)), "week": day.isoformat()})


def split_camera_week(key: str | dg.MultiPartitionKey) -> tuple[int, date]:
    """``"3|2024-01-08"`` -> (3, date(2024, 1, 8)), the camera and the week's Monday."""
    return _split(key, "week")


#: The census (paper, "Toy Outlier Search") covers the hemispherical cameras only (the zenith
#: camera is excluded, as in the paper), a local calendar month per partition: see
#: ``census_assets`` for why a month.
census_camera_partitions = dg.StaticPartitionsDefinition(
    [str(c.id) for c in _site.cameras if c.elevation_deg < 90.0])
#: ``end_offset=1``: the month in progress is a partition too (the daily census re-runs it as
#: its days arrive), not only the months that have ended.
month_partitions = dg.MonthlyPartitionsDefinition(start_date=ARCHIVE_START,
                                                  timezone=_site.timezone, end_offset=1)
camera_month_partitions = dg.MultiPartitionsDefinition(
    {"camera": census_camera_partitions, "month": month_partitions}
)


def camera_month_key(camera: int | str, month: date | str) -> dg.MultiPartitionKey:
    """The Dagster key of a camera-month partition, ``"<camera>|<YYYY-MM-01>"``."""
    day = month if isinstance(month, date) else date.fromisoformat(str(month))
    return dg.MultiPartitionKey({"camera": str(int(camera)), "month": day.replace(day=1)
                                 .isoformat()})


def split_camera_month(key: str | dg.MultiPartitionKey) -> tuple[int, date]:
    """``"3|2024-01-01"`` -> (3, date(2024, 1, 1)), the camera and the month's first day."""
    return _split(key, "month")


def days_of(time_dim: str) -> dg.MultiPartitionMapping:
    """Camera x ``time_dim`` (week, month) -> the same camera's local days inside it. The days
    before the archive's first one (the first week starts on the Monday before it) do not exist
    and are allowed. The mapping is Dagster "beta": its warning at every import is noise."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dg.BetaWarning)
        return dg.MultiPartitionMapping({
            "camera": dg.DimensionPartitionMapping("camera", dg.IdentityPartitionMapping()),
            "day": dg.DimensionPartitionMapping(
                time_dim,
                dg.TimeWindowPartitionMapping(allow_nonexistent_upstream_partitions=True)),
        })
