"""Tracking a camera-day carries tracks across contiguous segments and ends them at long gaps."""

from datetime import UTC, date, datetime, timedelta

import pandas as pd

from dalek_assets.ids import camera_day_id_base
from dalek_assets.reconstruction.sort import SortParams
from dalek_assets.reconstruction.tracking import track_camera_day

DAY = date(2024, 1, 15)
DAY_START = datetime(2024, 1, 15, 5, tzinfo=UTC)  # local midnight (EST)
FPS = 10.0


def segments(starts, frames=50):
    return pd.DataFrame({
        "file_name": [f"seg{i}.mp4" for i in range(len(starts))],
        "start_utc": pd.to_datetime(starts, utc=True),
        "frame_count": [frames] * len(starts),
    })


def moving_object(segs, speed=1.0):
    rows, det_id = [], 0
    for seg in segs.itertuples():
        for k in range(seg.frame_count):
            t = seg.start_utc + timedelta(seconds=k / FPS)
            x = 10 + speed * (t - segs["start_utc"].iloc[0]).total_seconds() * FPS
            rows.append((seg.file_name, k, t, x, 100.0, x + 6, 104.0, det_id))
            det_id += 1
    return pd.DataFrame(rows, columns=["segment", "frame_index", "timestamp", "x1", "y1",
                                       "x2", "y2", "detection_id"])


def test_a_track_continues_into_the_next_segment():
    t0 = DAY_START + timedelta(hours=1)
    segs = segments([t0, t0 + timedelta(seconds=5)])  # 50 frames = 5 s: contiguous
    pts = track_camera_day(moving_object(segs), segs, 1, DAY, DAY_START, FPS)
    assert pts["track_id"].nunique() == 1
    assert pts["track_id"].iloc[0] == camera_day_id_base(1, DAY) + 1 == 1_2024_0115_0000001
    assert set(pts["segment"]) == {"seg0.mp4", "seg1.mp4"}
    assert pts["frame"].is_monotonic_increasing
    assert pts["frame"].iloc[0] == 3600 * 10  # frames since local midnight
    # Every point points back at the detection that updated the track.
    assert pts["detection_id"].is_unique


def test_a_short_gap_is_bridged_and_a_long_gap_ends_the_track():
    t0 = DAY_START + timedelta(hours=2)
    short = segments([t0, t0 + timedelta(seconds=5 + 3)])  # 30-frame gap < max_age 100
    pts = track_camera_day(moving_object(short), short, 1, DAY, DAY_START, FPS)
    assert pts["track_id"].nunique() == 1
    long = segments([t0, t0 + timedelta(seconds=5 + 20)])  # 200-frame gap > max_age
    pts = track_camera_day(moving_object(long), long, 1, DAY, DAY_START, FPS)
    assert pts["track_id"].nunique() == 2
    assert pts.groupby("track_id")["segment"].nunique().max() == 1


def test_no_detections_no_tracks():
    segs = segments([DAY_START])
    empty = moving_object(segs).iloc[:0]
    assert track_camera_day(empty, segs, 2, DAY, DAY_START, FPS, SortParams()).empty
