"""Parquet partitions in a hive layout, written atomically, with DuckDB views over them.

Why this design: a DuckDB database file admits one writing process at a time, so parallel
backfill runs writing into it would fight over its lock. Instead each partition of each table is
its own Parquet file::

    <warehouse>/<table>/camera=<c>/day=<YYYY-MM-DD>/data.parquet   (camera x day tables)
    <warehouse>/<table>/day=<YYYY-MM-DD>/data.parquet              (site-wide tables)

written to a hidden temporary file in the same folder and renamed over the previous version, so
a reader sees the old partition or the new one, never half of one and never both. The DuckDB
file ``<warehouse>/dalek.duckdb`` only holds one view per table over the glob of its files; it
is touched only when a table gets its first view, so queries can run while a backfill writes.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import time
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, date, datetime
from pathlib import Path

import duckdb
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from dalek_assets.warehouse.tables import LINEAGE, TABLES, full_schema

DB_FILE = "dalek.duckdb"
PARTITION_FILE = "data.parquet"
#: Columns that change on every run and so are left out of the data version.
VOLATILE = {f.name for f in LINEAGE}


@dataclass(frozen=True)
class Lineage:
    """Provenance stamped on every row of a partition."""

    run_id: str
    code_version: str


@dataclass(frozen=True)
class WriteResult:
    """What a partition write produced, for Dagster metadata."""

    table: str
    path: Path
    row_count: int
    schema: pa.Schema
    data_version: str


class WarehouseLockedError(RuntimeError):
    """The DuckDB catalogue file stayed locked by another process beyond the retry budget."""


def _partition_value(key: str, value) -> str:
    if key == "day":
        return value.isoformat() if isinstance(value, date) else str(date.fromisoformat(str(value)))
    return str(int(value))


def data_version_of(table: pa.Table) -> str:
    """Content hash of a partition, independent of run id and write time."""
    h = hashlib.sha256()
    stable = table.select([n for n in table.column_names if n not in VOLATILE])
    h.update(stable.schema.to_string().encode())
    for batch in stable.to_batches():
        for column in batch.columns:
            for buf in column.buffers():
                if buf is not None:
                    h.update(buf)
    return h.hexdigest()[:16]


class Warehouse:
    """A folder of Parquet partitions plus the DuckDB catalogue of views over them."""

    def __init__(self, root: str | os.PathLike, lock_timeout_s: float = 30.0):
        self.root = Path(root).resolve()
        self.lock_timeout_s = lock_timeout_s

    @property
    def db_path(self) -> Path:
        return self.root / DB_FILE

    # ----------------------------------------------------------------- partitions
    def partition_dir(self, table: str, partition: Mapping[str, object]) -> Path:
        keys, _ = TABLES[table]
        path = self.root / table
        for field in keys:
            if field.name not in partition:
                raise KeyError(f"table {table} is partitioned by {[f.name for f in keys]}")
            path = path / f"{field.name}={_partition_value(field.name, partition[field.name])}"
        return path

    def partition_path(self, table: str, partition: Mapping[str, object]) -> Path:
        return self.partition_dir(table, partition) / PARTITION_FILE

    def to_arrow(
        self, table: str, df: pd.DataFrame, partition: Mapping[str, object], lineage: Lineage
    ) -> pa.Table:
        """Stamp partition keys and lineage on ``df`` and cast it to the table schema."""
        schema = full_schema(table)
        keys, data = TABLES[table]
        missing = [n for n in data.names if n not in df.columns]
        extra = [c for c in df.columns if c not in schema.names]
        if missing or extra:
            raise ValueError(f"{table}: columns missing {missing}, unexpected {extra}")
        n = len(df)
        now = datetime.now(UTC)
        columns = {}
        for field in keys:
            value = partition[field.name]
            if field.name == "day":
                value = date.fromisoformat(_partition_value("day", value))
            else:
                value = int(value)
            columns[field.name] = pa.array([value] * n, type=field.type)
        for field in data:
            columns[field.name] = pa.array(df[field.name], type=field.type, from_pandas=True)
        columns["dagster_run_id"] = pa.array([lineage.run_id] * n, type=pa.string())
        columns["code_version"] = pa.array([lineage.code_version] * n, type=pa.string())
        columns["materialized_at"] = pa.array([now] * n, type=schema.field("materialized_at").type)
        return pa.Table.from_pydict(columns, schema=schema)

    def write_partition(
        self, table: str, df: pd.DataFrame, partition: Mapping[str, object], lineage: Lineage
    ) -> WriteResult:
        """Write one partition atomically, replacing its previous version (no duplicates)."""
        arrow = self.to_arrow(table, df, partition, lineage)
        final = self.partition_path(table, partition)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.parent / f".{PARTITION_FILE}.{uuid.uuid4().hex}.tmp"
        try:
            pq.write_table(arrow, tmp, compression="zstd")
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        self.ensure_view(table)
        return WriteResult(table, final, arrow.num_rows, arrow.schema, data_version_of(arrow))

    def read_partition(self, table: str, partition: Mapping[str, object]) -> pd.DataFrame:
        """Read one partition; a partition never written raises ``FileNotFoundError``."""
        path = self.partition_path(table, partition)
        if not path.exists():
            raise FileNotFoundError(
                f"{table} partition {dict(partition)} has not been materialized ({path})"
            )
        return pq.read_table(path).to_pandas()

    def tables_with_data(self) -> list[str]:
        return [t for t in TABLES if any((self.root / t).glob(f"**/{PARTITION_FILE}"))]

    # ----------------------------------------------------------------- DuckDB views
    def view_sql(self, table: str) -> str:
        glob = (self.root / table / "**" / PARTITION_FILE).as_posix().replace("'", "''")
        return (
            f"CREATE OR REPLACE VIEW {table} AS SELECT * FROM read_parquet('{glob}', "
            "hive_partitioning = false, union_by_name = true)"
        )

    @contextmanager
    def _catalog_lock(self) -> Iterator[None]:
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / ".catalog.lock", "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def _connect(self, read_only: bool) -> duckdb.DuckDBPyConnection:
        """Open the catalogue, retrying while another process holds DuckDB's file lock."""
        deadline = time.monotonic() + self.lock_timeout_s
        delay = 0.05
        while True:
            try:
                return duckdb.connect(str(self.db_path), read_only=read_only)
            except duckdb.IOException as exc:
                if "lock" not in str(exc).lower() or time.monotonic() > deadline:
                    raise WarehouseLockedError(
                        f"could not open {self.db_path} ({'read' if read_only else 'write'}): {exc}"
                    ) from exc
                time.sleep(delay)
                delay = min(delay * 2, 1.0)

    def existing_views(self) -> set[str]:
        if not self.db_path.exists():
            return set()
        con = self._connect(read_only=True)
        try:
            return {r[0] for r in con.execute("select view_name from duckdb_views()").fetchall()}
        finally:
            con.close()

    def ensure_view(self, table: str) -> None:
        """Create ``table``'s view if the catalogue lacks it; a no-op (read-only) otherwise."""
        if table in self.existing_views():
            return
        self.refresh_views()

    def refresh_views(self) -> list[str]:
        """(Re)create the view of every table that has at least one partition file."""
        tables = self.tables_with_data()
        with self._catalog_lock():
            con = self._connect(read_only=False)
            try:
                for table in tables:
                    con.execute(self.view_sql(table))
            finally:
                con.close()
        return tables

    def query(self, sql: str) -> tuple[list[str], list[tuple]]:
        """Run SQL read-only against the catalogue; returns (column names, rows)."""
        if not self.root.is_dir():
            raise FileNotFoundError(
                f"no warehouse at {self.root}: run `dalek demo` or materialize assets first"
            )
        if not self.db_path.exists() or set(self.tables_with_data()) - self.existing_views():
            self.refresh_views()
        con = self._connect(read_only=True)
        try:
            cur = con.execute(sql)
            names = [d[0] for d in cur.description] if cur.description else []
            return names, cur.fetchall()
        finally:
            con.close()
