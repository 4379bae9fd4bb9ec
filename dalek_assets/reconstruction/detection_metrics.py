"""The detector benchmark of the paper's section "YOLOv5 Benchmark on Manually Labeled Dataset".

Per frame, detections are matched one-to-one to ground-truth boxes by the Hungarian algorithm on
IoU (maximum total IoU), and a pair with IoU >= ``iou`` (0.01 in the paper: any real overlap) is
a true positive; an unmatched detection is a false positive, an unmatched truth box a false
negative. Then precision TP/(TP+FP), recall TP/(TP+FN), F1 (their harmonic mean) and accuracy
(TP+TN)/(TP+FP+TN+FN).

Reading of TN. The paper lists TN among the detection errors but its table gives none, and its
accuracies are reproduced only with TN = 0: synthetic-only 24465 / (24465 + 8728 + 14535) =
51.3 % exactly as printed (the mixed model's 6.60 % is 2588 / 39435 = 6.56 %, within the
rounding of its recall). A box-level detector has no countable negative boxes, so by default
``tn = 0`` and accuracy = TP / (TP + FP + FN). The literal alternative, frames that have neither
a truth box nor a detection, needs the number of frames (they are in neither file): pass
``n_frames`` and TN counts the frames 1..n_frames without a scored truth box and without a
detection counted as TP or FP (on the paper's 904,257 frames, 96 % of them empty, that accuracy
would be ~0.98 and says little about the detector).

Conventions where the paper leaves a choice:

* ``min_area`` (the minimum bounding-box area of fig:synth_vs_mix, swept 0..100 px^2) removes
  truth boxes and detections with ``w * h < min_area`` before matching.
* Truth rows with ``conf == 0`` (MOTChallenge's ignore flag, e.g. boxes hidden by the treeline)
  are not scored: never FN, and a detection left unmatched by the scored truth that overlaps an
  ignored box with IoU >= ``iou`` is neither TP nor FP (``ignored``). Ignored boxes are kept
  whatever their area, so a detection of a real but hidden object never turns into a FP.
  Scored truth is matched first.
* Truth rows of a class no labeler boxes (``unlabeled_classes``, by default flock hulls, clouds
  and the Moon, :data:`UNLABELED_CLASSES`; MOT class ids of :mod:`~dalek_assets.mot`) are removed
  before scoring: a detection on a cloud is a false positive, as against a human's labels (see
  :mod:`~dalek_assets.synthetic.labeling`, which sets the simulator truth's ``conf``).
* Boxes are MOTChallenge ``x, y, w, h`` (top-left corner), truth and detections both in the
  project's pixel-centre convention.
* A folder of ground truth (``**/<stem>.gt.txt``, e.g. a simulated archive's ``truth/``) is
  scored against a folder of detections at the same relative paths (``<stem>.txt``, what
  ``dalek detect ARCHIVE --out DIR`` writes) as one dataset: every video's frames are kept apart.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

__all__ = [
    "UNLABELED_CLASSES",
    "DetectionScores",
    "area_sweep",
    "detection_metrics",
    "eval_detection_main",
    "plot_area_sweep",
    "read_pairs",
]

PAPER_IOU = 0.01
UNLABELED_CLASSES = ("flock", "cloud", "moon")
GT_SUFFIX, DET_SUFFIX = ".gt.txt", ".txt"
SWEEP_AREAS = range(0, 101, 10)
_METRICS = ("accuracy", "f1", "precision", "recall")


@dataclass(frozen=True)
class DetectionScores:
    """Counts and rates of one evaluation (rates are NaN where their denominator is 0)."""

    tp: int
    fp: int
    fn: int
    tn: int
    ignored: int
    n_gt: int
    n_det: int
    iou: float
    min_area: float
    precision: float
    recall: float
    accuracy: float
    f1: float

    def to_dict(self) -> dict:
        """JSON-ready (NaN -> None)."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def _ratio(a: float, b: float) -> float:
    return a / b if b else float("nan")


@dataclass
class _Prepared:
    """Boxes of both sides and every same-frame (det, truth) pair with IoU >= threshold."""

    det_frame: np.ndarray
    det_area: np.ndarray
    gt_frame: np.ndarray
    gt_area: np.ndarray
    gt_ignore: np.ndarray
    pair_det: np.ndarray
    pair_gt: np.ndarray
    pair_iou: np.ndarray


def _boxes(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    for c in ("frame", "x", "y", "w", "h"):
        if c not in df.columns:
            raise ValueError(f"MOTChallenge rows need a {c!r} column")
    x, y, w, h = (df[c].to_numpy(np.float64) for c in ("x", "y", "w", "h"))
    return df["frame"].to_numpy(np.int64), np.stack([x, y, x + w, y + h], axis=1)


def _labeled(gt: pd.DataFrame, unlabeled_classes) -> pd.DataFrame:
    from dalek_assets.mot import CLASS_IDS

    if not unlabeled_classes or "class" not in gt.columns:
        return gt
    ids = [CLASS_IDS[c] if isinstance(c, str) else int(c) for c in unlabeled_classes]
    return gt[~gt["class"].isin(ids)]


def _prepare(gt: pd.DataFrame, det: pd.DataFrame, iou: float,
             unlabeled_classes=UNLABELED_CLASSES) -> _Prepared:
    gt = _labeled(gt, unlabeled_classes)
    gf, gb = _boxes(gt)
    df_, db = _boxes(det)
    ignore = (gt["conf"].to_numpy(np.float64) == 0) if "conf" in gt.columns else np.zeros(len(gt))
    # Every same-frame pair, vectorised: truth sorted by frame, each detection repeated once
    # per truth box of its frame.
    order = np.argsort(gf, kind="stable")
    gf_s = gf[order]
    lo = np.searchsorted(gf_s, df_, side="left")
    hi = np.searchsorted(gf_s, df_, side="right")
    cnt = hi - lo
    total = int(cnt.sum())
    pd_ = np.repeat(np.arange(len(df_)), cnt)
    start = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
    pg = order[start + np.arange(total)] if total else np.zeros(0, np.intp)
    a, b = db[pd_], gb[pg]
    iw = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    union = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union -= inter
    pi = np.zeros(total)
    np.divide(inter, union, out=pi, where=union > 0)
    ok = pi >= iou
    return _Prepared(
        det_frame=df_, det_area=(db[:, 2] - db[:, 0]) * (db[:, 3] - db[:, 1]),
        gt_frame=gf, gt_area=(gb[:, 2] - gb[:, 0]) * (gb[:, 3] - gb[:, 1]),
        gt_ignore=np.asarray(ignore, bool),
        pair_det=pd_[ok], pair_gt=pg[ok], pair_iou=pi[ok],
    )


def _score(p: _Prepared, iou: float, min_area: float, n_frames: int | None) -> DetectionScores:
    det_ok = p.det_area >= min_area
    scored = (~p.gt_ignore) & (p.gt_area >= min_area)
    live = det_ok[p.pair_det]
    to_scored = live & scored[p.pair_gt]
    matched = _matched_dets(p, to_scored)
    tp = int(matched.sum())
    # Detections not matched to scored truth: those overlapping an ignored box are not FPs.
    to_ignored = live & p.gt_ignore[p.pair_gt]
    near_ignored = np.zeros(len(p.det_frame), bool)
    near_ignored[p.pair_det[to_ignored]] = True
    n_det = int(det_ok.sum())
    ignored = int((det_ok & ~matched & near_ignored).sum())
    fp = n_det - tp - ignored
    n_gt = int(scored.sum())
    fn = n_gt - tp
    tn = 0
    if n_frames is not None:
        counted = det_ok & ~(near_ignored & ~matched)
        busy = np.union1d(p.gt_frame[scored], p.det_frame[counted])
        tn = int(n_frames - np.count_nonzero((busy >= 1) & (busy <= n_frames)))
    return DetectionScores(
        tp=tp, fp=fp, fn=fn, tn=tn, ignored=ignored, n_gt=n_gt, n_det=n_det,
        iou=float(iou), min_area=float(min_area),
        precision=_ratio(tp, tp + fp), recall=_ratio(tp, tp + fn),
        accuracy=_ratio(tp + tn, tp + fp + tn + fn), f1=_ratio(2 * tp, 2 * tp + fp + fn),
    )


def _matched_dets(p: _Prepared, sel: np.ndarray) -> np.ndarray:
    """Detections matched one-to-one to truth over the admissible pairs ``sel``, maximising
    total IoU. Pairs that share neither their detection nor their truth box with another pair
    are matched directly (the common case on a sparse sky); only frames with conflicts get the
    Hungarian algorithm."""
    out = np.zeros(len(p.det_frame), bool)
    pdet, pgt, piou = p.pair_det[sel], p.pair_gt[sel], p.pair_iou[sel]
    frames = p.det_frame[pdet]
    d_deg = np.bincount(pdet)[pdet]
    g_deg = np.bincount(pgt)[pgt]
    simple = (d_deg == 1) & (g_deg == 1)
    out[pdet[simple]] = True
    rest = ~simple
    f, rd, rg, ri = frames[rest], pdet[rest], pgt[rest], piou[rest]
    order = np.argsort(f, kind="stable")
    f, rd, rg, ri = f[order], rd[order], rg[order], ri[order]
    bounds = np.flatnonzero(np.diff(f)) + 1 if len(f) else np.zeros(0, int)
    for s, e in zip(np.r_[0, bounds], np.r_[bounds, len(f)], strict=True):
        if e <= s:
            continue
        ud, di = np.unique(rd[s:e], return_inverse=True)
        ug, gi = np.unique(rg[s:e], return_inverse=True)
        w = np.zeros((len(ud), len(ug)))
        w[di, gi] = ri[s:e] + 1e-9  # > 0 marks an admissible pair, even at IoU 0
        r, c = linear_sum_assignment(w, maximize=True)
        out[ud[r[w[r, c] > 0]]] = True
    return out


def detection_metrics(
    gt: pd.DataFrame,
    det: pd.DataFrame,
    iou: float = PAPER_IOU,
    min_area: float = 0.0,
    n_frames: int | None = None,
    unlabeled_classes=UNLABELED_CLASSES,
) -> DetectionScores:
    """TP/FP/FN/TN, precision, recall, accuracy, F1 of detections against truth (module doc).

    ``gt``/``det``: MOTChallenge DataFrames (``frame, x, y, w, h``; ``conf == 0`` in ``gt``
    marks an ignored box), e.g. from :func:`~dalek_assets.mot.read_mot`.
    """
    return _score(_prepare(gt, det, iou, unlabeled_classes), iou, min_area, n_frames)


def area_sweep(
    gt: pd.DataFrame,
    det: pd.DataFrame,
    areas: Iterable[float] = SWEEP_AREAS,
    iou: float = PAPER_IOU,
    n_frames: int | None = None,
    unlabeled_classes=UNLABELED_CLASSES,
) -> pd.DataFrame:
    """The metrics at each minimum bounding-box area (fig:synth_vs_mix: 0..100 px^2 by 10);
    the same-frame IoU pairs are computed once for the whole sweep."""
    p = _prepare(gt, det, iou, unlabeled_classes)
    rows = [asdict(_score(p, iou, float(a), n_frames)) for a in areas]
    return pd.DataFrame(rows)


def plot_area_sweep(
    sweeps: pd.DataFrame | Mapping[str, pd.DataFrame],
    path: str | os.PathLike,
    title: str | None = None,
) -> Path:
    """PNG of accuracy, F1, precision and recall against the minimum box area, one line per
    model (``{"synthetic": df, "mixed": df}``), like the paper's fig:synth_vs_mix."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if isinstance(sweeps, pd.DataFrame):
        sweeps = {"detector": sweeps}
    fig = Figure(figsize=(10, 7), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    for ax, metric in zip(axes.ravel(), _METRICS, strict=True):
        for label, df in sweeps.items():
            ax.plot(df["min_area"], df[metric], marker="o", label=label)
        ax.set_title({"f1": "F1-score"}.get(metric, metric.capitalize()))
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("minimum bounding-box area (px$^2$)")
    axes[0, 0].legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def read_pairs(gt: Path, pred: Path) -> tuple[pd.DataFrame, pd.DataFrame, int]:
    """Truth and detections as two MOT tables, ``(gt, det, n_videos)``: one file each, or two
    folders paired by relative path (module doc), each video's frames offset by a multiple of
    10^7 so that they stay apart. A truth file without its detections file is an error (no
    detections is an empty file, not a missing one)."""
    from dalek_assets.mot import read_mot

    gt, pred = Path(gt), Path(pred)
    if not gt.is_dir():
        return read_mot(gt, kind="gt"), read_mot(pred, kind="det"), 1
    if not pred.is_dir():
        raise ValueError(f"{gt} is a folder of ground truth, so {pred} must be a folder too")
    files = sorted(p for p in gt.rglob(f"*{GT_SUFFIX}") if not p.name.startswith("."))
    if not files:
        raise ValueError(f"no ground-truth files (*{GT_SUFFIX}) under {gt}")
    pairs = [(f, pred / f.relative_to(gt).with_name(f.name[: -len(GT_SUFFIX)] + DET_SUFFIX))
             for f in files]
    missing = [str(d) for _, d in pairs if not d.is_file()]
    if missing:
        raise ValueError(f"{len(missing)} detection file(s) missing, e.g. {missing[0]}")
    gts, dets = [], []
    for k, (g, d) in enumerate(pairs):
        a, b = read_mot(g, kind="gt"), read_mot(d, kind="det")
        a["frame"] += k * 10_000_000
        b["frame"] += k * 10_000_000
        gts.append(a)
        dets.append(b)
    return pd.concat(gts, ignore_index=True), pd.concat(dets, ignore_index=True), len(pairs)


def eval_detection_main(gt: Path, pred: Path, iou: float, min_area: float, as_json: bool,
                        sweep: Path | None = None) -> str:
    """``dalek eval detection GT PRED --iou 0.01 [--min-area A] [--sweep PNG] [--json]``: the
    text to print (``--sweep`` adds the minimum-area sweep as a table and writes its plot)."""
    truth, dets, n_videos = read_pairs(gt, pred)
    s = detection_metrics(truth, dets, iou=iou, min_area=min_area)
    d = {"videos": n_videos, **s.to_dict()}
    table = None
    if sweep is not None:
        table = area_sweep(truth, dets, iou=iou)
        plot_area_sweep(table, sweep, title=f"{gt} (IoU >= {iou:g})")
    if as_json:
        if table is not None:
            d["area_sweep"] = [DetectionScores(**r).to_dict() for r in table.to_dict("records")]
        return json.dumps(d, indent=2)
    lines = [f"detection benchmark: {gt} vs {pred} (IoU >= {iou:g}, min area {min_area:g} px^2)"]
    for k, v in d.items():
        if k in ("iou", "min_area"):
            continue
        if k in ("precision", "recall", "accuracy", "f1"):
            text = "n/a" if v is None else f"{100 * v:.2f} %"
        else:
            text = str(v)
        lines.append(f"  {k:<10} {text:>10}")
    if table is not None:
        lines += ["", "minimum-area sweep (fig:synth_vs_mix):",
                  format_sweep(table), f"plot: {sweep}"]
    return "\n".join(lines)


def format_sweep(table: pd.DataFrame) -> str:
    """The sweep as a fixed-width text table."""
    head = f"{'min area':>8} {'TP':>7} {'FP':>7} {'FN':>7} {'precision':>9} {'recall':>7} " \
           f"{'F1':>6} {'accuracy':>8}"
    rows = [head]
    for r in table.itertuples():
        rows.append(f"{r.min_area:>8g} {r.tp:>7} {r.fp:>7} {r.fn:>7} {r.precision:>9.3f} "
                    f"{r.recall:>7.3f} {r.f1:>6.3f} {r.accuracy:>8.3f}")
    return "\n".join(rows)
