"""Recording schedule of each camera from the sunshade table (paper, Appendix table
``fig:dalek_schedule`` and section "The Dalek Infrared Camera Array").

Two clocks are involved, as in the paper: the ``recording_off`` hours (no recording at all) are
given in *local* time (UTC-5 in winter, UTC-4 in summer), while the season's sunshade closures
are given in fixed UTC-4. Hours are inclusive: ``13,20`` means 13:00 to 20:59:59. Seasons are
summer (May-July), winter (November-January) and equinox (the other months). Camera 2 never
closes; a camera without a row for a season stays open that season.

All windows are returned as UTC-aware ``[start, end)`` pairs, so expected durations are in real
seconds and a daylight-saving day (23 h or 25 h) is counted as it was lived.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from datetime import UTC, date, datetime, time, timedelta, timezone
from functools import lru_cache
from pathlib import Path
from zoneinfo import ZoneInfo

from dalek_assets.site import SiteConfig

SEASONS = ("summer", "winter", "equinox")
SUNSHADE_CLOCK = timezone(timedelta(hours=-4), "UTC-4")

Window = tuple[datetime, datetime]


def season_of(day: date) -> str:
    """Season of the sunshade schedule: summer May-Jul, winter Nov-Jan, equinox otherwise."""
    if day.month in (5, 6, 7):
        return "summer"
    if day.month in (11, 12, 1):
        return "winter"
    return "equinox"


@dataclass(frozen=True)
class HourRange:
    """Inclusive range of whole hours, e.g. 13-20 is 13:00:00 to 20:59:59."""

    first_hour: int
    last_hour: int


@dataclass(frozen=True)
class SunshadeSchedule:
    """Parsed sunshade table: per camera, the closed hours per season and the off hours."""

    closed: dict[tuple[int, str], HourRange]
    recording_off: dict[int, HourRange]


@lru_cache(maxsize=4)
def load_sunshade_schedule(path: Path) -> SunshadeSchedule:
    """Read ``camera,row,first_hour,last_hour`` rows; a malformed row raises with its line."""
    closed: dict[tuple[int, str], HourRange] = {}
    off: dict[int, HourRange] = {}
    with open(path, newline="") as fh:
        for lineno, row in enumerate(csv.DictReader(fh), start=2):
            try:
                cam = int(row["camera"])
                rng = HourRange(int(row["first_hour"]), int(row["last_hour"]))
                kind = row["row"].strip()
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"{path}:{lineno}: malformed sunshade row {row!r}") from exc
            if not (0 <= rng.first_hour <= rng.last_hour <= 23):
                raise ValueError(f"{path}:{lineno}: hours must satisfy 0 <= first <= last <= 23")
            if kind == "recording_off":
                off[cam] = rng
            elif kind.endswith("_closed") and kind.removesuffix("_closed") in SEASONS:
                closed[(cam, kind.removesuffix("_closed"))] = rng
            else:
                raise ValueError(f"{path}:{lineno}: unknown row kind {kind!r}")
    return SunshadeSchedule(closed=closed, recording_off=off)


def local_day_bounds(day: date, tz: ZoneInfo) -> Window:
    """UTC bounds of a local calendar day (23 h, 24 h or 25 h long)."""
    start = datetime.combine(day, time(0), tzinfo=tz).astimezone(UTC)
    end = datetime.combine(day + timedelta(days=1), time(0), tzinfo=tz).astimezone(UTC)
    return start, end


def _hours_window(day: date, rng: HourRange, tz) -> Window:
    """``[first_hour:00, (last_hour + 1):00)`` of ``day`` on the clock ``tz``, in UTC."""
    start = datetime.combine(day, time(rng.first_hour), tzinfo=tz)
    if rng.last_hour == 23:
        end = datetime.combine(day + timedelta(days=1), time(0), tzinfo=tz)
    else:
        end = datetime.combine(day, time(rng.last_hour + 1), tzinfo=tz)
    return start.astimezone(UTC), end.astimezone(UTC)


def intersect_windows(window: Window, windows: list[Window] | tuple[Window, ...]) -> list[Window]:
    """The parts of ``window`` inside any of ``windows`` (assumed disjoint)."""
    out = []
    for s, e in windows:
        lo, hi = max(window[0], s), min(window[1], e)
        if hi > lo:
            out.append((lo, hi))
    return out


def subtract_windows(windows, holes) -> list[Window]:
    """``windows`` minus every hole in ``holes``."""
    out = list(windows)
    for hs, he in holes:
        nxt = []
        for s, e in out:
            if he <= s or hs >= e:
                nxt.append((s, e))
                continue
            if hs > s:
                nxt.append((s, hs))
            if he < e:
                nxt.append((he, e))
        out = nxt
    return out


def expected_windows(site: SiteConfig, camera_id: int, day: date) -> list[Window]:
    """Expected recording windows of a camera on a local day: the day minus ``recording_off``."""
    schedule = load_sunshade_schedule(site.sunshade_schedule_path)
    day_window = local_day_bounds(day, site.tz)
    off = schedule.recording_off.get(int(camera_id))
    if off is None:
        return [day_window]
    return subtract_windows([day_window], [_hours_window(day, off, site.tz)])


def expected_seconds(site: SiteConfig, camera_id: int, day: date) -> float:
    """Expected recording duration (s) of a camera on a local day, from the schedule."""
    return sum((b - a).total_seconds() for a, b in expected_windows(site, camera_id, day))


def sunshade_closed_windows(site: SiteConfig, camera_id: int, day: date) -> list[Window]:
    """Sunshade-closed windows (UTC) on a local day; hours of the table are in fixed UTC-4.

    In winter these need not coincide with ``recording_off`` (local time): the paper notes
    recordings of blank frames while the shade is closed.
    """
    schedule = load_sunshade_schedule(site.sunshade_schedule_path)
    rng = schedule.closed.get((int(camera_id), season_of(day)))
    if rng is None:
        return []
    day_window = local_day_bounds(day, site.tz)
    closed = _hours_window(day, rng, SUNSHADE_CLOCK)
    start, end = max(day_window[0], closed[0]), min(day_window[1], closed[1])
    return [(start, end)] if end > start else []


def is_recording_expected(site: SiteConfig, camera_id: int, t: datetime) -> bool:
    """True when the schedule expects camera ``camera_id`` to be recording at instant ``t``."""
    local_day = t.astimezone(site.tz).date()
    return any(a <= t < b for a, b in expected_windows(site, camera_id, local_day))
