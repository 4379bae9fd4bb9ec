"""Schedules: every morning (site time) yesterday's site-day and camera-day partitions; every
Monday the weekly extrinsic refit of the week that just ended."""


from datetime import timedelta

import dagster as dg

from dalek_assets.defs.partitions import camera_day_key, camera_partitions, camera_week_key
from dalek_assets.site import load_site

CAMERA_DAY_ASSETS = ("video_segments", "recording_efficiency", "detections",
                     "detection_segments", "tracks", "trajectories", "adsb_projections",
                     "adsb_matches")
SITE_DAY_ASSETS = ("adsb_states", "adsb_rejected", "weather_hourly")

camera_day_job = dg.define_asset_job(
    "camera_day_job",
    selection=dg.AssetSelection.assets(*CAMERA_DAY_ASSETS),
    description="Every camera-day asset of one camera and one local day, in one process.",
    executor_def=dg.in_process_executor,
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
    executor_def=dg.in_process_executor,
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
    executor_def=dg.in_process_executor,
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
