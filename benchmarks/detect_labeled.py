"""The detector on the simulator's labeled set: the paper's "YOLOv5 Benchmark on Manually Labeled
Dataset" (TP, FP, FN, precision, recall, accuracy, F1 at IoU >= 0.01) and the minimum-box-area
sweep of ``fig:synth_vs_mix``, as a table and a plot.

The labeled set is ``dalek dataset labeled-frames`` (every camera, the five-minute videos at
midnight, noon and 6 PM on three January days; the labeler's rule of
:mod:`dalek_assets.synthetic.labeling` decides which truth boxes count), generated here with
``--seed`` if ``--data`` does not hold it yet: use a seed the model never trained on (the
training frames come from a different generator and seed altogether). Detections go through the
pipeline's own path (``dalek detect ARCHIVE``: FFC square dropped, treeline-masked boxes left
out). ``--card`` writes the figures into the model's card.

These figures are in-distribution: the model's training frames share the renderer, the codec
(mp4v) and the labeler with this set. ``--shifted`` scores it out of distribution instead, on
the ``labeled-shifted`` preset (:mod:`dalek_assets.synthetic.shifted`: another codec, noise,
vignetting and gain, treeline, a harsher weather mix and the FFC square in colour), its
treeline masks used for the detections' ``masked`` flag as a deployment's own would be.
``--days N`` keeps the first N days of the set (both kinds, so that they compare).

    python benchmarks/detect_labeled.py [--model M.onnx] [--seed 1] [--data DIR] [--card] [--reuse]
                                        [--days N] [--shifted]

Physical limit quoted: decode + detect frames/s against the 80 frames/s that keep up with
eight cameras at 10 fps.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from dalek_assets.reconstruction.detect_segment import default_model_path, detect_main
from dalek_assets.reconstruction.detection_metrics import (
    PAPER_IOU,
    area_sweep,
    detection_metrics,
    format_sweep,
    plot_area_sweep,
    read_pairs,
)
from dalek_assets.reconstruction.detector import OnnxDetector


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=None, help="ONNX model (default: packaged)")
    ap.add_argument("--seed", type=int, default=1, help="labeled-set seed (never trained on)")
    ap.add_argument("--data", type=Path, default=None,
                    help="labeled set folder (default: benchmarks/out/labeled_<seed>)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    ap.add_argument("--card", action="store_true", help="record the figures in the model card")
    ap.add_argument("--reuse", action="store_true",
                    help="score existing detections of this model instead of detecting again "
                         "(at the model's current threshold)")
    ap.add_argument("--days", type=int, default=None, help="first N days only (default: all 3)")
    ap.add_argument("--shifted", action="store_true",
                    help="the out-of-distribution set (preset labeled-shifted)")
    args = ap.parse_args()
    model = args.model or default_model_path()
    name = ("labeled_shifted" if args.shifted else "labeled") + f"_{args.seed}"
    if args.days is not None:
        name += f"_d{args.days}"
    data = args.data or args.out / name
    if not (data / "truth" / "labeling.json").exists():
        t0 = time.perf_counter()
        _generate(data, args.seed, args.days, args.shifted)
        print(f"generated {data} in {time.perf_counter() - t0:.0f} s")
    det_dir = args.out / f"{name}_det_{model.stem}"
    t0 = time.perf_counter()
    if args.reuse and det_dir.is_dir():
        print(f"re-scoring the detections in {det_dir} (--reuse: made by this model earlier)")
    else:
        site_file = data / "site" / "site.toml"
        if site_file.is_file():  # the shifted set's own treeline masks
            os.environ["DALEK_SITE"] = str(site_file)
        print(detect_main(data, model, det_dir))
    seconds = time.perf_counter() - t0

    gt, det, n_videos = read_pairs(data / "truth", det_dir)
    threshold = OnnxDetector(model).conf_threshold
    if args.reuse:  # detections made at a lower threshold: keep what the model keeps now
        det = det[det["conf"] >= threshold]
    s = detection_metrics(gt, det, iou=PAPER_IOU)
    sweep = area_sweep(gt, det, iou=PAPER_IOU)
    kind = "shifted labeled set" if args.shifted else "labeled set"
    plot = plot_area_sweep(sweep, args.out / f"{name}_area_sweep.png",
                           title=f"{model.name} on the {kind} (seed {args.seed})")
    labeling = json.loads((data / "truth" / "labeling.json").read_text())
    print(f"\n{n_videos} videos, {labeling['labeled']} labeled boxes of {labeling['boxes']} "
          f"truth boxes; IoU >= {PAPER_IOU} (paper: precision 0.737, recall 0.627)")
    for k in ("tp", "fp", "fn", "ignored", "precision", "recall", "accuracy", "f1"):
        v = getattr(s, k)
        print(f"  {k:<10} {v:.4f}" if isinstance(v, float) else f"  {k:<10} {v}")
    print("\nminimum-area sweep (fig:synth_vs_mix)")
    print(format_sweep(sweep))
    print(f"\nplot: {plot}; detection took {seconds:.0f} s")
    if args.card:
        card_path = model.with_suffix(".card.json")
        card = json.loads(card_path.read_text()) if card_path.exists() else {}
        key = "labeled_set_shifted" if args.shifted else "labeled_set"
        if args.days is not None:
            key += f"_{args.days}day"
        card.setdefault("metrics", {})[key] = {
            "generator": ("benchmarks/detect_labeled.py --shifted (preset labeled-shifted)"
                          if args.shifted else "dalek dataset labeled-frames"),
            "distribution": "out-of-distribution" if args.shifted else "in-distribution",
            "days": args.days or 3, "seed": args.seed, "videos": n_videos,
            "labeled_boxes": labeling["labeled"], "labeling_rule": labeling["rule"],
            "iou": PAPER_IOU, "conf_threshold": threshold,
            **{k: (round(v, 4) if isinstance(v, float) else v)
               for k, v in s.to_dict().items() if k not in ("iou", "min_area", "tn")},
            "area_sweep": [{k: (round(r[k], 4) if isinstance(r[k], float) else r[k])
                            for k in ("min_area", "tp", "fp", "fn", "precision", "recall",
                                      "f1", "accuracy")}
                           for r in sweep.to_dict("records")],
        }
        card_path.write_text(json.dumps(card, indent=2) + "\n")
        print(f"model card updated: {card_path}")


def _generate(data: Path, seed: int, days: int | None, shifted: bool) -> None:
    """Simulate and label the set (what ``dalek dataset labeled-frames`` does, or the shifted
    preset with its own site folder)."""
    from dalek_assets.synthetic.archive import simulate_archive
    from dalek_assets.synthetic.labeling import label_archive

    if shifted:
        from dalek_assets.synthetic.shifted import simulate_shifted

        simulate_shifted(data, seed, days=days)
    else:
        simulate_archive(data, "labeled", seed=seed, days=days, pipeline_inputs=False)
    lab = label_archive(data)
    print(f"{lab['labeled']} of {lab['boxes']} boxes labeled, decoded noise "
          f"{lab['noise_dn_median']} DN")


if __name__ == "__main__":
    main()
