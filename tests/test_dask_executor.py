"""The executor chosen by configuration (issue 13, item 3): ``DALEK_EXECUTOR`` picks it; on a
real ``distributed.LocalCluster`` (two worker processes on loopback) the Dask executor keeps the
in-process plan semantics (a retry policy retries, a failed step stops its downstream steps),
and a camera-day materialized through it, with the warehouse on a local S3 server and the
instance on a local PostgreSQL, writes partitions with the same data versions as the default
in-process run. Both runs go through the code location by module name (``dagster job execute -m
dalek_assets.definitions`` and ``execute_job(ReconstructableJob)``), as the daemon runs them."""

import json
import os
import shutil
import subprocess
import sys
from datetime import date
from pathlib import Path

import dagster as dg
import pytest
import yaml
from dagster._core.definitions.reconstruct import ReconstructableRepository
from dagster._core.system_config.objects import ResolvedRunConfig

from dalek_assets import executors
from dalek_assets.defs.adsb_assets import adsb_states, weather_hourly
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.defs.schedules import CAMERA_DAY_ASSETS
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.warehouse.store import Warehouse
from dalek_assets.warehouse.tables import TABLES
from tests import pgserver
from tests.s3server import s3_server  # noqa: F401  (fixture)

pg_server = pgserver.pg_server
pg_database = pgserver.pg_database

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DAY = date(2024, 1, 15)
KEY = f"1|{DAY}"
#: What a worker's first step would do first: load the code location and build its repository.
WARM_UP = "import dalek_assets.definitions as d; d.defs.get_repository_def()"


@pytest.mark.parametrize("value, name", [(None, "in_process"), ("", "in_process"),
                                         ("in_process", "in_process"),
                                         ("multiprocess", "multiprocess"), ("Dask", "dask")])
def test_the_variable_names_the_executor(value, name):
    environ = {} if value is None else {"DALEK_EXECUTOR": value}
    executor = executors.executor_from_env(environ)
    assert executor.name == name
    if name == "in_process":
        assert executor is dg.in_process_executor


def test_an_unknown_executor_is_a_clear_error(monkeypatch):
    with pytest.raises(ValueError, match="DALEK_EXECUTOR='spark'.*in_process, multiprocess, "
                                         "dask, k8s"):
        executors.executor_from_env({"DALEK_EXECUTOR": "spark"})
    # ... and the code location does not load with it (the message names the variable)
    from dalek_assets.definitions import build_definitions

    monkeypatch.setenv("DALEK_EXECUTOR", "spark")
    with pytest.raises(ValueError, match="DALEK_EXECUTOR"):
        build_definitions()


def test_k8s_names_dagster_k8s_which_the_image_adds():
    try:
        import dagster_k8s
    except ImportError:
        with pytest.raises(ImportError, match="needs dagster-k8s"):
            executors.executor_from_env({"DALEK_EXECUTOR": "k8s"})
    else:
        assert executors.executor_from_env({"DALEK_EXECUTOR": "k8s"}) is (
            dagster_k8s.k8s_job_executor)


def _job(executor_def):
    @dg.op
    def one():
        return 1

    @dg.job(executor_def=executor_def)
    def job():
        one()

    return job


def bare_dask_job():
    """A dask job with neither a cluster in run config nor DALEK_DASK_ADDRESS."""
    return _job(executors.dask_executor_from_env({}))


def test_the_dask_cluster_comes_from_run_config_or_the_address_variable(monkeypatch):
    with_address = _job(executors.dask_executor_from_env({"DALEK_DASK_ADDRESS": "tcp://a:1"}))
    monkeypatch.setenv("DALEK_DASK_ADDRESS", "tcp://10.0.0.7:8786")  # read when the run starts
    assert ResolvedRunConfig.build(with_address, {}).execution.execution_engine_config == {
        "cluster": {"existing": {"address": "tcp://10.0.0.7:8786"}}, "retries": {"enabled": {}}}
    slurm = {"execution": {"config": {"cluster": {"slurm": {"queue": "long", "cores": 8}}}}}
    assert ResolvedRunConfig.build(with_address, slurm).execution.execution_engine_config[
        "cluster"] == {"slurm": {"queue": "long", "cores": 8}}
    # without the variable the run config must name a cluster, else the run stops at its start
    monkeypatch.delenv("DALEK_DASK_ADDRESS")
    assert "cluster" not in ResolvedRunConfig.build(
        bare_dask_job(), {}).execution.execution_engine_config
    with dg.instance_for_test() as instance:
        result = dg.execute_job(dg.reconstructable(bare_dask_job), instance)
        assert not result.success
        (failure,) = instance.all_logs(result.run_id, of_type=dg.DagsterEventType.RUN_FAILURE)
    assert "DALEK_EXECUTOR=dask needs a Dask cluster" in str(
        failure.dagster_event.event_specific_data.error)
    with pytest.raises(ValueError, match="unknown Dask cluster type"):
        executors.DaskStepExecutor("spark", {}, executors.RetryMode.ENABLED)


@pytest.mark.parametrize("name", ["existing.yaml", "slurm.yaml"])
def test_the_worked_examples_are_valid_run_config(name):
    run_config = yaml.safe_load((ROOT / "deploy" / "dask" / name).read_text())
    config = ResolvedRunConfig.build(bare_dask_job(), run_config).execution.execution_engine_config
    ((kind, cluster),) = config["cluster"].items()
    assert kind == name.removesuffix(".yaml") and cluster
    if kind == "slurm":  # one thread per Dask worker process: Dagster is not thread-safe
        assert cluster["cores"] == cluster["processes"]
        executor = executors.DaskStepExecutor(kind, cluster, executors.RetryMode.ENABLED)
        try:
            import dask_jobqueue  # noqa: F401
        except ImportError:  # not installed here: the error says what to install
            with pytest.raises(ImportError, match="needs dask-jobqueue"), executor.cluster("j"):
                pass


@pytest.mark.slow
def test_on_dask_a_failed_step_stops_its_downstream_and_a_retry_policy_retries(tmp_path):
    """The plan semantics of the in-process executor, which dagster-dask's own executor lacks
    (it submits every step up front, with retries disabled)."""
    from distributed import Client, LocalCluster

    from tests.dask_jobs import plan_semantics

    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
            result = dg.execute_job(dg.reconstructable(plan_semantics), instance, run_config={
                "ops": {"flaky": {"config": {"marker": str(tmp_path / "flaky-marker")}}},
                "execution": {"config": {"cluster": {"existing": {
                    "address": cluster.scheduler_address}}}}})
            logs = instance.all_logs(result.run_id)
    events = [e.dagster_event for e in logs if e.dagster_event and e.dagster_event.step_key]
    assert not result.success
    kinds = {(e.step_key, e.event_type_value) for e in events}
    assert {("flaky", "STEP_UP_FOR_RETRY"), ("flaky", "STEP_SUCCESS"),
            ("fails", "STEP_FAILURE")} <= kinds
    # abandoned as in process: never started, with Dagster's "Not executing" message
    assert not {kind for step, kind in kinds if step == "after_failure"}
    assert any(e.step_key == "after_failure" and "failed: ['fails']. Not executing"
               in e.user_message for e in logs)
    assert ("flaky", "STEP_RESTARTED") in kinds  # the second attempt, on a worker too
    starts = [e for e in events if e.event_type_value in ("STEP_START", "STEP_RESTARTED")]
    assert {e.pid for e in starts} <= worker_pids


def _versions(root: Path | str) -> dict[tuple[str, str], dict]:
    """(table, partition) -> the partition file's lineage footer, for every file written."""
    wh, out = Warehouse(root), {}
    for table in TABLES:
        for partition in wh.partitions(table):
            out[table, json.dumps(partition, default=str, sort_keys=True)] = wh.partition_info(
                table, partition)
    return out


def _run_config(archive: Path, warehouse: Path | str) -> dict:
    """Resources by run config: shipped with every step to the Dask workers."""
    return {"resources": {"archive": {"config": {"root": str(archive)}},
                          "warehouse": {"config": {"root": str(warehouse)}}}}


def _site_day(archive: Path, warehouse: Path | str) -> None:
    """The day's ADS-B states and weather: the site-wide inputs of the camera-day's ADS-B
    assets (the camera-day job reads them, another job makes them)."""
    resources = {**default_resources(), "archive": ArchiveResource(root=str(archive)),
                 "warehouse": WarehouseResource(root=str(warehouse))}
    with dg.instance_for_test() as scratch:
        assert dg.materialize([adsb_states, weather_hourly], partition_key=DAY.isoformat(),
                              resources=resources, instance=scratch).success


@pytest.mark.slow
def test_a_camera_day_on_dask_with_s3_and_postgres_equals_the_in_process_run(
        s3_server, pg_database, tmp_path, monkeypatch):  # noqa: F811
    """Issue 13's "Must show", on one camera-day: ``camera_day_job`` through ``DALEK_EXECUTOR=
    dask dagster job execute -m dalek_assets.definitions`` on a LocalCluster of 2 worker
    processes (the scheduler's address in run config), the warehouse on the local S3 server
    (moto), the instance on the local PostgreSQL (deploy/dagster-postgres.yaml); and the same job
    in process into a local warehouse with a SQLite instance. Every partition written has the
    same data version and rows."""
    from distributed import Client, LocalCluster

    archive = tmp_path / "archive"  # the demo preset: 1 camera, 1 hour, one 2-s segment
    simulate_archive(archive, "demo", seed=3, cameras=[1], days=1, hours=(0,),
                     segments_per_hour=1, segment_seconds=2)
    for name in ("DALEK_EXECUTOR", "DALEK_DASK_ADDRESS", "DALEK_ARCHIVE", "DALEK_WAREHOUSE"):
        monkeypatch.delenv(name, raising=False)  # resources come from the run config
    # what the workers (started below, so they inherit it) and the run need: S3 and PostgreSQL
    for name, value in {**s3_server.env, **pg_database.dagster_env()}.items():
        monkeypatch.setenv(name, value)
    home = tmp_path / "pg-home"
    home.mkdir()
    shutil.copy(ROOT / "deploy" / "dagster-postgres.yaml", home / "dagster.yaml")
    local, remote = tmp_path / "wh-in-process", s3_server.uri("warehouse")

    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        # the workers load the code location meanwhile (what each one's first step would do;
        # the test is no weaker for it, only shorter)
        warm = [client.submit(exec, WARM_UP, workers=[w], pure=False)
                for w in client.scheduler_info()["workers"]]
        _site_day(archive, local)
        _site_day(archive, remote)

        # The default, in process, through the reconstructable job (what a run worker executes).
        repo = ReconstructableRepository.for_module("dalek_assets.definitions", "defs",
                                                    working_directory=str(ROOT))
        assert repo.get_definition().get_job("camera_day_job").executor_def is (
            dg.in_process_executor)
        with dg.instance_for_test() as instance:  # SQLite
            baseline = dg.execute_job(repo.get_reconstructable_job("camera_day_job"), instance,
                                      run_config=_run_config(archive, local),
                                      tags={"dagster/partition": KEY})
            assert baseline.success

        migrate = subprocess.run([str(BIN / "dagster"), "instance", "migrate"], cwd=tmp_path,
                                 env={**os.environ, "DAGSTER_HOME": str(home)},
                                 capture_output=True, text=True, timeout=120)
        assert migrate.returncode == 0, migrate.stdout + migrate.stderr
        client.gather(warm)
        config = tmp_path / "dask-run.yaml"
        config.write_text(yaml.safe_dump({**_run_config(archive, remote), "execution": {
            "config": {"cluster": {"existing": {"address": cluster.scheduler_address}}}}}))
        proc = subprocess.run(
            [str(BIN / "dagster"), "job", "execute", "-m", "dalek_assets.definitions",
             "-j", "camera_day_job", "-c", str(config), "--tags",
             json.dumps({"dagster/partition": KEY})],
            cwd=ROOT, capture_output=True, text=True, timeout=300,
            env={**os.environ, "DAGSTER_HOME": str(home), "DALEK_EXECUTOR": "dask"})
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    with dg.DagsterInstance.from_config(str(home)) as instance:
        assert type(instance.run_storage).__name__ == "PostgresRunStorage"
        (run,) = instance.get_runs()
        assert run.status == dg.DagsterRunStatus.SUCCESS
        assert run.run_config["execution"]["config"]["cluster"]["existing"]
        starts = instance.all_logs(run.run_id, of_type=dg.DagsterEventType.STEP_START)
        step_pids = {e.dagster_event.step_key: e.dagster_event.pid for e in starts}
    # every step ran in a worker process of the cluster, and both workers took steps
    assert set(CAMERA_DAY_ASSETS) - {"detection_segments"} <= set(step_pids)
    assert set(step_pids.values()) <= worker_pids and len(set(step_pids.values())) == 2

    expected, got = _versions(local), _versions(remote)
    assert set(CAMERA_DAY_ASSETS) <= {table for table, _ in expected}
    assert got.keys() == expected.keys()
    for key, info in expected.items():
        assert info["data_version"] and got[key]["data_version"] == info["data_version"], key
        assert got[key]["rows"] == info["rows"], key
        if key[0] in CAMERA_DAY_ASSETS:  # written by the two runs
            assert (info["run_id"], got[key]["run_id"]) == (baseline.run_id, run.run_id), key
