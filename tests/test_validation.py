"""The partition checks' pure functions: a good partition passes, each kind of bad one is named."""

from datetime import UTC, date, datetime, timedelta

import pandas as pd
import pyarrow as pa

from dalek_assets.ids import BLOCK, camera_day_id_base
from dalek_assets.ingest.schedule import local_day_bounds
from dalek_assets.site import load_site
from dalek_assets.warehouse.tables import full_schema
from dalek_assets.warehouse.validation import (
    detections_problems,
    recording_efficiency_problems,
    schema_problems,
    tracks_problems,
    trajectories_problems,
)

DAY = date(2024, 1, 10)
START, END = local_day_bounds(DAY, load_site().tz)
BASE = camera_day_id_base(1, DAY)
T0 = datetime(2024, 1, 10, 6, 0, tzinfo=UTC)


def _detections(n=3, **changes):
    df = pd.DataFrame({
        "detection_id": BASE + 1 + pd.RangeIndex(n), "segment": "a.mp4",
        "timestamp": [T0 + timedelta(seconds=i) for i in range(n)],
        "x1": 10.0, "y1": 10.0, "x2": 14.0, "y2": 13.0, "score": 0.5,
    })
    for col, (row, value) in changes.items():
        df.loc[row, col] = value
    return df


def _det(df):
    return detections_problems(df, 1, DAY, 640, 512, START, END, segments=["a.mp4"])


def test_good_detections_pass():
    assert _det(_detections()) == {"keys": [], "ranges": []}


def test_each_bad_detection_is_named():
    assert "duplicate detection ids" in _det(_detections(detection_id=(1, BASE + 1)))["keys"][0]
    wrapped = _det(_detections(detection_id=(2, BASE + BLOCK + 1)))["keys"][0]
    assert "outside the camera-day's id block" in wrapped
    assert "not ok in video_segments" in _det(_detections(segment=(0, "b.mp4")))["keys"][0]
    assert "boxes outside the image" in _det(_detections(x2=(0, 640.0)))["ranges"][0]
    assert _det(_detections(x2=(0, 639.5)))["ranges"] == []  # the last pixel's edge is inside
    assert "scores outside [0, 1]" in _det(_detections(score=(1, 1.5)))["ranges"][0]
    late = _det(_detections(timestamp=(0, END + timedelta(hours=1))))["ranges"][0]
    assert "timestamps outside the local day" in late


def test_tracks_must_point_at_existing_detections():
    tracks = pd.DataFrame({"track_id": [BASE + 1] * 2, "frame": [0, 1],
                           "timestamp": [T0, T0 + timedelta(seconds=0.1)],
                           "x1": 1.0, "y1": 1.0, "x2": 2.0, "y2": 2.0,
                           "detection_id": [BASE + 1, BASE + 2]})
    ok = tracks_problems(tracks, 1, DAY, 640, 512, START, END, detection_ids=[BASE + 1, BASE + 2])
    assert ok == {"keys": [], "ranges": []}
    missing = tracks_problems(tracks, 1, DAY, 640, 512, START, END, detection_ids=[BASE + 1])
    assert missing["keys"] == [f"detection ids missing from detections: 1 of 2 (e.g. {BASE + 2})"]


def test_trajectories_match_their_tracks():
    df = pd.DataFrame({"track_id": [BASE + 1], "points": [3], "duration_s": [1.0],
                       "path_length_px": [2.0], "start_end_px": [1.5]})
    assert trajectories_problems(df, [BASE + 1]) == {"keys": [], "ranges": []}
    assert "tracks without a trajectory row" in trajectories_problems(
        df, [BASE + 1, BASE + 2])["keys"][0]
    assert "negative lengths" in trajectories_problems(
        df.assign(path_length_px=-1.0), [BASE + 1])["ranges"][0]


def test_efficiency_must_be_one_non_negative_row():
    row = pd.DataFrame({"segments_total": [2], "segments_ok": [1], "segments_bad": [1],
                        "recorded_s": [300.0], "expected_s": [600.0], "efficiency": [0.5]})
    assert recording_efficiency_problems(row) == {"keys": [], "ranges": []}
    assert recording_efficiency_problems(pd.concat([row, row]))["keys"]
    assert "negative efficiencies" in recording_efficiency_problems(
        row.assign(efficiency=-0.1))["ranges"][0]


def test_schema_check_names_the_wrong_column():
    schema = full_schema("recording_efficiency")
    assert schema_problems("recording_efficiency", schema, pd.DataFrame(), {}) == []
    wrong = schema.set(schema.get_field_index("efficiency"), pa.field("efficiency", pa.string()))
    assert "efficiency: string (expected double)" in schema_problems(
        "recording_efficiency", wrong, pd.DataFrame(), {})[0]
    keys = pd.DataFrame({"camera": [1, 2], "day": [DAY, DAY]})
    assert "rows whose camera is not 1" in schema_problems(
        "recording_efficiency", schema, keys, {"camera": 1, "day": DAY})[0]
