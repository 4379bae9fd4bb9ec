"""Parquet partitions + DuckDB catalogue: atomic replacement, typed schemas, parallel writers,
a catalogue outside the write path, a relocatable warehouse, lineage in the Parquet footer."""

import multiprocessing as mp
import shutil
from datetime import date

import duckdb
import pandas as pd
import pyarrow.parquet as pq
import pytest

from dalek_assets.cli import main as cli_main
from dalek_assets.warehouse.store import Lineage, Warehouse
from dalek_assets.warehouse.tables import placeholder_rows

LIN = Lineage(run_id="run-test", code_version="1")


def efficiency_rows(n: int, value: float = 0.5) -> pd.DataFrame:
    df = placeholder_rows("recording_efficiency", n)  # every column of the current schema
    df["efficiency"] = [value] * n
    df["source"] = ["video_segments/camera=1/day=2024-01-01/data.parquet"] * n
    return df


def test_hive_layout_lineage_and_typed_schema(tmp_path):
    wh = Warehouse(tmp_path)
    res = wh.write_partition("recording_efficiency", efficiency_rows(1), {"camera": 3,
                             "day": date(2024, 1, 2)}, LIN)
    assert res.path == tmp_path / "recording_efficiency" / "camera=3" / "day=2024-01-02" / \
        "data.parquet"
    table = pq.read_table(res.path)
    assert table.schema.field("camera").type == "int16"
    assert table.schema.field("day").type == "date32[day]"
    row = table.to_pylist()[0]
    assert (row["camera"], row["day"], row["dagster_run_id"], row["code_version"]) == (
        3, date(2024, 1, 2), "run-test", "1")
    assert row["materialized_at"] is not None
    # An empty partition is still a typed file the view can read.
    wh.write_partition("recording_efficiency", efficiency_rows(0), {"camera": 4, "day":
                       "2024-01-02"}, LIN)
    _, rows = wh.query("select camera, count(*) from recording_efficiency group by 1 order by 1")
    assert rows == [(3, 1)]


def test_rewrite_replaces_the_partition(tmp_path):
    wh = Warehouse(tmp_path)
    part = {"camera": 1, "day": "2024-01-01"}
    first = wh.write_partition("recording_efficiency", efficiency_rows(2, 0.5), part, LIN)
    again = wh.write_partition("recording_efficiency", efficiency_rows(2, 0.5), part,
                               Lineage("run-2", "1"))
    assert first.data_version == again.data_version  # same content, other run: same version
    changed = wh.write_partition("recording_efficiency", efficiency_rows(2, 0.7), part, LIN)
    assert changed.data_version != first.data_version
    assert wh.query("select count(*), max(efficiency) from recording_efficiency")[1] == [(2, 0.7)]
    leftovers = [p.name for p in first.path.parent.iterdir()]
    assert leftovers == ["data.parquet"]


def test_schema_is_enforced(tmp_path):
    wh = Warehouse(tmp_path)
    with pytest.raises(ValueError, match="missing"):
        wh.write_partition("recording_efficiency", efficiency_rows(1).drop(columns="efficiency"),
                           {"camera": 1, "day": "2024-01-01"}, LIN)
    with pytest.raises(FileNotFoundError, match="has not been materialized"):
        wh.read_partition("recording_efficiency", {"camera": 1, "day": "2024-01-01"})


def test_sql_is_read_only(tmp_path):
    wh = Warehouse(tmp_path)
    wh.write_partition("recording_efficiency", efficiency_rows(1), {"camera": 1, "day":
                       "2024-01-01"}, LIN)
    with pytest.raises(duckdb.Error):
        wh.query("create table hack as select 1")


def _writer(root: str, camera: int, n_rounds: int) -> None:
    wh = Warehouse(root)
    for i in range(n_rounds):
        wh.write_partition("recording_efficiency", efficiency_rows(5, 0.1 * (i % 5)),
                           {"camera": camera, "day": "2024-01-01"}, Lineage(f"r{i}", "1"))


def _reader(root: str, n_queries: int, out) -> None:
    wh = Warehouse(root)
    counts = []
    for _ in range(n_queries):
        counts.append(wh.query("select count(*) from recording_efficiency")[1][0][0])
    out.put(counts)


def test_parallel_writers_and_a_reader_never_collide(tmp_path):
    # Seed one partition so the view exists, then 4 processes rewrite 4 partitions 20 times each
    # while another process queries: no lock errors, and the reader only ever sees whole
    # partitions (multiples of 5 rows, never a duplicate partition).
    _writer(str(tmp_path), 1, 1)
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(str(tmp_path), cam, 20)) for cam in (1, 2, 3, 4)]
    reader = ctx.Process(target=_reader, args=(str(tmp_path), 40, out))
    for p in [*procs, reader]:
        p.start()
    counts = out.get(timeout=120)
    for p in [*procs, reader]:
        p.join(timeout=120)
        assert p.exitcode == 0
    assert all(c % 5 == 0 and 5 <= c <= 20 for c in counts), counts
    assert Warehouse(tmp_path).query("select count(*) from recording_efficiency")[1] == [(20,)]


def _locked_writer(root: str, camera: int, out) -> None:
    # A lock timeout far beyond the test's join timeout: a write that waited on the catalogue
    # would fail the test instead of passing late.
    wh = Warehouse(root, lock_timeout_s=3600, view_wait_s=0.5)
    part = {"camera": camera, "day": "2024-01-01"}
    viewed = wh.write_partition("recording_efficiency", efficiency_rows(1), part, LIN)
    first = wh.write_partition("detection_segments", placeholder_rows("detection_segments", 2),
                               part, LIN)
    out.put((camera, viewed.view_pending, first.view_pending))


def test_a_user_holding_the_catalogue_never_stalls_or_fails_a_write(tmp_path):
    # recording_efficiency has its view, detection_segments none yet. While a user holds a
    # read-write connection on dalek.duckdb, 4 processes write both tables: every write
    # succeeds; the first only needs no catalogue, the second leaves its view pending.
    wh = Warehouse(tmp_path)
    wh.write_partition("recording_efficiency", efficiency_rows(1), {"camera": 1, "day":
                       "2024-01-01"}, LIN)
    user = duckdb.connect(str(wh.db_path))
    try:
        ctx = mp.get_context("spawn")
        out = ctx.Queue()
        procs = [ctx.Process(target=_locked_writer, args=(str(tmp_path), cam, out))
                 for cam in (2, 3, 4, 5)]
        for p in procs:
            p.start()
        results = sorted(out.get(timeout=120) for _ in procs)
        for p in procs:
            p.join(timeout=120)
            assert p.exitcode == 0
        assert results == [(cam, False, True) for cam in (2, 3, 4, 5)]
        assert "detection_segments" not in {
            r[0] for r in user.execute("select view_name from duckdb_views()").fetchall()}
    finally:
        user.close()
    assert wh.query("select count(*) from recording_efficiency")[1] == [(5,)]
    assert wh.query("select count(*), count(distinct camera) from detection_segments")[1] == [
        (8, 4)]
    # The pending view was created by that query, and marked: the next write opens no catalogue.
    assert (tmp_path / ".catalog" / "detection_segments.view").exists()


def test_a_lost_catalogue_is_rebuilt_by_the_next_query(tmp_path):
    wh = Warehouse(tmp_path)
    part = {"camera": 1, "day": "2024-01-01"}
    wh.write_partition("recording_efficiency", efficiency_rows(3), part, LIN)
    wh.db_path.unlink()
    wh.write_partition("recording_efficiency", efficiency_rows(2), part, LIN)  # marker: no view
    assert not wh.db_path.exists()
    assert wh.query("select count(*) from recording_efficiency")[1] == [(2,)]


def _three_partitions(root) -> Warehouse:
    wh = Warehouse(root)
    for cam in (1, 2, 3):
        wh.write_partition("recording_efficiency", efficiency_rows(1), {"camera": cam, "day":
                           "2024-01-01"}, LIN)
    return wh


COUNT = "select count(*) from recording_efficiency"


def test_a_copied_warehouse_answers_from_its_own_files(tmp_path, monkeypatch, capsys):
    orig = _three_partitions(tmp_path / "orig")
    shutil.copytree(tmp_path / "orig", tmp_path / "copy")
    copy = Warehouse(tmp_path / "copy")
    (copy.partition_path("recording_efficiency", {"camera": 2, "day": "2024-01-01"})).unlink()
    assert copy.query(COUNT)[1] == [(2,)]
    assert orig.query(COUNT)[1] == [(3,)]
    # `dalek sql --warehouse COPY`, the way a user runs it.
    capsys.readouterr()
    assert cli_main(["sql", COUNT, "--warehouse", str(tmp_path / "copy"), "--format",
                     "csv"]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == ["2"]
    # A plain DuckDB client: from inside the copy it reads the copy; from elsewhere it fails
    # loudly instead of reading the original; SET file_search_path re-points it.
    for cwd, expect in ((tmp_path / "copy", 2), (tmp_path / "orig", 3)):
        monkeypatch.chdir(cwd)
        con = duckdb.connect(str(copy.db_path), read_only=True)
        assert con.execute(COUNT).fetchall() == [(expect,)]
        con.close()
    monkeypatch.chdir(tmp_path)
    con = duckdb.connect(str(copy.db_path), read_only=True)
    with pytest.raises(duckdb.IOException, match="No files found"):
        con.execute(COUNT)
    con.execute(f"SET file_search_path = '{tmp_path / 'copy'}'")
    assert con.execute(COUNT).fetchall() == [(2,)]
    con.close()
    # Nothing in the copy's catalogue names the original's folder.
    shutil.rmtree(tmp_path / "orig")
    assert copy.query(COUNT)[1] == [(2,)]


def test_a_catalogue_with_absolute_globs_is_repointed(tmp_path):
    # Catalogues written before relocatable views hold absolute globs to the original.
    _three_partitions(tmp_path / "orig")
    shutil.copytree(tmp_path / "orig", tmp_path / "copy")
    copy = Warehouse(tmp_path / "copy")
    con = duckdb.connect(str(copy.db_path))
    con.execute("CREATE OR REPLACE VIEW recording_efficiency AS SELECT * FROM read_parquet("
                f"'{tmp_path / 'orig'}/recording_efficiency/**/data.parquet')")
    con.close()
    copy.partition_path("recording_efficiency", {"camera": 1, "day": "2024-01-01"}).unlink()
    assert copy.query(COUNT)[1] == [(2,)]
    assert str(tmp_path / "orig") not in copy.query(
        "select sql from duckdb_views() where view_name = 'recording_efficiency'")[1][0][0]


def test_source_of_is_relative_to_the_root(tmp_path):
    wh = Warehouse(tmp_path)
    assert wh.source_of("tracks", {"camera": 7, "day": date(2024, 3, 9)}) == \
        "tracks/camera=7/day=2024-03-09/data.parquet"


def test_footer_lineage_and_partition_listing(tmp_path):
    wh = Warehouse(tmp_path)
    part = {"camera": 2, "day": "2024-01-05"}
    assert wh.partition_info("recording_efficiency", part) is None
    inputs = {"video_segments": "abc123"}
    res = wh.write_partition("recording_efficiency", efficiency_rows(4), part,
                             Lineage("run-a", "cv-7"), inputs=inputs)
    assert wh.partition_info("recording_efficiency", part) == {
        "data_version": res.data_version, "code_version": "cv-7", "inputs": inputs,
        "run_id": "run-a", "rows": 4}
    # Footer metadata is not content: other inputs and run, same rows -> same data version.
    again = wh.write_partition("recording_efficiency", efficiency_rows(4), part,
                               Lineage("run-b", "cv-7"), inputs={"video_segments": "zzz"})
    assert again.data_version == res.data_version
    info = wh.partition_info("recording_efficiency", part)
    assert (info["run_id"], info["inputs"]) == ("run-b", {"video_segments": "zzz"})
    assert wh.read_partition("recording_efficiency", part).shape[0] == 4
    # A file from before footers carried lineage: only its row count is known.
    old = wh.partition_path("recording_efficiency", {"camera": 1, "day": "2024-01-05"})
    old.parent.mkdir(parents=True)
    pq.write_table(pq.read_table(res.path).replace_schema_metadata(None), old)
    assert wh.partition_info("recording_efficiency", {"camera": 1, "day": "2024-01-05"}) == {
        "data_version": None, "code_version": None, "inputs": None, "run_id": None, "rows": 4}
    # Listing: typed keys from the hive paths, sorted; stray folders and temp files ignored.
    wh.write_partition("recording_efficiency", efficiency_rows(0), {"camera": 2, "day":
                       "2023-12-31"}, LIN)
    (tmp_path / "recording_efficiency" / "notes").mkdir()
    (tmp_path / "recording_efficiency" / "notes" / "x").mkdir()
    (tmp_path / "recording_efficiency" / "notes" / "x" / "data.parquet").write_text("")
    (old.parent / ".data.parquet.1234.tmp").write_text("")
    assert wh.partitions("recording_efficiency") == [
        {"camera": 1, "day": date(2024, 1, 5)},
        {"camera": 2, "day": date(2023, 12, 31)},
        {"camera": 2, "day": date(2024, 1, 5)},
    ]
    assert wh.partitions("tracks") == []
