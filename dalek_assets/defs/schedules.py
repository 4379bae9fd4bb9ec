"""Schedules: every morning (site time) yesterday's site-day and camera-day partitions, then the
census of yesterday's month and the archive-wide census models and limit; every Monday the
weekly extrinsic refit of the week that just ended."""


from datetime import timedelta

import dagster as dg

from dalek_assets.defs.partitions import (
    camera_day_key,
    camera_month_key,
    camera_partitions,
    camera_week_key,
    census_camera_partitions,
)
from dalek_assets.site import load_site

CAMERA_DAY_ASSETS = ("video_segments", "recording_efficiency", "detections",
                     "detection_segments", "tracks", "trajectories", "adsb_projections",
                     "adsb_matches")
SITE_DAY_ASSETS = ("adsb_states", "adsb_rejected", "weather_hourly")

camera_day_job = dg.define_asset_job(
    "camera_day_job",
    selection=dg.AssetSelection.assets(*CAMERA_DAY_ASSETS),
    description="Every camera-day asset of one camera and one local day, in one run.",
)


def _local_date(context: dg.ScheduleEvaluationContext):
    """The tick's date in the site's timezone."""
    return context.scheduled_execution_time.astimezone(load_site().tz).date()


def _per_camera(key_of, when):
    """One run per camera of the partition ``key_of(camera, when)``, keyed by it."""
    for camera in camera_partitions.get_partition_keys():
        key = key_of(camera, when)
        yield dg.RunRequest(run_key=str(key), partition_key=key)


site_day_job = dg.define_asset_job(
    "site_day_job",
    selection=dg.AssetSelection.assets(*SITE_DAY_ASSETS),
    description="The site-wide assets of one local day: ADS-B state vectors and weather.",
)


@dg.schedule(
    job=site_day_job,
    cron_schedule="30 6 * * *",
    execution_timezone=load_site().timezone,
    description="06:30 site time: the local day that just ended (its ADS-B and weather), before "
                "the camera-days that read them.",
)
def daily_site_day_schedule(context: dg.ScheduleEvaluationContext):
    yesterday = _local_date(context) - timedelta(days=1)
    return dg.RunRequest(run_key=yesterday.isoformat(), partition_key=yesterday.isoformat())


@dg.schedule(
    job=camera_day_job,
    cron_schedule="0 7 * * *",
    execution_timezone=load_site().timezone,
    description="07:00 site time: one run per camera for the local day that just ended.",
)
def daily_camera_day_schedule(context: dg.ScheduleEvaluationContext):
    yesterday = _local_date(context) - timedelta(days=1)
    yield from _per_camera(camera_day_key, yesterday)


weekly_refit_job = dg.define_asset_job(
    "weekly_refit_job",
    selection=dg.AssetSelection.assets("extrinsic_refit", "extrinsic_refit_pairs"),
    description="The extrinsic refit of one camera and one week (Monday to Sunday, local).",
)


@dg.schedule(
    job=weekly_refit_job,
    cron_schedule="0 9 * * 1",
    execution_timezone=load_site().timezone,
    description="Monday 09:00 site time (after the daily runs of Sunday): one run per camera for "
                "the week that just ended.",
)
def weekly_refit_schedule(context: dg.ScheduleEvaluationContext):
    today = _local_date(context)
    yield from _per_camera(camera_week_key, today - timedelta(days=today.weekday() + 7))


census_month_job = dg.define_asset_job(
    "census_month_job",
    selection=dg.AssetSelection.assets("trajectory_census"),
    description="The census of one hemispherical camera and one local month.",
)
CENSUS_ASSETS = ("census_density", "census_bands", "flagged_trajectories", "outlier_limit")
census_job = dg.define_asset_job(
    "census_job",
    selection=dg.AssetSelection.assets(*CENSUS_ASSETS),
    description="The archive-wide census: density models, threshold and flagged trajectories, "
                "and the outlier limit.",
)


@dg.schedule(
    job=census_month_job,
    cron_schedule="0 10 * * *",
    execution_timezone=load_site().timezone,
    description="10:00 site time (after the camera-days): the census of the month holding the "
                "local day that just ended, one run per hemispherical camera.",
)
def daily_census_schedule(context: dg.ScheduleEvaluationContext):
    yesterday = _local_date(context) - timedelta(days=1)
    for camera in census_camera_partitions.get_partition_keys():
        key = camera_month_key(camera, yesterday)
        # the month is re-run every day: the run key names the day that was added
        yield dg.RunRequest(run_key=f"{key}@{yesterday}", partition_key=key)


@dg.schedule(
    job=census_job,
    cron_schedule="0 11 * * *",
    execution_timezone=load_site().timezone,
    description="11:00 site time (after the month's census): the density models, the flagged "
                "trajectories and the outlier limit over the whole archive.",
)
def daily_census_models_schedule(context: dg.ScheduleEvaluationContext):
    yesterday = _local_date(context) - timedelta(days=1)
    return dg.RunRequest(run_key=yesterday.isoformat())
