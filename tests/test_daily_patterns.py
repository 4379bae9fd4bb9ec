"""Who is in view when: object counts per class and local hour over a whole day, all eight
cameras (paper, "Environment Effects on Spatial Distribution of Detection Counts per Camera" and
"Performance Results": the evening approach peak, the mid-day flight school, birds at dawn and
dusk, leaves on windy days, the Moon on cameras 1 and 4 at night)."""

import dataclasses
from datetime import date

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration.geodesy import site_frame
from dalek_assets.site import load_site
from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES
from dalek_assets.synthetic.archive import flights_of_day
from dalek_assets.synthetic.presets import PRESETS
from dalek_assets.synthetic.render import aircraft_tracks
from dalek_assets.synthetic.scene import SkyScene, WeatherTable, sun_azel
from dalek_assets.synthetic.truth import object_census
from dalek_assets.synthetic.weather import simulate_weather

SITE = load_site()
SEED = 0
DAY = date(2024, 1, 25)  # full Moon: it rises in camera 4 at dusk and sets in camera 1 at dawn
PRESET = dataclasses.replace(PRESETS["month"], cameras=tuple(SITE.camera_ids))


@pytest.fixture(scope="module")
def census():
    weather = WeatherTable(simulate_weather(SITE, [DAY], SEED))
    scene = SkyScene(SITE, SEED, PRESET.scene, weather)
    aircraft = aircraft_tracks(flights_of_day(SITE, DAY, SEED), site_frame(SITE), DAY, SEED)
    c = object_census(SITE, DAY, SEED, PRESET, scene=scene, aircraft=aircraft)
    by_tid = {a.trajectory_id: a for a in aircraft}
    c["lane"] = c["trajectory_id"].map(lambda t: by_tid[t].flight.lane if t in by_tid else "")
    c["category"] = c["trajectory_id"].map(
        lambda t: AIRCRAFT_TYPES[by_tid[t].typecode].category if t in by_tid else ""
    )
    return c


def _per_hour(c: pd.DataFrame) -> pd.Series:
    """Distinct objects in view of any camera, per local hour (0-23, zeros filled in)."""
    return c.groupby("hour")["trajectory_id"].nunique().reindex(range(24), fill_value=0)


def test_counts_per_class_and_hour(census):
    table = census.groupby(["class", "hour"])["trajectory_id"].nunique().unstack(1)
    table = table.reindex(columns=range(24), fill_value=0).fillna(0).astype(int)
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(f"\nobjects in view per local hour, all 8 cameras, {DAY}:\n{table}")
        ac = census[census["class"] == "airplane"]
        lanes = ac.groupby(["lane", "hour"])["trajectory_id"].nunique().unstack(1)
        print(lanes.reindex(columns=range(24), fill_value=0).fillna(0).astype(int))
    for cls in ("airplane", "bird", "cloud", "leaf", "moon"):
        assert table.loc[cls].sum() > 0, cls


def test_evening_approach_peak_and_midday_flight_school(census):
    ac = census[census["class"] == "airplane"]
    big = _per_hour(ac[ac["category"].isin(["airliner", "regional", "widebody"])])
    light = _per_hour(ac[ac["category"] == "light"])
    approach = _per_hour(ac[ac["lane"] == "approach"])
    # Commercial jets on approach peak in the early evening (paper: captured by camera 5).
    assert approach.loc[16:19].mean() > 2 * approach.loc[8:13].mean()
    assert approach.loc[16:19].mean() > 5 * approach.loc[0:4].mean()
    assert approach.idxmax() in range(16, 21)
    assert big.loc[16:21].mean() > 3 * big.loc[0:5].mean()
    # Small propeller planes of the flight school fly at mid-day, not at night.
    assert light.loc[9:15].mean() > 3 * light.loc[[*range(0, 6), *range(20, 24)]].mean()
    school = census[census["lane"] == "school"]
    assert school["hour"].between(7, 19).all()
    # The approach lane is seen by the south-east to west cameras (paper: cameras 5 and 7).
    cams = ac[ac["lane"] == "approach"].groupby("camera")["trajectory_id"].nunique()
    assert {5, 7} <= set(cams[cams >= 0.5 * cams.max()].index)


def test_birds_at_dawn_and_dusk_few_at_night_leaves_in_daylight(census):
    t = np.arange(24) * 3600.0 + pd.Timestamp(DAY, tz=SITE.tz).timestamp() + 1800
    sun = pd.Series(sun_azel(t, SITE.latitude_deg, SITE.longitude_deg)[1], index=range(24))
    birds = _per_hour(census[census["class"].isin(["bird", "flock"])])
    twilight = sun[(sun > -4) & (sun < 8)].index
    day = sun[sun > 15].index
    night = sun[sun < -12].index
    assert birds[twilight].mean() > 1.5 * birds[day].mean() > 0
    assert birds[day].mean() > 3 * birds[night].mean()
    leaves = _per_hour(census[census["class"] == "leaf"])
    assert leaves[sun[sun < 0].index].sum() == 0 and leaves[day].sum() > 0


def test_moon_only_at_night_and_only_on_cameras_1_and_4(census):
    moon = census[census["class"] == "moon"]
    assert set(moon["camera"]) == {1, 4}  # rising in the east, setting in the west-north-west
    for t in (moon["t_first"], moon["t_last"]):
        sun_el = sun_azel(t.to_numpy(), SITE.latitude_deg, SITE.longitude_deg)[1]
        assert (sun_el < PRESET.scene.night_sun_elevation_deg).all()
    evening = moon[moon["camera"] == 4]["hour"]
    morning = moon[moon["camera"] == 1]["hour"]
    assert evening.min() >= 17 and morning.max() <= 7
