"""Reference SORT: one filterpy Kalman filter per object, written as plainly as the algorithm of
Bewley et al. (2016) reads.

It is the yardstick of :mod:`dalek_assets.reconstruction.sort` (which steps all filters at once):
the tests require both to give the same boxes and ids, and ``benchmarks/track.py`` measures how
much faster the vectorised one is. Not used by the pipeline.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from dalek_assets.reconstruction.sort import (
    P0,
    F,
    H,
    Q,
    R,
    SortParams,
    associate,
    box_to_z,
    scale_boxes,
    x_to_box,
)


class _Track:
    def __init__(self, box: np.ndarray, track_id: int):
        self.kf = KalmanFilter(dim_x=7, dim_z=4)
        self.kf.F, self.kf.H = F.copy(), H.copy()
        self.kf.P, self.kf.Q, self.kf.R = P0.copy(), Q.copy(), R.copy()
        self.kf.x[:4, 0] = box_to_z(box[None, :4])[0]
        self.id = track_id
        self.time_since_update = 0
        self.hits = 0
        self.hit_streak = 0
        self.age = 0

    def predict(self) -> np.ndarray:
        if self.kf.x[6, 0] + self.kf.x[2, 0] <= 0:
            self.kf.x[6, 0] = 0.0
        self.kf.predict()
        self.age += 1
        if self.time_since_update > 0:
            self.hit_streak = 0
        self.time_since_update += 1
        return self.state()

    def update(self, box: np.ndarray) -> None:
        self.time_since_update = 0
        self.hits += 1
        self.hit_streak += 1
        self.kf.update(box_to_z(box[None, :4])[0])

    def state(self) -> np.ndarray:
        return x_to_box(self.kf.x[:, 0][None, :])[0]


class ReferenceSort:
    """Same interface and output as :class:`~dalek_assets.reconstruction.sort.Sort`."""

    def __init__(self, params: SortParams | None = None, **overrides):
        p = params or SortParams()
        self.params = SortParams(**{**p.__dict__, **overrides}) if overrides else p
        self.tracks: list[_Track] = []
        self.frame_count = 0
        self._next_id = 0

    def update(self, dets: np.ndarray | None = None) -> np.ndarray:
        p = self.params
        self.frame_count += 1
        dets = np.empty((0, 4)) if dets is None or len(dets) == 0 else np.asarray(dets, float)
        dets = scale_boxes(dets[:, :4], p.scale_factor)
        predicted = []
        for track in list(self.tracks):
            box = track.predict()
            if np.isfinite(box).all():
                predicted.append(box)
            else:
                self.tracks.remove(track)
        trks = np.array(predicted).reshape(-1, 4)
        matches, unmatched_d, _ = associate(dets, trks, p.iou_threshold)
        came_from = {}
        for d, t in matches:
            self.tracks[t].update(dets[d])
            came_from[id(self.tracks[t])] = d
        for d in unmatched_d:
            track = _Track(dets[d], self._next_id)
            self._next_id += 1
            self.tracks.append(track)
            came_from[id(track)] = d
        out = []
        for track in reversed(self.tracks):
            if track.time_since_update < 1 and (
                track.hit_streak >= p.min_hits or self.frame_count <= p.min_hits
            ):
                box = scale_boxes(track.state()[None, :], 1.0 / p.scale_factor)[0]
                out.append([*box, track.id + 1, came_from.get(id(track), -1)])
        self.tracks = [t for t in self.tracks if t.time_since_update <= p.max_age]
        return np.array(out, dtype=float).reshape(-1, 6)
