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
