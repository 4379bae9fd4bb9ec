"""OnnxDetector on real onnxruntime sessions of tiny ONNX graphs built with onnx.helper.

The graphs return a CONSTANT tensor of known boxes (plus 0 x the mean of the input, so the input
is consumed and the batch follows it), with YOLOv5's ``stride``/``names`` metadata: what the
detector decodes is therefore known to the last bit, in input pixels, and must come back in the
original frame's pixels.
"""

from __future__ import annotations

import re

import dagster as dg
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

import dalek_assets.reconstruction.detect_segment as detect_segment_module
from dalek_assets.mot import read_mot
from dalek_assets.reconstruction.detect_segment import (
    DETECTION_COLUMNS,
    TreelineMask,
    detect_main,
    detect_segment,
    write_mot_detections,
)
from dalek_assets.reconstruction.detector import (
    OnnxDetector,
    letterbox_params,
    nms,
    parse_imgsz,
    parse_names,
    parse_stride,
)
from dalek_assets.synthetic.writer import SegmentWriter

NAMES = "{0: 'airplane', 1: 'bird'}"


def constant_model(
    rows: np.ndarray,
    input_shape=(1, 3, 640, 640),
    metadata: dict[str, str] | None = None,
) -> bytes:
    """A model whose output is ``rows`` ([N, K] -> [B, N, K], or any [1, a, b] layout) for any
    input: out = rows + 0 * mean(images over C, H, W) broadcast over the batch."""
    rows = np.asarray(rows, dtype=np.float32)
    if rows.ndim == 2:
        rows = rows[None]
    const = numpy_helper.from_array(rows, name="rows")
    axes = numpy_helper.from_array(np.array([1, 2, 3], np.int64), name="axes")
    unsq = numpy_helper.from_array(np.array([1, 2], np.int64), name="unsq")
    zero = numpy_helper.from_array(np.array(0.0, np.float32), name="zero")
    nodes = [
        helper.make_node("ReduceMean", ["images", "axes"], ["m"], keepdims=0),
        helper.make_node("Unsqueeze", ["m", "unsq"], ["m3"]),
        helper.make_node("Mul", ["m3", "zero"], ["z"]),
        helper.make_node("Add", ["rows", "z"], ["output0"]),
    ]
    dims = list(input_shape)  # ints are static, strings named dynamic dimensions
    out_dims = ["batch" if not isinstance(input_shape[0], int) else input_shape[0],
                rows.shape[1], rows.shape[2]]
    graph = helper.make_graph(
        nodes,
        "constant_detector",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, dims)],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, out_dims)],
        initializer=[const, axes, unsq, zero],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    meta = {"stride": "32", "names": NAMES} if metadata is None else metadata
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model)
    return model.SerializeToString()


# Rows in letterboxed input pixels (640x640; a 640x512 frame sits at rows 64..575).
# cx, cy, w, h, obj, cls0, cls1
V5_ROWS = np.array(
    [
        [100.0, 164.0, 20.0, 10.0, 0.9, 0.8, 0.1],  # A: airplane, conf 0.72
        [101.0, 164.0, 20.0, 10.0, 0.8, 0.8, 0.1],  # A': duplicate of A, conf 0.64 -> NMS
        [100.0, 164.0, 20.0, 10.0, 0.9, 0.1, 0.9],  # B: same box, bird 0.81: other class, kept
        [300.0, 300.0, 8.0, 8.0, 0.9, 0.2, 0.1],  # C: conf 0.18 < 0.25 -> dropped
        [400.0, 400.0, 8.0, 8.0, 0.2, 1.0, 0.0],  # D: objectness 0.2 < 0.25 -> dropped
        [630.0, 60.0, 30.0, 20.0, 0.7, 0.9, 0.0],  # E: half in the top padding -> clipped
        [250.5, 500.25, 6.5, 3.25, 0.5, 0.6, 0.0],  # F: conf 0.30, fractional pixels
    ],
    dtype=np.float32,
)


def _conf(obj, cls):
    return float(np.float32(obj)) * float(np.float32(cls))


# Expected in the original 640x512 frame: y - 64, clipped to [0, 640] x [0, 512].
EXPECTED = np.array(
    [
        [90.0, 95.0, 110.0, 105.0, _conf(0.9, 0.9), 1],  # B
        [90.0, 95.0, 110.0, 105.0, _conf(0.9, 0.8), 0],  # A
        [615.0, 0.0, 640.0, 6.0, _conf(0.7, 0.9), 0],  # E
        [247.25, 434.625, 253.75, 437.875, _conf(0.5, 0.6), 0],  # F
    ]
)


def frame_640x512(seed=0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (512, 640), dtype=np.uint8)


def test_yolov5_layout_letterboxed_boxes_exact():
    det = OnnxDetector(constant_model(V5_ROWS))
    assert det.layout == "yolov5" and det.nc == 2
    assert det.input_name == "images" and det.input_hw == (640, 640)
    assert det.names == {0: "airplane", 1: "bird"} and det.stride == 32
    out = det.detect(frame_640x512())
    assert out.shape == EXPECTED.shape
    np.testing.assert_allclose(out[:, :4], EXPECTED[:, :4], atol=1e-4, rtol=0)
    np.testing.assert_allclose(out[:, 4], EXPECTED[:, 4], rtol=1e-7)  # conf = obj x cls
    np.testing.assert_array_equal(out[:, 5], EXPECTED[:, 5])


def test_nms_and_thresholds_are_parameters():
    det = OnnxDetector(constant_model(V5_ROWS), conf_threshold=0.1, iou_threshold=0.99)
    out = det.detect(frame_640x512())
    # C (0.18) and D (0.2) now pass; at IoU 0.99 the 1-px shifted duplicate A' (IoU 0.9) stays.
    assert len(out) == 7
    assert np.isclose(out[:, 4], _conf(0.8, 0.8)).any()
    assert np.isclose(out[:, 4], _conf(0.9, 0.2)).any()
    agnostic = OnnxDetector(constant_model(V5_ROWS), agnostic_nms=True)
    out = agnostic.detect(frame_640x512())
    assert len(out) == 3 and out[0, 5] == 1  # bird B suppresses airplane A across classes
    one = OnnxDetector(constant_model(V5_ROWS), max_det=1).detect(frame_640x512())
    assert len(one) == 1 and one[0, 4] == pytest.approx(_conf(0.9, 0.9))


def test_yolov8_layout_transposed_no_objectness():
    # [4 + nc, N]: cx, cy, w, h, cls0, cls1 (confidence = best class score).
    rows = np.array(
        [
            [100.0, 164.0, 20.0, 10.0, 0.72, 0.1],
            [101.0, 164.0, 20.0, 10.0, 0.64, 0.1],
            [300.0, 300.0, 8.0, 8.0, 0.2, 0.1],
            [630.0, 60.0, 30.0, 20.0, 0.1, 0.63],
        ],
        dtype=np.float32,
    ).T[None]
    det = OnnxDetector(constant_model(rows))
    assert det.layout == "yolov8" and det.nc == 2
    out = det.detect(frame_640x512())
    expected = np.array(
        [[90.0, 95.0, 110.0, 105.0, 0.72, 0], [615.0, 0.0, 640.0, 6.0, 0.63, 1]]
    )
    np.testing.assert_allclose(out[:, :4], expected[:, :4], atol=1e-4, rtol=0)
    np.testing.assert_allclose(out[:, 4], expected[:, 4], rtol=1e-6)
    np.testing.assert_array_equal(out[:, 5], expected[:, 5])


def test_downscaled_letterbox_maps_back_exactly():
    # 320x320 input: r = 0.5, the frame becomes 320x256 at rows 32..287.
    rows = np.array([[50.0, 82.0, 10.0, 6.0, 0.9, 0.9, 0.0]], np.float32)
    det = OnnxDetector(constant_model(rows, input_shape=(1, 3, 320, 320)))
    out = det.detect(frame_640x512())
    np.testing.assert_allclose(out[0, :4], [90.0, 94.0, 110.0, 106.0], atol=1e-4, rtol=0)


def test_letterbox_geometry_and_padding():
    lb = letterbox_params(512, 640, 640, 640)
    assert (lb.new_h, lb.new_w, lb.top, lb.left) == (512, 640, 64, 0)
    odd = letterbox_params(511, 640, 640, 640)  # 129 px of padding: 64 top, 65 bottom
    assert (odd.top, odd.new_h) == (64, 511)
    assert letterbox_params(512, 640, 512, 640).identity
    det = OnnxDetector(constant_model(V5_ROWS))
    frame = frame_640x512(1)
    tensor, _ = det.preprocess([frame])
    assert tensor.dtype == np.float32 and tensor.shape == (1, 3, 640, 640)
    pad = np.float32(114) / np.float32(255)
    assert np.all(tensor[0, :, :64] == pad) and np.all(tensor[0, :, 576:] == pad)
    for c in range(3):  # grey replicated to R, G, B; scaled by 1/255
        np.testing.assert_array_equal(tensor[0, c, 64:576], frame / np.float32(255))


def test_bgr_frames_become_rgb():
    det = OnnxDetector(constant_model(V5_ROWS, input_shape=(1, 3, 512, 640)))
    bgr = np.random.default_rng(2).integers(0, 256, (512, 640, 3), dtype=np.uint8)
    tensor, lb = det.preprocess([bgr])
    assert lb.identity
    np.testing.assert_array_equal(tensor[0, 0], bgr[..., 2] / np.float32(255))
    np.testing.assert_array_equal(tensor[0, 2], bgr[..., 0] / np.float32(255))


def test_native_512x640_model_skips_letterbox():
    rows = V5_ROWS.copy()
    rows[:, 1] -= 64.0  # the same boxes, now in native frame pixels
    det = OnnxDetector(constant_model(rows, input_shape=(1, 3, 512, 640)))
    assert det.input_hw == (512, 640)
    frames = np.stack([frame_640x512(3)])
    tensor, lb = det.preprocess(frames)
    assert lb.identity
    np.testing.assert_array_equal(tensor[0, 1], frames[0] / np.float32(255))
    out = det.detect_batch(frames)[0]
    expected = EXPECTED.copy()
    expected[2, :4] = [615.0, 0.0, 640.0, 6.0]  # E: y from -4 to 6 -> clipped at 0 as before
    np.testing.assert_allclose(out[:, :4], expected[:, :4], atol=1e-4, rtol=0)
    assert det.detect_batch(list(frames))[0].tolist() == out.tolist()


def test_metadata_parsing():
    assert parse_names("{0: 'airplane', 1: 'bird'}") == {0: "airplane", 1: "bird"}
    assert parse_names("['a', 'b']") == {0: "a", 1: "b"}
    assert parse_names("__import__('os').system('true')", nc=2) == {0: "class_0", 1: "class_1"}
    assert parse_names(None, nc=1) == {0: "class_0"}
    assert parse_names("{0: 'plane'}", nc=3) == {0: "plane", 1: "class_1", 2: "class_2"}
    assert parse_stride("32") == 32 and parse_stride("[8, 16, 32]") == 32
    assert parse_stride("garbage", default=16) == 16 and parse_stride(None) == 32
    det = OnnxDetector(constant_model(V5_ROWS, metadata={}))
    assert det.names == {0: "class_0", 1: "class_1"} and det.stride == 32
    rows = np.zeros((20, 8), np.float32)  # nc = 3 from the shape when names are missing
    assert OnnxDetector(constant_model(rows, metadata={})).nc == 3


def test_dynamic_batch_and_static_batch_padding():
    rows = np.array([[100.0, 164.0, 20.0, 10.0, 0.9, 0.8, 0.1]], np.float32)
    dyn = OnnxDetector(constant_model(rows, input_shape=("batch", 3, 640, 640)), batch_size=3)
    assert dyn.dynamic_batch and dyn.batch_size == 3
    frames = np.stack([frame_640x512(i) for i in range(7)])
    out = dyn.detect_batch(frames)
    assert len(out) == 7
    for o in out:
        np.testing.assert_allclose(o[:, :4], [[90.0, 95.0, 110.0, 105.0]], atol=1e-4)
    static = OnnxDetector(constant_model(np.repeat(rows[None], 2, 0),
                                         input_shape=(2, 3, 640, 640)), batch_size=5)
    assert not static.dynamic_batch and static.batch_size == 2  # the model's batch wins
    assert len(static.detect_batch(list(frames[:3]))) == 3  # last batch padded


def test_dynamic_input_size_uses_imgsz_rounded_to_stride():
    rows = np.array([[50.0, 82.0, 10.0, 6.0, 0.9, 0.9, 0.0]], np.float32)
    det = OnnxDetector(constant_model(rows, input_shape=(1, 3, "h", "w")), imgsz=300)
    assert det.input_hw == (320, 320)
    out = det.detect(frame_640x512())
    np.testing.assert_allclose(out[0, :4], [90.0, 94.0, 110.0, 106.0], atol=1e-4, rtol=0)


def test_nms_keeps_best_and_suppresses_above_threshold():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10.0]])
    scores = np.array([0.5, 0.9, 0.3, 0.1])
    assert nms(boxes, scores, 0.45, 300).tolist() == [1, 2]
    assert nms(boxes, scores, 0.95, 300).tolist() == [1, 0, 2]
    assert nms(boxes, scores, 0.45, 1).tolist() == [1]
    assert nms(boxes[:0], scores[:0], 0.45, 300).tolist() == []


def test_empty_output_and_bad_models():
    rows = np.array([[100.0, 164.0, 20.0, 10.0, 0.1, 0.8, 0.1]], np.float32)
    out = OnnxDetector(constant_model(rows)).detect(frame_640x512())
    assert out.shape == (0, 6)
    with pytest.raises(ValueError):
        OnnxDetector(constant_model(V5_ROWS), layout="yolov7")


# ------------------------------------------------- end-to-end layout, refusals, imgsz metadata

# What ultralytics writes into an `nms=True` export (str() of each value) and into an
# end-to-end (YOLOv10/YOLO26) one.
ULTRA_NMS = {"author": "Ultralytics", "task": "detect", "stride": "32", "names": NAMES,
             "imgsz": "[640, 640]", "batch": "1", "end2end": "False",
             "args": "{'batch': 1, 'half': False, 'dynamic': False, 'nms': True}"}
ULTRA_E2E = {**ULTRA_NMS, "end2end": "True", "args": "{'batch': 1, 'nms': False}"}

# x1, y1, x2, y2, score, class in letterboxed input pixels (frame at rows 64..575), NMS-ed.
E2E_ROWS = np.array(
    [
        [90.0, 159.0, 110.0, 169.0, 0.9, 1],  # A: bird
        [615.0, 50.0, 645.0, 70.0, 0.7, 0],  # B: into the top padding and past the right edge
        [247.25, 498.625, 253.75, 501.875, 0.3, 0],  # C: fractional pixels
        [300.0, 300.0, 308.0, 308.0, 0.2, 1],  # D: 0.2 < 0.25 -> dropped
        [90.0, 159.0, 110.0, 169.0, 0.8, 0],  # E: A's box as an airplane: no NMS on top
        [0.0, 0.0, 0.0, 0.0, 0.0, 0],  # padding rows of the fixed-K output
        [0.0, 0.0, 0.0, 0.0, 0.0, 0],
    ],
    dtype=np.float32,
)
E2E_EXPECTED = np.array(  # y - 64, clipped to the 640x512 frame, best score first
    [
        [90.0, 95.0, 110.0, 105.0, np.float32(0.9), 1],  # A
        [90.0, 95.0, 110.0, 105.0, np.float32(0.8), 0],  # E
        [615.0, 0.0, 640.0, 6.0, np.float32(0.7), 0],  # B
        [247.25, 434.625, 253.75, 437.875, np.float32(0.3), 0],  # C
    ]
)


def _assert_dets(out, expected):
    assert out.shape == expected.shape
    np.testing.assert_allclose(out[:, :4], expected[:, :4], atol=1e-4, rtol=0)
    np.testing.assert_allclose(out[:, 4], expected[:, 4], rtol=1e-7)
    np.testing.assert_array_equal(out[:, 5], expected[:, 5])


@pytest.mark.parametrize("meta", [ULTRA_NMS, ULTRA_E2E, {"stride": "32", "names": NAMES}])
def test_end2end_layout_letterboxed_boxes_exact(meta):
    # [1, K, 6] with 2 classes fits only the end-to-end layout, whatever else the metadata says.
    det = OnnxDetector(constant_model(E2E_ROWS, metadata=meta))
    assert det.layout == "end2end" and det.nc == 2
    assert det.names == {0: "airplane", 1: "bird"}
    _assert_dets(det.detect(frame_640x512()), E2E_EXPECTED)
    # The threshold and max_det apply; iou_threshold does not (the model did the NMS).
    low = OnnxDetector(constant_model(E2E_ROWS, metadata=meta), conf_threshold=0.1,
                       iou_threshold=0.01, max_det=5).detect(frame_640x512())
    assert len(low) == 5 and low[4, 4] == pytest.approx(0.2)
    one = OnnxDetector(constant_model(E2E_ROWS, metadata=meta), max_det=1)
    _assert_dets(one.detect(frame_640x512()), E2E_EXPECTED[:1])


def test_one_class_six_columns_by_the_exporters_metadata():
    # With one class [1, K, 6] fits YOLOv5 (5 + 1) and end-to-end: the exporter's metadata decides.
    # Read as YOLOv5 these rows have class score 0 (nothing); as end-to-end, two boxes.
    names = "{0: 'airplane'}"
    rows = np.array([[90.0, 159.0, 110.0, 169.0, 0.9, 0.0],
                     [50.0, 100.0, 70.0, 120.0, 0.5, 0.0]], np.float32)
    expected = np.array([[90.0, 95.0, 110.0, 105.0, np.float32(0.9), 0.0],
                         [50.0, 36.0, 70.0, 56.0, 0.5, 0.0]])
    v5_meta = {"stride": "32", "names": names}  # YOLOv5's exporter writes only these
    v5 = OnnxDetector(constant_model(rows, metadata=v5_meta))
    assert (v5.layout, v5.nc) == ("yolov5", 1)
    assert v5.detect(frame_640x512()).shape == (0, 6)
    for meta in (ULTRA_NMS, ULTRA_E2E, {"author": "Ultralytics"}, {"task": "detect"}):
        e2e = OnnxDetector(constant_model(rows, metadata={**meta, "names": names}))
        assert (e2e.layout, e2e.nc) == ("end2end", 1)
        _assert_dets(e2e.detect(frame_640x512()), expected)
    forced = OnnxDetector(constant_model(rows, metadata=v5_meta), layout="end2end")
    _assert_dets(forced.detect(frame_640x512()), expected)


@pytest.mark.parametrize(
    ("shape", "layout"),
    [((1, 25200, 8), None), ((1, 9, 8400), None), ((1, 300, 9), None), ((1, 25200, 8), "yolov5"),
     ((1, 9, 8400), "yolov8"), ((1, 300, 7), "end2end")],
)
def test_output_that_fits_no_layout_is_refused_naming_its_shape(shape, layout):
    # Two classes in `names`: YOLOv5 needs [B, N, 7], YOLOv8 [B, 6, N], end-to-end [B, K, 6].
    model = constant_model(np.zeros(shape, np.float32))
    dims = str(list(shape))
    with pytest.raises(ValueError, match=re.escape(dims)):
        OnnxDetector(model, layout=layout)


def test_refusals_of_other_outputs_and_tasks():
    with pytest.raises(ValueError, match=re.escape("[1, 300]")):
        _two_dim = helper.make_graph(
            [helper.make_node("ReduceMean", ["images"], ["output0"], keepdims=0, axes=[1, 3])],
            "flat", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 300, 64])],
            [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 300])])
        m = helper.make_model(_two_dim, opset_imports=[helper.make_opsetid("", 13)])
        m.ir_version = 9
        helper.set_model_props(m, {"names": NAMES})
        OnnxDetector(m.SerializeToString())
    for meta, what in (({**ULTRA_NMS, "task": "segment"}, "segment"),
                       ({**ULTRA_NMS, "head": "RTDETRDecoder"}, "RT-DETR")):
        with pytest.raises(ValueError, match=what):
            OnnxDetector(constant_model(E2E_ROWS, metadata=meta))
    # A class column that is no class index (RT-DETR-like scores, or past nc) is not decoded.
    for bad in (0.5, 2.0, -1.0):
        rows = E2E_ROWS.copy()
        rows[2, 5] = bad
        det = OnnxDetector(constant_model(rows, metadata=ULTRA_NMS))
        with pytest.raises(ValueError, match="class column"):
            det.detect(frame_640x512())


def test_dynamic_input_size_honours_imgsz_metadata():
    # 320x320 from the metadata: r = 0.5, the frame becomes 320x256 at rows 32..287.
    rows = np.array([[45.0, 79.0, 55.0, 85.0, 0.9, 1]], np.float32)
    meta = {**ULTRA_NMS, "imgsz": "[320, 320]"}
    dyn = ("batch", 3, "height", "width")
    det = OnnxDetector(constant_model(rows, input_shape=dyn, metadata=meta))
    assert det.input_hw == (320, 320) and det.layout == "end2end"
    _assert_dets(det.detect(frame_640x512()),
                 np.array([[90.0, 94.0, 110.0, 106.0, np.float32(0.9), 1]]))
    wide = OnnxDetector(constant_model(rows, input_shape=dyn,
                                       metadata={**meta, "imgsz": "[256, 320]"}))
    assert wide.input_hw == (256, 320)  # (H, W): the frame fills it, no padding
    tensor, lb = wide.preprocess([frame_640x512()])
    assert tensor.shape[1:] == (3, 256, 320) and (lb.top, lb.left, lb.new_h) == (0, 0, 256)
    # The caller's imgsz wins; a static input ignores both; no metadata keeps 640 x 640.
    assert OnnxDetector(constant_model(rows, input_shape=dyn, metadata=meta),
                        imgsz=640).input_hw == (640, 640)
    assert OnnxDetector(constant_model(rows, input_shape=(1, 3, 512, 640),
                                       metadata=meta)).input_hw == (512, 640)
    no_meta = {k: v for k, v in meta.items() if k != "imgsz"}
    assert OnnxDetector(constant_model(rows, input_shape=dyn,
                                       metadata=no_meta)).input_hw == (640, 640)
    assert parse_imgsz("[640, 480]") == (640, 480) and parse_imgsz("320") == (320, 320)
    assert parse_imgsz("[0, 640]") is None and parse_imgsz("x") is None
    assert parse_imgsz(None) is None


# ------------------------------------------------------------------ treeline mask and segments


def test_treeline_mask_flags_any_masked_pixel_inside_the_box():
    mask = np.zeros((512, 640), bool)
    mask[500:, :] = True  # treeline along the bottom
    mask[100, 200] = True  # one obstructed pixel
    tm = TreelineMask(mask)
    boxes = np.array(
        [
            [10, 480, 20, 499.9],  # ends inside row 499: clear
            [10, 480, 20, 500.1],  # reaches row 500
            [199.5, 99.5, 200.5, 100.5],  # covers pixel (100, 200)
            [200.0, 101.0, 203.0, 104.0],  # beside it: rows 101-103
            [201.0, 99.0, 205.0, 101.0],  # starts at column 201: clear
            [200.2, 100.2, 200.2, 100.2],  # degenerate, inside the pixel
            [-50, -50, 700, 10],  # out of the image on three sides: clipped, clear
            [630, 505, 700, 600],  # beyond the corner: the masked corner pixels count
        ]
    )
    assert tm.overlaps(boxes).tolist() == [False, True, True, False, False, True, False, True]
    assert tm.overlaps(np.zeros((0, 4))).shape == (0,)
    # Same answer as the brute force on random boxes.
    rng = np.random.default_rng(0)
    rnd = np.sort(rng.uniform(-20, 660, (300, 2)), axis=1)
    rnd = np.stack([rnd[:, 0], np.sort(rng.uniform(-20, 530, (300, 2)), axis=1)[:, 0],
                    rnd[:, 1], np.sort(rng.uniform(-20, 530, (300, 2)), axis=1)[:, 1]], 1)
    brute = []
    for x1, y1, x2, y2 in rnd:
        c0, c1 = int(np.clip(np.floor(x1), 0, 640)), int(np.clip(np.ceil(x2), 0, 640))
        r0, r1 = int(np.clip(np.floor(y1), 0, 512)), int(np.clip(np.ceil(y2), 0, 512))
        brute.append(bool(mask[r0:r1, c0:c1].any()))
    assert tm.overlaps(rnd).tolist() == brute


# Native-size boxes (x1, y1, x2, y2) the constant model returns in every frame.
SEG_BOXES = {
    "free": (100.0, 100.0, 110.0, 108.0),
    "on_ffc": (600.0, 20.0, 612.0, 32.0),  # on the FFC square (590..630 x 10..50)
    "treeline": (300.0, 490.0, 320.0, 505.0),  # reaches the mask (rows >= 500)
}


def _segment_model() -> bytes:
    rows = []
    for i, (x1, y1, x2, y2) in enumerate(SEG_BOXES.values()):
        rows.append([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1, 0.9, 0.9 - 0.1 * i, 0.0])
    return constant_model(np.array(rows, np.float32), input_shape=("batch", 3, 512, 640))


def _write_segment(path, n=25, ffc=range(10, 15)):
    rng = np.random.default_rng(0)
    base = rng.integers(95, 105, (512, 640), dtype=np.uint8)
    with SegmentWriter(path, fsync=False) as w:
        for i in range(n):
            f = np.roll(base, i, axis=1)
            if i in ffc:
                f = f.copy()
                f[10:50, 590:630] = 240  # the simulator's FFC square
            w.write(f)


def test_detect_segment_ffc_and_mask(tmp_path):
    path = tmp_path / "seg.mp4"
    _write_segment(path)
    mask = np.zeros((512, 640), bool)
    mask[500:] = True
    det = OnnxDetector(_segment_model(), batch_size=4)
    df, s = detect_segment(path, det, mask=mask, batch=4)
    assert list(df.columns) == list(DETECTION_COLUMNS)
    assert s["frames_read"] == 25 and s["frames_expected"] == 25 and s["decode_errors"] == 0
    assert s["ffc_frames"] == 5 and s["ffc_dropped"] == 5
    assert s["detections"] == len(df) == 25 * 3 - 5
    assert s["masked_detections"] == 25
    ffc_rows = df[df["frame_index"].between(10, 14)]
    assert len(ffc_rows) == 10 and ffc_rows["ffc"].all()
    assert not df[~df["frame_index"].between(10, 14)]["ffc"].any()
    # The table is in the pixel-centre convention: the model's (pixel-edge) boxes minus 0.5.
    assert not ((df["x1"] == 599.5) & df["frame_index"].between(10, 14)).any()
    tree = df[df["y1"] == 489.5]
    assert tree["masked"].all() and len(tree) == 25
    assert not df[df["y1"] != 489.5]["masked"].any()
    first = df[df["frame_index"] == 0].sort_values("score", ascending=False).iloc[0]
    assert (first.x1, first.y1, first.x2, first.y2) == tuple(c - 0.5 for c in SEG_BOXES["free"])
    assert (first.cx, first.cy, first.w, first.h) == (104.5, 103.5, 10.0, 8.0)
    assert first.area == 80.0 and first.aspect == 1.25 and first.class_name == "airplane"
    # MOTChallenge detections: 1-based frames, treeline rows left out by default.
    out = write_mot_detections(df, tmp_path / "det.txt")
    mot = read_mot(out, kind="det")
    assert len(mot) == 45 and mot["frame"].min() == 1 and mot["frame"].max() == 25
    assert (mot["id"] == -1).all()
    row = mot[(mot["frame"] == 1) & (mot["x"] == 99.5)].iloc[0]
    assert (row.y, row.w, row.h) == (99.5, 10.0, 8.0) and row.conf == pytest.approx(0.81)
    assert out.read_text().splitlines()[0].endswith(",-1,-1,-1")
    assert len(read_mot(write_mot_detections(df, tmp_path / "all.txt", include_masked=True),
                        kind="det")) == 70


def test_detect_segment_records_a_decode_failure(tmp_path):
    path = tmp_path / "seg.mp4"
    _write_segment(path, n=40, ffc=())
    data = bytearray(path.read_bytes())
    a = len(data) // 2
    data[a : a + len(data) // 4] = np.random.default_rng(1).bytes(len(data) // 4)
    path.write_bytes(bytes(data))
    df, s = detect_segment(path, OnnxDetector(_segment_model()))
    assert s["frames_expected"] == 40 and s["frames_read"] < 40
    assert s["decode_errors"] == 1
    assert len(df) == 3 * s["frames_read"]
    with pytest.raises(ValueError):
        detect_segment(tmp_path / "missing.mp4", OnnxDetector(_segment_model()))


def test_detect_main_writes_mot(tmp_path, monkeypatch):
    path = tmp_path / "seg.mp4"
    _write_segment(path, n=12)
    model = tmp_path / "m.onnx"
    model.write_bytes(_segment_model())
    text = detect_main(path, model, tmp_path / "out" / "det.txt")
    assert "12 frames" in text and "2 FFC frames" in text
    assert len(read_mot(tmp_path / "out" / "det.txt", kind="det")) == 12 * 3 - 2
    monkeypatch.setattr(detect_segment_module, "DEFAULT_MODEL_PATH", tmp_path / "none.onnx")
    with pytest.raises(FileNotFoundError, match="dalek train-detector"):
        detect_main(path, None, tmp_path / "det.txt")


def test_detect_main_over_an_archive_folder(tmp_path):
    from dalek_assets.synthetic.archive import simulate_archive

    arch = tmp_path / "arch"
    simulate_archive(arch, "labeled", seed=3, cameras=(5,), days=1, hours=(0,),
                     segment_seconds=20, pipeline_inputs=False)
    videos = sorted(arch.glob("cam5/*/*.mp4"))
    assert videos
    bad = videos[0].with_name("cam5_20240108T050500Z.mp4")  # a corrupt segment among them
    bad.write_bytes(b"not a video")
    model = tmp_path / "m.onnx"
    model.write_bytes(_segment_model())
    text = detect_main(arch, model, tmp_path / "det")
    out = sorted((tmp_path / "det").rglob("*.txt"))
    assert [p.relative_to(tmp_path / "det") for p in out] == [
        v.relative_to(arch).with_suffix(".txt") for v in videos]
    assert f"{len(videos) + 1} segments" in text and "1 segment(s) not fully read" in text
    assert bad.name in text
    # 200 frames x the model's 3 boxes, less the FFC-square one and any on camera 5's treeline.
    n = len(read_mot(out[0], kind="det"))
    assert 0 < n <= 3 * 200


def test_execution_providers_default_to_the_cpu_and_refuse_what_is_missing():
    """A GPU worker is configuration (DALEK_DETECTOR_PROVIDERS); a provider this onnxruntime
    lacks is an error, never onnxruntime's silent fall-back to the CPU."""
    from dalek_assets.defs.resources import DetectorResource
    from dalek_assets.reconstruction.detector import execution_providers

    assert execution_providers(None) == execution_providers([""]) == ["CPUExecutionProvider"]
    det = OnnxDetector(constant_model(V5_ROWS), providers=["CPUExecutionProvider"])
    assert det.providers == ["CPUExecutionProvider"]
    with pytest.raises(ValueError, match="no NoSuchExecutionProvider.*onnxruntime-gpu"):
        execution_providers(["NoSuchExecutionProvider", "CPUExecutionProvider"])
    with pytest.raises(dg.Failure, match="DALEK_DETECTOR_PROVIDERS"):
        DetectorResource(providers="NoSuchExecutionProvider").load()
