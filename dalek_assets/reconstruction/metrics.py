"""Tracking metrics of the paper's section "Benchmark for SORT on the Synthetic Video Dataset":
CLEAR MOT (Bernardin & Stiefelhagen 2008), track quality (MT/PT/ML, FM) and the identity metrics
of Ristani et al. (2016), computed from ground-truth and hypothesis boxes frame by frame.

Inputs are DataFrames with columns ``frame, id, x, y, w, h`` (MOTChallenge: x, y the top-left
corner). A ground-truth box and a hypothesis box may match when their IoU is at least ``iou``
(0.5 in the paper).

Conventions, where the literature leaves a choice:

* Per-frame matching keeps each object's last correspondence while it is still valid, then
  solves the rest with the Hungarian algorithm maximising total IoU (CLEAR MOT).
* IDS: a matched ground-truth object whose hypothesis id differs from the one it was last
  matched to (in any earlier frame).
* FM: number of times a ground-truth trajectory goes from tracked to untracked and is tracked
  again later (an interruption); losing it for good at the end is not a fragmentation.
* MT / PT / ML: tracked for >= 80 %, 20-80 %, < 20 % of the frames it exists in.
* MOTP: we report ``motp`` = mean (1 - IoU) of the matches, the distance convention of the
  paper's table ``tab:synthetic_data_metrics_transposed`` (0.14 there; lower is better), and
  ``motp_overlap`` = mean IoU, the overlap form of the paper's formula (higher is better).
* IDP / IDR / IDF1: one-to-one matching of whole trajectories maximising the number of frames
  in which they match (IDTP); IDP = IDTP / hypothesis boxes, IDR = IDTP / true boxes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from dalek_assets.reconstruction.sort import SortParams, iou_matrix, scale_boxes


def xywh_to_xyxy(df: pd.DataFrame) -> np.ndarray:
    x, y, w, h = (df[c].to_numpy(dtype=np.float64) for c in ("x", "y", "w", "h"))
    return np.stack([x, y, x + w, y + h], axis=1)


def _by_frame(df: pd.DataFrame) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for frame, g in df.groupby("frame", sort=True):
        out[int(frame)] = (g["id"].to_numpy(), xywh_to_xyxy(g))
    return out


@dataclass(frozen=True)
class FrameMatches:
    """Per-frame CLEAR MOT correspondences: (frame, gt id, hyp id, IoU) plus counts."""

    pairs: pd.DataFrame
    n_gt: int
    n_hyp: int


def match_frames(gt: pd.DataFrame, hyp: pd.DataFrame, iou: float = 0.5) -> FrameMatches:
    """CLEAR MOT per-frame matching with correspondence carry-over."""
    gt_f, hyp_f = _by_frame(gt), _by_frame(hyp)
    last: dict = {}  # gt id -> hyp id it was last matched to (in any earlier frame)
    rows = []
    for frame in sorted(set(gt_f) | set(hyp_f)):
        g_ids, g_box = gt_f.get(frame, (np.empty(0), np.empty((0, 4))))
        h_ids, h_box = hyp_f.get(frame, (np.empty(0), np.empty((0, 4))))
        if len(g_ids) == 0 or len(h_ids) == 0:
            continue
        m = iou_matrix(g_box, h_box)
        valid = m >= iou
        used_g = np.zeros(len(g_ids), bool)
        used_h = np.zeros(len(h_ids), bool)
        current = {}
        h_index = {h: j for j, h in enumerate(h_ids)}
        for i, g in enumerate(g_ids):  # keep earlier correspondences that are still valid
            j = h_index.get(last.get(g))
            if j is not None and valid[i, j] and not used_h[j]:
                used_g[i] = used_h[j] = True
                current[g] = (h_ids[j], m[i, j])
        free_g, free_h = np.flatnonzero(~used_g), np.flatnonzero(~used_h)
        if len(free_g) and len(free_h):
            sub = np.where(valid[np.ix_(free_g, free_h)], m[np.ix_(free_g, free_h)], 0.0)
            r, c = linear_sum_assignment(-sub)
            for i, j in zip(free_g[r], free_h[c], strict=True):
                if valid[i, j]:
                    current[g_ids[i]] = (h_ids[j], m[i, j])
        for g, (h, v) in current.items():
            rows.append((frame, g, h, v))
        last.update({g: h for g, (h, _) in current.items()})
    pairs = pd.DataFrame(rows, columns=["frame", "gt_id", "hyp_id", "iou"])
    return FrameMatches(pairs=pairs, n_gt=len(gt), n_hyp=len(hyp))


@dataclass(frozen=True)
class TrackingMetrics:
    """The paper's tracking metrics (table ``tab:synthetic_data_metrics_transposed``)."""

    gt: int
    hyp: int
    tp: int
    fp: int
    fn: int
    recall: float
    precision: float
    ids: int
    mota: float
    motp: float
    motp_overlap: float
    fm: int
    gt_trajectories: int
    mt: int
    pt: int
    ml: int
    idtp: int
    idfp: int
    idfn: int
    idp: float
    idr: float
    idf1: float

    def to_dict(self) -> dict:
        return asdict(self)


def _ratio(a: float, b: float) -> float:
    return float(a) / float(b) if b else float("nan")


def _identity_counts(gt: pd.DataFrame, hyp: pd.DataFrame, iou: float) -> tuple[int, int, int]:
    """IDTP, IDFP, IDFN from the best one-to-one trajectory assignment (Ristani et al.)."""
    if len(gt) == 0 or len(hyp) == 0:
        return 0, len(hyp), len(gt)
    g_ids, g_inv = np.unique(gt["id"].to_numpy(), return_inverse=True)
    h_ids, h_inv = np.unique(hyp["id"].to_numpy(), return_inverse=True)
    shared = np.zeros((len(g_ids), len(h_ids)))
    gt = gt.assign(_g=g_inv)
    hyp = hyp.assign(_h=h_inv)
    hyp_f = {f: g for f, g in hyp.groupby("frame")}
    for frame, g in gt.groupby("frame"):
        h = hyp_f.get(frame)
        if h is None:
            continue
        ok = iou_matrix(xywh_to_xyxy(g), xywh_to_xyxy(h)) >= iou
        gi, hi = np.nonzero(ok)
        np.add.at(shared, (g["_g"].to_numpy()[gi], h["_h"].to_numpy()[hi]), 1)
    r, c = linear_sum_assignment(-shared)
    idtp = int(shared[r, c].sum())
    return idtp, len(hyp) - idtp, len(gt) - idtp


def drop_ignored(gt: pd.DataFrame, hyp: pd.DataFrame, iou: float = 0.5):
    """MOTChallenge preprocessing: ground-truth boxes flagged ``conf == 0`` (e.g. hidden by the
    treeline) are not scored, and neither are hypotheses that match one of them."""
    if "conf" not in gt.columns or (gt["conf"] != 0).all():
        return gt, hyp
    ignored, kept = gt[gt["conf"] == 0], gt[gt["conf"] != 0]
    drop = np.zeros(len(hyp), dtype=bool)
    positions = {f: np.flatnonzero(hyp["frame"].to_numpy() == f) for f in ignored["frame"].unique()}
    for frame, g in ignored.groupby("frame"):
        rows = positions[frame]
        if len(rows):
            hit = (iou_matrix(xywh_to_xyxy(hyp.iloc[rows]), xywh_to_xyxy(g)) >= iou).any(axis=1)
            drop[rows[hit]] = True
    return kept, hyp[~drop]


def tracking_metrics(gt: pd.DataFrame, hyp: pd.DataFrame, iou: float = 0.5) -> TrackingMetrics:
    """All CLEAR MOT, track-quality and identity metrics of one sequence (ground-truth boxes
    flagged ``conf == 0`` are ignored, see :func:`drop_ignored`)."""
    gt, hyp = drop_ignored(gt, hyp, iou)
    fm_ = match_frames(gt, hyp, iou)
    pairs = fm_.pairs
    tp = len(pairs)
    fn, fp = fm_.n_gt - tp, fm_.n_hyp - tp

    ids = 0
    last_hyp: dict = {}
    for g, h in zip(pairs["gt_id"], pairs["hyp_id"], strict=True):
        if g in last_hyp and last_hyp[g] != h:
            ids += 1
        last_hyp[g] = h

    matched = set(zip(pairs["frame"], pairs["gt_id"], strict=True))
    mt = pt = ml = frag = 0
    for g, frames in gt.groupby("id")["frame"]:
        tracked = np.array([(f, g) in matched for f in np.sort(frames.to_numpy())])
        ratio = tracked.mean()
        mt += ratio >= 0.8
        ml += ratio < 0.2
        pt += 0.2 <= ratio < 0.8
        if tracked.any():
            seq = tracked[tracked.argmax(): len(tracked) - tracked[::-1].argmax()]
            frag += int(np.sum(seq[:-1] & ~seq[1:]))  # tracked -> untracked, resumed later

    idtp, idfp, idfn = _identity_counts(gt, hyp, iou)
    n_gt = fm_.n_gt
    return TrackingMetrics(
        gt=n_gt, hyp=fm_.n_hyp, tp=tp, fp=fp, fn=fn,
        recall=_ratio(tp, n_gt), precision=_ratio(tp, tp + fp), ids=ids,
        mota=1.0 - _ratio(fn + fp + ids, n_gt),
        motp=float((1.0 - pairs["iou"]).mean()) if tp else float("nan"),
        motp_overlap=float(pairs["iou"].mean()) if tp else float("nan"),
        fm=frag, gt_trajectories=int(gt["id"].nunique()), mt=int(mt), pt=int(pt), ml=int(ml),
        idtp=idtp, idfp=idfp, idfn=idfn, idp=_ratio(idtp, idtp + idfp),
        idr=_ratio(idtp, idtp + idfn), idf1=_ratio(2 * idtp, 2 * idtp + idfp + idfn),
    )


def combine(metrics: list[TrackingMetrics]) -> TrackingMetrics:
    """Metrics of several sequences together: counts add up, ratios are recomputed from them
    (MOTP weighted by matches), as an evaluation over the whole dataset would."""
    tot = {k: sum(getattr(m, k) for m in metrics) for k in (
        "gt", "hyp", "tp", "fp", "fn", "ids", "fm", "gt_trajectories", "mt", "pt", "ml",
        "idtp", "idfp", "idfn")}
    tp = tot["tp"]
    motp = sum(m.motp * m.tp for m in metrics if m.tp) / tp if tp else float("nan")
    return TrackingMetrics(
        **tot, recall=_ratio(tp, tot["gt"]), precision=_ratio(tp, tp + tot["fp"]),
        mota=1.0 - _ratio(tot["fn"] + tot["fp"] + tot["ids"], tot["gt"]), motp=motp,
        motp_overlap=1.0 - motp, idp=_ratio(tot["idtp"], tot["idtp"] + tot["idfp"]),
        idr=_ratio(tot["idtp"], tot["idtp"] + tot["idfn"]),
        idf1=_ratio(2 * tot["idtp"], 2 * tot["idtp"] + tot["idfp"] + tot["idfn"]),
    )


@dataclass(frozen=True)
class PipelineCounts:
    """Detection + reconstruction counts of table ``tab:yolo_sort_synthetic`` for one video
    (section "Evaluation Using a Synthetic Dataset"), plus the counts that say why trajectories
    are lost or split (see :func:`pipeline_counts`); add them up with ``+``."""

    true_boxes: int = 0
    detections: int = 0
    matched_true_boxes: int = 0
    matched_detections: int = 0
    matched_detections_untracked: int = 0
    true_trajectories: int = 0
    true_with_match: int = 0
    true_with_match_untracked: int = 0
    true_reconstructed: int = 0
    reconstructed: int = 0
    reconstructed_matched: int = 0
    videos: int = 0
    # Why: reconstructed tracks ...
    reconstructed_short: int = 0
    reconstructed_warmup: int = 0
    warmup_on_too_fast: int = 0
    unmatched_long_on_truth: int = 0
    matched_pairs: int = 0
    restarts_after_gap: int = 0
    # ... and true trajectories.
    true_too_fast: int = 0
    missed_too_fast: int = 0
    missed_short: int = 0

    def __add__(self, other: PipelineCounts) -> PipelineCounts:
        return PipelineCounts(**{k: getattr(self, k) + getattr(other, k)
                                 for k in self.__dataclass_fields__})

    @property
    def matchable(self) -> int:
        """Reconstructed tracks with enough boxes to match (>= min_matched_boxes)."""
        return self.reconstructed - self.reconstructed_short

    def rates(self) -> dict[str, float]:
        """The table's fractions. Purity and fragmentation twice: over every reconstructed
        track, and over the matchable ones (a track of fewer boxes than a match needs can never
        match, so counting it only measures SORT's short output)."""
        return {
            "detection_precision": _ratio(self.matched_detections, self.detections),
            "detection_recall": _ratio(self.matched_true_boxes, self.true_boxes),
            "matched_detections_without_trajectory": _ratio(
                self.matched_detections_untracked, self.matched_detections),
            "true_trajectories_with_a_matched_box": _ratio(
                self.true_with_match, self.true_trajectories),
            "true_trajectories_with_a_matched_box_but_no_trajectory": _ratio(
                self.true_with_match_untracked, self.true_trajectories),
            "efficiency": _ratio(self.true_reconstructed, self.true_trajectories),
            "purity_all_tracks": _ratio(self.reconstructed_matched, self.reconstructed),
            "purity_matchable_tracks": _ratio(self.reconstructed_matched, self.matchable),
            "fragmentation_all_tracks": _ratio(self.reconstructed, self.true_trajectories),
            "fragmentation_matchable_tracks": _ratio(self.matchable, self.true_trajectories),
            "matching_tracks_per_reconstructed_true": _ratio(
                self.matched_pairs, self.true_reconstructed),
        }

    def diagnosis(self) -> dict[str, int]:
        """Where the reconstructed tracks and the missed true trajectories come from (counts)."""
        restarts = self.matched_pairs - self.true_reconstructed
        return {
            "reconstructed_tracks": self.reconstructed,
            "short_tracks": self.reconstructed_short,
            "short_tracks_in_warmup": self.reconstructed_warmup,
            "short_tracks_in_warmup_on_too_fast_truth": self.warmup_on_too_fast,
            "short_tracks_after_warmup": self.reconstructed_short - self.reconstructed_warmup,
            "matchable_tracks": self.matchable,
            "matched_tracks": self.reconstructed_matched,
            "unmatched_matchable_tracks": self.matchable - self.reconstructed_matched,
            "unmatched_matchable_tracks_on_truth": self.unmatched_long_on_truth,
            "restarts": restarts,
            "restarts_after_a_detection_gap": self.restarts_after_gap,
            "restarts_detected_throughout": restarts - self.restarts_after_gap,
            "true_trajectories": self.true_trajectories,
            "true_too_fast": self.true_too_fast,
            "true_missed": self.true_trajectories - self.true_reconstructed,
            "missed_too_fast": self.missed_too_fast,
            "missed_short": self.missed_short,
            "missed_other": (self.true_trajectories - self.true_reconstructed
                             - self.missed_too_fast - self.missed_short),
        }


def _step_iou(boxes: np.ndarray) -> np.ndarray:
    """IoU of each (x1, y1, x2, y2) box with the next one (n - 1 values)."""
    a, b = boxes[:-1], boxes[1:]
    iw = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    area = lambda x: (x[:, 2] - x[:, 0]) * (x[:, 3] - x[:, 1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def pipeline_counts(gt: pd.DataFrame, dets: pd.DataFrame, tracks: pd.DataFrame,
                    iou: float = 0.1, min_side: float = 3.0, min_matched_boxes: int = 3,
                    sort: SortParams | None = None) -> PipelineCounts:
    """Counts of the paper's YOLOv5 + SORT evaluation for one video.

    One size filter for all three: only boxes larger than ``min_side`` x ``min_side`` px count,
    true boxes, detections and track boxes alike (the paper keeps boxes larger than 3x3 px of
    labels and detections; a track box is a box too, and a track of tiny boxes can match no
    kept true box). A *reconstructed trajectory* is a track with at least one box left.

    A true box and a detection match when IoU > ``iou`` (one-to-one per frame). A detection is
    "in a trajectory" when a kept track point came from it (``tracks.det_row``, the row position
    in ``dets``). A true and a reconstructed trajectory match when at least
    ``min_matched_boxes`` of the trajectory's boxes match the true trajectory's boxes at IoU >
    ``iou``; a true trajectory may match several tracks (efficiency), a track counts once
    (purity). Tracks of fewer boxes (*short*) can never match: purity and fragmentation are
    given over all tracks and over the others (:meth:`PipelineCounts.rates`).

    The diagnosis, with ``sort`` the tracker's parameters and ``tracks`` its output from frame 1
    on (as :func:`~dalek_assets.reconstruction.tracking.track_mot_detections` gives it):

    * *warm-up* short tracks: all their boxes lie in the first ``min_hits`` frames, where SORT
      reports every track, confirmed or not; *on too-fast truth* when their first box matches a
      box of a too-fast true trajectory (below);
    * *restarts*: the second and later tracks matching one true trajectory (in order of their
      first box); *after a detection gap* when, in some frame between the previous track's last
      box and this one's first, the object has no matched detection;
    * *unmatched on truth*: matchable tracks that match nothing though most of their points came
      from detections matched to a true box (the track's own box lagging the object);
    * *too fast*: true trajectories whose consecutive boxes, scaled by ``scale_factor``, overlap
      at a median IoU below ``iou_threshold``. A new SORT track predicts its object at rest, so
      its next detection does not associate and it is never confirmed;
    * *missed short*: missed true trajectories (not too fast) with fewer than ``min_hits +
      min_matched_boxes`` boxes: past the warm-up, SORT reports a track from its
      (min_hits + 1)-th hit, so they cannot show a matching track.
    """
    sort = sort or SortParams()
    big = lambda df: (df["w"] > min_side) & (df["h"] > min_side)  # noqa: E731
    gt = gt[big(gt)]
    if "conf" in gt.columns:
        gt = gt[gt["conf"] != 0]
    det_ok = big(dets).to_numpy()
    dets = dets.assign(_row=np.arange(len(dets)))[det_ok]
    if len(tracks):
        tracks = tracks[big(tracks)]
    tracked_rows = set(tracks["det_row"].astype(int)) if len(tracks) else set()

    matched_det, matched_gt = set(), set()
    gt_of_det: dict[int, int] = {}
    detected: dict[int, set] = {}  # true id -> frames with a matched detection
    dets_by_f = {f: g for f, g in dets.groupby("frame")}
    for frame, g in gt.groupby("frame"):
        d = dets_by_f.get(frame)
        if d is None:
            continue
        m = iou_matrix(xywh_to_xyxy(g), xywh_to_xyxy(d))
        r, c = linear_sum_assignment(-m)
        for i, j in zip(r, c, strict=True):
            if m[i, j] > iou:
                row, tid = int(d["_row"].iloc[j]), int(g["id"].iloc[i])
                matched_det.add(row)
                matched_gt.add(g.index[i])
                gt_of_det[row] = tid
                detected.setdefault(tid, set()).add(int(frame))

    true_ids = set(gt["id"])
    with_match = set(gt_of_det.values())
    with_tracked_match = {t for row, t in gt_of_det.items() if row in tracked_rows}

    # Trajectory matching: track boxes against true boxes of the same frame.
    pair_counts: dict[tuple, int] = {}
    gt_by_f = {f: g for f, g in gt.groupby("frame")}
    for frame, h in tracks.groupby("frame") if len(tracks) else []:
        g = gt_by_f.get(frame)
        if g is None:
            continue
        m = iou_matrix(xywh_to_xyxy(h), xywh_to_xyxy(g)) > iou
        for i, j in zip(*np.nonzero(m), strict=True):
            key = (int(h["id"].iloc[i]), int(g["id"].iloc[j]))
            pair_counts[key] = pair_counts.get(key, 0) + 1
    good = {k for k, n in pair_counts.items() if n >= min_matched_boxes}
    matched_tracks = {h for h, _ in good}
    reconstructed_true = {t for _, t in good}

    # Diagnosis of the true trajectories ...
    too_fast, missed_fast, missed_short = set(), 0, 0
    for true_id, g in gt.groupby("id"):
        g = g.sort_values("frame")
        step = np.diff(g["frame"].to_numpy()) == 1
        if step.any():
            ious = _step_iou(scale_boxes(xywh_to_xyxy(g), sort.scale_factor))[step]
            if np.median(ious) < sort.iou_threshold:
                too_fast.add(true_id)
        if true_id in reconstructed_true:
            continue
        if true_id in too_fast:
            missed_fast += 1
        elif len(g) < sort.min_hits + min_matched_boxes:
            missed_short += 1

    # ... and of the tracks.
    short = warmup = warmup_fast = on_truth = after_gap = 0
    fast_gt = gt[gt["id"].isin(too_fast)]
    span: dict[int, tuple[int, int]] = {}
    for tid, h in tracks.groupby("id") if len(tracks) else []:
        frames = h["frame"].to_numpy(np.int64)
        span[int(tid)] = (int(frames.min()), int(frames.max()))
        if len(h) < min_matched_boxes:
            short += 1
            if frames.max() <= sort.min_hits:
                warmup += 1
                g = fast_gt[fast_gt["frame"] == frames[0]]
                warmup_fast += bool(len(g)) and bool(
                    (iou_matrix(xywh_to_xyxy(h.iloc[:1]), xywh_to_xyxy(g)) > iou).any())
        elif int(tid) not in matched_tracks:
            on_truth += int(h["det_row"].astype(int).isin(gt_of_det).mean() > 0.5)
    for true_id in reconstructed_true:
        spans = sorted(span[h] for h, t in good if t == true_id)
        seen = detected.get(true_id, set())
        for (_, prev_last), (first, _) in zip(spans[:-1], spans[1:], strict=True):
            after_gap += any(f not in seen for f in range(prev_last + 1, first))

    n_tracks = int(tracks["id"].nunique()) if len(tracks) else 0
    return PipelineCounts(
        true_boxes=len(gt), detections=int(det_ok.sum()), matched_true_boxes=len(matched_gt),
        matched_detections=len(matched_det),
        matched_detections_untracked=len(matched_det - tracked_rows),
        true_trajectories=len(true_ids), true_with_match=len(with_match),
        true_with_match_untracked=len(with_match - with_tracked_match),
        true_reconstructed=len(reconstructed_true), reconstructed=n_tracks,
        reconstructed_matched=len(matched_tracks), videos=1,
        reconstructed_short=short, reconstructed_warmup=warmup, warmup_on_too_fast=warmup_fast,
        unmatched_long_on_truth=on_truth, matched_pairs=len(good),
        restarts_after_gap=after_gap, true_too_fast=len(too_fast),
        missed_too_fast=missed_fast, missed_short=missed_short,
    )
