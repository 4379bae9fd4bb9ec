"""What a partition must satisfy before anything downstream may read it.

Pure functions of a partition's rows (as stored) returning the problems found, each a sentence
with examples; an empty list means the partition passed. The Dagster asset checks
(:mod:`dalek_assets.defs.checks`) are thin wrappers: ``schema`` (columns, types, partition keys),
``keys`` (ids unique, inside the camera-day's id block, references that resolve) and ``ranges``
(boxes inside the image, scores in [0, 1], times inside the local day, non-negative counts and
efficiencies). They are blocking: a partition that fails one stops the run before the next stage
reads it.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import date, datetime, timedelta

import numpy as np
import pandas as pd
import pyarrow as pa

from dalek_assets.ids import in_block
from dalek_assets.ingest.probe import STATUSES
from dalek_assets.warehouse.tables import full_schema

#: How far past the local day's end a detection may lie: a segment starting just before midnight
#: belongs to its start's day and runs on for one segment length (plus a few seconds of clock).
SEGMENT_SLACK = timedelta(minutes=6)
#: Boxes may touch the image border: pixel centres are integers, so the image spans
#: [-0.5, width - 0.5]; allow float32 rounding.
_EDGE_TOL = 1e-3
_EXAMPLES = 3


def _problem(what: str, bad: Iterable, total: int) -> list[str]:
    bad = list(bad)
    if not bad:
        return []
    shown = ", ".join(str(b) for b in bad[:_EXAMPLES])
    return [f"{what}: {len(bad)} of {total} (e.g. {shown})"]


def schema_problems(table: str, schema: pa.Schema, df: pd.DataFrame,
                    partition: dict[str, object]) -> list[str]:
    """The stored schema is the table's, and every row carries the partition's keys."""
    problems = []
    expected = full_schema(table)
    if schema.names != expected.names:
        problems.append(f"columns {schema.names} != expected {expected.names}")
    else:
        wrong = [f"{f.name}: {f.type} (expected {expected.field(f.name).type})"
                 for f in schema if f.type != expected.field(f.name).type]
        problems += [f"column types differ: {'; '.join(wrong)}"] if wrong else []
    for key, value in partition.items():
        if key in df.columns and len(df):
            is_date = pa.types.is_date(expected.field(key).type)
            is_text = pa.types.is_string(expected.field(key).type)
            want = value if is_date or is_text else int(value)
            got = df[key]
            if is_date:
                got = pd.to_datetime(got).dt.date
            bad = df.index[got != want]
            problems += _problem(f"rows whose {key} is not {want}", bad, len(df))
    return problems


def _duplicates(values: pd.Series) -> list:
    return values[values.duplicated()].unique().tolist()


def _boxes_outside(df: pd.DataFrame, width: int, height: int) -> list:
    x1, y1, x2, y2 = (df[c].to_numpy(np.float64) for c in ("x1", "y1", "x2", "y2"))
    lo, hx, hy = -0.5 - _EDGE_TOL, width - 0.5 + _EDGE_TOL, height - 0.5 + _EDGE_TOL
    with np.errstate(invalid="ignore"):
        ok = ((x1 >= lo) & (y1 >= lo) & (x2 <= hx) & (y2 <= hy) & (x1 <= x2) & (y1 <= y2))
    return [f"({a:.1f}, {b:.1f}, {c:.1f}, {d:.1f})"
            for a, b, c, d in zip(x1[~ok], y1[~ok], x2[~ok], y2[~ok], strict=True)]


def _times_outside(times: pd.Series, day_start: datetime, day_end: datetime,
                   slack: timedelta = timedelta(0)) -> list:
    t = pd.to_datetime(times, utc=True)
    bad = t[(t < pd.Timestamp(day_start)) | (t >= pd.Timestamp(day_end + slack))]
    return [x.isoformat() for x in bad]


def video_segments_problems(df: pd.DataFrame, width: int, height: int,
                            day_start: datetime, day_end: datetime) -> dict[str, list[str]]:
    n = len(df)
    keys = _problem("duplicate file names", _duplicates(df["file_name"]), n)
    ranges = _problem("unknown statuses", df.loc[~df["status"].isin(STATUSES), "status"], n)
    ok = df[df["status"] == "ok"]
    ranges += _problem("ok segments of another resolution",
                       ok.loc[(ok["width"] != width) | (ok["height"] != height), "file_name"], n)
    ranges += _problem("ok segments without frames", ok.loc[~(ok["frame_count"] > 0),
                                                           "file_name"], n)
    ranges += _problem("ok segments starting outside the local day",
                       _times_outside(ok["start_utc"], day_start, day_end), n)
    ranges += _problem("negative durations", df.loc[df["duration_s"] < 0, "file_name"], n)
    return {"keys": keys, "ranges": ranges}


def recording_efficiency_problems(df: pd.DataFrame) -> dict[str, list[str]]:
    keys = [] if len(df) == 1 else [f"{len(df)} rows, expected exactly one per camera-day"]
    ranges = []
    if len(df):
        eff, expected = df["efficiency"], df["expected_s"]
        ranges += _problem("negative efficiencies", eff[eff < 0], len(df))
        ranges += _problem("missing efficiency on a scheduled day",
                           eff[eff.isna() & (expected > 0)], len(df))
        ranges += _problem("segment counts that do not add up", df.index[
            df["segments_ok"] + df["segments_bad"] != df["segments_total"]], len(df))
        ranges += _problem("negative durations", df.index[
            (df["recorded_s"] < 0) | (df["expected_s"] < 0)], len(df))
    return {"keys": keys, "ranges": ranges}


def detections_problems(df: pd.DataFrame, camera: int, day: date, width: int, height: int,
                        day_start: datetime, day_end: datetime,
                        segments: Iterable[str]) -> dict[str, list[str]]:
    n = len(df)
    ids = df["detection_id"]
    keys = _problem("duplicate detection ids", _duplicates(ids), n)
    keys += _problem("detection ids outside the camera-day's id block",
                     ids[~in_block(ids, camera, day)], n)
    keys += _problem("detections of segments that are not ok in video_segments",
                     sorted(set(df["segment"]) - set(segments)), n)
    ranges = _problem("boxes outside the image", _boxes_outside(df, width, height), n)
    score = df["score"]
    ranges += _problem("scores outside [0, 1]", score[~((score >= 0) & (score <= 1))], n)
    ranges += _problem("timestamps outside the local day",
                       _times_outside(df["timestamp"], day_start, day_end, SEGMENT_SLACK), n)
    return {"keys": keys, "ranges": ranges}


def detection_segments_problems(df: pd.DataFrame, model_sha256: str) -> dict[str, list[str]]:
    n = len(df)
    keys = _problem("duplicate segments", _duplicates(df["segment"]), n)
    counts = ["frames_expected", "frames_read", "ffc_frames", "ffc_dropped", "decode_errors",
              "detections", "masked_detections"]
    negative = df.index[(df[counts] < 0).any(axis=1)]
    ranges = _problem("negative counts", df.loc[negative, "segment"], n)
    ranges += _problem("more FFC than read frames",
                       df.loc[df["ffc_frames"] > df["frames_read"], "segment"], n)
    listed = df["ffc_frame_indices"].map(len)
    ranges += _problem("FFC frame list disagrees with ffc_frames",
                       df.loc[listed != df["ffc_frames"], "segment"], n)
    ranges += _problem(f"rows of another model than {model_sha256[:12]}",
                       df.loc[df["model_sha256"] != model_sha256, "segment"], n)
    return {"keys": keys, "ranges": ranges}


def tracks_problems(df: pd.DataFrame, camera: int, day: date, width: int, height: int,
                    day_start: datetime, day_end: datetime,
                    detection_ids: Iterable[int]) -> dict[str, list[str]]:
    n = len(df)
    twice = df.loc[df.duplicated(["track_id", "frame"]), ["track_id", "frame"]]
    keys = _problem("duplicate (track, frame) points",
                    [f"{t}@{f}" for t, f in twice.itertuples(index=False)], n)
    keys += _problem("track ids outside the camera-day's id block",
                     df.loc[~in_block(df["track_id"], camera, day), "track_id"].unique(), n)
    keys += _problem("detection ids missing from detections",
                     df.loc[~df["detection_id"].isin(detection_ids), "detection_id"], n)
    ranges = _problem("track boxes not finite", df.index[
        ~np.isfinite(df[["x1", "y1", "x2", "y2"]].to_numpy(np.float64)).all(axis=1)], n)
    ranges += _problem("timestamps outside the local day",
                       _times_outside(df["timestamp"], day_start, day_end, SEGMENT_SLACK), n)
    return {"keys": keys, "ranges": ranges}


def trajectories_problems(df: pd.DataFrame, track_ids: Iterable[int]) -> dict[str, list[str]]:
    n = len(df)
    keys = _problem("duplicate track ids", _duplicates(df["track_id"]), n)
    expected = set(track_ids)
    got = set(df["track_id"])
    keys += _problem("tracks without a trajectory row", sorted(expected - got), len(expected))
    keys += _problem("trajectories of unknown tracks", sorted(got - expected), n)
    ranges = _problem("trajectories with no points", df.loc[~(df["points"] >= 1), "track_id"], n)
    ranges += _problem("negative durations", df.loc[df["duration_s"] < 0, "track_id"], n)
    lengths = [c for c in df.columns if "length" in c or c.startswith("start_end")]
    negative = df.index[(df[lengths] < 0).any(axis=1)]
    ranges += _problem("negative lengths", df.loc[negative, "track_id"], n)
    return {"keys": keys, "ranges": ranges}


def stale_partitions(wh, table: str, upstream: Iterable[str], current=None) -> list[dict]:
    """Partitions of ``table`` whose recorded input data versions differ from the current ones.

    ``current(partition) -> {name: value}`` adds inputs that are not tables (e.g. the
    calibration in force). Reads only Parquet footers (``Warehouse.partition_info``), so a whole
    warehouse is cheap.
    """
    stale = []
    for partition in wh.partitions(table):
        info = wh.partition_info(table, partition) or {}
        recorded = info.get("inputs") or {}
        changed = []
        for name in upstream:
            now = wh.partition_info(name, partition)
            if now is None:
                changed.append(f"{name}: gone")
            elif recorded.get(name) != now["data_version"]:
                changed.append(f"{name}: {recorded.get(name)} -> {now['data_version']}")
        for name, now in (current(partition) if current else {}).items():
            if recorded.get(name) != now:
                changed.append(f"{name}: {recorded.get(name)} -> {now}")
        if changed:
            stale.append({**{k: str(v) for k, v in partition.items()}, "inputs": changed})
    return stale
