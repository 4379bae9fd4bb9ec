"""Training frames for the default detector, made with the simulator's own rendering parts.

Paper, "Synthetic Image Dataset": AeroSynth images carry many objects each (25 labels per image),
because a frame of real sky holds one object at best and a detector learns from positives. So
the training frames here are dense: each one is a camera's simulated static sky and treeline
(:func:`~dalek_assets.synthetic.render.camera_view`, random sky level, vignetting and noise), the
simulator's sensor noise, and a few dozen point objects drawn exactly as the renderer draws
aircraft and birds (Gaussian of FWHM sqrt(s^2 + psf^2), 1-12 px, faint to bright), plus
unlabelled distractors the detector must not fire on: cloud sprites and the FFC square. Objects
behind the trees are not drawn. Frames are written through the archive's mp4 writer and decoded
back, so the network learns on the codec's artefacts. Everything is drawn from ``seed``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.ingest.probe import iter_frames
from dalek_assets.site import load_site
from dalek_assets.synthetic.archive import CameraSky
from dalek_assets.synthetic.blobs import draw_blobs, sigma_for_size
from dalek_assets.synthetic.render import camera_view, cloud_sprites
from dalek_assets.synthetic.writer import SegmentWriter

PSF_PX = 1.5
AIRPLANE, BIRD = 0, 1


def _objects(rng, view, n):
    """n objects over clear sky: (class, u, v, size_px, amplitude_dn)."""
    h, w = view.shape
    sky = view.sky > 0
    ys, xs = np.nonzero(sky[4:-4, 4:-4])
    pick = rng.integers(0, len(ys), n)
    u = xs[pick] + 4 + rng.uniform(-0.5, 0.5, n)
    v = ys[pick] + 4 + rng.uniform(-0.5, 0.5, n)
    cls = (rng.random(n) < 0.3).astype(int)  # 30 % birds
    size = np.where(cls == BIRD, np.exp(rng.uniform(np.log(1.0), np.log(5.0), n)),
                    np.exp(rng.uniform(np.log(1.0), np.log(12.0), n)))
    amp = np.exp(rng.uniform(np.log(4.0), np.log(80.0), n))
    amp *= np.where(rng.random(n) < 0.1, -0.5, 1.0)  # a few objects colder than the sky
    return cls, u, v, size, amp


def render_training_frame(rng: np.random.Generator, views, n_objects: int):
    """One (uint8 frame, boxes (k, 5) [class, x1, y1, x2, y2])."""
    view = views[int(rng.integers(len(views)))]
    h, w = view.shape
    m = view.bank.shape[1] - h
    i, j = rng.integers(0, len(view.bank), 2)
    oy, ox = rng.integers(0, m + 1, 2)
    frame = (view.low.astype(np.float32) + view.bank[i, oy:oy + h, ox:ox + w]
             + view.bank[j, m - oy:m - oy + h, m - ox:m - ox + w])
    layer = np.zeros((h, w), np.float32)
    cls, u, v, size, amp = _objects(rng, view, n_objects)
    s2, p2 = size**2, PSF_PX**2
    draw_blobs(layer, u, v, sigma_for_size(np.sqrt(s2 + p2)), amp * s2 / (s2 + p2))
    sprites = cloud_sprites(0)
    for _ in range(int(rng.poisson(0.7))):  # unlabelled, low-contrast clouds
        k = int(rng.integers(len(sprites)))
        size_c = int(rng.integers(24, 96))
        x0, y0 = int(rng.integers(0, w - size_c)), int(rng.integers(0, h - size_c))
        spr = cv2.resize(sprites[k], (size_c, size_c))
        layer[y0:y0 + size_c, x0:x0 + size_c] += rng.uniform(3, 15) * spr
    frame += layer * view.sky
    if rng.random() < 0.05:  # an FFC square, never a label
        frame[10:50, w - 50:w - 10] = 240.0
    half = np.maximum(size, 2.0) / 2.0
    boxes = np.column_stack([cls, u - half, v - half, u + half, v + half])
    return np.clip(np.rint(frame), 0, 255).astype(np.uint8), boxes


def make_training_set(n_frames: int, seed: int, site=None, objects_per_frame: int = 20):
    """(N, H, W) uint8 frames decoded from mp4 and their boxes."""
    site = site or load_site()
    rng = np.random.default_rng([seed, 4242])
    views = []
    for cam_id, model in site_cameras(site).items():
        for k in range(3):
            sky = CameraSky(camera=cam_id, level=float(rng.uniform(50, 150)),
                            vignetting=float(rng.uniform(0.0, 0.25)),
                            noise_std=float(rng.uniform(0.8, 2.5)))
            views.append(camera_view(model, sky, seed=int(seed) * 10 + k))
    h, w = views[0].shape
    frames = np.empty((n_frames, h, w), np.uint8)
    boxes = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "train.mp4"
        with SegmentWriter(path, fps=10.0, width=w, height=h, fsync=False) as writer:
            for _ in range(n_frames):
                f, b = render_training_frame(rng, views, int(rng.poisson(objects_per_frame)))
                writer.write(f)
                boxes.append(b)
        for idx, f in iter_frames(path):
            frames[idx] = f
    return frames, boxes
