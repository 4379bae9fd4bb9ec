"""Expected recording windows from the sunshade table (paper appendix), DST aware."""

from datetime import UTC, date, datetime, timedelta

import pytest

from dalek_assets.ingest.schedule import (
    expected_seconds,
    expected_windows,
    is_recording_expected,
    load_sunshade_schedule,
    season_of,
    sunshade_closed_windows,
)
from dalek_assets.site import load_site

SITE = load_site()
H = 3600.0


@pytest.mark.parametrize(
    ("month", "season"),
    [(5, "summer"), (7, "summer"), (11, "winter"), (1, "winter"), (2, "equinox"), (10, "equinox")],
)
def test_seasons(month, season):
    assert season_of(date(2024, month, 15)) == season


def test_expected_hours_on_an_ordinary_day():
    # recording_off rows (local time, inclusive): cam1 13-20, cam3 5-9, cam4 6-12, cam5 7-13,
    # cam6 10-19, cam7 11-20, cam8 10-19; camera 2 never stops.
    hours = {c: expected_seconds(SITE, c, date(2024, 1, 10)) / H for c in SITE.camera_ids}
    assert hours == {1: 16, 2: 24, 3: 19, 4: 17, 5: 17, 6: 14, 7: 14, 8: 14}


def test_daylight_saving_days_count_real_seconds():
    assert expected_seconds(SITE, 2, date(2024, 3, 10)) == 23 * H  # spring forward
    assert expected_seconds(SITE, 2, date(2023, 11, 5)) == 25 * H  # fall back
    assert expected_seconds(SITE, 1, date(2024, 3, 10)) == 15 * H


def test_recording_off_is_local_time_in_both_seasons():
    # Camera 1 stops 13:00-20:59 local: 18:00-02:00 UTC in winter (EST), 17:00-01:00 in summer.
    winter = expected_windows(SITE, 1, date(2024, 1, 10))
    utc = lambda *a: datetime(*a, tzinfo=UTC)  # noqa: E731
    assert winter[0] == (utc(2024, 1, 10, 5), utc(2024, 1, 10, 18))
    assert winter[1] == (utc(2024, 1, 11, 2), utc(2024, 1, 11, 5))
    summer = expected_windows(SITE, 1, date(2024, 6, 10))
    assert summer[0][1] == datetime(2024, 6, 10, 17, tzinfo=UTC)
    assert summer[1][0] == datetime(2024, 6, 11, 1, tzinfo=UTC)
    t = datetime(2024, 1, 10, 17, 59, tzinfo=UTC)
    assert is_recording_expected(SITE, 1, t)
    assert not is_recording_expected(SITE, 1, t + timedelta(minutes=1))


def test_sunshade_closures_are_in_fixed_utc_minus_4():
    # Camera 3 winter closure 7-9 (UTC-4) is 11:00-14:00 UTC, even though local time is UTC-5.
    assert sunshade_closed_windows(SITE, 3, date(2024, 1, 10)) == [
        (datetime(2024, 1, 10, 11, tzinfo=UTC), datetime(2024, 1, 10, 14, tzinfo=UTC))
    ]
    assert sunshade_closed_windows(SITE, 2, date(2024, 6, 1)) == []  # camera 2 never closes
    assert sunshade_closed_windows(SITE, 1, date(2024, 1, 10)) == []  # no winter row for cam 1
    assert sunshade_closed_windows(SITE, 8, date(2024, 6, 1))[0][0] == datetime(
        2024, 6, 1, 12, tzinfo=UTC
    )


def test_malformed_schedule_row_is_reported_with_its_line(tmp_path):
    bad = tmp_path / "schedule.csv"
    bad.write_text("camera,row,first_hour,last_hour\n1,recording_off,13,20\n3,winter_closed,x,9\n")
    with pytest.raises(ValueError, match=r"schedule.csv:3"):
        load_sunshade_schedule(bad)
