"""Parquet partitions + DuckDB catalogue: atomic replacement, typed schemas, parallel writers."""

import multiprocessing as mp
from datetime import date

import duckdb
import pandas as pd
import pyarrow.parquet as pq
import pytest

from dalek_assets.warehouse.store import Lineage, Warehouse

LIN = Lineage(run_id="run-test", code_version="1")


def efficiency_rows(n: int, value: float = 0.5) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "season": ["winter"] * n,
            "segments_total": [3] * n,
            "segments_ok": [2] * n,
            "segments_bad": [1] * n,
            "recorded_s": [600.0] * n,
            "recorded_in_schedule_s": [600.0] * n,
            "expected_s": [1200.0] * n,
            "efficiency": [value] * n,
            "source": ["video_segments/camera=1/day=2024-01-01"] * n,
        }
    )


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
