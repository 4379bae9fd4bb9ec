"""Tracking a camera-day carries tracks across contiguous segments and ends them at long gaps;
it tracks treeline-masked detections (the points keep the flag) and skips FFC frames' detections
(the frames stay tracker steps)."""

from datetime import UTC, date, datetime, timedelta

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.ids import camera_day_id_base
from dalek_assets.reconstruction.sort import SortParams
from dalek_assets.reconstruction.tracking import track_camera_day
from dalek_assets.reconstruction.trajectories import summarize_tracks
from dalek_assets.site import load_site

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
            rows.append((seg.file_name, k, t, x, 100.0, x + 6, 104.0, det_id, False, False))
            det_id += 1
    return pd.DataFrame(rows, columns=["segment", "frame_index", "timestamp", "x1", "y1",
                                       "x2", "y2", "detection_id", "masked", "ffc"])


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


def test_a_track_through_the_treeline_mask_keeps_one_id_and_the_flag():
    # The object's boxes in frames 10-19 touch the treeline: they are tracked like the others
    # (SORT sees every detection) and their points say so.
    t0 = DAY_START + timedelta(hours=3)
    segs = segments([t0])
    det = moving_object(segs)
    det["masked"] = det["frame_index"].between(10, 19)
    pts = track_camera_day(det, segs, 1, DAY, DAY_START, FPS)
    assert pts["track_id"].nunique() == 1
    assert len(pts) == 50  # every frame: warm-up output, then a streak never broken
    assert pts["masked"].sum() == 10
    flags = det.set_index("detection_id")["masked"]
    assert (pts["masked"].to_numpy() == flags.loc[pts["detection_id"]].to_numpy()).all()
    # Dropping the masked detections first (the old rule) broke the track's output: after the
    # 10-frame hole SORT hides it until 3 new hits, so frames 20 and 21 were lost too.
    old = track_camera_day(det[~det["masked"]], segs, 1, DAY, DAY_START, FPS)
    assert len(old) == 38


def test_ffc_frames_are_empty_steps_and_their_detections_are_not_tracked():
    t0 = DAY_START + timedelta(hours=4)
    segs = segments([t0])
    det = moving_object(segs)
    # FFC in frames 20-26: the frozen image repeats frame 19, so the detector sees the object
    # standing still at frame 19's place.
    ffc = det["frame_index"].between(20, 26)
    frozen = det.loc[det["frame_index"] == 19, ["x1", "x2"]].to_numpy()
    det.loc[ffc, ["x1", "x2"]] = np.repeat(frozen, ffc.sum(), axis=0)
    det["ffc"] = ffc
    pts = track_camera_day(det, segs, 1, DAY, DAY_START, FPS)
    assert pts["track_id"].nunique() == 1  # the FFC frames were coasted through: same id
    assert not set(pts["detection_id"]) & set(det.loc[ffc, "detection_id"])
    # By hand: frames 0-19 reported; 20-26 are steps without detections (the track coasts,
    # its hit streak resets); 27, 28 rebuild the streak (SORT's min_hits output rule) and the
    # track is reported again from frame 29.
    first = pts["frame"].iloc[0]
    assert list(pts["frame"] - first) == list(range(20)) + list(range(29, 50))
    # The prediction counted the FFC frames: the first point after them is where the object is.
    after = pts[pts["frame"] - first == 29].iloc[0]
    assert after["x1"] == pytest.approx(10 + 29, abs=0.5)


def test_detections_on_ffc_frames_alone_make_no_track():
    # The bug this fixes: the FFC square's still copies made a 4-point "trajectory".
    segs = segments([DAY_START + timedelta(hours=5)])
    det = moving_object(segs, speed=0.0).iloc[:8].copy()
    det["ffc"] = True
    assert track_camera_day(det, segs, 1, DAY, DAY_START, FPS).empty
    det["ffc"] = False
    assert len(track_camera_day(det, segs, 1, DAY, DAY_START, FPS)) == 8


def test_detections_must_say_masked_and_ffc():
    segs = segments([DAY_START])
    with pytest.raises(ValueError, match="ffc"):
        track_camera_day(moving_object(segs).drop(columns="ffc"), segs, 1, DAY, DAY_START, FPS)


def points(track_id, xy, masked):
    x, y = np.asarray(xy, float).T
    n = len(x)
    return pd.DataFrame({
        "track_id": track_id, "frame": np.arange(n),
        "timestamp": pd.Timestamp("2024-01-15T06:00Z") + pd.to_timedelta(np.arange(n) / FPS,
                                                                          unit="s"),
        "x1": x - 2, "y1": y - 2, "x2": x + 2, "y2": y + 2, "masked": masked})


def test_trajectory_figures_in_full_and_over_the_sky_points():
    model = site_cameras(load_site())[1]
    # Track 1 dips behind a treeline spire: points 3-5 are masked (a V of 4 px depth).
    xy = [(300, 200), (301, 200), (302, 200), (303, 204), (304, 208), (305, 204), (306, 200),
          (307, 200)]
    masked = [False, False, False, True, True, True, False, False]
    # Track 2 never leaves the treeline.
    p = pd.concat([points(1, xy, masked), points(2, [(100, 500), (103, 504)], [True, True])])
    t = summarize_tracks(p, model).set_index("track_id")
    one, two = t.loc[1], t.loc[2]
    assert (one["points"], one["sky_points"]) == (8, 5)
    assert one["path_length_px"] == pytest.approx(3 + 4 * np.hypot(1, 4))
    assert one["sky_path_length_px"] == pytest.approx(2 + 4 + 1)  # 302 -> 306 in one step
    assert one["start_end_px"] == one["sky_start_end_px"] == pytest.approx(7)
    rays = model.pixel_to_ray(np.array([300.0, 301, 302, 306, 307]), np.full(5, 200.0))
    steps = np.degrees(np.arccos(np.clip((rays[1:] * rays[:-1]).sum(1), -1, 1)))
    assert one["sky_path_length_deg"] == pytest.approx(steps.sum(), rel=1e-4)
    assert one["sky_path_length_deg"] < one["path_length_deg"]
    assert one["duration_s"] == pytest.approx(0.7)
    assert (two["points"], two["sky_points"]) == (2, 0)
    assert two["path_length_px"] == pytest.approx(5.0)
    assert np.isnan(two["sky_path_length_px"]) and np.isnan(two["sky_start_end_deg"])
