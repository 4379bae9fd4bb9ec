"""The Dagster code location of dalek-assets (``dagster dev`` in the repository root loads it)."""

import dagster as dg

from dalek_assets.defs.detection_assets import DetectorResource, detections
from dalek_assets.defs.ingest_assets import recording_efficiency, video_segments
from dalek_assets.defs.resources import default_resources
from dalek_assets.defs.schedules import camera_day_job, daily_camera_day_schedule
from dalek_assets.defs.tracking_assets import TrackerResource, tracks, trajectories

defs = dg.Definitions(
    assets=[video_segments, recording_efficiency, detections, tracks, trajectories],
    jobs=[camera_day_job],
    schedules=[daily_camera_day_schedule],
    resources={**default_resources(), "detector": DetectorResource(),
               "tracker": TrackerResource()},
)
