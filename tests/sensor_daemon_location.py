"""Code location of ``tests/test_sensor_daemon.py``: the project's definitions, its
``archive_sensor`` built by the same factory at test speed (a tick every 5 s, the daemon's
shortest loop; files settled after 2 s; a full scan every 3rd tick) instead of 120 s, 120 s and
15 ticks, so that a running daemon shows several ticks within a test's time."""

import dagster as dg

from dalek_assets.definitions import build_definitions
from dalek_assets.defs.sensors import build_archive_sensor

SETTLE_SECONDS = 2
INTERVAL_SECONDS = 5
FULL_SCAN_EVERY = 3



def _definitions() -> dg.Definitions:
    """(A function: a module may hold only one Definitions object.)"""
    project = build_definitions()
    return dg.Definitions(
        assets=project.assets, asset_checks=project.asset_checks, jobs=project.jobs,
        schedules=project.schedules, resources=project.resources, executor=project.executor,
        sensors=[build_archive_sensor(settle_seconds=SETTLE_SECONDS,
                                      full_scan_every=FULL_SCAN_EVERY,
                                      minimum_interval_seconds=INTERVAL_SECONDS)],
    )


defs = _definitions()
