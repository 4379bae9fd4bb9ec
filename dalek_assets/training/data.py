"""Training frames for the default detector, made with the simulator's own rendering parts.

Paper, "Synthetic Image Dataset": AeroSynth images carry many objects each (25 labels per image),
because a frame of real sky holds one object at best and a detector learns from positives. So
the training frames here are dense: short sequences of a camera's simulated static sky and
treeline (:func:`~dalek_assets.synthetic.render.camera_view`, random sky level, vignetting and
noise), the simulator's sensor noise, and a few dozen point objects drawn exactly as the renderer
draws aircraft and birds (Gaussian of FWHM sqrt(s^2 + psf^2), 1-16 px, faint to bright, a few
colder than the sky), moving in straight lines, plus unlabelled distractors the detector must
not fire on: drifting cloud sprites and the FFC square. Objects behind the trees are not drawn.

The sequences are written through the archive's mp4 writer and decoded back, so the network
learns on the codec's artefacts as the archive has them (a static sky with moving objects: the
codec's block patterns around them are the detector's commonest false positives). Labels follow
the labeled set's rule (:mod:`~dalek_assets.synthetic.labeling`): an object is a positive only
when its decoded contrast reaches the labeler's threshold; fainter ones stay in the image,
unlabelled. Boxes are in YOLO's pixel-edge convention (what the network predicts). Everything is
drawn from ``seed``.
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
from dalek_assets.synthetic.labeling import (
    MIN_VISIBILITY,
    contrast_threshold,
    decoded_contrast,
    decoded_noise,
)
from dalek_assets.synthetic.render import camera_view, cloud_sprites
from dalek_assets.synthetic.writer import SegmentWriter

PSF_PX = 1.5
AIRPLANE, BIRD = 0, 1
SEQ_FRAMES = 8


def _objects(rng, view, n):
    """n moving objects over clear sky: class, u, v (pixel centres), du, dv (px/frame), size
    (px) and amplitude (DN)."""
    sky = view.sky > 0
    ys, xs = np.nonzero(sky[4:-4, 4:-4])
    pick = rng.integers(0, len(ys), n)
    u = xs[pick] + 4 + rng.uniform(-0.5, 0.5, n)
    v = ys[pick] + 4 + rng.uniform(-0.5, 0.5, n)
    cls = (rng.random(n) < 0.3).astype(int)  # 30 % birds
    size = np.where(cls == BIRD, np.exp(rng.uniform(np.log(1.0), np.log(16.0), n)),
                    np.exp(rng.uniform(np.log(1.0), np.log(12.0), n)))
    # Rendered peaks of 8-150 DN: the codec erases < ~15 DN at 1.5 px and keeps a third of 30,
    # so the labelled ones straddle the labeler's 3 DN decoded threshold.
    amp = np.exp(rng.uniform(np.log(8.0), np.log(150.0), n))
    amp *= np.where(rng.random(n) < 0.1, -0.5, 1.0)  # a few objects colder than the sky
    speed = np.exp(rng.uniform(np.log(0.05), np.log(4.0), n))
    ang = rng.uniform(0, 2 * np.pi, n)
    return cls, u, v, speed * np.cos(ang), speed * np.sin(ang), size, amp


def render_training_sequence(rng: np.random.Generator, views, n_objects: int,
                             n_frames: int = SEQ_FRAMES):
    """``n_frames`` float frames of one view with the same moving objects, and the objects:
    a list of (frame float32 HxW, table (k, 7) [class, u, v, size, visibility, amp, in_image])."""
    view = views[int(rng.integers(len(views)))]
    h, w = view.shape
    m = view.bank.shape[1] - h
    cls, u0, v0, du, dv, size, amp = _objects(rng, view, n_objects)
    s2, p2 = size**2, PSF_PX**2
    sig, peak = sigma_for_size(np.sqrt(s2 + p2)), amp * s2 / (s2 + p2)
    sprites = cloud_sprites(0)
    clouds = []
    for _ in range(int(rng.poisson(0.7))):  # unlabelled, low-contrast, slowly drifting
        size_c = int(rng.integers(24, 96))
        clouds.append((cv2.resize(sprites[int(rng.integers(len(sprites)))], (size_c, size_c)),
                       rng.uniform(0, w - size_c), rng.uniform(0, h - size_c),
                       rng.uniform(-0.5, 0.5, 2), rng.uniform(3, 15)))
    ffc_at = int(rng.integers(n_frames)) if rng.random() < 0.05 else -1
    out = []
    for t in range(n_frames):
        i, j = rng.integers(0, len(view.bank), 2)
        oy, ox = rng.integers(0, m + 1, 2)
        frame = (view.low.astype(np.float32) + view.bank[i, oy:oy + h, ox:ox + w]
                 + view.bank[j, m - oy:m - oy + h, m - ox:m - ox + w])
        layer = np.zeros((h, w), np.float32)
        u, v = u0 + t * du, v0 + t * dv
        inside = (u > -0.5) & (u < w - 0.5) & (v > -0.5) & (v < h - 0.5)
        draw_blobs(layer, u[inside], v[inside], sig[inside], peak[inside])
        for spr, x0, y0, vel, a in clouds:
            c = spr.shape[0]
            xi = int(np.clip(x0 + t * vel[0], 0, w - c))
            yi = int(np.clip(y0 + t * vel[1], 0, h - c))
            layer[yi:yi + c, xi:xi + c] += a * spr
        frame += layer * view.sky
        if t == ffc_at:
            frame[10:50, w - 50:w - 10] = 240.0
        r = np.clip(np.rint(v), 0, h - 1).astype(int), np.clip(np.rint(u), 0, w - 1).astype(int)
        vis = np.where(inside, view.sky[r], 0.0)
        table = np.column_stack([cls, u, v, size, vis, amp, inside])
        out.append((np.clip(np.rint(frame), 0, 255).astype(np.uint8), table))
    return out


def _label(frames: list[np.ndarray], tables: list[np.ndarray]) -> list[np.ndarray]:
    """The labeler's boxes (k, 5) [class, x1, y1, x2, y2] (pixel edges) of decoded frames."""
    threshold = contrast_threshold(decoded_noise(frames))
    boxes = []
    for f, tab in zip(frames, tables, strict=True):
        cls, u, v, size, vis, _, inside = tab.T
        half = np.maximum(size, 2.0) / 2.0
        cand = (inside > 0) & (vis >= MIN_VISIBILITY)
        c = np.zeros(len(tab))
        c[cand] = decoded_contrast(f, u[cand], v[cand], half[cand])
        keep = cand & (c >= threshold)
        ue, ve, hk = u[keep] + 0.5, v[keep] + 0.5, half[keep]
        boxes.append(np.column_stack([cls[keep], ue - hk, ve - hk, ue + hk, ve + hk]))
    return boxes


def make_training_set(n_frames: int, seed: int, site=None, objects_per_frame: int = 20):
    """(N, H, W) uint8 frames decoded from mp4 and their labelled boxes (pixel edges)."""
    site = site or load_site()
    rng = np.random.default_rng([seed, 4242])
    views = []
    for cam_id, model in site_cameras(site).items():
        for k in range(3):
            sky = CameraSky(camera=cam_id, level=float(rng.uniform(50, 150)),
                            vignetting=float(rng.uniform(0.0, 0.25)),
                            noise_std=float(rng.uniform(0.8, 2.2)))
            views.append(camera_view(model, sky, seed=int(seed) * 10 + k))
    h, w = views[0].shape
    frames = np.empty((n_frames, h, w), np.uint8)
    boxes: list[np.ndarray] = []
    with tempfile.TemporaryDirectory() as tmp:
        n_seq = -(-n_frames // SEQ_FRAMES)
        for s in range(n_seq):
            path = Path(tmp) / f"seq{s}.mp4"
            seq = render_training_sequence(rng, views, int(rng.poisson(objects_per_frame)))
            with SegmentWriter(path, fps=10.0, width=w, height=h, fsync=False) as writer:
                for f, _ in seq:
                    writer.write(f)
            decoded = [f.copy() for _, f in iter_frames(path)]
            path.unlink()
            labels = _label(decoded, [tab for _, tab in seq])
            for f, b in zip(decoded, labels, strict=True):
                k = len(boxes)
                if k < n_frames:
                    frames[k] = f
                    boxes.append(b)
    return frames, boxes
