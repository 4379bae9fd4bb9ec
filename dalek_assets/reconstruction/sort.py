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

# Constant-velocity model with dt = 1 frame, measurement of (u, v, s, r).
F = np.eye(7)
F[0, 4] = F[1, 5] = F[2, 6] = 1.0
H = np.eye(4, 7)
P0 = np.diag([10.0, 10.0, 10.0, 10.0, 1e4, 1e4, 1e4])
Q = np.diag([1.0, 1.0, 1.0, 1.0, 1e-2, 1e-2, 1e-4])
R = np.diag([1.0, 1.0, 10.0, 10.0])

# The block form used by :class:`Sort`: the fields (rows) of its state table, a column per track.
_PU, _PS, _PR = 7, 10, 13  # (a, b, c) of the (u, u') block (shared by (v, v')), of (s, s'); r
_TSU, _AGE, _HITS, _STREAK, _ID, _DET = 14, 15, 16, 17, 18, 19  # _DET: this frame's detection
_NCOL = 20
_A, _B, _C = slice(_PU, _PR, 3), slice(_PU + 1, _PR, 3), slice(_PU + 2, _PR, 3)  # both blocks
_R_POS = np.array([[R[0, 0]], [R[2, 2]]])


def _predict_map() -> tuple[np.ndarray, np.ndarray]:
    """The predict step on fields 0.._AGE as new = M @ old + q: x <- F x; per 2x2 covariance
    block [[a, b], [b, c]] of (pos, vel): F P F' + Q = [[a + 2b + c + q_pos, b + c],
    [., c + q_vel]]; r's variance + Q_rr; time since update and age + 1."""
    n = _AGE + 1
    M, q = np.eye(n), np.zeros((n, 1))
    M[0, 4] = M[1, 5] = M[2, 6] = 1.0
    for blk, (qp, qv) in ((_PU, (Q[0, 0], Q[4, 4])), (_PS, (Q[2, 2], Q[6, 6]))):
        a, b, c = blk, blk + 1, blk + 2
        M[a, b], M[a, c], M[b, c] = 2.0, 1.0, 1.0
        q[a, 0], q[c, 0] = qp, qv
    q[_PR, 0], q[_TSU, 0], q[_AGE, 0] = Q[3, 3], 1.0, 1.0
    return M, q


_N_PREDICT = _AGE + 1
_PREDICT_M, _PREDICT_Q = _predict_map()
_P0_BLOCKS = np.array([[P0[0, 0]], [P0[0, 4]], [P0[4, 4]], [P0[2, 2]], [P0[2, 6]], [P0[6, 6]]])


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
    return _boxes(np.asarray(x, dtype=np.float64).T, 1.0).T


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of (x1, y1, x2, y2) boxes: rows ``a``, columns ``b``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return _iou(a[:, :4].T, b[:, :4].T)


def _match(iou: np.ndarray, iou_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """SORT's assignment on an IoU matrix: the pairs above the threshold if no row or column
    has two of them, else the Hungarian solution on -IoU; pairs below the threshold rejected.
    Returns (detection indices, track indices)."""
    above = iou > iou_threshold
    md, mt = np.nonzero(above)  # md sorted: unique rows <=> strictly increasing
    if len(md) and (len(md) == 1 or (md[1:] > md[:-1]).all()) and (
            np.bincount(mt).max() == 1):
        return md, mt
    from scipy.optimize import linear_sum_assignment  # lazily (start-up cost)
    md, mt = linear_sum_assignment(-iou)
    ok = iou[md, mt] >= iou_threshold
    return md[ok], mt[ok]


def associate(dets: np.ndarray, trks: np.ndarray, iou_threshold: float):
    """Original SORT association: (matches (k, 2) [det, trk], unmatched dets, unmatched trks)."""
    if len(trks) == 0 or len(dets) == 0:
        return (np.empty((0, 2), dtype=int), np.arange(len(dets)), np.arange(len(trks)))
    md, mt = _match(iou_matrix(dets, trks), iou_threshold)
    free_d = np.ones(len(dets), dtype=bool)
    free_d[md] = False
    free_t = np.ones(len(trks), dtype=bool)
    free_t[mt] = False
    return np.stack([md, mt], axis=1), np.flatnonzero(free_d), np.flatnonzero(free_t)


class Sort:
    """Online tracker: feed every frame's detections in order (an empty array for a frame with
    none) and get back the confirmed tracks of that frame.

    ``update(dets)`` takes an (n, >=4) array of (x1, y1, x2, y2[, ...]) boxes at their original
    size and returns an (m, 6) array of (x1, y1, x2, y2, track_id, det_index): the tracked box at
    its original size, the track's id (1, 2, ... in order of creation, as in the original) and the
    index of the detection that updated the track this frame.

    Why it is fast: P0, Q, R and H = [I4 | 0] are block-diagonal in the pairs (u, u'), (v, v'),
    (s, s') and the single r, and F couples only within them, so P keeps that structure forever:
    the 7x7 filter is three 2-state filters with a scalar measurement and a scalar one, in closed
    form (no matrix products or solves). (u, u') and (v, v') have the same P0, Q and R and are
    updated together, so they share one covariance. All tracks live in one field-major table
    (one contiguous row per field, :data:`_NCOL` fields, one column per track), so a frame costs
    a fixed few dozen whole-array operations whatever the number of tracks.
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
        self.T = np.empty((_NCOL, 0))
        # (x1, y1, x2, y2) -> scaled (x1, y1, x2, y2), centre (u, v), scaled (w, h).
        f = p.scale_factor
        lo, hi = (1.0 + f) / 2.0, (1.0 - f) / 2.0
        self._det_map = np.array([
            [lo, 0, hi, 0], [0, lo, 0, hi], [hi, 0, lo, 0], [0, hi, 0, lo],
            [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [-f, 0, f, 0], [0, -f, 0, f]])

    @property
    def tracks_created(self) -> int:
        """How many tracks this tracker has started (its ids run 1..tracks_created)."""
        return self._next_id

    @property
    def x(self) -> np.ndarray:
        """The live tracks' states [u, v, s, r, u', v', s'] (n, 7)."""
        return self.T[:7].T.copy()

    @property
    def P(self) -> np.ndarray:
        """The live tracks' full 7x7 covariances, rebuilt from the blocks (for inspection)."""
        P = np.zeros((self.T.shape[1], 7, 7))
        for (i, j), blk in (((0, 4), _PU), ((1, 5), _PU), ((2, 6), _PS)):
            P[:, i, i], P[:, i, j], P[:, j, j] = self.T[blk:blk + 3]
            P[:, j, i] = P[:, i, j]
        P[:, 3, 3] = self.T[_PR]
        return P

    def _predict(self) -> np.ndarray:
        """Step every track; returns the predicted boxes as (4, n) rows x1, y1, x2, y2."""
        T = self.T
        T[6, (T[6] + T[2]) <= 0] = 0.0
        T[_STREAK, T[_TSU] > 0] = 0.0
        # x <- F x, each P block <- F P F' + Q, r's variance + Q_rr, time since update and age
        # + 1: one affine map of the first fields (:data:`_PREDICT_M`, :data:`_PREDICT_Q`).
        T[:_N_PREDICT] = _PREDICT_M @ T[:_N_PREDICT] + _PREDICT_Q
        return _boxes(T, 1.0)

    def _update(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Kalman update of tracks ``idx`` with measurements ``z`` (4, k) rows u, v, s, r: per
        block S = a + R, K = (a, b) / S, x += K (z - x), P <- (I - K H) P. That equals
        filterpy's Joseph form for the optimal gain (the tests hold the two together)."""
        t = self.T[:, idx]
        a, b, c = t[_A], t[_B], t[_C]
        s = a + _R_POS
        ka, kb = a / s, b / s
        y = z - t[:4]
        t[0:2] += ka[0] * y[:2]  # u and v share the first block's gain
        t[4:6] += kb[0] * y[:2]
        t[2] += ka[1] * y[2]
        t[6] += kb[1] * y[2]
        c -= kb * b
        b -= ka * b
        a -= ka * a
        pr = t[_PR]
        kr = pr / (pr + R[3, 3])
        t[3] += kr * y[3]
        pr -= kr * pr
        t[_TSU] = 0.0
        t[_HITS:_STREAK + 1] += 1.0
        self.T[:, idx] = t

    def update(self, dets: np.ndarray | None = None) -> np.ndarray:
        p = self.params
        self.frame_count += 1
        n_trk = self.T.shape[1]
        if n_trk == 0 and (dets is None or len(dets) == 0):
            return np.empty((0, 6))  # nothing to predict, nothing to start: an idle frame
        d = np.empty((0, 4)) if dets is None else np.asarray(dets, dtype=np.float64)
        d = d.reshape(-1, d.shape[-1] if d.size else 4)[:, :4].T
        # The scaled boxes (what SORT tracks), centres and scaled sizes in one linear map, then
        # the measurements (u, v, s = w h, r = w / h).
        lin = self._det_map @ d
        boxes, wh = lin[:4], lin[6:]
        z = np.empty((4, d.shape[1]))
        z[:2] = lin[4:6]
        np.multiply(wh[0], wh[1], out=z[2])
        np.divide(wh[0], wh[1], out=z[3])

        predicted = self._predict()
        if not np.isfinite(predicted.sum()):  # a track whose area went negative: dropped
            finite = np.isfinite(predicted).all(axis=0)
            self.T = self.T[:, finite]
            predicted = predicted[:, finite]

        # Association as :func:`associate` (only the unmatched detections are needed here).
        T = self.T
        T[_DET] = -1.0
        n_det = boxes.shape[1]
        unmatched = np.arange(n_det)
        if T.shape[1] and n_det:
            md, mt = _match(_iou(boxes, predicted), p.iou_threshold)
            if len(md):
                self._update(mt, z[:, md])
                T[_DET, mt] = md
                free = np.ones(n_det, dtype=bool)
                free[md] = False
                unmatched = unmatched[free]

        if len(unmatched):
            n = len(unmatched)
            new = np.zeros((_NCOL, n))
            new[:4] = z[:, unmatched]
            new[_PU:_PR] = _P0_BLOCKS
            new[_PR] = P0[3, 3]
            new[_ID] = np.arange(self._next_id, self._next_id + n)
            new[_DET] = unmatched
            self._next_id += n
            T = self.T = np.concatenate([T, new], axis=1)

        out = T[_STREAK] >= p.min_hits
        if self.frame_count <= p.min_hits:
            out[:] = True
        out &= T[_TSU] < 1
        # The original walks its track list backwards when it collects the output.
        cols = T[:, out][:, ::-1]
        result = np.empty((cols.shape[1], 6))
        if cols.shape[1]:
            result[:, :4] = _boxes(cols, 1.0 / p.scale_factor).T
            result[:, 4] = cols[_ID] + 1.0
            result[:, 5] = cols[_DET]
        if (T[_TSU] > p.max_age).any():
            self.T = T[:, T[_TSU] <= p.max_age]
        return result


def _boxes(T: np.ndarray, scale: float) -> np.ndarray:
    """Boxes (4, n) x1, y1, x2, y2 of a field-major state table, width and height times
    ``scale``; NaN (through the square root) where the area or aspect is negative."""
    sr = T[2] * T[3]
    if sr.size == 0 or sr.min() > 0:
        w = np.sqrt(sr)
        h = T[2] / w
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.sqrt(sr)
            h = T[2] / w
    b = np.empty((4, T.shape[1]))
    half = b[2:]
    half[0], half[1] = w, h
    half *= 0.5 * scale
    np.subtract(T[:2], half, out=b[:2])
    half += T[:2]
    return b


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (4, n) and (4, m) box rows (field-major), as an (n, m) matrix; 0 where the union
    is not positive (then the intersection is 0 too: it needs two boxes of positive size)."""
    ax1, ay1, ax2, ay2 = a[:, :, None]
    bx1, by1, bx2, by2 = b[:, None, :]
    w = np.minimum(ax2, bx2)
    w -= np.maximum(ax1, bx1)
    np.maximum(w, 0.0, out=w)
    h = np.minimum(ay2, by2)
    h -= np.maximum(ay1, by1)
    np.maximum(h, 0.0, out=h)
    inter = w * h
    union = ((a[2] - a[0]) * (a[3] - a[1]))[:, None] + (b[2] - b[0]) * (b[3] - b[1])
    union -= inter
    np.maximum(union, 1e-300, out=union)
    inter /= union
    return inter
