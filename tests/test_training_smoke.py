"""The detector's training code runs end to end on a few frames and exports a YOLOv5-layout ONNX
file that onnxruntime loads (needs the optional `train` extra: torch)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")


def test_train_two_steps_and_export(tmp_path):
    import onnxruntime as ort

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
