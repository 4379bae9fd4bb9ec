"""SORT multi-object tracking (Bewley et al. 2016) with the paper's box scale factor.

Paper, "Benchmark for SORT on the Synthetic Video Dataset": max_age = 100 frames, min_hits = 3,
iou_threshold = 0.3, and scale_factor = 4, a multiplicative factor applied to every box's width
and height (about its centre) before tracking, so that the tiny boxes of distant aircraft still
overlap from one frame to the next when YOLOv5 misses a few frames; tracked boxes are reported at
their original size.

The algorithm is the original one, step for step: state x = [u, v, s, r, u', v', s'] (centre,
area, aspect ratio w/h, and the velocities of the first three), constant velocity with dt = 1
frame, the original P0, Q and R, IoU association (greedy when unambiguous, else the Hungarian
solution on -IoU), and the original output and deletion rules. Unlike the original, the Kalman
filters of all tracks are stepped together as stacked numpy arrays, which is what makes a busy
sky cheap; with scale_factor = 1 the output equals the one-filter-per-object reference
(:mod:`dalek_assets.reconstruction.sort_reference`) box for box and id for id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

# Constant-velocity model with dt = 1 frame, measurement of (u, v, s, r).
F = np.eye(7)
F[0, 4] = F[1, 5] = F[2, 6] = 1.0
H = np.eye(4, 7)
P0 = np.diag([10.0, 10.0, 10.0, 10.0, 1e4, 1e4, 1e4])
Q = np.diag([1.0, 1.0, 1.0, 1.0, 1e-2, 1e-2, 1e-4])
R = np.diag([1.0, 1.0, 10.0, 10.0])


@dataclass(frozen=True)
class SortParams:
    """The paper's SORT parameters (section "SORT parameter optimization")."""

    max_age: int = 100
    min_hits: int = 3
    iou_threshold: float = 0.3
    scale_factor: float = 4.0


def scale_boxes(boxes: np.ndarray, factor: float) -> np.ndarray:
    """Scale (x1, y1, x2, y2) boxes' width and height by ``factor`` about their centres."""
    boxes = np.array(boxes, dtype=np.float64)
    if factor != 1.0:
        c = (boxes[:, :2] + boxes[:, 2:4]) * 0.5
        half = (boxes[:, 2:4] - boxes[:, :2]) * (factor * 0.5)
        boxes[:, :2] = c - half
        boxes[:, 2:4] = c + half
    return boxes


def box_to_z(boxes: np.ndarray) -> np.ndarray:
    """(x1, y1, x2, y2) -> measurement (u, v, s = w h, r = w / h)."""
    z = np.empty((len(boxes), 4))
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    z[:, 0] = boxes[:, 0] + w / 2.0
    z[:, 1] = boxes[:, 1] + h / 2.0
    z[:, 2] = w * h
    z[:, 3] = w / h
    return z


def x_to_box(x: np.ndarray) -> np.ndarray:
    """State rows -> (x1, y1, x2, y2); NaN where the state has a non-positive area."""
    b = np.empty((len(x), 4))
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.sqrt(x[:, 2] * x[:, 3])
        h = x[:, 2] / w
    b[:, 0] = x[:, 0] - w / 2.0
    b[:, 1] = x[:, 1] - h / 2.0
    b[:, 2] = x[:, 0] + w / 2.0
    b[:, 3] = x[:, 1] + h / 2.0
    return b


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of (x1, y1, x2, y2) boxes: rows ``a``, columns ``b``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax1, ay1, ax2, ay2 = (a[:, i, None] for i in range(4))
    bx1, by1, bx2, by2 = (b[None, :, i] for i in range(4))
    w = np.maximum(np.minimum(ax2, bx2) - np.maximum(ax1, bx1), 0.0)
    h = np.maximum(np.minimum(ay2, by2) - np.maximum(ay1, by1), 0.0)
    inter = w * h
    union = (ax2 - ax1) * (ay2 - ay1) + (bx2 - bx1) * (by2 - by1) - inter
    out = np.zeros_like(inter)
    np.divide(inter, union, out=out, where=union > 0)
    return out


def associate(dets: np.ndarray, trks: np.ndarray, iou_threshold: float):
    """Original SORT association: (matches (k, 2) [det, trk], unmatched dets, unmatched trks)."""
    if len(trks) == 0 or len(dets) == 0:
        return (np.empty((0, 2), dtype=int), np.arange(len(dets)), np.arange(len(trks)))
    iou = iou_matrix(dets, trks)
    above = (iou > iou_threshold).astype(np.int32)
    if above.sum(1).max() == 1 and above.sum(0).max() == 1:
        pairs = np.stack(np.where(above), axis=1)
    else:
        rows, cols = linear_sum_assignment(-iou)
        pairs = np.stack([rows, cols], axis=1)
    matches = pairs[iou[pairs[:, 0], pairs[:, 1]] >= iou_threshold]
    free_d = np.ones(len(dets), dtype=bool)
    free_d[matches[:, 0]] = False
    free_t = np.ones(len(trks), dtype=bool)
    free_t[matches[:, 1]] = False
    return matches, np.flatnonzero(free_d), np.flatnonzero(free_t)


class Sort:
    """Online tracker: feed every frame's detections in order (an empty array for a frame with
    none) and get back the confirmed tracks of that frame.

    ``update(dets)`` takes an (n, >=4) array of (x1, y1, x2, y2[, ...]) boxes at their original
    size and returns an (m, 6) array of (x1, y1, x2, y2, track_id, det_index): the tracked box at
    its original size, the track's id (1, 2, ... in order of creation, as in the original) and the
    index of the detection that updated the track this frame.
    """

    def __init__(self, params: SortParams | None = None, **overrides):
        p = params or SortParams()
        if overrides:
            p = SortParams(**{**p.__dict__, **overrides})
        if p.scale_factor <= 0:
            raise ValueError(f"scale_factor must be positive, got {p.scale_factor}")
        self.params = p
        self.frame_count = 0
        self._next_id = 0
        self.x = np.empty((0, 7))
        self.P = np.empty((0, 7, 7))
        self.ids = np.empty(0, dtype=np.int64)
        self.time_since_update = np.empty(0, dtype=np.int64)
        self.hits = np.empty(0, dtype=np.int64)
        self.hit_streak = np.empty(0, dtype=np.int64)
        self.age = np.empty(0, dtype=np.int64)

    @property
    def tracks_created(self) -> int:
        """How many tracks this tracker has started (its ids run 1..tracks_created)."""
        return self._next_id

    def _keep(self, keep: np.ndarray) -> None:
        for name in ("x", "P", "ids", "time_since_update", "hits", "hit_streak", "age"):
            setattr(self, name, getattr(self, name)[keep])

    def _predict(self) -> np.ndarray:
        x, P = self.x, self.P
        x[(x[:, 6] + x[:, 2]) <= 0, 6] = 0.0
        # x <- F x and P <- F P F' + Q, with F = I plus the velocity coupling written as slices.
        x[:, :3] += x[:, 4:]
        P[:, :3, :] += P[:, 4:, :]
        P[:, :, :3] += P[:, :, 4:]
        P += Q
        self.age += 1
        self.hit_streak[self.time_since_update > 0] = 0
        self.time_since_update += 1
        return x_to_box(self.x)

    def _update(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Kalman update of tracks ``idx`` with measurements ``z``.

        H = [I4 | 0] turns the products with H into slices: P H' = P[:, :, :4] and
        H P H' = P[:, :4, :4]. The covariance update P - K H P equals filterpy's Joseph form
        for the optimal gain (the tests hold the two implementations together).
        """
        x, P = self.x[idx], self.P[idx]
        PHt = P[:, :, :4]
        K = np.linalg.solve(P[:, :4, :4] + R, np.swapaxes(PHt, 1, 2)).swapaxes(1, 2)
        self.x[idx] = x + (K @ (z - x[:, :4])[:, :, None])[:, :, 0]
        self.P[idx] = P - K @ P[:, :4, :]
        self.time_since_update[idx] = 0
        self.hits[idx] += 1
        self.hit_streak[idx] += 1

    def update(self, dets: np.ndarray | None = None) -> np.ndarray:
        p = self.params
        self.frame_count += 1
        if len(self.ids) == 0 and (dets is None or len(dets) == 0):
            return np.empty((0, 6))  # nothing to predict, nothing to start: an idle frame
        dets = np.empty((0, 4)) if dets is None else np.asarray(dets, dtype=np.float64)
        dets = scale_boxes(dets.reshape(-1, dets.shape[-1] if dets.size else 4)[:, :4],
                           p.scale_factor)

        predicted = self._predict()
        finite = np.isfinite(predicted).all(axis=1)
        if not finite.all():  # a track whose area went negative: the original drops it
            self._keep(finite)
            predicted = predicted[finite]

        matches, unmatched_d, _ = associate(dets, predicted, p.iou_threshold)
        det_of_track = np.full(len(self.ids), -1, dtype=np.int64)
        if len(matches):
            self._update(matches[:, 1], box_to_z(dets[matches[:, 0]]))
            det_of_track[matches[:, 1]] = matches[:, 0]

        if len(unmatched_d):
            n = len(unmatched_d)
            x_new = np.zeros((n, 7))
            x_new[:, :4] = box_to_z(dets[unmatched_d])
            self.x = np.concatenate([self.x, x_new])
            self.P = np.concatenate([self.P, np.broadcast_to(P0, (n, 7, 7))])
            self.ids = np.concatenate([self.ids, self._next_id + np.arange(n)])
            self._next_id += n
            zeros = np.zeros(n, dtype=np.int64)
            self.time_since_update = np.concatenate([self.time_since_update, zeros])
            self.hits = np.concatenate([self.hits, zeros])
            self.hit_streak = np.concatenate([self.hit_streak, zeros])
            self.age = np.concatenate([self.age, zeros])
            det_of_track = np.concatenate([det_of_track, unmatched_d])

        out = (self.time_since_update < 1) & (
            (self.hit_streak >= p.min_hits) | (self.frame_count <= p.min_hits))
        boxes = scale_boxes(x_to_box(self.x[out]), 1.0 / p.scale_factor)
        # The original walks its track list backwards when it collects the output.
        order = np.arange(out.sum())[::-1]
        result = np.concatenate(
            [boxes[order], (self.ids[out][order] + 1)[:, None],
             det_of_track[out][order][:, None]], axis=1)
        alive = self.time_since_update <= p.max_age
        if not alive.all():
            self._keep(alive)
        return result
