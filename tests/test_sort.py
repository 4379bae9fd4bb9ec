"""SORT on hand-worked sequences, and the vectorised tracker against the one-filter-per-object
reference (the original algorithm) on random sequences."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dalek_assets.reconstruction.sort import Sort, SortParams, associate, iou_matrix, scale_boxes
from dalek_assets.reconstruction.sort_reference import ReferenceSort


def box(cx, cy, w=10.0, h=10.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def run(tracker, frames):
    """Feed frames (lists of boxes); return {frame: {track_id: (box, det_index)}}."""
    out = {}
    for f, dets in enumerate(frames, start=1):
        res = tracker.update(np.array(dets, dtype=float).reshape(-1, 4))
        out[f] = {int(r[4]): (r[:4], int(r[5])) for r in res}
    return out


def test_iou_and_scaling():
    a = np.array([box(0, 0, 10, 10)])
    b = np.array([box(5, 0, 10, 10), box(100, 100)])
    assert iou_matrix(a, b) == pytest.approx(np.array([[50 / 150, 0.0]]))
    s = scale_boxes(np.array([box(10, 20, 2, 4)]), 4.0)
    assert s[0] == pytest.approx(box(10, 20, 8, 16))
    assert scale_boxes(s, 0.25)[0] == pytest.approx(box(10, 20, 2, 4))


def test_association_greedy_and_hungarian():
    dets = np.array([box(0, 0), box(50, 0)])
    trks = np.array([box(52, 0), box(1, 0)])
    matches, ud, ut = associate(dets, trks, 0.3)
    assert sorted(map(tuple, matches)) == [(0, 1), (1, 0)] and len(ud) == len(ut) == 0
    # Ambiguous: one detection overlaps two tracks -> Hungarian picks the best total IoU.
    dets = np.array([box(0, 0), box(4, 0)])
    trks = np.array([box(3, 0), box(0.5, 0)])
    matches, _, _ = associate(dets, trks, 0.3)
    assert sorted(map(tuple, matches)) == [(0, 1), (1, 0)]
    # Below the threshold nothing matches.
    matches, ud, ut = associate(np.array([box(0, 0)]), np.array([box(9, 0)]), 0.3)
    assert len(matches) == 0 and list(ud) == [0] and list(ut) == [0]


def test_constant_velocity_object_keeps_one_id_and_is_tracked_closely():
    frames = [[box(100 + 3 * t, 200 + 1 * t)] for t in range(30)]
    out = run(Sort(scale_factor=1.0), frames)
    assert all(list(out[f]) == [1] for f in out)
    b, det = out[30][1]
    assert det == 0 and np.abs(b - np.array(box(187, 229))).max() < 0.5


def test_min_hits_gates_a_late_track():
    # Object A from frame 1; object B appears at frame 6. The first min_hits frames of the
    # sequence output everything (original rule frame_count <= min_hits); afterwards B needs
    # min_hits = 3 updates after the box that created it (frames 7, 8, 9): it shows at frame 9.
    frames = [[box(50, 50)] + ([box(300, 300)] if t >= 5 else []) for t in range(12)]
    out = run(Sort(scale_factor=1.0), frames)
    assert [sorted(out[f]) for f in (1, 2, 3)] == [[1], [1], [1]]
    assert [sorted(out[f]) for f in (6, 7, 8)] == [[1], [1], [1]]
    assert sorted(out[9]) == [1, 2] and sorted(out[12]) == [1, 2]


def test_a_missed_frame_keeps_the_id_but_resets_the_hit_streak():
    frames = [[box(100 + 2 * t, 100)] if t != 6 else [] for t in range(14)]
    out = run(Sort(scale_factor=1.0), frames)
    assert out[7] == {}  # missed: nothing is output for a track not updated this frame
    assert out[8] == {} and out[9] == {}  # back, but hit_streak restarts at 1, 2
    assert list(out[10]) == [1]  # same id after the miss, once hit_streak reaches 3
    assert list(out[14]) == [1]


def test_max_age_deletes_and_a_returning_object_gets_a_new_id():
    frames = [[box(100, 100)]] * 5 + [[]] * 3 + [[box(100, 100)]] * 5
    kept = run(Sort(max_age=3, scale_factor=1.0), frames)
    assert list(kept[13]) == [1]  # 3 missed frames <= max_age: the track survived
    frames = [[box(100, 100)]] * 5 + [[]] * 4 + [[box(100, 100)]] * 5
    dropped = run(Sort(max_age=3, scale_factor=1.0), frames)
    assert list(dropped[14]) == [2]  # 4 missed frames > max_age: deleted, new id


def test_crossing_objects_keep_their_ids():
    # A moves right, B moves left, 4 px apart vertically: they overlap around frame 16.
    frames = [[box(20 + 5 * t, 100), box(180 - 5 * t, 104)] for t in range(32)]
    out = run(Sort(scale_factor=1.0), frames)
    ids_left_to_right = {f: {tid: b[0] for tid, (b, _) in out[f].items()} for f in (5, 30)}
    a_id = min(ids_left_to_right[5], key=ids_left_to_right[5].get)  # A starts on the left
    assert ids_left_to_right[30][a_id] == max(ids_left_to_right[30].values())  # ends right
    assert sorted(out[30]) == [1, 2]


def test_scale_factor_bridges_tiny_boxes_that_never_overlap():
    # 2 px boxes moving 3 px per frame never overlap unscaled: every frame starts a new track
    # that is never confirmed, so after the first min_hits frames nothing is output at all.
    frames = [[box(100 + 3 * t, 100, 2, 2)] for t in range(10)]
    unscaled = run(Sort(scale_factor=1.0), frames)
    assert [sorted(unscaled[f]) for f in (1, 2, 3)] == [[1], [2], [3]]
    assert all(unscaled[f] == {} for f in range(4, 11))
    scaled = run(Sort(scale_factor=4.0), frames)
    assert {tid for f in scaled.values() for tid in f} == {1}
    b, _ = scaled[10][1]
    assert (b[2] - b[0]) == pytest.approx(2.0, abs=0.2)  # reported at the original size


boxes_strategy = st.lists(
    st.lists(
        st.tuples(st.floats(0, 600), st.floats(0, 480), st.floats(1, 40), st.floats(1, 40)),
        max_size=6,
    ),
    min_size=1,
    max_size=40,
)


@settings(max_examples=60, deadline=None)
@given(frames=boxes_strategy, scale=st.sampled_from([1.0, 4.0]), max_age=st.integers(1, 5))
def test_vectorised_sort_equals_reference_box_for_box_and_id_for_id(frames, scale, max_age):
    params = SortParams(max_age=max_age, min_hits=3, iou_threshold=0.3, scale_factor=scale)
    fast, ref = Sort(params), ReferenceSort(params)
    for dets in frames:
        d = np.array([[x, y, x + w, y + h] for x, y, w, h in dets], dtype=float).reshape(-1, 4)
        a, b = fast.update(d), ref.update(d)
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-6)


def test_smooth_random_walks_match_the_reference():
    rng = np.random.default_rng(3)
    n, frames = 20, 200
    pos = rng.uniform(50, 550, (n, 2))
    vel = rng.normal(0, 2, (n, 2))
    fast, ref = Sort(scale_factor=1.0), ReferenceSort(scale_factor=1.0)
    for _ in range(frames):
        pos += vel
        seen = rng.random(n) > 0.1
        d = np.array([box(x, y, 8, 6) for x, y in pos[seen]]).reshape(-1, 4)
        np.testing.assert_allclose(fast.update(d), ref.update(d), rtol=1e-9, atol=1e-6)
