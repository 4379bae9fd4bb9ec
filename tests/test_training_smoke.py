"""The detector's training code runs end to end on a few frames: two optimiser steps, an ONNX
export in the YOLOv5 layout, and the export loaded and run by the pipeline's own
:class:`OnnxDetector` on a frame (needs torch: the `dev` extra pins the same CPU build as
`train`).

Outside CI a missing torch skips this module; under CI (``CI`` set, as `.ci/run` runs) it fails
the test instead, so a broken install cannot silently drop the training code from the suite.
"""

import importlib.util
import os

import numpy as np
import pytest

UNDER_CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
# Looked up, not imported: torch is imported by the test itself, not at collection.
MISSING = [m for m in ("torch", "onnx") if importlib.util.find_spec(m) is None]
if MISSING and not UNDER_CI:
    pytest.skip(f"training needs the `train` extra (missing {MISSING})", allow_module_level=True)


def test_train_two_steps_export_and_detect(tmp_path):
    if MISSING:
        pytest.fail(f"CI installs `.[dev]`, which pins torch==2.13.0, yet {MISSING} are missing")
    import onnxruntime as ort

    from dalek_assets.reconstruction.detector import OnnxDetector
    from dalek_assets.training.data import make_training_set
    from dalek_assets.training.train import TrainConfig, export_onnx, train

    frames, boxes = make_training_set(8, seed=1, objects_per_frame=10)
    assert frames.shape == (8, 512, 640) and all(b.shape[1] == 5 for b in boxes)
    net = train(frames, boxes, TrainConfig(frames=8, epochs=1, batch=4), log=lambda *_: None)
    path = export_onnx(net, tmp_path / "m.onnx")
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["stride"] == "8" and meta["names"] == "{0: 'airplane', 1: 'bird'}"
    x = np.repeat(frames[:2, None], 3, axis=1).astype(np.float32) / 255
    (out,) = session.run(None, {"images": x})
    assert out.shape == (2, 64 * 80 * 2, 7)  # stride 8, 2 anchors, 5 + 2 classes
    assert np.all((out[..., 4:] >= 0) & (out[..., 4:] <= 1))  # sigmoid inside the graph

    # The pipeline's detector reads the export as the pipeline would: layout, classes and the
    # native input from the file, the same input tensor, and the best raw row back as the top
    # detection (two steps leave the scores low: the threshold sits just under the best one).
    conf = out[0, :, 4:5] * out[0, :, 5:]
    best = np.unravel_index(np.argmax(conf), conf.shape)
    det = OnnxDetector(path, conf_threshold=0.9 * float(conf[best]), batch_size=2)
    assert (det.layout, det.nc, det.input_hw) == ("yolov5", 2, (512, 640))
    assert det.names == {0: "airplane", 1: "bird"} and det.dynamic_batch
    tensor, lb = det.preprocess(frames[:2])
    assert lb.identity
    np.testing.assert_array_equal(tensor[:2], x)
    np.testing.assert_allclose(det.raw(tensor[:2]), out, rtol=1e-5, atol=1e-6)
    found = det.detect(frames[0])
    assert found.ndim == 2 and found.shape[1] == 6 and len(found) >= 1
    cx, cy, w, h = out[0, best[0], :4].astype(np.float64)
    top = np.clip([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 0, [640, 512, 640, 512])
    np.testing.assert_allclose(found[0, :4], top, rtol=1e-5, atol=1e-3)
    assert found[0, 4] == pytest.approx(float(conf[best]), rel=1e-5) and found[0, 5] == best[1]
    assert np.all(np.diff(found[:, 4]) <= 0)  # best first
