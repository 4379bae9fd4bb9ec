"""Backfill policies, the detector pool, declarative automation and retries (issue 13, item 1),
on the code location's real asset graph and a real Dagster instance.

The backfill plans come from ``build_run_requests_with_backfill_policies``, the function
Dagster's asset backfill daemon (``asset_backfill.py``) and the automation sensor call to cut
a selection into runs: an internal API, used here because no public one returns the plan.
"""

import shutil
import warnings
from datetime import date, timedelta
from pathlib import Path

import dagster as dg
import pytest
from dagster._core.definitions.automation_tick_evaluation_context import (
    build_run_requests_with_backfill_policies,
)
from dagster._core.definitions.events import AssetKeyPartitionKey

from dalek_assets.definitions import build_definitions, defs
from dalek_assets.defs.automation import CHUNK, DETECTOR_POOL, FOLLOW_UPSTREAM, TRANSIENT_IO
from dalek_assets.defs.partitions import camera_day_partitions, day_partitions
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.warehouse.store import Warehouse
from tests.conftest import DAY, build_faulty_day

ROOT = Path(__file__).resolve().parents[1]
CHUNKED = ("video_segments", "recording_efficiency", "adsb_states", "adsb_rejected",
           "weather_hourly")
DETECTION_RUN = ("detections", "detection_segments", "tracks", "trajectories",
                 "adsb_projections", "adsb_matches")
FOLLOWERS = ("recording_efficiency", *DETECTION_RUN)
#: The commissioning archive: 2023-11-01 to 2024-05-31, 213 local days.
FIVE_MONTHS = [(date(2023, 11, 1) + timedelta(days=i)).isoformat() for i in range(213)]


def _graph():
    return defs.resolve_asset_graph()


def _plan(assets, partition_keys):
    """The runs Dagster would launch for ``assets`` x ``partition_keys``."""
    with dg.instance_for_test() as instance:
        return build_run_requests_with_backfill_policies(
            [AssetKeyPartitionKey(dg.AssetKey(a), k) for a in assets for k in partition_keys],
            _graph(), instance)


def _keys(request, partitions_def):
    """The partition keys one run request covers."""
    if request.partition_key:
        return [request.partition_key]
    tags = request.tags
    return [str(k) for k in partitions_def.get_partition_keys_in_range(dg.PartitionKeyRange(
        tags["dagster/asset_partition_range_start"], tags["dagster/asset_partition_range_end"]))]


def test_policies_pool_and_retries_survive_the_code_versions():
    graph = _graph()
    for name in CHUNKED:
        node = graph.get(dg.AssetKey(name))
        assert node.backfill_policy == dg.BackfillPolicy.multi_run(CHUNK), name
    for name in DETECTION_RUN:
        assert graph.get(dg.AssetKey(name)).backfill_policy is None, name
    assert graph.get(dg.AssetKey("trajectory_census")).backfill_policy == \
        dg.BackfillPolicy.single_run()
    automated = {k.to_user_string() for k in graph.get_all_asset_keys()
                 if graph.get(k).automation_condition is not None}
    assert automated == set(FOLLOWERS)
    detections = defs.get_assets_def("detections")
    assert detections.op.pool == DETECTOR_POOL
    for name in ("weather_hourly", "adsb_states"):
        assert defs.get_assets_def(name).op.retry_policy == TRANSIENT_IO
    assert defs.get_assets_def("detections").op.retry_policy is None
    # map_asset_specs replaced the code versions without dropping the rest
    assert all(detections.code_versions_by_key.values())


def test_a_five_month_backfill_is_cut_into_chunks_and_camera_days():
    keys = [f"{c}|{d}" for c in range(1, 9) for d in FIVE_MONTHS]
    cheap = _plan(("video_segments", "recording_efficiency"), keys)
    assert len(cheap) == 8 * 7  # 213 days = 6 x 31 + 27, per camera
    covered = []
    for request in cheap:
        assert {k.to_user_string() for k in request.asset_selection} == {
            "video_segments", "recording_efficiency"}
        chunk = _keys(request, camera_day_partitions)
        assert 1 <= len(chunk) <= CHUNK and len({k.split("|")[0] for k in chunk}) == 1
        covered += chunk
    assert sorted(covered) == sorted(keys)  # every camera-day once

    detection = _plan(DETECTION_RUN, keys)
    assert len(detection) == len(keys)
    assert all({k.to_user_string() for k in r.asset_selection} == set(DETECTION_RUN)
               for r in detection)
    assert sorted(r.partition_key for r in detection) == sorted(keys)

    site = _plan(("adsb_states", "adsb_rejected", "weather_hourly"), FIVE_MONTHS)
    assert len(site) == 7
    assert sorted(k for r in site for k in _keys(r, day_partitions)) == FIVE_MONTHS


def test_assets_with_different_policies_never_share_a_run():
    """A UI backfill of the whole camera-day chain: the chunked assets in one run, the
    detection chain in another, even for a single camera-day."""
    runs = _plan(("video_segments", "recording_efficiency", *DETECTION_RUN), [f"3|{DAY}"])
    selections = sorted(sorted(k.to_user_string() for k in r.asset_selection) for r in runs)
    assert selections == [sorted(DETECTION_RUN), ["recording_efficiency", "video_segments"]]


def test_a_chunk_run_writes_every_partition_once(tmp_path):
    archive, warehouse = tmp_path / "archive", tmp_path / "wh"
    days = [DAY + timedelta(days=i) for i in range(3)]
    for day in days:
        build_faulty_day(archive, 1, day)
    keys = [f"1|{d}" for d in days]
    (request,) = _plan(("video_segments", "recording_efficiency"), keys)
    local = build_definitions({"archive": ArchiveResource(root=str(archive)),
                               "warehouse": WarehouseResource(root=str(warehouse))})
    with dg.instance_for_test() as instance:
        result = dg.materialize([*local.assets, *local.asset_checks], instance=instance,
                                resources=local.resources, selection=request.asset_selection,
                                tags=request.tags)
        assert result.success
        for asset in ("video_segments", "recording_efficiency"):
            records = instance.fetch_materializations(dg.AssetKey(asset), limit=100).records
            assert sorted(r.partition_key for r in records) == keys, asset
            assert len({r.run_id for r in records}) == 1
    wh = Warehouse(warehouse)
    assert wh.query("select day, count(*) from video_segments group by 1 order by 1")[1] == [
        (d, 7) for d in days]
    assert wh.query("select count(*) from recording_efficiency")[1] == [(3,)]


def test_the_project_instance_has_the_queue_pool_and_retry_limits(tmp_path, monkeypatch):
    shutil.copy(ROOT / "dagster.yaml", tmp_path / "dagster.yaml")
    monkeypatch.chdir(tmp_path)  # its relative storage paths land here, not in the repository
    instance = dg.DagsterInstance.from_config(str(tmp_path))
    try:
        config = instance.get_concurrency_config()
        assert config.run_queue_config.max_concurrent_runs == 2
        assert config.pool_config.default_pool_limit == 1
        assert config.pool_config.pool_granularity.value == "run"
        assert instance.run_retries_enabled and instance.run_retries_max_retries == 2
        assert not instance.run_retries_retry_on_asset_or_op_failure
        assert instance.auto_materialize_use_sensors
    finally:
        instance.dispose()


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from dalek_assets.synthetic.archive import simulate_archive

    root = tmp_path_factory.mktemp("automation")
    archive, warehouse = root / "archive", root / "warehouse"
    simulate_archive(archive, "demo", seed=3, cameras=[1, 2], days=1, hours=(0,),
                     segments_per_hour=1, segment_seconds=2)
    resources = {**default_resources(), "archive": ArchiveResource(root=str(archive)),
                 "warehouse": WarehouseResource(root=str(warehouse))}
    return build_definitions(resources), date(2024, 1, 15)


def _requested(result, graph):
    return {k.to_user_string(): sorted(str(p) for p in result.get_requested_partitions(k))
            for k in graph.get_all_asset_keys() if result.get_num_requested(k)}


def test_automation_brings_a_camera_days_followers_along_once(simulated):
    local, day = simulated
    graph = local.resolve_asset_graph()

    def run(selection, **kw):
        return dg.materialize([*local.assets, *local.asset_checks], instance=instance,
                              resources=local.resources, selection=selection, **kw)

    def tick(cursor):
        return dg.evaluate_automation_conditions(defs=local, instance=instance, cursor=cursor)

    with dg.instance_for_test() as instance:
        result = tick(None)
        assert result.total_requested == 0
        assert run(["adsb_states", "adsb_rejected", "weather_hourly"],
                   partition_key=day.isoformat()).success
        result = tick(result.cursor)  # the site-day alone: its camera-days have no video yet
        assert result.total_requested == 0
        key = f"1|{day}"
        assert run(["video_segments"], partition_key=key).success
        result = tick(result.cursor)
        assert _requested(result, graph) == {a: [key] for a in FOLLOWERS}
        # executed as the sensor launches them: the chunked follower alone, the chain together
        partitions = [AssetKeyPartitionKey(dg.AssetKey(a), key) for a in FOLLOWERS]
        requests = build_run_requests_with_backfill_policies(partitions, graph, instance)
        assert sorted(len(r.asset_selection) for r in requests) == [1, len(DETECTION_RUN)]
        for request in requests:
            assert run(request.asset_selection, partition_key=request.partition_key,
                       tags=request.tags).success
        result = tick(result.cursor)
        assert result.total_requested == 0  # materialized: nothing asked twice
        # a schedule's camera-day run (the whole chain in one run) triggers nothing
        assert run(["video_segments", *FOLLOWERS], partition_key=f"2|{day}").success
        result = tick(result.cursor)
        assert result.total_requested == 0
        # re-ingesting camera 1's day brings its followers along again
        assert run(["video_segments"], partition_key=key).success
        assert _requested(tick(result.cursor), graph) == {a: [key] for a in FOLLOWERS}


def _toy(retry_policy, fail_check, raise_error, attempts):
    """An upstream with a blocking check and a follower: Dagster's behaviour under our
    condition and retry policy."""
    @dg.asset(retry_policy=retry_policy,
              check_specs=[dg.AssetCheckSpec("ranges", asset="up", blocking=True)])
    def up():
        attempts.append(1)
        if raise_error and len(attempts) == 1:
            raise OSError("connection reset by peer")  # transient: gone on the next attempt
        return dg.MaterializeResult(check_results=[
            dg.AssetCheckResult(check_name="ranges", passed=not fail_check)])

    @dg.asset(deps=[up], automation_condition=FOLLOW_UPSTREAM)
    def down():
        pass

    return [up, down]


def test_a_failed_blocking_check_is_not_retried_nor_followed():
    attempts = []
    assets = _toy(TRANSIENT_IO, fail_check=True, raise_error=False, attempts=attempts)
    with dg.instance_for_test() as instance:
        first = dg.evaluate_automation_conditions(defs=assets, instance=instance)
        result = dg.materialize(assets, instance=instance, selection=["up"],
                                raise_on_error=False)
        assert not result.success
        assert len(attempts) == 1  # deterministic: no retry, no 30 s wait
        assert instance.get_latest_materialization_event(dg.AssetKey("up")) is not None
        after = dg.evaluate_automation_conditions(defs=assets, instance=instance,
                                                  cursor=first.cursor)
        assert after.total_requested == 0  # the follower does not read a failed partition


def test_a_transient_error_is_retried():
    attempts = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = TRANSIENT_IO._replace(delay=0.01)  # the same policy without the wait
    assets = _toy(fast, fail_check=False, raise_error=True, attempts=attempts)
    with dg.instance_for_test() as instance:
        result = dg.materialize(assets, instance=instance, selection=["up"])
        assert result.success and len(attempts) == 2


def _backfill_done(dev, backfill_id):
    import time

    deadline = time.monotonic() + 1800  # a hang, not a speed requirement
    while time.monotonic() < deadline:
        status = dev.graphql(f'{{ partitionBackfillOrError(backfillId: "{backfill_id}") '
                             '{ ... on PartitionBackfill { status } } }')
        status = status["partitionBackfillOrError"]["status"]
        if status not in ("REQUESTED", "CANCELING"):
            return status
        time.sleep(2)
    raise TimeoutError(f"backfill {backfill_id} did not end")


@pytest.mark.slow
def test_a_ui_backfill_runs_a_chunk_then_one_detection_run_at_a_time(tmp_path):
    """The UI's backfill of 2 camera-days x (video_segments, recording_efficiency, detections,
    detection_segments) through `dagster dev` and the project's dagster.yaml: one chunked run,
    then one run per camera-day for detection, never two detection runs at once (the pool)."""
    from dalek_assets.devserver import dagster_dev

    project = tmp_path / "project"
    project.mkdir()
    shutil.copy(ROOT / "dagster.yaml", project / "dagster.yaml")
    archive, warehouse = tmp_path / "archive", tmp_path / "warehouse"
    for camera in (1, 2):
        build_faulty_day(archive, camera)
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(warehouse)}
    assets = ["video_segments", "recording_efficiency", "detections", "detection_segments"]
    with dagster_dev(project, env) as dev:
        # Dagster 1.13 creates a pool's limit from `default_limit` the first time its run queue
        # sees the pool, but reads the configured pools before that: the runs dequeued in that
        # very first pass are not held. Setting the limit up front (as the UI's Concurrency page
        # or `dagster instance concurrency set detector 1` do) closes that window.
        dev.graphql(f'mutation {{ setConcurrencyLimit(concurrencyKey: "{DETECTOR_POOL}", '
                    'limit: 1) }')
        backfill = dev.launch_backfill([f"1|{DAY}", f"2|{DAY}"], assets)
        assert _backfill_done(dev, backfill) == "COMPLETED_SUCCESS"
        runs = dev.graphql("{ runsOrError { ... on Runs { results { status creationTime startTime "
                           "endTime updateTime "
                           "assetSelection { path } tags { key value } } } } }")
    runs = sorted(runs["runsOrError"]["results"], key=lambda r: r["startTime"])
    assert [r["status"] for r in runs] == ["SUCCESS"] * 3
    selections = [sorted(a["path"][0] for a in r["assetSelection"]) for r in runs]
    assert selections[0] == ["recording_efficiency", "video_segments"]
    assert selections[1:] == [["detection_segments", "detections"]] * 2
    tags = [{t["key"]: t["value"] for t in r["tags"]} for r in runs]
    assert (tags[0]["dagster/asset_partition_range_start"],
            tags[0]["dagster/asset_partition_range_end"]) == (f"1|{DAY}", f"2|{DAY}")
    assert sorted(t["dagster/partition"] for t in tags[1:]) == [f"1|{DAY}", f"2|{DAY}"]
    t0 = runs[0]["creationTime"]
    assert runs[1]["endTime"] <= runs[2]["startTime"], [
        [round(r[k] - t0, 1) for k in ("creationTime", "startTime", "endTime")] for r in runs]
    wh = Warehouse(warehouse)
    assert wh.query("select camera, count(*) from video_segments group by 1 order by 1")[1] == [
        (1, 7), (2, 7)]
    assert wh.query("select count(*) from detection_segments")[1] == [(6,)]
