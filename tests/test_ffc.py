"""FFC frames recognised from the image: the simulator's FFC pauses (real mp4 files) and drawn
squares are found, real-sky look-alikes in the top-right corner (clouds, the Moon, an aircraft,
a treeline) are not."""

from __future__ import annotations

import numpy as np
import pytest

from dalek_assets.ingest.probe import iter_frames
from dalek_assets.reconstruction.ffc import (
    FFCDetector,
    detect_ffc,
    drop_ffc_detections,
    ffc_box,
    is_ffc,
)
from dalek_assets.synthetic.presets import FFCParams
from dalek_assets.synthetic.writer import SegmentWriter

H, W = 512, 640


def sky(seed=0, level=100.0, noise=2.0) -> np.ndarray:
    """A vignetted noisy sky like the simulator's (level falling off to the corners)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = ((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / (W / 2) ** 2
    img = level * (1 - 0.15 * r2) + rng.normal(0, noise, (H, W))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def draw_square(frame, size=40, margin=10, level=240) -> np.ndarray:
    """The FFC overlay as the simulator draws it (``FFCParams``: a uniform square ``margin``
    px from the top and right edges)."""
    f = frame.copy()
    f[margin : margin + size, W - margin - size : W - margin] = level
    return f


def disk(frame, cx, cy, r, level) -> np.ndarray:
    f = frame.copy()
    yy, xx = np.mgrid[0:H, 0:W]
    f[(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = level
    return f


def test_simulated_square_found_exactly():
    p = FFCParams()
    f = draw_square(sky(), p.size, p.margin, p.level)
    assert is_ffc(f)
    assert ffc_box(f) == (590.0, 10.0, 630.0, 50.0)
    assert not is_ffc(sky())
    assert ffc_box(sky()) is None


@pytest.mark.parametrize(
    "size,margin,level,base",
    [(40, 10, 240, 100), (30, 4, 240, 60), (24, 10, 150, 40), (40, 10, 20, 120), (56, 0, 200, 90)],
)
def test_other_squares_found(size, margin, level, base):
    """Other sizes and margins, a dimmer (green-in-grey) or darker-than-sky square, flush with
    the corner (margin 0: no ring on the top and right)."""
    f = draw_square(sky(1, level=base), size, margin, level)
    box = ffc_box(f)
    assert box == (W - margin - size, margin, W - margin, margin + size)


def test_negatives_real_sky_in_the_corner():
    base = sky(2)
    yy, xx = np.mgrid[0:H, 0:W]
    cloud = base + 90 * np.exp(-(((xx - 590) / 45.0) ** 2 + ((yy - 40) / 30.0) ** 2))
    bright_cloud = np.clip(base + 200 * np.exp(-(((xx - 600) / 25.0) ** 2
                                                  + ((yy - 30) / 25.0) ** 2)), 0, 255)
    moon = disk(base, 600, 40, 4, 255)
    big_moon = disk(base, 600, 40, 22, 255)  # saturated disk: its box's corners are sky
    aircraft = base.copy()
    aircraft[38:41, 590:598] = 230
    textured = draw_square(base, level=200).astype(np.int16)
    textured[10:50, 590:630] += np.random.default_rng(3).integers(-40, 40, (40, 40)).astype(
        np.int16)
    low_contrast = draw_square(base, level=int(base[30, 610]) + 15)
    rect = base.copy()
    rect[10:22, 560:630] = 240  # a 70x12 bar: not a square
    trees = base.copy()
    trees[:, 560:] = np.where((xx[:, 560:] // 7) % 2, 30, trees[:, 560:])  # trunks
    blank = np.zeros((H, W), np.uint8)  # sunshade closed
    frames = [cloud, bright_cloud, moon, big_moon, aircraft, textured, low_contrast, rect,
              trees, blank, base]
    frames = np.stack([np.clip(f, 0, 255).astype(np.uint8) for f in frames])
    flags, boxes = detect_ffc(frames)
    assert not flags.any(), np.flatnonzero(flags)
    assert np.isnan(boxes).all()


def test_square_found_beside_a_treeline_in_the_corner():
    base = sky(4)
    base[60:, 500:] = 25  # dark trees right below and left of the square
    base[:, 500:560] = 25
    f = draw_square(base)
    assert ffc_box(f) == (590.0, 10.0, 630.0, 50.0)


def test_batch_vectorised_and_list_input():
    frames = np.stack([sky(i) for i in range(6)])
    frames[[1, 4]] = [draw_square(frames[1]), draw_square(frames[4])]
    flags, boxes = detect_ffc(frames)
    assert flags.tolist() == [False, True, False, False, True, False]
    assert boxes[1].tolist() == [590, 10, 630, 50]
    flags2, boxes2 = detect_ffc(list(frames))
    assert flags2.tolist() == flags.tolist()
    np.testing.assert_array_equal(boxes2, boxes)
    f, b = detect_ffc(frames[:0])
    assert f.shape == (0,) and b.shape == (0, 4)


def test_mp4_frames_of_the_simulator(tmp_path):
    """The square after mp4v compression, in a segment the simulator's writer encodes: frames
    of an FFC pause (the last live frame frozen with the square) and only those are found."""
    p = FFCParams()
    path = tmp_path / "seg.mp4"
    truth = np.zeros(30, bool)
    truth[12:19] = True
    rng = np.random.default_rng(5)
    base = sky(5)
    frozen = None
    with SegmentWriter(path, fsync=False) as w:
        for i in range(30):
            if truth[i]:
                if frozen is None:
                    frozen = draw_square(live, p.size, p.margin, p.level)  # noqa: F821
                w.write(frozen)
                continue
            live = np.clip(base + rng.normal(0, 1.5, base.shape), 0, 255).astype(np.uint8)
            w.write(live)
    frames = np.stack([f for _, f in iter_frames(path)])
    flags, boxes = detect_ffc(frames)
    assert flags.tolist() == truth.tolist()
    np.testing.assert_allclose(boxes[truth], [[590, 10, 630, 50]] * int(truth.sum()), atol=1)


def test_simulate_archive_ffc_pauses(tmp_path):
    """Whole simulator path (rendered sky, objects, FFC pauses from the plan) on one camera."""
    from dalek_assets.synthetic.archive import simulate_archive

    m = simulate_archive(tmp_path / "arch", "demo", seed=3, cameras=[1], days=1,
                         segment_seconds=10, ffc=FFCParams(interval_s=4.0))
    recs = [r for r in m.records if r.fault is None][:2]
    assert recs and any(r.ffc for r in recs)
    for r in recs:
        truth = np.zeros(r.frames, bool)
        for first, n in r.ffc:
            truth[first : first + n] = True
        frames = np.stack([f for _, f in iter_frames(tmp_path / "arch" / r.path)])
        flags, _ = detect_ffc(frames)
        assert flags.tolist() == truth.tolist()


def test_drop_detections_on_the_square():
    det = np.array(
        [
            [600, 20, 610, 30, 0.9, 0],  # inside the square
            [585, 45, 592, 52, 0.8, 0],  # straddles its edge
            [560, 20, 587.5, 30, 0.7, 0],  # 2.5 px left of it: beyond the 2 px pad
            [100, 100, 110, 110, 0.6, 0],  # elsewhere
        ],
        float,
    )
    kept, dropped = drop_ffc_detections(det, (590, 10, 630, 50))
    assert dropped.tolist() == [True, True, False, False]
    assert kept.tolist() == det[2:].tolist()
    kept, dropped = drop_ffc_detections(det, None)
    assert len(kept) == 4 and not dropped.any()
    kept, _ = drop_ffc_detections(det, (590, 10, 630, 50), pad=3.0)
    assert len(kept) == 1


def test_thresholds_are_configurable():
    f = draw_square(sky(6), size=10)  # smaller than the default min_size of 12
    assert not is_ffc(f)
    assert is_ffc(f, FFCDetector(min_size=8))


# ------------------------------------------------------------------ colour videos (green square)

GREEN = (0, 255, 0)  # BGR


def _write_video(path, frames, fourcc="mp4v", colour=False):
    with SegmentWriter(path, fsync=False, fourcc=fourcc, colour=colour) as w:
        for f in frames:
            w.write(f)


def _decode_bgr(path) -> np.ndarray:
    import cv2

    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    return np.stack(out)


def _ffc_clip(level=150.0, n=24, pause=(8, 15), colour=True):
    """A bright sky (where the green square's grey level, ~150 DN, hardly stands out) with an
    FFC pause: the last live frame frozen with the square, green (BGR) or at grey 150."""
    import cv2

    rng = np.random.default_rng(11)
    base = sky(11, level=level)
    truth = np.zeros(n, bool)
    truth[pause[0] : pause[1]] = True
    frames, frozen, live = [], None, base
    for i in range(n):
        if truth[i]:
            if frozen is None:
                frozen = cv2.cvtColor(live, cv2.COLOR_GRAY2BGR) if colour else live.copy()
                frozen[10:50, W - 50 : W - 10] = GREEN if colour else 150
            frames.append(frozen)
            continue
        live = np.clip(base + rng.normal(0, 1.5, base.shape), 0, 255).astype(np.uint8)
        frames.append(live)
    return frames, truth


@pytest.mark.parametrize("fourcc", ["mp4v", "mjpa"])
def test_colour_video_square_found_by_its_green(tmp_path, fourcc):
    """A real encoded colour video: the green square is found by colour, and only in the
    pause, where the grey rule on the same frames (BGR -> grey, square ~150 DN on a ~150 DN
    sky) finds nothing."""
    frames, truth = _ffc_clip()
    path = tmp_path / "colour.mp4"
    _write_video(path, frames, fourcc, colour=True)
    bgr = _decode_bgr(path)
    assert bgr.ndim == 4 and len(bgr) == len(truth)
    flags, boxes = detect_ffc(bgr)
    assert flags.tolist() == truth.tolist()
    np.testing.assert_allclose(boxes[truth], [[590, 10, 630, 50]] * int(truth.sum()), atol=1)
    grey = np.stack([f for _, f in iter_frames(path)])
    assert not detect_ffc(grey)[0].any()  # by grey level alone the square is missed


def test_grey_video_keeps_the_grey_rule(tmp_path):
    """A grey video decodes to BGR without colour: the BGR path answers as the grey one."""
    frames, truth = _ffc_clip(level=90.0, colour=False)
    frames = [np.where(f == 150, 240, f).astype(np.uint8) for f in frames]  # the grey square
    path = tmp_path / "grey.mp4"
    _write_video(path, frames)
    bgr = _decode_bgr(path)
    grey = np.stack([f for _, f in iter_frames(path)])
    assert not FFCDetector().has_colour(bgr[:, :128, -160:]).any()
    f1, b1 = detect_ffc(bgr)
    f2, b2 = detect_ffc(grey)
    assert f1.tolist() == f2.tolist() == truth.tolist()
    np.testing.assert_array_equal(b1, b2)


def test_green_must_be_a_square(tmp_path):
    """Colour in the corner that is not a filled square (a green ring, a thin bar) is no FFC."""
    import cv2

    f = cv2.cvtColor(sky(3), cv2.COLOR_GRAY2BGR)
    ring = f.copy()
    cv2.rectangle(ring, (590, 10), (629, 49), GREEN, 3)
    bar = f.copy()
    bar[10:50, 600:606] = GREEN
    flags, _ = detect_ffc(np.stack([ring, bar, f]))
    assert flags.tolist() == [False, False, False]


def test_detect_segment_on_colour_and_grey_videos(tmp_path):
    """The pipeline's segment reader (packaged detector, real onnxruntime) counts the FFC
    frames of a colour video by colour and of a grey video by grey level."""
    from dalek_assets.reconstruction.detect_segment import default_model_path, detect_segment
    from dalek_assets.reconstruction.detector import OnnxDetector

    det = OnnxDetector(default_model_path())
    frames, truth = _ffc_clip()
    _write_video(tmp_path / "c.mp4", frames, colour=True)
    _, s = detect_segment(tmp_path / "c.mp4", det, batch=5)
    assert s["ffc_frames"] == int(truth.sum()) and s["frames_read"] == len(truth)
    grey, gtruth = _ffc_clip(level=90.0, colour=False)
    grey = [np.where(f == 150, 240, f).astype(np.uint8) for f in grey]
    _write_video(tmp_path / "g.mp4", grey)
    _, s = detect_segment(tmp_path / "g.mp4", det, batch=5)
    assert s["ffc_frames"] == int(gtruth.sum())


def test_simulator_renders_the_square_in_colour(tmp_path):
    """``FFCParams(colour_bgr=...)`` writes colour videos whose pauses the recogniser finds by
    colour; the default stays a grey video (no colour anywhere)."""
    from dalek_assets.synthetic.archive import simulate_archive

    for colour in (GREEN, None):
        out = tmp_path / f"arch_{colour is not None}"
        m = simulate_archive(out, "demo", seed=3, cameras=[1], days=1, segment_seconds=10,
                             ffc=FFCParams(interval_s=4.0, colour_bgr=colour),
                             pipeline_inputs=False)
        rec = next(r for r in m.records if r.fault is None and r.ffc)
        truth = np.zeros(rec.frames, bool)
        for first, n in rec.ffc:
            truth[first : first + n] = True
        bgr = _decode_bgr(out / rec.path)
        has = FFCDetector().has_colour(bgr[:, :128, -160:])
        assert has.tolist() == (truth.tolist() if colour else [False] * rec.frames)
        assert detect_ffc(bgr)[0].tolist() == truth.tolist()
