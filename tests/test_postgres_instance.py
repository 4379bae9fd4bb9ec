"""The Dagster instance on PostgreSQL (issue 13, item 4): ``deploy/dagster-postgres.yaml``
loaded as a real instance against a real PostgreSQL server (tests/pgserver.py), the project's
ingest assets materialized through it, and what they recorded read back from the database."""

import contextlib
import os
import shutil
import subprocess
import sys
from datetime import date
from pathlib import Path

import dagster as dg
import pytest
from dagster._core.instance.config import dagster_instance_config
from dagster_postgres import PostgresEventLogStorage, PostgresRunStorage

from dalek_assets.defs.ingest_assets import recording_efficiency, video_segments
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.warehouse.store import Warehouse
from tests import pgserver

pg_server = pgserver.pg_server
pg_database = pgserver.pg_database

ROOT = Path(__file__).resolve().parents[1]
VARIANT = ROOT / "deploy" / "dagster-postgres.yaml"
BIN = Path(sys.executable).parent
#: Sections that say where things are stored: the only ones the variant may differ in.
STORAGE_SECTIONS = {"storage", "local_artifact_storage", "compute_logs"}
DAY = date(2024, 1, 15)  # the demo preset's first day
KEY = f"1|{DAY}"
ASSETS = ("video_segments", "recording_efficiency")


def _config(path: Path, tmp_path: Path) -> dict:
    """A dagster.yaml as Dagster validates and reads it."""
    home = tmp_path / path.stem
    home.mkdir()
    shutil.copy(path, home / "dagster.yaml")
    config, _ = dagster_instance_config(str(home))
    return dict(config)


def test_the_variant_has_every_setting_of_the_root_instance_but_storage(tmp_path):
    root = _config(ROOT / "dagster.yaml", tmp_path)
    variant = _config(VARIANT, tmp_path)
    assert set(variant) - STORAGE_SECTIONS == set(root) - STORAGE_SECTIONS
    for section in set(root) - STORAGE_SECTIONS:
        assert variant[section] == root[section], section
    assert {"concurrency", "run_retries", "run_coordinator"} <= set(variant)
    db = variant["storage"]["postgres"]["postgres_db"]
    assert db.pop("scheme") == "postgresql+psycopg2"  # the driver dagster-postgres installs
    assert db == {field: {"env": var} for field, var in (
        ("hostname", "DAGSTER_PG_HOST"), ("port", "DAGSTER_PG_PORT"),
        ("username", "DAGSTER_PG_USER"), ("password", "DAGSTER_PG_PASSWORD"),
        ("db_name", "DAGSTER_PG_DB"))}
    assert "local_artifact_storage" not in variant and "compute_logs" not in variant


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    """One simulated camera-day: one 2-s segment (the demo preset's hour 0)."""
    from dalek_assets.synthetic.archive import simulate_archive

    root = tmp_path_factory.mktemp("pg-archive") / "archive"
    simulate_archive(root, "demo", seed=3, cameras=[1], days=1, hours=(0,),
                     segments_per_hour=1, segment_seconds=2, pipeline_inputs=False)
    return root


@contextlib.contextmanager
def _instance(home: Path):
    instance = dg.DagsterInstance.from_config(str(home))
    try:
        yield instance
    finally:
        instance.dispose()


def _root_instance_settings(tmp_path: Path) -> tuple:
    home = tmp_path / "root-home"
    home.mkdir()
    shutil.copy(ROOT / "dagster.yaml", home / "dagster.yaml")
    with contextlib.chdir(home), _instance(home) as instance:  # its relative paths land here
        return _settings(instance)


def _settings(instance) -> tuple:
    c = instance.get_concurrency_config()
    return (c.run_queue_config.max_concurrent_runs, c.pool_config.default_pool_limit,
            c.pool_config.pool_granularity, instance.run_retries_enabled,
            instance.run_retries_max_retries, instance.run_retries_retry_on_asset_or_op_failure,
            instance.auto_materialize_use_sensors, type(instance.run_coordinator).__name__)


def test_assets_materialized_through_postgres_are_read_back_from_it(
        archive, pg_database, tmp_path, monkeypatch):
    home, warehouse = tmp_path / "home", tmp_path / "warehouse"
    home.mkdir()
    shutil.copy(VARIANT, home / "dagster.yaml")
    for name, value in pg_database.dagster_env().items():
        monkeypatch.setenv(name, value)
    monkeypatch.setenv("DAGSTER_HOME", str(home))

    # The documented first step: create the schema with Dagster's own CLI.
    migrate = subprocess.run([str(BIN / "dagster"), "instance", "migrate"], cwd=tmp_path,
                             env=os.environ, capture_output=True, text=True, timeout=120)
    assert migrate.returncode == 0, migrate.stdout + migrate.stderr

    with _instance(home) as instance:
        assert isinstance(instance.run_storage, PostgresRunStorage)
        assert isinstance(instance.event_log_storage, PostgresEventLogStorage)
        assert _settings(instance) == _root_instance_settings(tmp_path)
        result = dg.materialize(
            [video_segments, recording_efficiency], partition_key=KEY, instance=instance,
            resources={"site": SiteResource(), "archive": ArchiveResource(root=str(archive)),
                       "warehouse": WarehouseResource(root=str(warehouse))})
        assert result.success
        written = {e.asset_key.to_user_string(): e.materialization
                   for e in result.get_asset_materialization_events()}
    assert set(written) == set(ASSETS)
    assert Warehouse(warehouse).query("select count(*) from video_segments")[1] == [(1,)]

    # A second instance from the same yaml (another process would do the same) sees it all.
    with _instance(home) as other:
        run = other.get_run_by_id(result.run_id)
        assert run is not None and run.status == dg.DagsterRunStatus.SUCCESS
        for name in ASSETS:
            event = other.get_latest_materialization_event(dg.AssetKey(name))
            assert event is not None and event.run_id == result.run_id, name
            mat = event.asset_materialization
            assert mat.partition == KEY
            version = mat.tags["dagster/data_version"]
            assert version == written[name].tags["dagster/data_version"], name
            assert version == mat.metadata["data_version"].value, name
        records = other.fetch_materializations(dg.AssetKey("video_segments"), limit=10).records
        assert [r.partition_key for r in records] == [KEY]

    # ... because it is in PostgreSQL: the tables themselves, and no SQLite file anywhere.
    conn = pg_database.connect()
    try:
        with conn.cursor() as cur:
            cur.execute("select run_id, status from runs")
            assert cur.fetchall() == [(result.run_id, "SUCCESS")]
            cur.execute("select asset_key, partition from event_logs "
                        "where dagster_event_type = 'ASSET_MATERIALIZATION' order by asset_key")
            assert cur.fetchall() == [(f'["{a}"]', KEY) for a in sorted(ASSETS)]
    finally:
        conn.close()
    assert not [p for p in home.rglob("*") if p.suffix in (".db", ".sqlite")]


def test_a_wrong_password_is_refused(pg_database):
    """The server really authenticates (the yaml's password is not decorative)."""
    import psycopg2

    wrong = pgserver.PgDatabase(pg_database.host, pg_database.port, pg_database.user,
                                pg_database.password + "x", pg_database.db_name)
    if os.environ.get(pgserver.URL_ENV):
        pytest.skip("an external server's authentication is its own")
    with pytest.raises(psycopg2.OperationalError, match="password authentication failed"):
        wrong.connect().close()
