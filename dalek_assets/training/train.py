"""``dalek train-detector``: train the default detector on simulated frames and export it.

Paper, "Datasets for Training and Evaluation" and "YOLOv5 Benchmark on Manually Labeled Dataset":
the synthetic-only model beat the one fine-tuned on real images, so the default model is trained
on frames rendered by this project's simulator only (:mod:`.data`), with a fixed seed, on the CPU.
The result is an ONNX file in YOLOv5's output layout (what :class:`OnnxDetector` loads, like any
YOLOv5 export) and a model card next to it recording the data, seed, time and metrics.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from dalek_assets.training.loss import yolo_loss
from dalek_assets.training.model import ANCHORS, STRIDE, DalekNet, Exported
from dalek_assets.training.operating_point import (
    VALIDATION_CAMERAS,
    choose_conf_threshold,
    set_model_metadata,
    validation_set,
)

CLASS_NAMES = ("airplane", "bird")


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 20240101
    frames: int = 10000  # the packaged model's (its card): `dalek train-detector` reproduces it
    epochs: int = 20
    batch: int = 8
    lr: float = 3e-3
    width: int = 8
    threads: int = 2
    crop: tuple[int, int] = (256, 320)


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    """(B, H, W) uint8 grey -> (B, 3, H, W) float RGB / 255, the YOLOv5 input convention."""
    x = torch.from_numpy(frames).float().div_(255.0)
    return x[:, None].expand(-1, 3, -1, -1).contiguous()


def targets_tensor(boxes: list[np.ndarray]) -> torch.Tensor:
    """Per-image (k, 5) [class, x1, y1, x2, y2] -> (n, 6) [image, class, cx, cy, w, h]."""
    rows = []
    for i, b in enumerate(boxes):
        if len(b):
            cx, cy = (b[:, 1] + b[:, 3]) / 2, (b[:, 2] + b[:, 4]) / 2
            w, h = b[:, 3] - b[:, 1], b[:, 4] - b[:, 2]
            rows.append(np.column_stack([np.full(len(b), i), b[:, 0], cx, cy, w, h]))
    if not rows:
        return torch.zeros((0, 6))
    return torch.from_numpy(np.concatenate(rows)).float()


def _crops(frames, boxes, idx, crop, rng):
    """Random ``crop`` windows (the net is fully convolutional: a quarter-size window trains
    4x faster and exports at full size), flipped left-right half the time; boxes follow."""
    ch, cw = crop
    _, h, w = frames.shape
    out = np.empty((len(idx), ch, cw), np.uint8)
    kept = []
    flip = rng.random() < 0.5  # the sky has no handedness
    for n, i in enumerate(idx):
        y0 = int(rng.integers(0, h - ch + 1)) // STRIDE * STRIDE
        x0 = int(rng.integers(0, w - cw + 1)) // STRIDE * STRIDE
        out[n] = frames[i, y0:y0 + ch, x0:x0 + cw]
        b = boxes[i].copy()
        b[:, [1, 3]] -= x0
        b[:, [2, 4]] -= y0
        cx, cy = (b[:, 1] + b[:, 3]) / 2, (b[:, 2] + b[:, 4]) / 2
        b = b[(cx >= 0) & (cx < cw) & (cy >= 0) & (cy < ch)]
        if flip:
            b[:, [1, 3]] = cw - b[:, [3, 1]]
        kept.append(b)
    if flip:
        out = out[:, :, ::-1].copy()
    return out, kept


def train(frames: np.ndarray, boxes: list[np.ndarray], cfg: TrainConfig, log=print) -> DalekNet:
    """Train on (N, H, W) uint8 frames with per-frame boxes; deterministic for a given seed."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    net = DalekNet(nc=len(CLASS_NAMES), width=cfg.width)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=5e-4)
    steps = cfg.epochs * math.ceil(len(frames) / cfg.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=steps,
                                                pct_start=0.1)
    net.train()
    step = 0
    for epoch in range(cfg.epochs):
        order = rng.permutation(len(frames))
        t0, parts_sum = time.monotonic(), np.zeros(4)
        for k in range(0, len(order), cfg.batch):
            idx = order[k:k + cfg.batch]
            batch, b = _crops(frames, boxes, idx, cfg.crop, rng)
            loss, parts = yolo_loss(net(to_tensor(batch)), targets_tensor(b), net)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            parts_sum += [float(loss.detach()), parts["box"], parts["obj"], parts["cls"]]
        n = math.ceil(len(order) / cfg.batch)
        log(f"epoch {epoch + 1}/{cfg.epochs}: loss {parts_sum[0] / n:.4f} (box "
            f"{parts_sum[1] / n:.3f}, obj {parts_sum[2] / n:.4f}, cls {parts_sum[3] / n:.3f}) "
            f"{time.monotonic() - t0:.0f} s")
    return net.eval()


def export_onnx(net: DalekNet, path: Path, height: int = 512, width: int = 640) -> Path:
    """ONNX at the native input, YOLOv5 layout, with YOLOv5's ``stride``/``names`` metadata
    (the operating point is added by :func:`choose_conf_threshold`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.onnx")
    torch.onnx.export(
        Exported(net.eval()), torch.zeros(1, 3, height, width), str(tmp),
        input_names=["images"], output_names=["output0"], opset_version=17,
        dynamic_axes={"images": {0: "batch"}, "output0": {0: "batch"}}, dynamo=False,
    )
    set_model_metadata(tmp, stride=str(STRIDE), names=str(dict(enumerate(CLASS_NAMES))),
                       anchors=json.dumps(ANCHORS), producer="dalek-assets train-detector")
    tmp.replace(path)
    return path


def write_model_card(path: Path, cfg: TrainConfig, data: dict, metrics: dict,
                     seconds: float) -> Path:
    card = {"model": path.name, "architecture": "DalekNet (stride-8 YOLO head, 512x640 input)",
            "classes": list(CLASS_NAMES), "train_config": asdict(cfg), "training_data": data,
            "training_seconds": round(seconds), "metrics": metrics}
    out = path.with_suffix(".card.json")
    out.write_text(json.dumps(card, indent=2) + "\n")
    return out


def train_detector_main(out: Path, frames: int, epochs: int, seed: int) -> str:
    """Make the training frames, train, export ONNX + model card; returns a summary."""
    import tempfile

    from dalek_assets.training.data import make_training_set

    cfg = TrainConfig(seed=seed, frames=frames, epochs=epochs)
    t0 = time.monotonic()
    images, boxes = make_training_set(frames, seed=seed)
    net = train(images, boxes, cfg)
    path = export_onnx(net, out)
    data = {"generator": "dalek_assets.training.data.make_training_set", "seed": seed,
            "frames": frames, "boxes": int(sum(len(b) for b in boxes))}
    del images
    with tempfile.TemporaryDirectory() as tmp:
        val = validation_set(Path(tmp) / "val", seed + 1)
        chosen = choose_conf_threshold(path, val, Path(tmp))
    metrics = {"validation": {"generator": "dalek dataset labeled-frames (first day, cameras "
                              f"{list(VALIDATION_CAMERAS)})", "seed": seed + 1, "iou": 0.01,
                              **chosen}}
    seconds = time.monotonic() - t0
    card = write_model_card(path, cfg, data, metrics=metrics, seconds=seconds)
    size = path.stat().st_size / 1e6
    return f"trained in {seconds:.0f} s: {path} ({size:.2f} MB), model card {card}"
