"""The Dagster code location of dalek-assets (``dagster dev`` in the repository root loads it).

:func:`build_definitions` derives every asset's code version from its code and configuration
(:mod:`dalek_assets.defs.versions`), so the UI marks partitions built by other code, another
detector model or other SORT parameters as stale. Runs execute in one process
(``in_process_executor``) by default; ``DALEK_EXECUTOR`` chooses another, Dask included
(:mod:`dalek_assets.executors`): a camera-day's steps run one after the other anyway, and a
process per step cost more than the step on a small camera-day; parallelism comes from the run
queue (several camera-day runs at once, ``dagster.yaml``).
"""

from __future__ import annotations

from collections.abc import Mapping

import dagster as dg

from dalek_assets.defs.adsb_assets import (
    FILE_CHECKS,
    acceptance_efficiency,
    adsb_matches,
    adsb_projections,
    adsb_states,
    weather_hourly,
)
from dalek_assets.defs.adsb_live import ADSB_LIVE_JOBS, ADSB_LIVE_SCHEDULES, adsb_live_resources
from dalek_assets.defs.calibration_assets import extrinsic_refit
from dalek_assets.defs.census_assets import (
    CENSUS_CHECKS,
    census_models,
    outlier_limit,
    review,
    trajectory_census,
)
from dalek_assets.defs.checks import freshness_checks
from dalek_assets.defs.detection_assets import detections
from dalek_assets.defs.ingest_assets import recording_efficiency, video_segments
from dalek_assets.defs.resources import default_resources
from dalek_assets.defs.schedules import (
    camera_day_job,
    census_job,
    census_month_job,
    daily_camera_day_schedule,
    daily_census_models_schedule,
    daily_census_schedule,
    daily_site_day_schedule,
    site_day_job,
    weekly_refit_job,
    weekly_refit_schedule,
)
from dalek_assets.defs.sensors import archive_sensor
from dalek_assets.defs.tracking_assets import tracks, trajectories
from dalek_assets.defs.versions import asset_code_versions
from dalek_assets.executors import executor_from_env

ASSETS = (video_segments, recording_efficiency, detections, tracks, trajectories,
          adsb_states, weather_hourly, adsb_projections, adsb_matches, acceptance_efficiency,
          extrinsic_refit, trajectory_census, census_models, outlier_limit)


def versioned_assets(resources: Mapping[str, object]) -> list[dg.AssetsDefinition]:
    """The assets with code versions derived for ``resources``."""
    versions = asset_code_versions(resources)
    return dg.map_asset_specs(
        lambda spec: spec.replace_attributes(code_version=versions[spec.key.to_user_string()]),
        list(ASSETS),
    )


def build_definitions(resources: Mapping[str, object] | None = None) -> dg.Definitions:
    """The code location, with the default resources updated by ``resources``."""
    resources = {**default_resources(), **adsb_live_resources(), **(resources or {})}
    return dg.Definitions(
        assets=[*versioned_assets(resources), review],
        asset_checks=[*freshness_checks(), *FILE_CHECKS, *CENSUS_CHECKS],
        jobs=[site_day_job, camera_day_job, weekly_refit_job, census_month_job, census_job,
              *ADSB_LIVE_JOBS],
        schedules=[daily_site_day_schedule, daily_camera_day_schedule, weekly_refit_schedule,
                   daily_census_schedule, daily_census_models_schedule, *ADSB_LIVE_SCHEDULES],
        sensors=[archive_sensor],
        resources=resources,
        executor=executor_from_env(),
    )


defs = build_definitions()
