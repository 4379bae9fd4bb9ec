"""Parquet partitions in a hive layout, written atomically, with DuckDB views over them.

Why this design: a DuckDB database file admits one writing process at a time, so parallel
backfill runs writing into it would fight over its lock. Instead each partition of each table is
its own Parquet file::

    <warehouse>/<table>/camera=<c>/day=<YYYY-MM-DD>/data.parquet   (camera x day tables)
    <warehouse>/<table>/day=<YYYY-MM-DD>/data.parquet              (site-wide tables)

written to a hidden temporary file in the same folder and renamed over the previous version, so
a reader sees the old partition or the new one, never half of one and never both. Each file's
footer carries its lineage (data version, code version, run id, the data versions of its inputs)
under the key-value metadata key ``dalek``, so checks read it without scanning the data.

The DuckDB file ``<warehouse>/dalek.duckdb`` only holds one view per table over the glob of its
files. It stays out of the write path: once a table's view exists (the marker
``.catalog/<table>.view``, written under the catalogue flock after the view is created), a write
never opens it, so a user holding a read-write DuckDB connection cannot stall a backfill. A write
that must create a view and finds the catalogue locked still succeeds; the view is then pending
and the next :meth:`Warehouse.query` or :meth:`Warehouse.refresh_views` creates it.

The catalogue is relocatable: the views hold globs relative to the warehouse root
(``'<table>/**/data.parquet'``), and every connection this class opens sets DuckDB's
``file_search_path`` to the root, so a copied or synced warehouse answers from its own files.
(DuckDB resolves relative paths against the search path, else the process's working directory,
never against the database file, and the search path is a session setting, not stored in the
file; absolute globs would make a copy silently read the original's files.) A plain DuckDB
client therefore reads a warehouse from inside its folder, or after
``SET file_search_path = '<root>'``; from anywhere else it fails with "No files found".

**A warehouse in object storage** (issue 13): ``Warehouse("s3://bucket/prefix")`` keeps the same
layout, footers and data versions in an S3 bucket (:mod:`dalek_assets.warehouse.objectstore`:
configuration from the AWS environment variables, and why a partition is replaced atomically
there without a rename: one object, one PUT or multipart upload, visible whole). It has no
``dalek.duckdb`` and no catalogue flock: S3 has no shared lock to serialise view creation, and
DuckDB 2.0 has no S3 reader offline (httpfs must be downloaded), so :meth:`Warehouse.query`
opens a private DuckDB session instead, reads the partitions of the tables the SQL names (each
one whole, old or new), and registers each table's union of partitions (union by name, as the
local views) as a view of that name. Such views are objects of that session, so there is no
catalogue to keep.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import tempfile
import time
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, date, datetime
from pathlib import Path

import duckdb
import pandas as pd
import pyarrow as pa

from dalek_assets.warehouse.objectstore import open_store
from dalek_assets.warehouse.tables import LINEAGE, TABLES, full_schema

log = logging.getLogger(__name__)

DB_FILE = "dalek.duckdb"
PARTITION_FILE = "data.parquet"
#: Folder of the per-table markers "this table's view exists in the catalogue".
MARKER_DIR = ".catalog"
#: Parquet key-value metadata key of a partition's lineage (JSON).
META_KEY = b"dalek"
#: Columns that change on every run and so are left out of the data version.
VOLATILE = {f.name for f in LINEAGE}
#: Parallel GETs of an object-storage query session.
S3_READERS = 16


@dataclass(frozen=True)
class Lineage:
    """Provenance stamped on every row of a partition."""

    run_id: str
    code_version: str


@dataclass(frozen=True)
class WriteResult:
    """What a partition write produced, for Dagster metadata.

    ``view_pending``: the table had no view yet and the catalogue was locked by another process;
    the partition is written, and the next query creates the view. ``path``: the file, or its
    ``s3://`` URI in object storage.
    """

    table: str
    path: Path | str
    row_count: int
    schema: pa.Schema
    data_version: str
    view_pending: bool = False


class WarehouseLockedError(RuntimeError):
    """The DuckDB catalogue file stayed locked by another process beyond the retry budget."""


def _partition_value(field: pa.Field, value) -> str:
    """A partition key as its hive folder writes it: ISO dates, integers, or a plain name."""
    if pa.types.is_date(field.type):
        return value.isoformat() if isinstance(value, date) else str(date.fromisoformat(str(value)))
    if pa.types.is_string(field.type):
        text = str(value)
        if not text or any(c in text for c in "/\\=") or text.startswith("."):
            raise ValueError(f"partition key {field.name}={text!r} is not a plain name")
        return text
    return str(int(value))


def _typed_value(field: pa.Field, text: str) -> object:
    if pa.types.is_date(field.type):
        return date.fromisoformat(text)
    return text if pa.types.is_string(field.type) else int(text)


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


def _sql_str(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


class Warehouse:
    """A folder (or ``s3://bucket/prefix``) of Parquet partitions plus the DuckDB catalogue of
    views over them.

    ``lock_timeout_s`` bounds how long queries and :meth:`refresh_views` wait for the catalogue;
    ``view_wait_s`` bounds how long a write that must create a table's first view waits before
    leaving the view pending (a write never fails on the catalogue). ``root`` is the resolved
    folder (a ``Path``), or the ``s3://`` URI (a ``str``).
    """

    def __init__(self, root: str | os.PathLike, lock_timeout_s: float = 30.0,
                 view_wait_s: float = 0.5):
        self.store = open_store(root)
        self.root = self.store.root
        self.lock_timeout_s = lock_timeout_s
        self.view_wait_s = view_wait_s

    @property
    def is_local(self) -> bool:
        return self.store.is_local

    @property
    def db_path(self) -> Path | None:
        """The DuckDB catalogue file; None in object storage, which has none."""
        return self.root / DB_FILE if self.is_local else None

    # ----------------------------------------------------------------- partitions
    def _rel_dir(self, table: str, partition: Mapping[str, object]) -> str:
        keys, _ = TABLES[table]
        parts = [table]
        for field in keys:
            if field.name not in partition:
                raise KeyError(f"table {table} is partitioned by {[f.name for f in keys]}")
            parts.append(f"{field.name}={_partition_value(field, partition[field.name])}")
        return "/".join(parts)

    def _rel(self, table: str, partition: Mapping[str, object]) -> str:
        return f"{self._rel_dir(table, partition)}/{PARTITION_FILE}"

    def partition_dir(self, table: str, partition: Mapping[str, object]) -> Path | str:
        return self.store.location(self._rel_dir(table, partition))

    def partition_path(self, table: str, partition: Mapping[str, object]) -> Path | str:
        """The partition's file (a ``Path``), or its ``s3://`` URI; read it with
        :meth:`read_partition`/:meth:`read_arrow`, which work on both."""
        return self.store.location(self._rel(table, partition))

    def has_partition(self, table: str, partition: Mapping[str, object]) -> bool:
        return self.store.exists(self._rel(table, partition))

    def source_of(self, table: str, partition: Mapping[str, object]) -> str:
        """The partition file relative to the warehouse root (posix), for ``source`` columns:
        it stays true when the warehouse is copied or synced elsewhere."""
        return self._rel(table, partition)

    @contextmanager
    def lock(self, name: str) -> Iterator[None]:
        """An exclusive lock ``name`` (a path relative to the root). In object storage it holds
        among the processes of one host only (S3 has no lock; see ``objectstore``)."""
        with self.store.lock(name):
            yield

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
            value = _typed_value(field, _partition_value(field, value))
            columns[field.name] = pa.array([value] * n, type=field.type)
        for field in data:
            columns[field.name] = pa.array(df[field.name], type=field.type, from_pandas=True)
        columns["dagster_run_id"] = pa.array([lineage.run_id] * n, type=pa.string())
        columns["code_version"] = pa.array([lineage.code_version] * n, type=pa.string())
        columns["materialized_at"] = pa.array([now] * n, type=schema.field("materialized_at").type)
        return pa.Table.from_pydict(columns, schema=schema)

    def write_partition(
        self,
        table: str,
        df: pd.DataFrame,
        partition: Mapping[str, object],
        lineage: Lineage,
        inputs: Mapping[str, str] | None = None,
    ) -> WriteResult:
        """Write one partition atomically, replacing its previous version (no duplicates).

        ``inputs`` (upstream name -> its data version) is recorded with the partition's own data
        and code version in the file's footer (see :meth:`partition_info`). The catalogue is
        opened only when the table has no view yet, and a locked catalogue never fails a write.
        """
        arrow = self.to_arrow(table, df, partition, lineage)
        version = data_version_of(arrow)  # before the footer metadata, which is not content
        info = {
            "data_version": version,
            "code_version": lineage.code_version,
            "run_id": lineage.run_id,
            "inputs": dict(sorted((inputs or {}).items())),
        }
        meta = dict(arrow.schema.metadata or {})
        meta[META_KEY] = json.dumps(info, sort_keys=True).encode()
        arrow = arrow.replace_schema_metadata(meta)
        # Locally a temporary file renamed over the old one; in S3 one whole-object upload.
        final = self.store.write_parquet(self._rel(table, partition), arrow, compression="zstd")
        pending = not self.ensure_view(table)
        return WriteResult(table, final, arrow.num_rows, arrow.schema, version, pending)

    def read_arrow(self, table: str, partition: Mapping[str, object],
                   columns: list[str] | None = None) -> pa.Table:
        """One partition as stored (old or new whole, never half); a partition never written
        raises ``FileNotFoundError``."""
        rel = self._rel(table, partition)
        try:
            return self.store.read_table(rel, columns=columns)
        except FileNotFoundError:
            raise FileNotFoundError(f"{table} partition {dict(partition)} has not been "
                                    f"materialized ({self.store.location(rel)})") from None

    def read_partition(self, table: str, partition: Mapping[str, object],
                       columns: list[str] | None = None) -> pd.DataFrame:
        """Read one partition; a partition never written raises ``FileNotFoundError``."""
        if self.is_local and not self.store.exists(self._rel(table, partition)):
            raise FileNotFoundError(f"{table} partition {dict(partition)} has not been "
                                    f"materialized ({self.partition_path(table, partition)})")
        return self.read_arrow(table, partition, columns).to_pandas()

    def partition_info(self, table: str, partition: Mapping[str, object]) -> dict | None:
        """Lineage of a partition from its Parquet footer alone (no data read): ``data_version``,
        ``code_version``, ``inputs``, ``run_id`` and ``rows``; None if it was never written.

        A file written before footers carried lineage gives None for all but ``rows``.
        """
        try:
            meta = self.store.read_metadata(self._rel(table, partition))
        except FileNotFoundError:
            return None
        raw = (meta.metadata or {}).get(META_KEY)
        info = json.loads(raw) if raw else {}
        return {
            "data_version": info.get("data_version"),
            "code_version": info.get("code_version"),
            "inputs": info.get("inputs"),
            "run_id": info.get("run_id"),
            "rows": meta.num_rows,
        }

    def partitions(self, table: str) -> list[dict]:
        """The partition keys of every file of ``table``, from the hive paths (sorted), typed
        as the writer takes them: ``{"camera": int, "day": date}``."""
        fields = {f.name: f for f in TABLES[table][0]}
        keys = list(fields)
        found = []
        for parts in self.store.glob(table, len(keys), PARTITION_FILE):
            pairs = [p.split("=", 1) for p in parts]
            if [k for k, *_ in pairs] != keys or any(len(p) != 2 for p in pairs):
                continue
            try:
                found.append({k: _typed_value(fields[k], v) for k, v in pairs})
            except ValueError:
                continue  # not a partition this writer made
        return sorted(found, key=lambda d: [d[k] for k in keys])

    def tables_with_data(self) -> list[str]:
        found = self.store.top_dirs_with(PARTITION_FILE)
        return [t for t in TABLES if t in found]

    # ----------------------------------------------------------------- DuckDB views
    @staticmethod
    def view_glob(table: str) -> str:
        """The glob of ``table``'s files relative to the warehouse root."""
        return f"{table}/**/{PARTITION_FILE}"

    def view_sql(self, table: str) -> str:
        return (
            f"CREATE OR REPLACE VIEW {table} AS SELECT * FROM "
            f"read_parquet({_sql_str(self.view_glob(table))}, "
            "hive_partitioning = false, union_by_name = true)"
        )

    def _marker(self, table: str) -> Path:
        return self.root / MARKER_DIR / f"{table}.view"

    @contextmanager
    def _catalog_lock(self, timeout_s: float) -> Iterator[None]:
        """The flock that serialises view creation among this warehouse's processes."""
        self.root.mkdir(parents=True, exist_ok=True)
        deadline = time.monotonic() + timeout_s
        with open(self.root / ".catalog.lock", "w") as fh:
            while True:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        raise WarehouseLockedError(
                            f"{self.root / '.catalog.lock'} held beyond {timeout_s:.0f} s"
                        ) from None
                    time.sleep(0.05)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def _connect(self, read_only: bool, timeout_s: float | None = None
                 ) -> duckdb.DuckDBPyConnection:
        """Open the catalogue with relative paths resolving against the warehouse root,
        retrying while another process holds DuckDB's file lock."""
        if "," in str(self.root):
            raise ValueError(f"a warehouse root may not contain ',' (DuckDB's file_search_path "
                             f"separator): {self.root}")
        timeout_s = self.lock_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        delay = 0.05
        while True:
            try:
                con = duckdb.connect(str(self.db_path), read_only=read_only)
                break
            except duckdb.IOException as exc:
                if "lock" not in str(exc).lower() or time.monotonic() > deadline:
                    raise WarehouseLockedError(
                        f"could not open {self.db_path} ({'read' if read_only else 'write'}): {exc}"
                    ) from exc
                time.sleep(max(0.0, min(delay, deadline - time.monotonic())))
                delay = min(delay * 2, 1.0)
        con.execute(f"SET file_search_path = {_sql_str(str(self.root))}")
        return con

    @staticmethod
    def _views(con: duckdb.DuckDBPyConnection) -> dict[str, str]:
        return dict(con.execute("select view_name, sql from duckdb_views() "
                                "where not internal").fetchall())

    def existing_views(self) -> set[str]:
        """The catalogue's views (object storage has no catalogue: none)."""
        if not self.is_local or not self.db_path.exists():
            return set()
        con = self._connect(read_only=True)
        try:
            return set(self._views(con))
        finally:
            con.close()

    def _stale(self, views: Mapping[str, str]) -> list[str]:
        """Tables with files whose view is missing or not over the root-relative glob (a
        catalogue from before relocatable views holds absolute globs)."""
        return [t for t in self.tables_with_data()
                if f"read_parquet({_sql_str(self.view_glob(t))}" not in views.get(t, "")]

    def _create_views(self, tables: list[str], timeout_s: float, skip_marked: bool) -> list[str]:
        """Create ``tables``' views under the flock, then mark them; returns those created.

        Without ``skip_marked`` the catalogue file is opened (so created) even for no tables.
        """
        with self._catalog_lock(timeout_s):
            todo = [t for t in tables if not (skip_marked and self._marker(t).exists())]
            if skip_marked and not todo:
                return []  # another writer made them while this one waited for the flock
            con = self._connect(read_only=False, timeout_s=timeout_s)
            try:
                for table in todo:
                    con.execute(self.view_sql(table))
            finally:
                con.close()
            (self.root / MARKER_DIR).mkdir(exist_ok=True)
            for table in todo:
                self._marker(table).write_text(self.view_glob(table) + "\n")
            return todo

    def ensure_view(self, table: str) -> bool:
        """Make sure ``table`` has its view; True if it has, False if it is left pending.

        With the table's marker present this touches no DuckDB file. Otherwise it waits at most
        ``view_wait_s`` for the catalogue: a user's read-write connection leaves the view pending
        (logged) for the next :meth:`query`/:meth:`refresh_views`, never an error. In object
        storage there is nothing to create (each query session makes its own views).
        """
        if not self.is_local or self._marker(table).exists():
            return True
        try:
            self._create_views([table], self.view_wait_s, skip_marked=True)
            return True
        except (WarehouseLockedError, duckdb.Error) as exc:  # the file holds the data: never fail
            log.warning("view of %s pending (the catalogue is locked); the next query creates "
                        "it: %s", table, exc)
            return False

    def refresh_views(self) -> list[str]:
        """(Re)create the view of every table that has at least one partition file (in object
        storage: only list them, there is no catalogue)."""
        tables = self.tables_with_data()
        if not self.is_local:
            return tables
        self._create_views(tables, self.lock_timeout_s, skip_marked=False)
        return tables

    def query(self, sql: str) -> tuple[list[str], list[tuple]]:
        """Run SQL read-only against the catalogue; returns (column names, rows).

        Views that are pending or built for another layout are (re)created first, so a copied
        warehouse, or one whose writes found the catalogue locked, answers from its own files.
        In object storage: :meth:`_query_session`.
        """
        if not self.is_local:
            return self._query_session(sql)
        if not self.root.is_dir():
            raise FileNotFoundError(
                f"no warehouse at {self.root}: run `dalek demo` or materialize assets first"
            )
        con = self._connect(read_only=True) if self.db_path.exists() else None
        if con is None or self._stale(self._views(con)):
            if con is not None:
                con.close()
            self.refresh_views()
            con = self._connect(read_only=True)
        try:
            cur = con.execute(sql)
            names = [d[0] for d in cur.description] if cur.description else []
            return names, cur.fetchall()
        finally:
            con.close()

    # ----------------------------------------------------------------- object storage
    def _snapshot(self, table: str) -> pa.Table:
        """Every partition of ``table``, each read whole (one GET), concatenated by column name
        (a column missing in older partitions reads as null, as ``union_by_name``)."""
        parts = self.partitions(table)
        with ThreadPoolExecutor(max_workers=S3_READERS) as pool:
            tables = list(pool.map(lambda p: self.read_arrow(table, p), parts))
        tables = [t.replace_schema_metadata(None) for t in tables]
        if not tables:
            return full_schema(table).empty_table()
        return pa.concat_tables(tables, promote_options="permissive")

    def _query_session(self, sql: str) -> tuple[list[str], list[tuple]]:
        """``query`` over object storage: a private read-only DuckDB session in which each table
        that ``sql`` names and that has data is a view of its partitions as read now.

        The session's database is an empty file in a temporary folder opened read-only, so the
        SQL is read-only as locally (``CREATE TABLE`` fails); memory holds the tables the SQL
        names, so a scan of a very large table is better done with ``pyarrow.dataset``.
        """
        with_data = self.tables_with_data()
        if not with_data:
            raise FileNotFoundError(f"no warehouse at {self.root} (no partition found): "
                                    "materialize assets into it first")
        try:
            named = {t.lower() for t in duckdb.get_table_names(sql)}
        except duckdb.Error:
            named = set()  # executing it reports the error
        with tempfile.TemporaryDirectory(prefix="dalek-sql-") as tmp:
            db = str(Path(tmp) / "session.duckdb")
            duckdb.connect(db).close()
            con = duckdb.connect(db, read_only=True)
            try:
                for table in (t for t in with_data if t in named):
                    con.register(table, self._snapshot(table))
                cur = con.execute(sql)
                names = [d[0] for d in cur.description] if cur.description else []
                return names, cur.fetchall()
            finally:
                con.close()
