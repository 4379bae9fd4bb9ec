"""The code location loads, partitions are camera x local day, the daily schedule asks for
yesterday's camera-days."""

from datetime import datetime
from zoneinfo import ZoneInfo

import dagster as dg

from dalek_assets.definitions import defs
from dalek_assets.defs.partitions import camera_day_partitions, split_camera_day


def test_definitions_load_with_the_ingest_graph():
    repo = defs.get_repository_def()
    keys = {k.to_user_string() for k in repo.asset_graph.get_all_asset_keys()}
    assert {"video_segments", "recording_efficiency", "detections", "detection_segments",
            "tracks", "trajectories"} <= keys
    graph = repo.asset_graph
    upstream = graph.get(dg.AssetKey("recording_efficiency")).parent_keys
    assert dg.AssetKey("video_segments") in upstream
    assert dg.AssetKey("detections") in graph.get(dg.AssetKey("tracks")).parent_keys
    assert dg.AssetKey("tracks") in graph.get(dg.AssetKey("trajectories")).parent_keys


def test_partitions_are_camera_by_local_day():
    dims = {d.name: d.partitions_def for d in camera_day_partitions.partitions_defs}
    assert dims["camera"].get_partition_keys() == [str(c) for c in range(1, 9)]
    day = dims["day"]
    assert day.timezone == "America/New_York"
    assert day.get_first_partition_key() == "2023-11-01"
    assert split_camera_day("3|2024-01-05")[0] == 3


def test_daily_schedule_requests_yesterday_for_every_camera():
    repo = defs.get_repository_def()
    schedule = repo.get_schedule_def("daily_camera_day_schedule")
    assert schedule.execution_timezone == "America/New_York"
    when = datetime(2024, 3, 11, 7, 0, tzinfo=ZoneInfo("America/New_York"))
    with dg.instance_for_test() as instance:
        ctx = dg.build_schedule_context(
            instance=instance, scheduled_execution_time=when, repository_def=repo
        )
        requests = list(schedule.evaluate_tick(ctx).run_requests)
    assert sorted(r.partition_key for r in requests) == [f"{c}|2024-03-10" for c in range(1, 9)]
    assert len({r.run_key for r in requests}) == 8


def test_site_day_schedule_requests_yesterday_and_the_adsb_graph_maps_days():
    repo = defs.get_repository_def()
    schedule = repo.get_schedule_def("daily_site_day_schedule")
    when = datetime(2024, 3, 11, 6, 30, tzinfo=ZoneInfo("America/New_York"))
    with dg.instance_for_test() as instance:
        ctx = dg.build_schedule_context(
            instance=instance, scheduled_execution_time=when, repository_def=repo
        )
        requests = list(schedule.evaluate_tick(ctx).run_requests)
    assert [r.partition_key for r in requests] == ["2024-03-10"]
    graph = repo.asset_graph
    parents = graph.get(dg.AssetKey("adsb_projections")).parent_keys
    assert {dg.AssetKey("adsb_states"), dg.AssetKey("weather_hourly"),
            dg.AssetKey("detection_segments")} <= parents
    # camera-day "5|2024-03-10" reads the site-wide day "2024-03-10"
    mapping = graph.get_partition_mapping(dg.AssetKey("adsb_projections"),
                                          dg.AssetKey("adsb_states"))
    upstream = mapping.get_upstream_mapped_partitions_result_for_partitions(
        camera_day_partitions.subset_with_partition_keys(["5|2024-03-10"]),
        camera_day_partitions, graph.get(dg.AssetKey("adsb_states")).partitions_def)
    assert list(upstream.partitions_subset.get_partition_keys()) == ["2024-03-10"]
    assert graph.get(dg.AssetKey("acceptance_efficiency")).partitions_def is None


def test_weekly_refit_schedule_and_the_week_reads_its_seven_camera_days():
    from dalek_assets.defs.partitions import camera_week_partitions

    repo = defs.get_repository_def()
    schedule = repo.get_schedule_def("weekly_refit_schedule")
    when = datetime(2024, 1, 15, 9, 0, tzinfo=ZoneInfo("America/New_York"))  # a Monday
    with dg.instance_for_test() as instance:
        ctx = dg.build_schedule_context(
            instance=instance, scheduled_execution_time=when, repository_def=repo
        )
        requests = list(schedule.evaluate_tick(ctx).run_requests)
    assert sorted(r.partition_key for r in requests) == [f"{c}|2024-01-08" for c in range(1, 9)]
    graph = repo.asset_graph
    mapping = graph.get_partition_mapping(dg.AssetKey("extrinsic_refit"),
                                          dg.AssetKey("detections"))
    upstream = mapping.get_upstream_mapped_partitions_result_for_partitions(
        camera_week_partitions.subset_with_partition_keys(["3|2024-01-08"]),
        camera_week_partitions, camera_day_partitions)
    assert sorted(upstream.partitions_subset.get_partition_keys()) == [
        f"3|2024-01-{d:02d}" for d in range(8, 15)]
    checks = {k.name for k in graph.get(dg.AssetKey("extrinsic_refit")).check_keys}
    assert "orientation_alarm" in checks


def test_daily_census_schedules_rerun_the_month_of_yesterday():
    repo = defs.get_repository_def()
    month = repo.get_schedule_def("daily_census_schedule")
    models = repo.get_schedule_def("daily_census_models_schedule")
    tz = ZoneInfo("America/New_York")
    with dg.instance_for_test() as instance:
        def requests(schedule, when):
            ctx = dg.build_schedule_context(instance=instance, scheduled_execution_time=when,
                                            repository_def=repo)
            return list(schedule.evaluate_tick(ctx).run_requests)

        first = requests(month, datetime(2024, 3, 1, 10, 0, tzinfo=tz))  # yesterday: Feb 29
        second = requests(month, datetime(2024, 3, 2, 10, 0, tzinfo=tz))  # yesterday: Mar 1
        archive = requests(models, datetime(2024, 3, 2, 11, 0, tzinfo=tz))
    assert sorted(r.partition_key for r in first) == [f"{c}|2024-02-01" for c in range(1, 8)]
    assert sorted(r.partition_key for r in second) == [f"{c}|2024-03-01" for c in range(1, 8)]
    assert len({r.run_key for r in first + second}) == 14  # a new run every day
    assert len(archive) == 1 and archive[0].partition_key is None
    graph = repo.asset_graph
    assert graph.get(dg.AssetKey("outlier_limit")).partitions_def is None
    assert dg.AssetKey("review") in graph.get(dg.AssetKey("outlier_limit")).parent_keys
