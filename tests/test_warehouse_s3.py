"""The warehouse in object storage (issue 13): a real S3 endpoint (moto's server over HTTP), the
same partitions, footers, data versions and SQL answers as a local warehouse, whole-object
replacement (a reader sees the old or the new partition, never half), and a Dagster
materialization of camera-day assets into ``s3://``."""

import threading
from datetime import date

import dagster as dg
import duckdb
import pandas as pd
import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq
import pytest

from dalek_assets.defs.checks import freshness_checks
from dalek_assets.defs.detection_assets import DetectorResource, detections
from dalek_assets.defs.ingest_assets import recording_efficiency, video_segments
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.defs.tracking_assets import TrackerResource, tracks, trajectories
from dalek_assets.warehouse.objectstore import S3Store
from dalek_assets.warehouse.store import VOLATILE, Lineage, Warehouse
from dalek_assets.warehouse.tables import placeholder_rows
from tests import s3server
from tests.conftest import DAY
from tests.test_detection_assets import ROWS
from tests.test_detector_onnx import constant_model
from tests.test_warehouse import efficiency_rows

s3_server, s3_env = s3server.s3_server, s3server.s3_env  # the fixtures, found by name
LIN = Lineage(run_id="run-s3", code_version="1")
P1 = {"camera": 1, "day": date(2024, 1, 1)}
P2 = {"camera": 2, "day": date(2024, 1, 2)}


def _stable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in df.columns if c in VOLATILE]).reset_index(drop=True)


def _fill(wh: Warehouse) -> dict:
    """The same writes into any warehouse: two camera-days, a rewrite, an empty partition, a
    site-wide table; returns the data versions written."""
    out = {}
    out["first"] = wh.write_partition("recording_efficiency", efficiency_rows(3, 0.5), P1, LIN)
    wh.write_partition("recording_efficiency", efficiency_rows(2, 0.25), P2, LIN)
    out["again"] = wh.write_partition("recording_efficiency", efficiency_rows(4, 0.75), P1, LIN)
    wh.write_partition("detection_segments", placeholder_rows("detection_segments", 1)[:0], P1,
                       LIN)
    wh.write_partition("weather_hourly", placeholder_rows("weather_hourly", 2),
                       {"day": "2024-01-01"}, LIN)
    wh.write_partition("adsb_daily_counts", placeholder_rows("adsb_daily_counts", 3), {}, LIN)
    return out


QUERIES = (
    "select camera, day, count(*), sum(efficiency), min(source) from recording_efficiency "
    "group by all order by all",
    "select count(*) from detection_segments",
    "select count(*), min(aircraft) from adsb_daily_counts",
    "select r.camera, count(*) from recording_efficiency r join weather_hourly w "
    "on r.day = w.day group by all order by all",
)


def test_an_s3_warehouse_matches_a_local_one(s3_env, tmp_path):
    s3, local = Warehouse(s3_env.uri("wh")), Warehouse(tmp_path / "wh")
    got, want = _fill(s3), _fill(local)
    assert s3.root.startswith("s3://") and s3.db_path is None
    assert got["again"].path == f"{s3.root}/recording_efficiency/camera=1/day=2024-01-01/" \
        "data.parquet"
    for key in got:
        assert got[key].data_version == want[key].data_version  # same bytes of content
    assert got["first"].data_version != got["again"].data_version
    assert s3.tables_with_data() == local.tables_with_data() == [
        "recording_efficiency", "detection_segments", "weather_hourly", "adsb_daily_counts"]
    assert s3.partitions("recording_efficiency") == local.partitions("recording_efficiency") \
        == [P1, P2]
    assert s3.partition_info("recording_efficiency", P1) == \
        local.partition_info("recording_efficiency", P1)
    assert s3.partition_info("recording_efficiency", P1)["rows"] == 4  # replaced, not appended
    assert s3.partition_info("recording_efficiency", {"camera": 3, "day": "2024-01-01"}) is None
    assert s3.source_of("recording_efficiency", P1) == local.source_of("recording_efficiency", P1)
    pd.testing.assert_frame_equal(_stable(s3.read_partition("recording_efficiency", P1)),
                                  _stable(local.read_partition("recording_efficiency", P1)))
    assert s3.has_partition("recording_efficiency", P2)
    assert not s3.has_partition("recording_efficiency", {"camera": 5, "day": "2024-01-01"})
    with pytest.raises(FileNotFoundError, match="has not been materialized"):
        s3.read_partition("recording_efficiency", {"camera": 5, "day": "2024-01-01"})
    for sql in QUERIES:
        assert s3.query(sql) == local.query(sql), sql
    assert s3.query(QUERIES[0])[1][0][2] == 4  # the rewrite left no duplicate rows
    # One object per partition: no temporary or marker objects, no catalogue file.
    assert s3_env.keys(s3.root) == [
        "adsb_daily_counts/data.parquet",
        "detection_segments/camera=1/day=2024-01-01/data.parquet",
        "recording_efficiency/camera=1/day=2024-01-01/data.parquet",
        "recording_efficiency/camera=2/day=2024-01-02/data.parquet",
        "weather_hourly/day=2024-01-01/data.parquet"]
    assert s3.partitions("adsb_daily_counts") == [{}]


def test_views_unite_partitions_by_column_name(s3_env, tmp_path):
    # A partition written before a column existed reads as null there, as union_by_name does
    # for the local views; the same older file is planted in both warehouses.
    s3, local = Warehouse(s3_env.uri("wh")), Warehouse(tmp_path / "wh")
    for wh in (s3, local):
        wh.write_partition("recording_efficiency", efficiency_rows(2, 0.5), P1, LIN)
    older = local.to_arrow("recording_efficiency", efficiency_rows(3, 0.1), P2, LIN)
    older = older.drop_columns(["source"])
    path = local.partition_path("recording_efficiency", P2)
    path.parent.mkdir(parents=True)
    pq.write_table(older, path)
    with s3_env.filesystem().open_output_stream(
            s3.partition_path("recording_efficiency", P2).removeprefix("s3://")) as out:
        out.write(path.read_bytes())
    sql = ("select camera, count(*), count(source), sum(efficiency) from recording_efficiency "
           "group by all order by all")
    assert s3.query(sql) == local.query(sql) == (
        ["camera", "count_star()", "count(\"source\")", "sum(efficiency)"],
        [(1, 2, 2, 1.0), (2, 3, 0, pytest.approx(0.3))])


def test_sql_is_read_only_and_an_empty_root_says_so(s3_env):
    wh = Warehouse(s3_env.uri("wh"))
    with pytest.raises(FileNotFoundError, match="no warehouse at s3://"):
        wh.query("select 1")
    wh.write_partition("recording_efficiency", efficiency_rows(1), P1, LIN)
    with pytest.raises(duckdb.Error):
        wh.query("create table hack as select 1")
    with pytest.raises(duckdb.CatalogException):
        wh.query("select * from detections")  # no data: no view, as locally
    assert wh.query("select count(*) from Recording_Efficiency")[1] == [(1,)]


def test_a_reader_during_rewrites_sees_the_old_or_the_new_partition(s3_env):
    # One writer replaces a partition 30 times, alternating a 5-row and a 2000-row version (so
    # the objects differ in size); readers at the same time never see anything else, nor a
    # missing partition (S3 has no window between a delete and a create: there is none).
    root = s3_env.uri("wh")
    writer = Warehouse(root)
    versions = {5: 0.125, 2000: 0.75}
    writer.write_partition("recording_efficiency", efficiency_rows(5, 0.125), P1, LIN)
    done, seen, errors = threading.Event(), [], []

    def write():
        try:
            for i in range(30):
                n = 2000 if i % 2 == 0 else 5
                writer.write_partition("recording_efficiency", efficiency_rows(n, versions[n]),
                                       P1, Lineage(f"r{i}", "1"))
        except Exception as exc:  # reported below
            errors.append(exc)
        finally:
            done.set()

    def read():
        wh = Warehouse(root)  # its own client
        try:
            while not done.is_set():
                df = wh.read_partition("recording_efficiency", P1)
                seen.append((len(df), frozenset(df["efficiency"])))
                info = wh.partition_info("recording_efficiency", P1)
                seen.append((info["rows"], None))
                (count, low, high), = wh.query("select count(*), min(efficiency), "
                                               "max(efficiency) from recording_efficiency")[1]
                seen.append((count, frozenset({low, high})))
        except Exception as exc:
            errors.append(exc)

    threads = [threading.Thread(target=write), *(threading.Thread(target=read) for _ in "ab")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    assert len(seen) >= 6
    for n, values in seen:
        assert n in versions and values in (None, frozenset({versions[n]})), (n, values)
    assert {n for n, _ in seen} == {5, 2000}  # both versions were read while rewriting


class _ReplaceOnOpen(pafs.FileSystemHandler):
    """A pyarrow filesystem over the server that, the first time a file is opened for reading,
    replaces it with ``new`` right after the open (its HEAD) and before the read (its GET): the
    race a real rewrite can win."""

    def __init__(self, fs: pafs.FileSystem, new: bytes):
        self.fs, self.new, self.opened = fs, new, 0

    def open_input_file(self, path):
        fh = self.fs.open_input_file(path)
        self.opened += 1
        if self.opened == 1:
            with self.fs.open_output_stream(path) as out:
                out.write(self.new)
        return fh

    def get_type_name(self):
        return "replace-on-open"

    def get_file_info(self, paths):
        return self.fs.get_file_info(paths)

    def get_file_info_selector(self, selector):
        return self.fs.get_file_info(selector)

    def normalize_path(self, path):
        return path

    def create_dir(self, *a): raise NotImplementedError
    def delete_dir(self, *a): raise NotImplementedError
    def delete_dir_contents(self, *a): raise NotImplementedError
    def delete_root_dir_contents(self): raise NotImplementedError
    def delete_file(self, *a): raise NotImplementedError
    def move(self, *a): raise NotImplementedError
    def copy_file(self, *a): raise NotImplementedError
    def open_input_stream(self, path): return self.fs.open_input_stream(path)
    def open_output_stream(self, path, metadata): raise NotImplementedError
    def open_append_stream(self, path, metadata): raise NotImplementedError


@pytest.mark.parametrize("old_rows, new_rows", [(5, 2000), (2000, 5)])
def test_a_read_that_races_a_replace_reads_the_new_partition_whole(s3_env, old_rows, new_rows):
    # The object grows (the GET of the old size gets a prefix of the new file) or shrinks (the
    # GET comes back short): either way the first attempt is refused and the second reads the
    # new version whole.
    wh = Warehouse(s3_env.uri("wh"))
    wh.write_partition("recording_efficiency", efficiency_rows(old_rows, 0.25), P1, LIN)
    rel = "recording_efficiency/camera=1/day=2024-01-01/data.parquet"
    new = wh.to_arrow("recording_efficiency", efficiency_rows(new_rows, 0.5), P1, LIN)
    sink = pa.BufferOutputStream()
    pq.write_table(new, sink)
    handler = _ReplaceOnOpen(s3_env.filesystem(), sink.getvalue().to_pybytes())
    racing = S3Store(wh.root, fs=pafs.PyFileSystem(handler))
    table = racing.read_table(rel)
    assert handler.opened == 2  # refused once, read again
    assert table.num_rows == new_rows and set(table.column("efficiency").to_pylist()) == {0.5}


@pytest.mark.slow  # 47 s on the shared 2-core machine (two materializations)
def test_camera_day_assets_materialize_into_s3_as_into_a_folder(s3_env, faulty_archive,
                                                                 tmp_path):
    # Ingest, detection (a real ONNX model with constant outputs), tracks and trajectories of one
    # camera-day, with their freshness checks, by a real Dagster instance: into s3:// and into a
    # folder, the same partitions with the same data versions and the same rows.
    model = tmp_path / "model.onnx"
    model.write_bytes(constant_model(ROWS, input_shape=("batch", 3, 512, 640),
                                     metadata={"stride": "8",
                                               "names": "{0: 'airplane', 1: 'bird'}"}))
    assets = [video_segments, recording_efficiency, detections, tracks, trajectories]
    checks = [c for c in freshness_checks()
              if {k.asset_key for k in c.check_keys} <= {k for a in assets for k in a.keys}]
    roots = {"s3": s3_env.uri("wh"), "local": str(tmp_path / "wh")}
    with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
        for name, root in roots.items():
            resources = {"site": SiteResource(),
                         "archive": ArchiveResource(root=str(faulty_archive)),
                         "warehouse": WarehouseResource(root=root),
                         "detector": DetectorResource(model_path=str(model)),
                         "tracker": TrackerResource()}
            result = dg.materialize([*assets, *checks], partition_key=f"1|{DAY}",
                                    instance=instance, resources=resources)
            assert result.success, name
            evaluations = result.get_asset_check_evaluations()
            assert evaluations and all(e.passed for e in evaluations), name
            if name == "s3":
                mat = instance.get_latest_materialization_event(
                    dg.AssetKey("trajectories")).asset_materialization
                assert mat.metadata["path"].value.startswith(root + "/trajectories/camera=1/")
    s3, local = Warehouse(roots["s3"]), Warehouse(roots["local"])
    tables = s3.tables_with_data()
    assert tables == local.tables_with_data() and len(tables) == 6  # + detection_segments
    part = {"camera": 1, "day": DAY}
    for table in tables:
        a, b = s3.partition_info(table, part), local.partition_info(table, part)
        assert a["data_version"] == b["data_version"] and a["rows"] == b["rows"], table
        assert a["inputs"] == b["inputs"], table
    assert s3.partition_info("detections", part)["rows"] == 120
    sql = ("select class_name, masked, count(*), count(distinct detection_id) from detections "
           "group by all order by all")
    assert s3.query(sql) == local.query(sql)
    assert s3.query("select count(*), sum(points) from trajectories") == \
        local.query("select count(*), sum(points) from trajectories")
