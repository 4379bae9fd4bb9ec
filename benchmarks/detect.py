"""Detector-stage speed and memory: decode only vs decode + detect of a 5-minute segment.

Paper, "Reconstruction of Aerial Objects Using YOLOv5 and SORT": YOLOv5 runs on every frame of
the 10 fps archive. A 3000-frame (5-minute) 640x512 segment is written with the simulator's
SegmentWriter (noise sky, an FFC square in a few frames); then

* decode only: :func:`~dalek_assets.ingest.probe.iter_frames` over the segment;
* decode + detect: :func:`~dalek_assets.reconstruction.detect_segment.detect_segment` (batches,
  ONNX inference at the native 512x640 input, FFC recognition, treeline flagging) with the
  packaged model ``dalek_assets/resources/models/detector.onnx`` if it exists, else a small
  YOLOv5-layout CNN built here with onnx.helper (stride-2 3x3 convs with SiLU to a stride-8
  head, 3 anchors, sigmoid and grid decoding in the graph; random weights, objectness biased
  low so that, as on a real sky, almost nothing passes the threshold);
* peak RSS of decode + detect in a fresh process at 1x and 3x the segment length (memory must
  not depend on the length).

Target: >= 100 frames/s decode + detect on the 2-core machine. Figures only, no assertions.

    python benchmarks/detect.py [--frames 3000] [--batch 4] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dalek_assets.ingest.probe import iter_frames
from dalek_assets.reconstruction.detect_segment import DEFAULT_MODEL_PATH, detect_segment
from dalek_assets.reconstruction.detector import OnnxDetector
from dalek_assets.synthetic.writer import SegmentWriter

H, W = 512, 640


def small_cnn(path: Path, nc: int = 1, widths=(8, 16, 32), seed: int = 0) -> Path:
    """A representative small YOLOv5-layout detector: ``[B,3,512,640] -> [B, 3*64*80, 5+nc]``."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    inits, nodes = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr), name=name))
        return name

    def conv(x, cin, cout, k, s, name, act=True, bias=None):
        w = const(f"{name}.w", rng.normal(0, (2.0 / (cin * k * k)) ** 0.5,
                                          (cout, cin, k, k)).astype(np.float32))
        b = const(f"{name}.b", np.zeros(cout, np.float32) if bias is None else bias)
        y = f"{name}.y"
        nodes.append(helper.make_node("Conv", [x, w, b], [y], kernel_shape=[k, k],
                                      strides=[s, s], pads=[k // 2] * 4))
        if not act:
            return y
        nodes.append(helper.make_node("Sigmoid", [y], [f"{name}.s"]))
        nodes.append(helper.make_node("Mul", [y, f"{name}.s"], [f"{name}.a"]))
        return f"{name}.a"

    x, cin = "images", 3
    for i, c in enumerate(widths):
        x, cin = conv(x, cin, c, 3, 2, f"down{i}"), c
    x = conv(x, cin, cin, 3, 1, "neck")
    na, no = 3, 5 + nc
    stride = 2 ** len(widths)
    gh, gw = H // stride, W // stride
    bias = np.zeros((na, no), np.float32)
    bias[:, 4] = -9.0  # objectness ~1e-4 on an empty sky
    x = conv(x, cin, na * no, 1, 1, "head", act=False, bias=bias.ravel())
    nodes += [
        helper.make_node("Reshape", [x, const("s5", np.array([-1, na, no, gh, gw]))], ["r5"]),
        helper.make_node("Transpose", ["r5"], ["t5"], perm=[0, 1, 3, 4, 2]),
        helper.make_node("Sigmoid", ["t5"], ["p"]),
        helper.make_node("Split", ["p", const("sp", np.array([2, 2, no - 4]))],
                         ["pxy", "pwh", "prest"], axis=4),
    ]
    gy, gx = np.mgrid[0:gh, 0:gw]
    grid = (np.stack([gx, gy], -1)[None, None] - 0.5).astype(np.float32)
    anchors = np.array([[10, 13], [16, 30], [33, 23]], np.float32).reshape(1, na, 1, 1, 2)
    nodes += [  # xy = (2 s - 0.5 + grid) * stride, wh = (2 s)^2 * anchor
        helper.make_node("Mul", ["pxy", const("two", np.float32(2.0))], ["xy2"]),
        helper.make_node("Add", ["xy2", const("grid", grid)], ["xyg"]),
        helper.make_node("Mul", ["xyg", const("stride", np.float32(stride))], ["xy"]),
        helper.make_node("Mul", ["pwh", "two"], ["wh2"]),
        helper.make_node("Mul", ["wh2", "wh2"], ["whsq"]),
        helper.make_node("Mul", ["whsq", const("anchors", anchors)], ["wh"]),
        helper.make_node("Concat", ["xy", "wh", "prest"], ["cat"], axis=4),
        helper.make_node("Reshape", ["cat", const("s3", np.array([-1, na * gh * gw, no]))],
                         ["output0"]),
    ]
    graph = helper.make_graph(
        nodes, "small_yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, H, W])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT,
                                       ["batch", na * gh * gw, no])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    helper.set_model_props(model, {"stride": str(stride), "names": "{0: 'airplane'}"})
    onnx.checker.check_model(model)
    path.write_bytes(model.SerializeToString())
    return path


def write_segment(path: Path, frames: int, seed: int = 0) -> Path:
    """A noise-sky segment (vignetted level, 1.5 DN noise) with an FFC square every 1800
    frames for 7 frames, written by the simulator's SegmentWriter."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    base = 100 * (1 - 0.15 * ((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / (W / 2) ** 2)
    bank = np.clip(base[None] + rng.normal(0, 1.5, (16, H, W)), 0, 255).astype(np.uint8)
    with SegmentWriter(path, fsync=False) as w:
        for i in range(frames):
            f = bank[i % len(bank)]
            if 900 <= i % 1800 < 907:
                f = f.copy()
                f[10:50, 590:630] = 240
            w.write(f)
    return path


def child(video: str, model: str, batch: int, threads: int | None) -> None:
    """Decode + detect in this process; print the summary and the peak RSS (KiB) as JSON."""
    det = OnnxDetector(model, batch_size=batch, intra_op_num_threads=threads)
    mask = np.zeros((H, W), bool)
    mask[480:] = True
    _, s = detect_segment(video, det, mask=mask, batch=batch)
    s["peak_rss_kib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps(s))


def run_child(video: Path, model: Path, batch: int, threads: int | None) -> dict:
    cmd = [sys.executable, __file__, "--child", str(video), str(model), "--batch", str(batch)]
    if threads:
        cmd += ["--threads", str(threads)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    ap.add_argument("--child", nargs=2, metavar=("VIDEO", "MODEL"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], args.child[1], args.batch, args.threads)
        return

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if DEFAULT_MODEL_PATH.is_file():
            model, which = DEFAULT_MODEL_PATH, f"packaged model {DEFAULT_MODEL_PATH}"
        else:
            model = small_cnn(tmp / "small_cnn.onnx")
            which = ("small YOLOv5-layout CNN built here (3x3/s2 convs 8-16-32 + 3x3 neck, "
                     "SiLU, stride-8 head, 3 anchors, 15360 rows) - no packaged model yet")
        t0 = time.perf_counter()
        seg = write_segment(tmp / "seg1.mp4", args.frames)
        seg3 = write_segment(tmp / "seg3.mp4", 3 * args.frames)
        t_write = time.perf_counter() - t0

        decode = []
        for _ in range(2):
            t0 = time.perf_counter()
            n = sum(1 for _ in iter_frames(seg))
            decode.append(n / (time.perf_counter() - t0))
        det = OnnxDetector(model, batch_size=args.batch, intra_op_num_threads=args.threads)
        full = 0.0  # best of 2 runs (the machine may be shared): the first warms up
        for _ in range(2):
            t0 = time.perf_counter()
            _, s = detect_segment(seg, det, batch=args.batch)
            full = max(full, s["frames_read"] / (time.perf_counter() - t0))
        first = np.stack([f for i, f in iter_frames(seg) if i < args.batch])
        tensor = det.preprocess(first)[0].copy()
        infer, reps = 0.0, 25
        for _ in range(4):
            t0 = time.perf_counter()
            for _ in range(reps):
                det.raw(tensor)
            infer = max(infer, reps * args.batch / (time.perf_counter() - t0))

        r1 = run_child(seg, model, args.batch, args.threads)
        r3 = run_child(seg3, model, args.batch, args.threads)

    threads = det.session.get_session_options().intra_op_num_threads
    print(f"detector stage on a {args.frames}-frame 640x512 segment ({os.cpu_count()} cores, "
          f"batch {args.batch}, onnxruntime threads {threads})")
    print(f"  model: {which}")
    print(f"  (segments written in {t_write:.1f} s)")
    print(f"  decode only (iter_frames)            : {max(decode):8.0f} frames/s")
    print(f"  inference only (session.run, best)   : {infer:8.0f} frames/s")
    print(f"  decode + detect (detect_segment)     : {full:8.0f} frames/s  (target >= 100)")
    print(f"  detect stage alone (from the two)    : {1 / (1 / full - 1 / max(decode)):8.0f} "
          "frames/s")
    print(f"  ratio decode+detect / decode         : {full / max(decode):8.2f}")
    print(f"  FFC frames found / detections        : {s['ffc_frames']} / {s['detections']}")
    print(f"  peak RSS, {args.frames:5d} frames               : "
          f"{r1['peak_rss_kib'] / 1024:8.1f} MiB  ({r1['fps']:.0f} frames/s)")
    print(f"  peak RSS, {3 * args.frames:5d} frames               : "
          f"{r3['peak_rss_kib'] / 1024:8.1f} MiB  ({r3['fps']:.0f} frames/s)")


if __name__ == "__main__":
    main()
