"""Detections of a whole camera-day: every readable segment through the detector, in time order.

Paper, "Reconstruction of Aerial Objects Using YOLOv5 and SORT" and "Basic Checks on Recorded
Dataset". Only ``ok`` segments of ``video_segments`` are read; a segment that fails while being
decoded is recorded in the per-segment summary (``error``) and the day goes on. Each detection
gets a warehouse-unique id (:mod:`dalek_assets.ids`) and the timestamp of its
frame (segment start + frame index / fps). ``archive_root`` may be ``s3://bucket/prefix``: each
segment is then decoded from a temporary local copy (:mod:`dalek_assets.ingest.archive_store`),
and an object that is gone is recorded like a local file that cannot be opened.
"""

from __future__ import annotations

from datetime import date
from pathlib import Path

import pandas as pd

from dalek_assets.ids import camera_day_ids
from dalek_assets.ingest.archive_store import ArchiveRoot
from dalek_assets.reconstruction.detect_segment import DETECTION_COLUMNS, detect_segment
from dalek_assets.reconstruction.detector import OnnxDetector

SUMMARY_KEYS = ("frames_expected", "frames_read", "ffc_frames", "ffc_dropped", "decode_errors",
                "detections", "masked_detections")


def detect_camera_day(segments: pd.DataFrame, archive_root: str | Path, detector: OnnxDetector,
                      mask, camera: int, day: date, model_name: str, model_sha256: str = ""):
    """(detections, per-segment summary) DataFrames of one camera-day.

    ``model_name`` and ``model_sha256`` identify the model in the summary: a name alone does not
    tell two trainings of ``detector.onnx`` apart.
    """
    ok = segments[segments["status"] == "ok"].sort_values("start_utc")
    store = ArchiveRoot(archive_root)
    dets, summaries = [], []
    for seg in ok.itertuples():
        try:
            df, summary = detect_segment(store.locate(seg.source), detector, mask)
            error = ""
        except (ValueError, OSError) as exc:
            df, summary = pd.DataFrame(columns=list(DETECTION_COLUMNS)), {}
            error = f"{type(exc).__name__}: {exc}"
        fps = seg.fps or 10.0
        df = df.assign(
            segment=seg.file_name,
            timestamp=seg.start_utc + pd.to_timedelta(df["frame_index"].astype(float) / fps,
                                                      unit="s"),
            source=seg.source,
        )
        dets.append(df)
        summaries.append({"segment": seg.file_name, "start_utc": seg.start_utc,
                          **{k: int(summary.get(k, 0)) for k in SUMMARY_KEYS},
                          "ffc_frame_indices": [int(i) for i in
                                                summary.get("ffc_frame_indices", [])],
                          "error": error, "model": model_name, "model_sha256": model_sha256,
                          "source": seg.source})
    det = pd.concat(dets, ignore_index=True) if dets else pd.DataFrame(
        columns=[*DETECTION_COLUMNS, "segment", "timestamp", "source"])
    det.insert(0, "detection_id", camera_day_ids(camera, day, len(det)))
    summary = pd.DataFrame(summaries, columns=["segment", "start_utc", *SUMMARY_KEYS,
                                               "ffc_frame_indices", "error",
                                               "model", "model_sha256", "source"])
    return det, summary
