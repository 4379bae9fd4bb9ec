"""YOLO ONNX object detector: letterbox, inference, decoding and per-class NMS.

Paper, "Reconstruction of Aerial Objects Using YOLOv5 and SORT": YOLOv5 marks detections on each
frame individually. :class:`OnnxDetector` runs a YOLOv5, YOLOv8-style or end-to-end ONNX export
with onnxruntime on the CPU, and refuses an output it cannot decode rather than guess:

* input: the session's first input (named ``images`` by the exporters; the name is read from the
  session), ``[B, 3, H, W]`` float32 RGB scaled by 1/255. Grey 8-bit frames are replicated to the
  three channels; 3-channel frames are taken as OpenCV's BGR and swapped to RGB.
* output: the session's first output, in one of three layouts (:data:`LAYOUTS`), all in
  letterboxed input pixels with the sigmoid and the grid decoding already in the graph:

  - ``yolov5``: ``[B, N, 5 + nc]`` rows of ``(cx, cy, w, h, objectness, class scores...)``;
  - ``yolov8``: ``[B, 4 + nc, N]`` (ultralytics' raw export: no objectness, confidence = the
    best class score);
  - ``end2end``: ``[B, K, 6]`` rows of ``(x1, y1, x2, y2, score, class)``, already NMS-ed:
    ultralytics' ``nms=True`` export and the NMS-free end-to-end heads (YOLOv10, YOLO26).

  ``nc`` comes from the ``names`` metadata (a Python dict literal, ``"{0: 'airplane'}"``,
  parsed with :func:`ast.literal_eval`; classes without a name become ``class_<i>``). The layout
  is the one the output shape fits for that ``nc``; an output whose shape fits none is refused
  (``ValueError`` naming the shape), never decoded with another class count. One ambiguity is
  left: with a single class, ``[B, K, 6]`` fits both YOLOv5 and end-to-end. Ultralytics'
  metadata settles it (``end2end: True``, ``args`` with ``'nms': True``, or ``author:
  Ultralytics``/a ``task`` key: ultralytics never exports the YOLOv5 layout); without it, it is
  YOLOv5 (whose exporter writes only ``stride``/``names``), and ``layout=`` overrides. Non-detect
  ultralytics tasks (``task`` other than ``detect``) and RT-DETR (``head: RTDETRDecoder``:
  normalised boxes) are refused. Without ``names`` the layout is guessed from the shape as
  before (the attribute axis is the short one).
* yolov5/yolov8: confidence = objectness x class score (YOLOv5's ``non_max_suppression``:
  candidates need objectness > ``conf_threshold`` first, then the best class's product >
  ``conf_threshold``; one label per box), then NMS per class (IoU > ``iou_threshold``
  suppresses the lower score), at most ``max_det`` boxes per image. end2end: rows with score >
  ``conf_threshold``, best first, at most ``max_det``, no further NMS; a class column that is not
  whole class indices in ``[0, nc)`` is refused (it is not this layout).
* input size: a static one is the model's; a dynamic one is the caller's ``imgsz`` if given,
  else ultralytics' ``imgsz`` metadata (``"[640, 640]"``, H and W), else 640 x 640, rounded up
  to the stride.

Letterbox (YOLOv5's with ``auto=False``, ``scaleFill=False``): scale ``r = min(H/h, W/w)``, the
resized image is ``round(w r) x round(h r)`` (Python ``round``, cv2 INTER_LINEAR), padded with
grey 114 to ``W x H``, the padding split ``left = round(dw/2 - 0.1)``, ``top = round(dh/2 - 0.1)``
(the odd pixel goes right/bottom). When the model's input size equals the frame size (a native
512x640 export) there is no resize and no padding: the frames go straight into the float buffer.

Box convention: YOLO's pixel-edge coordinates, the image spanning ``[0, w] x [0, h]`` (column c
covers ``[c, c + 1)``). A box is mapped back to the original frame exactly by undoing the actual
offset and the actual per-axis scale of the resized image (``x = (x' - left) / (round(w r) / w)``)
and clipped to the image. The camera model and the simulator's truth put pixel centres at
integer coordinates: subtract 0.5 to go there.
"""

from __future__ import annotations

import ast
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort

from dalek_assets.reconstruction.sort import iou_matrix

__all__ = [
    "DEFAULT_IMGSZ",
    "LAYOUTS",
    "Letterbox",
    "OnnxDetector",
    "letterbox_params",
    "nms",
    "parse_imgsz",
    "parse_names",
    "parse_stride",
]

LAYOUTS = ("yolov5", "yolov8", "end2end")
DEFAULT_IMGSZ = (640, 640)  # (H, W) for a model with a dynamic input size and no imgsz metadata
PAD_VALUE = 114
DEFAULT_CONF = 0.25  # YOLOv5's detect.py
_MAX_NMS = 30000  # candidates kept (highest confidence first) before NMS, as YOLOv5
_MAX_WH = 7680.0  # class offset of the per-class NMS: boxes of two classes never overlap
_EMPTY = np.zeros((0, 6), dtype=np.float64)


def parse_names(text: str | None, nc: int | None = None) -> dict[int, str]:
    """Class names from a model's ``names`` metadata: a dict or list literal (YOLOv5/v8 write
    ``"{0: 'airplane', 1: 'bird'}"``), parsed safely; missing/unreadable -> ``class_<i>``."""
    names: dict[int, str] = {}
    if text:
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            value = None
        if isinstance(value, dict):
            for k, v in value.items():
                try:
                    names[int(k)] = str(v)
                except (TypeError, ValueError):
                    continue
        elif isinstance(value, list | tuple):
            names = {i: str(v) for i, v in enumerate(value)}
    if nc is not None:
        names = {i: names.get(i, f"class_{i}") for i in range(nc)}
    return names


def parse_conf(text: str | None, default: float = DEFAULT_CONF) -> float:
    """A model's own operating point (metadata ``conf_threshold``, which this project's
    ``train-detector`` writes after choosing it on a validation set); YOLOv5's 0.25 otherwise."""
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"model metadata conf_threshold must be a number, got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise ValueError(f"model metadata conf_threshold must be in (0, 1), got {value}")
    return value


def parse_stride(text: str | None, default: int = 32) -> int:
    """The largest stride from a ``stride`` metadata value (``"32"`` or ``"[8, 16, 32]"``)."""
    if not text:
        return default
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return default
    if isinstance(value, list | tuple):
        value = max(value) if value else default
    try:
        return int(value)
    except (TypeError, ValueError):
        return default


def parse_imgsz(text: str | None) -> tuple[int, int] | None:
    """``(H, W)`` from ultralytics' ``imgsz`` metadata (``"[640, 640]"``, or ``"640"``);
    None when absent or unreadable."""
    if not text:
        return None
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None
    if isinstance(value, int):
        value = (value, value)
    if (not isinstance(value, list | tuple) or len(value) != 2
            or not all(isinstance(v, int) and v > 0 for v in value)):
        return None
    return int(value[0]), int(value[1])


def _literal(text: str | None):
    try:
        return ast.literal_eval(text) if text else None
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None


def _layout_hints(meta: dict[str, str]) -> tuple[bool, bool]:
    """(ultralytics export, end-to-end/NMS output) from ultralytics' export metadata."""
    args = _literal(meta.get("args"))
    e2e = (str(meta.get("end2end", "")).strip() == "True"
           or (isinstance(args, dict) and args.get("nms") is True))
    ultra = meta.get("author") == "Ultralytics" or "task" in meta
    return ultra or e2e, e2e


@dataclass(frozen=True)
class Letterbox:
    """How a ``(h, w)`` frame sits in the ``(H, W)`` model input: resized to ``new_w x new_h``
    and offset by ``(left, top)``; ``identity`` when nothing is resized or padded."""

    h: int
    w: int
    H: int
    W: int
    new_h: int
    new_w: int
    top: int
    left: int

    @property
    def identity(self) -> bool:
        return (self.h, self.w) == (self.H, self.W)

    @property
    def scale_x(self) -> float:
        return self.new_w / self.w

    @property
    def scale_y(self) -> float:
        return self.new_h / self.h

    def to_original(self, boxes: np.ndarray) -> np.ndarray:
        """(x1, y1, x2, y2) in input pixels -> original-frame pixels, clipped (in place)."""
        if not self.identity:
            boxes[:, [0, 2]] -= self.left
            boxes[:, [1, 3]] -= self.top
            boxes[:, [0, 2]] /= self.scale_x
            boxes[:, [1, 3]] /= self.scale_y
        boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0.0, self.w)
        boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0.0, self.h)
        return boxes


def letterbox_params(h: int, w: int, H: int, W: int) -> Letterbox:
    """YOLOv5's letterbox geometry (``auto=False``): see the module docstring for the rounding."""
    r = min(H / h, W / w)
    new_w, new_h = int(round(w * r)), int(round(h * r))
    dw, dh = (W - new_w) / 2.0, (H - new_h) / 2.0
    return Letterbox(h, w, H, W, new_h, new_w, int(round(dh - 0.1)), int(round(dw - 0.1)))


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, max_det: int) -> np.ndarray:
    """Greedy NMS: indices kept, best score first; IoU > ``iou_threshold`` suppresses.

    One IoU row per kept box against the survivors (O(kept x n)), so the cost follows the number
    of objects, not the number of candidates squared.
    """
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size and len(keep) < max_det:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        rest = order[1:]
        iou = iou_matrix(boxes[i : i + 1], boxes[rest])[0]
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.intp)


def execution_providers(requested: Sequence[str] | None = None) -> list[str]:
    """onnxruntime execution providers, best first (issue 13: a GPU worker by configuration).

    None or empty: the CPU. ``["CUDAExecutionProvider", "CPUExecutionProvider"]`` runs the model
    on the GPU and any operator CUDA lacks on the CPU. A provider this onnxruntime build lacks is
    an error, not onnxruntime's silent fall-back to the CPU: a "GPU" worker that quietly ran on
    its CPU would be a capacity plan off by an order of magnitude. The CUDA provider needs the
    ``onnxruntime-gpu`` package (instead of ``onnxruntime``) and CUDA on the worker.
    """
    wanted = [p.strip() for p in (requested or []) if p.strip()] or ["CPUExecutionProvider"]
    available = ort.get_available_providers()
    missing = [p for p in wanted if p not in available]
    if missing:
        raise ValueError(f"onnxruntime {ort.__version__} here has no {', '.join(missing)} "
                         f"(available: {', '.join(available)}); the CUDA provider needs "
                         "onnxruntime-gpu and CUDA on this worker")
    return wanted


def _cores() -> int:
    """Cores this process may run on (the affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _static(dim) -> int | None:
    return dim if isinstance(dim, int) and dim > 0 else None


class OnnxDetector:
    """A YOLOv5 (or YOLOv8-layout) ONNX export run with onnxruntime on the CPU.

    ``model``: a path or the serialised bytes. ``imgsz`` ``(H, W)`` (or one int) is used only when
    the model's input size is dynamic (default: the model's ``imgsz`` metadata, else 640 x 640);
    ``batch_size`` only when its batch is dynamic (a static batch is taken from the model).
    ``intra_op_num_threads=None`` uses every core. ``layout`` (one of :data:`LAYOUTS`) overrides
    the choice from the output shape (the class count must still fit it).

    :meth:`detect_batch` returns, per frame, a ``(k, 6)`` float64 array of
    ``x1, y1, x2, y2, score, class`` in original-frame pixels, best score first.
    """

    def __init__(
        self,
        model: str | os.PathLike | bytes,
        *,
        conf_threshold: float | None = None,
        iou_threshold: float = 0.45,
        max_det: int = 300,
        imgsz: int | tuple[int, int] | None = None,
        batch_size: int = 4,
        intra_op_num_threads: int | None = None,
        layout: str | None = None,
        agnostic_nms: bool = False,
        providers: Sequence[str] | None = None,
    ) -> None:
        if layout is not None and layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        self.iou_threshold = float(iou_threshold)
        self.max_det = int(max_det)
        self.agnostic_nms = bool(agnostic_nms)
        self.model_path = None if isinstance(model, bytes) else Path(model)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(intra_op_num_threads or _cores())
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        src = model if isinstance(model, bytes) else str(model)
        wanted = execution_providers(providers)
        self.session = ort.InferenceSession(src, opts, providers=wanted)
        #: The providers the session actually uses, best first (recorded in the metadata).
        self.providers: list[str] = list(self.session.get_providers())
        lost = [p for p in wanted if p != "CPUExecutionProvider" and p not in self.providers]
        if lost:  # built in, but not usable here (no GPU, no CUDA libraries): never run silently
            raise ValueError(f"onnxruntime could not start {', '.join(lost)} on this worker "
                             f"(the session has {', '.join(self.providers)}); check its GPU and "
                             "CUDA libraries")

        inp = self.session.get_inputs()[0]
        self.input_name: str = inp.name
        self.output_name: str = self.session.get_outputs()[0].name
        shape = list(inp.shape)
        if len(shape) != 4 or shape[1] not in (3, "3"):
            raise ValueError(f"model input {inp.name!r} must be [B, 3, H, W], got {inp.shape}")
        self.input_dtype = np.float16 if inp.type == "tensor(float16)" else np.float32
        meta = self.session.get_modelmeta().custom_metadata_map
        self.metadata: dict[str, str] = dict(meta)
        self.conf_threshold: float = (
            parse_conf(meta.get("conf_threshold")) if conf_threshold is None
            else float(conf_threshold)
        )
        self.stride: int = parse_stride(meta.get("stride"))
        task, head = meta.get("task"), meta.get("head")
        if task is not None and task != "detect":
            raise ValueError(f"model task {task!r}: only detection outputs are decoded")
        if head == "RTDETRDecoder":
            raise ValueError("RT-DETR exports (normalised boxes) are not decoded")
        if imgsz is None:
            imgsz = parse_imgsz(meta.get("imgsz")) or DEFAULT_IMGSZ
        if isinstance(imgsz, int):
            imgsz = (imgsz, imgsz)
        s = self.stride  # a dynamic size is rounded up to a multiple of the stride, as YOLOv5
        H, W = _static(shape[2]), _static(shape[3])
        self.input_hw: tuple[int, int] = (
            H or -(-int(imgsz[0]) // s) * s,
            W or -(-int(imgsz[1]) // s) * s,
        )
        self.dynamic_batch = _static(shape[0]) is None
        self.batch_size: int = int(batch_size) if self.dynamic_batch else int(shape[0])
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")

        named = parse_names(meta.get("names"))
        self._nc_meta = (max(named) + 1) if named else None
        self._ultralytics, self._end2end_hint = _layout_hints(self.metadata)
        self._layout_override = layout
        self.layout: str | None = None
        self.nc: int | None = None
        self.names: dict[int, str] = named
        self._resolve_layout(self.session.get_outputs()[0].shape)
        self._buf_f: np.ndarray | None = None
        self._buf_u8: np.ndarray | None = None

    # ------------------------------------------------------------------ layout and metadata

    def _no_fit(self, shape: Sequence, nc: int | None) -> str:
        """The refusal: the shape, the class count and the layouts it was checked against."""
        if nc is None:
            return (f"model output {list(shape)} fits no layout: YOLOv5 [B, N, 5+nc], "
                    f"YOLOv8 [B, 4+nc, N] or end-to-end [B, K, 6]")
        return (f"model output {list(shape)} fits no layout for the {nc} classes of its `names` "
                f"metadata: YOLOv5 [B, N, {5 + nc}], YOLOv8 [B, {4 + nc}, N] or end-to-end "
                f"[B, K, 6]")

    def _pick_layout(self, d1: int | None, d2: int | None, shape: Sequence) -> str | None:
        """The layout the output's static dims fit for the ``names`` class count (None: decide
        on the first run, from the actual output); see the module docstring."""
        nc = self._nc_meta
        if nc is None:
            if d2 == 6 and self._ultralytics:
                return "end2end"  # ultralytics exports no YOLOv5 layout
            if d1 is None and d2 is None:
                return None
            if d1 is not None and d2 is not None:  # the attribute axis is the short one
                return "yolov5" if (d2 <= d1 and d2 >= 6) or d1 < 5 else "yolov8"
            return "yolov5" if d2 is not None else "yolov8"
        fits = [name for name, ok in (("yolov5", d2 == 5 + nc), ("yolov8", d1 == 4 + nc),
                                      ("end2end", d2 == 6)) if ok]
        if len(fits) > 1 and self._ultralytics:
            fits = [f for f in fits if f != "yolov5"]
        if len(fits) > 1 and "end2end" in fits:
            fits = ["end2end"] if self._end2end_hint else [f for f in fits if f != "end2end"]
        if len(fits) > 1:  # YOLOv5 and YOLOv8 both fit: the attribute axis is the short one
            return "yolov5" if d2 <= d1 else "yolov8"
        if fits:
            return fits[0]
        if d1 is None or d2 is None:
            return None
        raise ValueError(self._no_fit(shape, nc))

    def _resolve_layout(self, shape: Sequence) -> None:
        """Pick the output's layout (:data:`LAYOUTS`) from its shape and the class count."""
        if len(shape) != 3:
            raise ValueError(self._no_fit(shape, self._nc_meta))
        d1, d2 = _static(shape[1]), _static(shape[2])
        nc = self._nc_meta
        layout = self._layout_override or self._pick_layout(d1, d2, shape)
        if layout is None:
            return
        attrs = d1 if layout == "yolov8" else d2
        if attrs is None:
            return  # decided on the first run, from the actual output
        if layout == "end2end":
            if attrs != 6:
                raise ValueError(f"model output {list(shape)} is not the end-to-end layout "
                                 f"[B, K, 6] (x1, y1, x2, y2, score, class)")
        else:
            nc_out = attrs - (5 if layout == "yolov5" else 4)
            if nc_out < 1:
                raise ValueError(f"output {list(shape)} has no class scores for layout {layout}")
            if nc is not None and nc_out != nc:
                raise ValueError(self._no_fit(shape, nc))
            nc = nc_out
        self.layout, self.nc = layout, nc
        if nc is not None:
            self.names = parse_names(self.metadata.get("names"), nc)

    # ------------------------------------------------------------------------- preprocessing

    def _float_buffer(self) -> np.ndarray:
        if self._buf_f is None:
            self._buf_f = np.empty((self.batch_size, 3, *self.input_hw), dtype=self.input_dtype)
        return self._buf_f

    def _letterbox_buffer(self, channels: int) -> np.ndarray:
        if self._buf_u8 is None or self._buf_u8.shape[1] != channels:
            self._buf_u8 = np.empty((self.batch_size, channels, *self.input_hw), dtype=np.uint8)
        return self._buf_u8

    def preprocess(self, frames: Sequence[np.ndarray] | np.ndarray) -> tuple[np.ndarray, Letterbox]:
        """Frames (all one size, grey HxW or BGR HxWx3 uint8) -> the model's input tensor.

        One vectorised uint8 -> float conversion per batch into a preallocated buffer (the grey
        channel broadcast to RGB); frames of the model's own size are converted directly (one
        ``np.divide`` for an ``(n, h, w)`` array), without letterbox copies. At most
        ``batch_size`` frames; the returned tensor is reused by the next call.
        """
        n = len(frames)
        if not 0 < n <= self.batch_size:
            raise ValueError(f"preprocess takes 1..{self.batch_size} frames, got {n}")
        first = np.asarray(frames[0])
        h, w = first.shape[:2]
        grey = first.ndim == 2
        lb = letterbox_params(h, w, *self.input_hw)
        fbuf = self._float_buffer()
        scale = self.input_dtype(255.0)
        if lb.identity:  # native size: straight into the float buffer, no staging copy
            if isinstance(frames, np.ndarray) and frames.dtype == np.uint8:
                src = frames[:, None] if grey else frames[..., ::-1].transpose(0, 3, 1, 2)
                np.divide(src, scale, out=fbuf[:n], casting="unsafe")
                return fbuf, lb
            for i, f in enumerate(frames):
                f = np.asarray(f)
                self._check(f, h, w, grey)
                src = f[None] if grey else f[..., ::-1].transpose(2, 0, 1)
                np.divide(src, scale, out=fbuf[i], casting="unsafe")
            return fbuf, lb
        ubuf = self._letterbox_buffer(1 if grey else 3)
        ubuf[:n].fill(PAD_VALUE)
        t, le = lb.top, lb.left
        for i, f in enumerate(frames):
            f = np.asarray(f)
            self._check(f, h, w, grey)
            r = cv2.resize(f, (lb.new_w, lb.new_h), interpolation=cv2.INTER_LINEAR)
            dst = ubuf[i, :, t : t + lb.new_h, le : le + lb.new_w]
            dst[:] = r[None] if grey else r[..., ::-1].transpose(2, 0, 1)
        np.divide(ubuf[:n], scale, out=fbuf[:n], casting="unsafe")
        return fbuf, lb

    @staticmethod
    def _check(f: np.ndarray, h: int, w: int, grey: bool) -> None:
        if f.shape[:2] != (h, w) or (f.ndim == 2) != grey or f.dtype != np.uint8:
            raise ValueError(f"frames of one batch must all be {h}x{w} uint8 of one kind")

    # -------------------------------------------------------------------------- inference

    def raw(self, tensor: np.ndarray) -> np.ndarray:
        """Run the session on one prepared ``[batch, 3, H, W]`` tensor; the first output."""
        out = self.session.run([self.output_name], {self.input_name: tensor})[0]
        if self.layout is None:
            self._resolve_layout(out.shape)
            if self.layout is None:
                raise ValueError(f"cannot tell the output layout of shape {out.shape}")
        return out

    def detect(self, frame: np.ndarray) -> np.ndarray:
        """Detections of one frame: ``(k, 6)`` x1, y1, x2, y2, score, class (original pixels)."""
        return self.detect_batch([frame])[0]

    def detect_batch(self, frames: Sequence[np.ndarray] | np.ndarray) -> list[np.ndarray]:
        """Detections of each frame (list of ``(k, 6)`` arrays), run ``batch_size`` at a time.

        A static-batch model gets its last, partial batch padded (the padding's results are
        dropped). ``frames`` may be a list or an ``(n, h, w)`` uint8 array (fastest).
        """
        out: list[np.ndarray] = []
        B = self.batch_size
        for s in range(0, len(frames), B):
            chunk = frames[s : s + B]
            n = len(chunk)
            tensor, lb = self.preprocess(chunk)
            if not self.dynamic_batch:
                if n < B:
                    tensor[n:] = 0
            else:
                tensor = tensor[:n]
            pred = self.raw(tensor)
            out.extend(self.postprocess(pred[i], lb) for i in range(n))
        return out

    # ------------------------------------------------------------------------ postprocessing

    def postprocess(self, pred: np.ndarray, lb: Letterbox) -> np.ndarray:
        """One image's raw output (``[N, 5+nc]``, ``[4+nc, N]`` or ``[K, 6]``) -> ``(k, 6)``."""
        conf_thr = self.conf_threshold
        if self.layout == "end2end":
            return self._postprocess_end2end(pred, lb)
        if self.layout == "yolov5":
            cand = pred[pred[:, 4] > conf_thr]
            if not len(cand):
                return _EMPTY.copy()
            cand = cand.astype(np.float64)
            cls_scores = cand[:, 5:] * cand[:, 4:5]
            xywh = cand[:, :4]
        else:
            mx = pred[4:].max(axis=0)
            sel = mx > conf_thr
            if not sel.any():
                return _EMPTY.copy()
            cand = pred[:, sel].T.astype(np.float64)
            cls_scores = cand[:, 4:]
            xywh = cand[:, :4]
        cls = cls_scores.argmax(axis=1)
        conf = cls_scores[np.arange(len(cls)), cls]
        ok = conf > conf_thr
        if not ok.all():
            xywh, conf, cls = xywh[ok], conf[ok], cls[ok]
        if not len(conf):
            return _EMPTY.copy()
        if len(conf) > _MAX_NMS:
            top = np.argsort(-conf, kind="stable")[:_MAX_NMS]
            xywh, conf, cls = xywh[top], conf[top], cls[top]
        boxes = np.empty((len(conf), 4))
        half = xywh[:, 2:4] * 0.5
        boxes[:, :2] = xywh[:, :2] - half
        boxes[:, 2:] = xywh[:, :2] + half
        offset = 0.0 if self.agnostic_nms else cls[:, None] * _MAX_WH
        keep = nms(boxes + offset, conf, self.iou_threshold, self.max_det)
        det = np.empty((len(keep), 6))
        det[:, :4] = boxes[keep]
        det[:, 4] = conf[keep]
        det[:, 5] = cls[keep]
        lb.to_original(det)
        return det

    def _postprocess_end2end(self, pred: np.ndarray, lb: Letterbox) -> np.ndarray:
        """``[K, 6]`` x1, y1, x2, y2, score, class rows, already NMS-ed by the model: threshold,
        best first, at most ``max_det``, mapped back through the letterbox."""
        det = pred[pred[:, 4] > self.conf_threshold].astype(np.float64)
        if not len(det):
            return _EMPTY.copy()
        cls = det[:, 5]
        nc = self.nc
        if (not np.all(np.isfinite(cls)) or np.any(cls != np.round(cls)) or cls.min() < 0
                or (nc is not None and cls.max() >= nc)):
            raise ValueError(
                f"end-to-end output: class column {np.unique(cls)[:5].tolist()} is not class "
                f"indices in [0, {nc if nc is not None else 'nc'}); this output is not "
                f"[x1, y1, x2, y2, score, class]")
        order = np.argsort(-det[:, 4], kind="stable")[: self.max_det]
        det = det[order]
        lb.to_original(det)
        return det

    def __repr__(self) -> str:
        src = self.model_path or "<bytes>"
        return (
            f"OnnxDetector({src}, layout={self.layout}, nc={self.nc}, input={self.input_hw}, "
            f"batch={self.batch_size}{' (dynamic)' if self.dynamic_batch else ''}, "
            f"conf={self.conf_threshold}, iou={self.iou_threshold})"
        )
