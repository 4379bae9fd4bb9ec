"""Detections of one archive segment: stream, batch, detect, drop the FFC square, flag treeline.

Paper, "Reconstruction of Aerial Objects Using YOLOv5 and SORT" (YOLOv5 marks detections on each
frame individually) and "Basic Checks on Recorded Dataset" (the flat-field-calibration square in
the top-right corner is detected by YOLO; detections overlapping the camera's treeline mask are
not used). :func:`detect_segment` streams a segment with
:func:`~dalek_assets.ingest.probe.iter_frames` into one reused ``(batch, H, W)`` buffer, so memory
does not grow with the segment's length, and per batch:

* runs the :class:`~dalek_assets.reconstruction.detector.OnnxDetector`;
* recognises FFC frames from the image (:mod:`~dalek_assets.reconstruction.ffc`) and drops every
  detection overlapping the FFC square in them (never reported); the rows of an FFC frame that
  survive carry ``ffc=True``. The decoder's BGR frame is kept for that (only its top-right
  search region): a colour video's square is recognised by its green, a grey video's by grey
  level; the detector always runs on the grey frame (``cv2.COLOR_BGR2GRAY``, as
  :func:`~dalek_assets.ingest.probe.iter_frames` gives it);
* flags ``masked`` detections, whose box covers at least one treeline pixel, in O(1) per box
  with a summed-area table of the mask; they stay in the table (the asset stores them,
  downstream stages ignore them).

Boxes: YOLO works in pixel edges (column c spans [c, c+1)); the table is in the project's
pixel-centre convention (OpenCV's and :class:`~dalek_assets.calibration.camera.CameraModel`'s:
column c spans [c - 0.5, c + 0.5)), so detections, the simulator's truth and projected ADS-B
positions compare directly: every coordinate is the detector's minus 0.5.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from dalek_assets.ingest.archive_store import open_video
from dalek_assets.mot import write_mot
from dalek_assets.reconstruction.detector import OnnxDetector
from dalek_assets.reconstruction.ffc import FFCDetector, drop_ffc_detections

__all__ = [
    "DEFAULT_MODEL_PATH",
    "DETECTION_COLUMNS",
    "TreelineMask",
    "default_model_path",
    "detect_main",
    "detect_segment",
    "write_mot_detections",
]

DEFAULT_MODEL_PATH = Path(__file__).resolve().parents[1] / "resources" / "models" / "detector.onnx"
PIXEL_CENTRE_SHIFT = 0.5
DETECTION_COLUMNS = (
    "frame_index", "x1", "y1", "x2", "y2", "cx", "cy", "w", "h", "area", "aspect", "score",
    "class_id", "class_name", "masked", "ffc",
)


class TreelineMask:
    """A treeline mask (bool HxW, True = obstructed) as a summed-area table: does a box cover
    any masked pixel, in four look-ups per box."""

    def __init__(self, mask: np.ndarray) -> None:
        m = np.asarray(getattr(mask, "mask", mask))
        if m.ndim != 2:
            raise ValueError(f"a treeline mask is 2-D (H, W), got shape {m.shape}")
        m = m if m.dtype == bool else m > 127
        self.shape: tuple[int, int] = m.shape
        self.sat = cv2.integral(m.astype(np.uint8), sdepth=cv2.CV_32S)  # (H+1, W+1)

    def overlaps(self, boxes: np.ndarray) -> np.ndarray:
        """bool per (x1, y1, x2, y2) box: it covers a masked pixel. Pixel (r, c) spans
        [c, c+1) x [r, r+1); a degenerate box still covers the pixel it lies in."""
        b = np.asarray(boxes, dtype=np.float64)
        if b.size == 0:
            return np.zeros(len(b), dtype=bool)
        b = b.reshape(-1, b.shape[-1])
        h, w = self.shape
        c0 = np.clip(np.floor(b[:, 0]), 0, w).astype(np.intp)
        r0 = np.clip(np.floor(b[:, 1]), 0, h).astype(np.intp)
        c1 = np.clip(np.ceil(b[:, 2]), 0, w).astype(np.intp)
        r1 = np.clip(np.ceil(b[:, 3]), 0, h).astype(np.intp)
        c1 = np.maximum(c1, np.minimum(c0 + 1, w))
        r1 = np.maximum(r1, np.minimum(r0 + 1, h))
        s = self.sat
        return (s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0]) > 0


def _empty_frame() -> pd.DataFrame:
    df = pd.DataFrame({c: np.zeros(0) for c in DETECTION_COLUMNS})
    return df.astype({"frame_index": np.int64, "class_id": np.int64, "class_name": object,
                      "masked": bool, "ffc": bool})


def _iter_decoded(path: Path, shown: str | Path | None = None):
    """Yield ``(index, grey HxW, decoded frame)``: :func:`~dalek_assets.ingest.probe.iter_frames`
    (same grey frames, same errors) that also hands out the decoder's BGR frame. ``shown``:
    the name errors give (the s3 URI of a temporary copy)."""
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened():
            raise ValueError(f"{shown or path}: cannot be opened as a video")
        index = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
            yield index, grey, frame
            index += 1
    finally:
        cap.release()


def _frame_count(path: Path) -> int | None:
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()
    return n if n > 0 else None


def detect_segment(
    path: str | Path,
    detector: OnnxDetector,
    mask: np.ndarray | TreelineMask | None = None,
    batch: int | None = None,
    *,
    ffc: FFCDetector | None = None,
    ffc_pad: float = 2.0,
) -> tuple[pd.DataFrame, dict]:
    """``(detections, summary)`` of one segment (columns :data:`DETECTION_COLUMNS`).

    ``mask``: the camera's treeline mask (bool HxW, a :class:`TreelineMask`, or a camera model
    with a ``mask``); ``batch``: frames per batch (default: the detector's batch size).
    ``summary``: frames_read, frames_expected (the container's count), ffc_frames,
    ffc_frame_indices (0-based: such a frame shows no sky), ffc_dropped, decode_errors,
    detections, masked_detections, seconds, fps. A file that cannot
    be opened raises :class:`ValueError` (probe segments first); a decode failure mid-file
    (an exception, or the stream ending before the container's frame count) ends the segment
    and is recorded in ``decode_errors``, not raised. An ``s3://`` path is decoded from a
    temporary local copy (:func:`~dalek_assets.ingest.archive_store.open_video`), deleted after.
    """
    t0 = time.perf_counter()
    with open_video(path) as local:
        return _detect_local(local, path, detector, mask, batch, ffc, ffc_pad, t0)


def _detect_local(path: Path, shown, detector: OnnxDetector, mask, batch: int | None,
                  ffc: FFCDetector | None, ffc_pad: float, t0: float
                  ) -> tuple[pd.DataFrame, dict]:
    """:func:`detect_segment` of a local file; ``shown``: the path as the caller gave it."""
    B = int(batch or detector.batch_size)
    if B < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    tmask = None if mask is None else mask if isinstance(mask, TreelineMask) else TreelineMask(mask)
    expected = _frame_count(path)
    ffc = ffc or FFCDetector()
    stream = _iter_decoded(path, shown)
    crops: np.ndarray | None = None  # the FFC search regions of the batch, as decoded
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (frame idx, det, ffc flag)
    buf: np.ndarray | None = None
    index = np.zeros(B, dtype=np.int64)
    n_read = n_ffc = n_dropped = errors = 0
    ffc_frames: list[np.ndarray] = []  # indices of the FFC frames (criterion 4 of the ADS-B sets)
    first = True
    done = False
    while not done:
        n = 0
        while n < B:
            try:
                item = next(stream)
            except StopIteration:
                done = True
                break
            except ValueError:
                if first:  # cannot be opened: not a mid-file failure
                    raise
                errors += 1
                done = True
                break
            except (cv2.error, OSError):
                errors += 1
                done = True
                break
            first = False
            i, frame, raw = item
            if buf is None:
                buf = np.empty((B, *frame.shape), dtype=np.uint8)
                if tmask is not None and tmask.shape != frame.shape[:2]:
                    raise ValueError(f"mask is {tmask.shape}, frames are {frame.shape[:2]}")
                rh, rw = ffc._crop_bounds(*frame.shape[:2])
                crops = np.empty((B, rh, rw, *raw.shape[2:]), dtype=np.uint8)
            elif frame.shape != buf.shape[1:] or raw.shape[2:] != crops.shape[3:]:
                errors += 1  # the stream changed size: treat as a decode failure
                done = True
                break
            buf[n] = frame
            crops[n] = raw[:rh, raw.shape[1] - rw :]
            index[n] = i
            n += 1
        if n == 0:
            break
        frames = buf[:n]
        dets = detector.detect_batch(frames)
        flags, boxes = ffc.detect_region(crops[:n], frames.shape[2])
        n_read += n
        n_ffc += int(flags.sum())
        ffc_frames.append(index[:n][flags].copy())
        for k in range(n):
            d = dets[k]
            if flags[k]:
                d, dropped = drop_ffc_detections(d, boxes[k], ffc_pad)
                n_dropped += int(dropped.sum())
            if len(d):
                parts.append((np.full(len(d), index[k]), d, np.full(len(d), bool(flags[k]))))
    if expected is not None and n_read < expected and errors == 0:
        errors = 1  # the decoder stopped before the end the container declares

    df = _table(parts, detector.names, tmask)
    seconds = time.perf_counter() - t0
    summary = {
        "path": str(shown),
        "frames_read": n_read,
        "frames_expected": expected,
        "ffc_frames": n_ffc,
        "ffc_frame_indices": (np.concatenate(ffc_frames) if ffc_frames
                              else np.zeros(0, np.int64)).astype(np.int32),
        "ffc_dropped": n_dropped,
        "decode_errors": errors,
        "detections": int(len(df)),
        "masked_detections": int(df["masked"].sum()) if len(df) else 0,
        "seconds": seconds,
        "fps": n_read / seconds if seconds > 0 else 0.0,
    }
    return df, summary


def _table(parts, names: dict[int, str], tmask: TreelineMask | None) -> pd.DataFrame:
    if not parts:
        return _empty_frame()
    frame_index = np.concatenate([p[0] for p in parts])
    det = np.concatenate([p[1] for p in parts])
    ffc = np.concatenate([p[2] for p in parts])
    masked = tmask.overlaps(det[:, :4]) if tmask is not None else np.zeros(len(det), bool)
    # The detector's pixel-edge boxes -> the project's pixel-centre convention (module doc).
    x1, y1, x2, y2 = (det[:, k] - PIXEL_CENTRE_SHIFT for k in range(4))
    w, h = x2 - x1, y2 - y1
    cls = det[:, 5].astype(np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        aspect = np.where(h > 0, w / np.where(h > 0, h, 1.0), np.nan)
    ids, inverse = np.unique(cls, return_inverse=True)
    class_name = np.array([names.get(int(c), f"class_{int(c)}") for c in ids], object)[inverse]
    return pd.DataFrame({
        "frame_index": frame_index.astype(np.int64), "x1": x1, "y1": y1, "x2": x2, "y2": y2,
        "cx": (x1 + x2) / 2, "cy": (y1 + y2) / 2, "w": w, "h": h, "area": w * h,
        "aspect": aspect, "score": det[:, 4], "class_id": cls, "class_name": class_name,
        "masked": masked, "ffc": ffc,
    })


def write_mot_detections(
    df: pd.DataFrame, path: str | Path, *, include_masked: bool = False
) -> Path:
    """MOTChallenge detections ``frame,-1,x,y,w,h,score,-1,-1,-1`` with 1-based frames, for SORT
    (:mod:`~dalek_assets.reconstruction.tracking`); treeline-masked rows are left out unless
    ``include_masked`` (downstream ignores them)."""
    if not include_masked and len(df):
        df = df[~df["masked"].to_numpy(bool)]
    rows = pd.DataFrame({
        "frame": df["frame_index"].to_numpy(np.int64) + 1,
        "id": np.full(len(df), -1, dtype=np.int64),
        "x": df["x1"].to_numpy(float), "y": df["y1"].to_numpy(float),
        "w": df["w"].to_numpy(float), "h": df["h"].to_numpy(float),
        "conf": df["score"].to_numpy(float),
    })
    return write_mot(path, rows, kind="det")


def default_model_path() -> Path:
    """The packaged detector, or a :class:`FileNotFoundError` saying how to get one."""
    if not DEFAULT_MODEL_PATH.is_file():
        raise FileNotFoundError(
            f"no packaged detector model at {DEFAULT_MODEL_PATH}: train one with "
            "`dalek train-detector` (it writes it there), or pass --model PATH.onnx"
        )
    return DEFAULT_MODEL_PATH


def _camera_mask(video: Path) -> tuple[np.ndarray | None, int | None]:
    """The treeline mask of the camera named by an archive-style file name, if any."""
    try:
        from dalek_assets.calibration.camera import site_cameras
        from dalek_assets.ingest.archive import parse_segment_name
        from dalek_assets.site import load_site

        site = load_site()
        camera, _ = parse_segment_name(video.resolve(), site.archive.pattern)
        return site_cameras(site)[camera].mask, camera
    except (ValueError, KeyError, OSError):
        return None, None


def detect_main(video: Path, model: Path | None, out: Path) -> str:
    """``dalek detect VIDEO [--model M] --out det.txt``: detect every frame, write MOTChallenge
    detections, return a summary. The treeline mask is the site camera's when the file name
    follows the archive layout (masked detections are then not written). ``VIDEO`` may be an
    archive folder: every segment under it (files named by the archive layout) goes to
    ``out/<relative path>.txt``; a segment that cannot be read is reported, not fatal."""
    video, out = Path(video), Path(out)
    model_path = Path(model) if model is not None else default_model_path()
    if not model_path.is_file():
        raise FileNotFoundError(f"detector model {model_path} does not exist")
    detector = OnnxDetector(model_path)
    if video.is_dir():
        return _detect_archive(video, detector, out)
    return _detect_one(video, detector, out)


def _detect_one(video: Path, detector: OnnxDetector, out: Path) -> str:
    mask, camera = _camera_mask(video)
    df, s = detect_segment(video, detector, mask=mask)
    write_mot_detections(df, out)
    written = s["detections"] - s["masked_detections"]
    lines = [
        f"{video}: {s['frames_read']} frames in {s['seconds']:.1f} s ({s['fps']:.0f} frames/s), "
        f"{s['ffc_frames']} FFC frames ({s['ffc_dropped']} detections on the FFC square dropped)",
        f"  {s['detections']} detections"
        + (f", {s['masked_detections']} on camera {camera}'s treeline (not written)"
           if camera is not None else " (no treeline mask: file name not in the archive layout)"),
        f"  {written} detections -> {out}",
    ]
    if s["decode_errors"]:
        lines.append(
            f"  decode error: stopped after {s['frames_read']} of {s['frames_expected']} frames"
        )
    return "\n".join(lines)


def _detect_archive(root: Path, detector: OnnxDetector, out: Path) -> str:
    from dalek_assets.calibration.camera import site_cameras
    from dalek_assets.ingest.archive import parse_segment_name
    from dalek_assets.site import load_site

    site = load_site()
    pattern = site.archive.pattern
    cameras = site_cameras(site)  # once: every segment of a camera shares its treeline mask
    videos = []
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.name.startswith("."):
            try:
                camera, _ = parse_segment_name(p.relative_to(root), pattern)
            except ValueError:
                continue
            videos.append((p, cameras[camera].mask if camera in cameras else None))
    if not videos:
        raise ValueError(f"no segments named by the archive layout ({pattern}) under {root}")
    t0 = time.perf_counter()
    frames = dets = 0
    failed = []
    for p, mask in videos:
        rel = p.relative_to(root)
        try:
            df, s = detect_segment(p, detector, mask=mask)
        except ValueError as exc:
            failed.append(f"  {rel}: {exc}")
            continue
        write_mot_detections(df, out / rel.with_suffix(".txt"))
        frames += s["frames_read"]
        dets += s["detections"] - s["masked_detections"]
        if s["decode_errors"]:
            failed.append(f"  {rel}: decode error after {s['frames_read']} frames (the "
                          "detections up to there are written)")
    seconds = time.perf_counter() - t0
    lines = [f"{root}: {len(videos)} segments, {frames} frames in {seconds:.0f} s "
             f"({frames / max(seconds, 1e-9):.0f} frames/s), {dets} detections -> {out}"]
    if failed:
        lines += [f"{len(failed)} segment(s) not fully read:", *failed]
    return "\n".join(lines)
