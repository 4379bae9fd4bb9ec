"""SORT on the simulator's synthetic video dataset: the paper's table
``tab:synthetic_data_metrics_transposed`` by trajectory type, the iou_threshold sweep
(``fig:sort_iou``: normalised IDS, MT/PT/ML) and the scale_factor sweep (``fig:sort_scale``: MOTA,
IDF1, MOTP), plus the reconstruction counts of ``tab:yolo_sort_synthetic``.

Detections: the visible ground-truth boxes, each one missed with probability ``--miss-rate``
and its centre jittered by ``--jitter`` px (seeded): an idealised detector with YOLOv5's
intermittent misses, which is what scale_factor is there to bridge. With ``--detector [MODEL]``
the detections are the ONNX detector's on each clip's video instead (default: the packaged
model): YOLO + SORT end to end, the paper's table ``tab:yolo_sort_synthetic`` (the sweeps are
then skipped). As in the pipeline, SORT tracks every detection and the treeline-masked ones and
their track points are removed afterwards (the paper's census masks after tracking).

The reconstruction counts apply one size filter (boxes > 3x3 px) to truth, detections and track
boxes; purity and fragmentation are printed over all tracks and over the tracks with enough
boxes to match (>= 3), with the diagnosis counts of
:func:`~dalek_assets.reconstruction.metrics.pipeline_counts` (warm-up fragments, restarts, true
trajectories too fast or too short for SORT).

    python benchmarks/sort_synthetic.py [--clips 60] [--seed 0] [--out benchmarks/out]
    python benchmarks/sort_synthetic.py --clips 60 --detector

Physical limit quoted: tracking cost per frame vs the 10 fps real time of one camera.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.mot import read_mot
from dalek_assets.reconstruction.metrics import (
    PipelineCounts,
    combine,
    pipeline_counts,
    tracking_metrics,
)
from dalek_assets.reconstruction.sort import SortParams
from dalek_assets.reconstruction.tracking import track_mot_detections
from dalek_assets.synthetic.video_dataset import generate_video_dataset

TYPES = ("curved", "piecewise", "straight")
IOU_SWEEP = (0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
SCALE_SWEEP = (0.5, 1, 2, 3, 4, 5, 7.5, 10, 15, 20, 30)


def detections_from_truth(gt: pd.DataFrame, miss_rate: float, jitter: float,
                          rng: np.random.Generator) -> pd.DataFrame:
    vis = gt[gt["conf"] != 0]
    keep = rng.random(len(vis)) >= miss_rate
    d = vis[keep]
    shift = rng.normal(0.0, jitter, (len(d), 2))
    return pd.DataFrame({"frame": d["frame"].to_numpy(), "id": -1,
                         "x": d["x"].to_numpy() + shift[:, 0],
                         "y": d["y"].to_numpy() + shift[:, 1],
                         "w": d["w"].to_numpy(), "h": d["h"].to_numpy(), "conf": 1.0})


def load_clips(root: Path, miss_rate: float, jitter: float, seed: int, detector=None):
    """(type, gt, detections) per clip: idealised detections, or ``detector``'s on the video."""
    mask = None
    if detector is not None:
        import json

        from dalek_assets.calibration.camera import site_cameras
        from dalek_assets.site import load_site

        cam = json.loads((root / "dataset.json").read_text())["camera"]["id"]
        mask = site_cameras(load_site())[cam].mask
    clips = []
    for t in TYPES:
        for k, clip in enumerate(sorted((root / t).glob("clip_*"))):
            gt = read_mot(clip / "gt" / "gt.txt", kind="gt")
            if detector is None:
                rng = np.random.default_rng([seed, TYPES.index(t), k])
                det = detections_from_truth(gt, miss_rate, jitter, rng)
            else:
                det = detector_detections(clip / "video.mp4", detector, mask)
            clips.append((t, gt, det))
    return clips


def detector_detections(video: Path, detector, mask) -> pd.DataFrame:
    """The detector's detections of one clip as MOTChallenge rows (1-based frames) with their
    ``masked`` flag (treeline)."""
    from dalek_assets.reconstruction.detect_segment import detect_segment

    df, _ = detect_segment(video, detector, mask=mask)
    return pd.DataFrame({"frame": df["frame_index"].to_numpy() + 1, "id": -1,
                         "x": df["x1"].to_numpy(), "y": df["y1"].to_numpy(),
                         "w": df["w"].to_numpy(), "h": df["h"].to_numpy(),
                         "conf": df["score"].to_numpy(),
                         "masked": df["masked"].to_numpy(bool)})


def mask_after_tracking(det: pd.DataFrame, hyp: pd.DataFrame):
    """Remove the treeline-masked detections and the track points they made, once SORT has
    seen them all (``det_row`` renumbered into the kept detections)."""
    if "masked" not in det.columns:
        return det, hyp
    masked = det["masked"].to_numpy(bool)
    new_row = np.cumsum(~masked) - 1
    rows = hyp["det_row"].to_numpy(np.int64)
    hyp = hyp[~masked[rows]].assign(det_row=new_row[rows[~masked[rows]]])
    return det[~masked].drop(columns="masked").reset_index(drop=True), hyp


def evaluate(clips, params: SortParams):
    per_type: dict[str, list] = {t: [] for t in TYPES}
    counts: dict[str, PipelineCounts] = {t: PipelineCounts() for t in TYPES}
    frames, t0 = 0, time.perf_counter()
    for t, gt, det in clips:
        det, hyp = mask_after_tracking(det, track_mot_detections(det, params))
        frames += int(gt["frame"].max())
        per_type[t].append(tracking_metrics(gt, hyp, iou=0.5))
        counts[t] = counts[t] + pipeline_counts(gt, det, hyp, sort=params)
    elapsed = time.perf_counter() - t0
    table = {t: combine(v) for t, v in per_type.items()}
    table["all"] = combine([m for v in per_type.values() for m in v])
    counts["all"] = sum(counts.values(), PipelineCounts())
    return table, counts, frames / elapsed


def fmt_table(rows: dict[str, dict], keys: list[str]) -> str:
    cols = list(rows)
    lines = ["| metric | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for k in keys:
        vals = []
        for c in cols:
            v = rows[c][k]
            vals.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        lines.append(f"| {k} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clips", type=int, default=60, help="clips per trajectory type")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--miss-rate", type=float, default=0.1)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    ap.add_argument("--detector", nargs="?", const="packaged", default=None, metavar="MODEL",
                    help="detect with an ONNX model (default: the packaged one): YOLO + SORT")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    data = args.out / f"synthetic_videos_{args.clips}_{args.seed}"
    if not (data / "index.csv").exists():
        t0 = time.perf_counter()
        generate_video_dataset(data, n_clips=args.clips, seed=args.seed)
        print(f"generated {data} in {time.perf_counter() - t0:.0f} s")
    detector = None
    if args.detector is not None:
        from dalek_assets.reconstruction.detect_segment import default_model_path
        from dalek_assets.reconstruction.detector import OnnxDetector

        model = default_model_path() if args.detector == "packaged" else Path(args.detector)
        detector = OnnxDetector(model)
    t0 = time.perf_counter()
    clips = load_clips(data, args.miss_rate, args.jitter, args.seed, detector)
    n_traj = sum(g["id"].nunique() for _, g, _ in clips)
    source = (f"the detector {args.detector} on each video ({time.perf_counter() - t0:.0f} s)"
              if detector is not None else
              f"visible truth, miss rate {args.miss_rate}, jitter {args.jitter} px")
    print(f"{len(clips)} clips, {n_traj} true trajectories; detections = {source}\n")

    table, counts, fps = evaluate(clips, SortParams())
    print("SORT, paper parameters (max_age 100, min_hits 3, IoU 0.3, scale 4), match IoU 0.5")
    keys = ["fp", "fn", "recall", "precision", "ids", "mota", "motp", "fm", "idp", "idr", "idf1",
            "gt_trajectories"]
    print(fmt_table({k: v.to_dict() for k, v in table.items()}, keys))
    print("\nReconstruction counts (tab:yolo_sort_synthetic; truth, detection and track boxes "
          "> 3x3 px, IoU > 0.1; matchable tracks: >= 3 boxes)")
    rates = {k: v.rates() for k, v in counts.items()}
    print(fmt_table(rates, list(rates["all"])))
    print("\nDiagnosis (counts; see dalek_assets.reconstruction.metrics.pipeline_counts)")
    diag = {k: v.diagnosis() for k, v in counts.items()}
    print(fmt_table(diag, list(diag["all"])))
    print(f"\ntracking + scoring: {fps:.0f} frames/s (real time for one camera: 10 frames/s)\n")
    if detector is not None:
        return

    iou_rows = []
    for thr in IOU_SWEEP:
        m = evaluate(clips, SortParams(iou_threshold=thr))[0]["all"]
        n = m.gt_trajectories
        iou_rows.append((thr, m.ids / n, m.mt / n, m.pt / n, m.ml / n, m.mota, m.idf1))
    iou_df = pd.DataFrame(iou_rows, columns=["iou_threshold", "ids_norm", "mt", "pt", "ml",
                                             "mota", "idf1"])
    print("iou_threshold sweep (fig:sort_iou), scale_factor 4")
    print(iou_df.to_string(index=False, float_format="%.3f"))

    scale_rows = []
    for sf in SCALE_SWEEP:
        m = evaluate(clips, SortParams(scale_factor=sf))[0]["all"]
        scale_rows.append((sf, m.mota, m.idf1, m.motp, m.ids / m.gt_trajectories))
    scale_df = pd.DataFrame(scale_rows, columns=["scale_factor", "mota", "idf1", "motp",
                                                 "ids_norm"])
    print("\nscale_factor sweep (fig:sort_scale), iou_threshold 0.3")
    print(scale_df.to_string(index=False, float_format="%.3f"))
    iou_df.to_csv(args.out / "sort_iou_sweep.csv", index=False)
    scale_df.to_csv(args.out / "sort_scale_sweep.csv", index=False)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for col in ("mt", "pt", "ml"):
        ax[0].plot(iou_df["iou_threshold"], iou_df[col], marker="o", label=col.upper())
    ax[0].set(xlabel="iou_threshold", ylabel="fraction of true trajectories")
    ax[0].legend()
    ax[1].plot(iou_df["iou_threshold"], iou_df["ids_norm"], marker="o")
    ax[1].set(xlabel="iou_threshold", ylabel="IDS / true trajectories")
    fig.tight_layout()
    fig.savefig(args.out / "sort_iou.png", dpi=120)
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for a, col in zip(ax, ("idf1", "mota", "motp"), strict=True):
        a.plot(scale_df["scale_factor"], scale_df[col], marker="o")
        a.set(xlabel="scale_factor", ylabel=col.upper(), xscale="log")
    fig.tight_layout()
    fig.savefig(args.out / "sort_scale.png", dpi=120)
    print(f"\nplots: {args.out / 'sort_iou.png'}, {args.out / 'sort_scale.png'}")


if __name__ == "__main__":
    main()
