"""The synthetic video dataset: 3D trajectories rendered through a camera model, MOT ground truth.

Paper, "Datasets for Training and Evaluation" / "Synthetic Video Dataset", used by "Benchmark for
SORT on the Synthetic Video Dataset" and "Evaluation Using a Synthetic Dataset": clips of 100
frames at 10 fps (0.1 s apart, the Dalek frame rate), each with 1-5 objects (uniform) moving at
once, ~1600 unique trajectories (default: 180 clips per type, ~1620; the paper's split was ~740
straight / 430 curved / 440 piecewise, here the three types get equal clip counts) of three kinds:

* **straight**: a random start point in 3D inside the camera's field of view, then a straight
  line in a uniformly random direction (uniform on the sphere);
* **curved**: two random points in the field of view joined by a circular arc whose radius is
  uniform in [0, 50] m. A circle of radius r cannot join points more than 2r apart, and two
  independent points in the field of view are typically kilometres apart, so the second point is
  drawn inside the field of view *within 2r of the first* (uniform in that ball): both points
  stay random in the field of view and the paper's radius law is kept exactly. The plane of the
  circle is random about the chord; the object runs along the shorter arc to the second point and
  then keeps turning on the same circle (constant speed, constant curvature) until the clip ends.
  :func:`circle_through` itself, given a radius below half the chord, falls back to the smallest
  circle (radius = half the chord, a semicircle) and reports the radius it used;
* **piecewise**: a random start point in the field of view, then 1-5 inflection points (uniform
  count) at uniformly random path lengths within the clip, joined by straight segments in
  independent uniformly random directions.

Speeds are uniform in [0, 100] m/s and constant along a trajectory, so the frame positions are
uniformly spaced in arc length (s = speed x t). Start points are a uniformly random pixel (a
clear-sky one when the treeline is applied) at a range chosen so that the object's apparent size
there is uniform in [2, 12] px; the object (after the paper's AeroSynth models: airplanes,
helicopters, drones, birds; drones and helicopters are MOT class "rotorcraft"; balloons have no
class id in :data:`~.mot.CLASS_IDS` and are left out) has a size in metres drawn per kind. The
apparent size then follows the range frame by frame (pinhole scale sqrt(fx fy) / range, clipped
to [2, 32] px: the point-object renderer does not draw close-ups).

Ground truth (``gt/gt.txt``, MOTChallenge, see :mod:`.mot`): one box per object and frame whose
centre is the exact projection of the object's 3D position at that frame's time through the
camera model, w = h = apparent size; no box while the centre is outside the image or the object
is behind the camera; below the treeline (mask applied) visibility = 0 and conf = 0 (MOT's
"ignore" flag, so standard evaluators do not count the hidden box). ``gt/positions.csv`` holds
the 3D truth (ENU metres, camera centre at the origin unless the model says otherwise) for range
and triangulation studies.

Pixels: a plain sky (level brighter toward the horizon, fixed-pattern noise), objects as warm
Gaussian blobs (:func:`~.blobs.draw_blobs`, FWHM = apparent size), temporal sensor noise (1-2 DN,
the range mp4v keeps compact, see :mod:`.archive`) and, optionally, the camera's treeline mask
painted over as warm textured trees, which hides objects below it.

Reproducibility: every clip draws from ``default_rng([seed, type_index, clip_index, stream])``
(stream 0: plan, 1: pixels; the sensor's fixed pattern from ``[seed, 99]``), so the plan of a
clip does not depend on the others or on the rendering, and the same seed gives byte-identical
``gt.txt``, ``positions.csv``, ``index.csv`` and ``dataset.json`` files.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.mot import CLASS_IDS, write_mot
from dalek_assets.site import SiteConfig, load_site
from dalek_assets.synthetic.blobs import draw_blobs, sigma_for_size
from dalek_assets.synthetic.writer import SegmentWriter

__all__ = [
    "DEFAULT_CAMERA",
    "DEFAULT_CLIPS_PER_TYPE",
    "FPS",
    "N_FRAMES",
    "OBJECT_KINDS",
    "TRAJECTORY_TYPES",
    "ClipPlan",
    "ObjectTrack",
    "VideoDataset",
    "circle_through",
    "clip_gt",
    "generate_video_dataset",
    "plan_clip",
    "render_clip",
    "resolve_camera",
    "sensor_base",
    "video_dataset_main",
]

TRAJECTORY_TYPES = ("straight", "curved", "piecewise")
N_FRAMES = 100
FPS = 10.0
MAX_OBJECTS = 5
SPEED_RANGE_MS = (0.0, 100.0)
RADIUS_RANGE_M = (0.0, 50.0)
INFLECTION_RANGE = (1, 5)
START_SIZE_PX = (2.0, 12.0)  # apparent size at the start point
BOX_SIZE_PX = (2.0, 32.0)  # clip of the per-frame apparent size (box w = h)
AMPLITUDE_DN = (40.0, 110.0)  # peak warm contrast of an object over the sky
DEFAULT_CAMERA = 3
#: 3 types x 180 clips x 1-5 objects (mean 3) ~ 1620 trajectories, the paper's ~1600.
DEFAULT_CLIPS_PER_TYPE = 180

#: AeroSynth-like object kinds: (MOT class name, size range in metres: wingspan / rotor span).
OBJECT_KINDS: dict[str, tuple[str, tuple[float, float]]] = {
    "airplane": ("airplane", (10.0, 60.0)),
    "helicopter": ("rotorcraft", (8.0, 20.0)),
    "drone": ("rotorcraft", (0.3, 2.0)),
    "bird": ("bird", (0.2, 1.5)),
}

INDEX_FILE = "index.csv"
DATASET_FILE = "dataset.json"
_PLAN, _PIXELS, _FPN = 0, 1, 99
_BANK_FRAMES, _BANK_MARGIN = 6, 16
_MAX_TRIES = 64


# ------------------------------------------------------------------------------ camera & records


def resolve_camera(
    camera: int | CameraModel = DEFAULT_CAMERA, site: SiteConfig | str | os.PathLike | None = None
) -> CameraModel:
    """A :class:`CameraModel` as is, or camera ``id`` of ``site`` (default site) at its nominal
    orientation."""
    if isinstance(camera, CameraModel):
        return camera
    site = site if isinstance(site, SiteConfig) else load_site(site)
    return CameraModel.from_config(site.camera(int(camera)), site)


@dataclass(frozen=True, eq=False)
class ObjectTrack:
    """One object of a clip: its draws and its 3D positions (ENU m) at the N_FRAMES frame times.

    ``radius_m`` (curved: the radius used), ``chord_m`` (curved: distance between the two
    points) and ``inflections`` (piecewise) are NaN / None for the other types.
    """

    id: int
    kind: str
    class_id: int
    trajectory: str
    speed_ms: float
    size_m: float
    range_m: float
    amplitude_dn: float
    positions: np.ndarray = field(repr=False)
    radius_m: float = math.nan
    chord_m: float = math.nan
    inflections: int | None = None


@dataclass(frozen=True, eq=False)
class ClipPlan:
    """Everything about a clip except its pixels: objects and sky parameters."""

    trajectory: str
    index: int
    seed: int
    objects: tuple[ObjectTrack, ...]
    sky_level: float
    sky_gradient: float
    noise_dn: float
    tree_contrast: float

    @property
    def name(self) -> str:
        return f"clip_{self.index:04d}"

    @property
    def relpath(self) -> str:
        return f"{self.trajectory}/{self.name}"


@dataclass(frozen=True, eq=False)
class VideoDataset:
    """What :func:`generate_video_dataset` wrote: the root, one index row per object."""

    root: Path
    seed: int
    camera_id: int | None
    clips_per_type: int
    types: tuple[str, ...]
    treeline: bool
    index: pd.DataFrame = field(repr=False)
    n_boxes: int
    elapsed_s: float

    @property
    def n_clips(self) -> int:
        return int(self.index["clip"].nunique()) if len(self.index) else 0

    @property
    def n_trajectories(self) -> int:
        return len(self.index)

    def summary(self) -> str:
        """One paragraph for a terminal."""
        per_type = self.index.groupby("type").size().to_dict()
        parts = ", ".join(f"{per_type.get(t, 0)} {t}" for t in self.types)
        return (
            f"synthetic video dataset (seed {self.seed}) in {self.root}: {self.n_clips} clips of "
            f"{N_FRAMES} frames at {FPS:g} fps through camera {self.camera_id}, "
            f"{self.n_trajectories} trajectories ({parts}), {self.n_boxes} ground-truth boxes, "
            f"treeline {'painted' if self.treeline else 'off'}; written in "
            f"{self.elapsed_s:.1f} s (<type>/clip_NNNN/video.mp4 + gt/gt.txt, {INDEX_FILE})."
        )


# ------------------------------------------------------------------------------------ geometry


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` directions uniform on the sphere (normalised 3D Gaussians)."""
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def circle_through(
    p1: np.ndarray, p2: np.ndarray, radius: float, roll_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Circle of ``radius`` through ``p1`` and ``p2``, its plane turned ``roll_rad`` about the
    chord: returns (centre, e1, e2, radius_used, arc_rad), the circle being
    ``centre + r (cos a e1 + sin a e2)`` with p1 at a = 0 and p2 at a = arc_rad in [0, pi].

    A radius below half the chord cannot join the points; the smallest circle that does (radius =
    half the chord, p1 and p2 diametrically opposite) is used instead and ``radius_used`` says so.
    Coincident points (chord 0) take the chord direction along the x axis.
    """
    p1, p2 = np.asarray(p1, dtype=float), np.asarray(p2, dtype=float)
    chord = p2 - p1
    length = float(np.linalg.norm(chord))
    r = max(float(radius), length / 2.0)
    a = chord / length if length > 0 else np.array([1.0, 0.0, 0.0])
    # Two unit vectors orthogonal to the chord, then the in-plane one turned by roll_rad.
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    b = np.cross(a, helper)
    b /= np.linalg.norm(b)
    c = np.cross(a, b)
    n_in = math.cos(roll_rad) * b + math.sin(roll_rad) * c
    h = math.sqrt(max(r * r - length * length / 4.0, 0.0))
    centre = (p1 + p2) / 2.0 + h * n_in
    if r == 0.0:
        return centre, a, n_in, 0.0, 0.0
    e1 = (p1 - centre) / r
    normal = np.cross(a, n_in)
    e2 = np.cross(normal, e1)
    if np.dot(p2 - centre, e2) < 0:
        e2 = -e2
    arc = math.atan2(float(np.dot(p2 - centre, e2)), float(np.dot(p2 - centre, e1)))
    return centre, e1, e2, r, abs(arc)


def _frame_times() -> np.ndarray:
    return np.arange(N_FRAMES) / FPS


def _in_image(camera: CameraModel, points: np.ndarray) -> np.ndarray:
    u, v, front = camera.enu_to_pixel(points)
    return front & camera.in_fov(u, v)


def _start_point(
    rng: np.random.Generator, camera: CameraModel, size_m: float, treeline: bool
) -> tuple[np.ndarray, float]:
    """A start point: uniform (clear-sky) pixel, range for a uniform start size in px."""
    for _ in range(_MAX_TRIES):
        u = rng.uniform(-0.5, camera.width - 0.5)
        v = rng.uniform(-0.5, camera.height - 0.5)
        if not treeline or camera.above_treeline(u, v):
            break
    size_px = rng.uniform(*START_SIZE_PX)
    rng_m = size_m * _focal(camera) / size_px
    ray = camera.pixel_to_enu_ray(u, v)
    return camera.center_enu + rng_m * ray, rng_m


def _focal(camera: CameraModel) -> float:
    return math.sqrt(camera.K[0, 0] * camera.K[1, 1])


def _straight(rng: np.random.Generator, p0: np.ndarray, s: np.ndarray) -> np.ndarray:
    d = _unit_vectors(rng, 1)[0]
    return p0 + s[:, None] * d


def _curved(
    rng: np.random.Generator, camera: CameraModel, p1: np.ndarray, s: np.ndarray
) -> tuple[np.ndarray, float, float]:
    radius = float(rng.uniform(*RADIUS_RANGE_M))
    p2 = p1
    bound = 2.0 * radius
    for attempt in range(_MAX_TRIES):
        if attempt and attempt % 16 == 0:
            bound /= 2.0  # p1 is inside the image, so a small enough ball fits
        d = _unit_vectors(rng, 1)[0]
        cand = p1 + d * bound * rng.random() ** (1.0 / 3.0)
        if _in_image(camera, cand[None])[0]:
            p2 = cand
            break
    centre, e1, e2, r, _ = circle_through(p1, p2, radius, rng.uniform(0.0, 2.0 * math.pi))
    if r <= 1e-9:
        return np.repeat(p1[None], len(s), axis=0), r, float(np.linalg.norm(p2 - p1))
    ang = s / r
    pos = centre + r * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    return pos, r, float(np.linalg.norm(p2 - p1))


def _piecewise(
    rng: np.random.Generator, p0: np.ndarray, s: np.ndarray, total: float
) -> tuple[np.ndarray, int]:
    k = int(rng.integers(INFLECTION_RANGE[0], INFLECTION_RANGE[1] + 1))
    dirs = _unit_vectors(rng, k + 1)
    breaks = np.concatenate([[0.0], np.sort(rng.uniform(0.0, total, k))])
    seg = np.searchsorted(breaks, s, side="right") - 1
    seg_len = np.diff(np.concatenate([breaks, [max(total, breaks[-1])]]))
    starts = p0 + np.concatenate([[np.zeros(3)], np.cumsum(seg_len[:-1, None] * dirs[:-1], 0)])
    return starts[seg] + (s - breaks[seg])[:, None] * dirs[seg], k


def plan_clip(
    seed: int, trajectory: str, index: int, camera: CameraModel, treeline: bool = True
) -> ClipPlan:
    """The objects and sky of clip ``index`` of ``trajectory`` type (pure, no I/O, ~1 ms)."""
    t_idx = TRAJECTORY_TYPES.index(trajectory)
    rng = np.random.default_rng([seed, t_idx, index, _PLAN])
    n_obj = int(rng.integers(1, MAX_OBJECTS + 1))
    kinds = list(OBJECT_KINDS)
    times = _frame_times()
    objects = []
    for oid in range(1, n_obj + 1):
        kind = kinds[int(rng.integers(len(kinds)))]
        cls, size_range = OBJECT_KINDS[kind]
        size_m = float(rng.uniform(*size_range))
        speed = float(rng.uniform(*SPEED_RANGE_MS))
        amplitude = float(rng.uniform(*AMPLITUDE_DN))
        p0, range_m = _start_point(rng, camera, size_m, treeline)
        s = speed * times
        extra: dict = {}
        if trajectory == "straight":
            pos = _straight(rng, p0, s)
        elif trajectory == "curved":
            pos, r, chord = _curved(rng, camera, p0, s)
            extra = {"radius_m": r, "chord_m": chord}
        else:
            pos, k = _piecewise(rng, p0, s, float(s[-1]))
            extra = {"inflections": k}
        objects.append(
            ObjectTrack(
                id=oid,
                kind=kind,
                class_id=CLASS_IDS[cls],
                trajectory=trajectory,
                speed_ms=speed,
                size_m=size_m,
                range_m=range_m,
                amplitude_dn=amplitude,
                positions=pos,
                **extra,
            )
        )
    return ClipPlan(
        trajectory=trajectory,
        index=index,
        seed=seed,
        objects=tuple(objects),
        sky_level=float(rng.uniform(50.0, 90.0)),
        sky_gradient=float(rng.uniform(5.0, 25.0)),
        noise_dn=float(rng.uniform(1.0, 2.0)),
        tree_contrast=float(rng.uniform(35.0, 70.0)),
    )


# -------------------------------------------------------------------------------- ground truth


def _project_plan(plan: ClipPlan, camera: CameraModel):
    """(n_obj, N_FRAMES) pixel centres, in-front flags and apparent sizes (px, clipped)."""
    pos = np.stack([o.positions for o in plan.objects])
    u, v, front = camera.enu_to_pixel(pos)
    dist = np.linalg.norm(pos - camera.center_enu, axis=-1)
    sizes = np.array([o.size_m for o in plan.objects])[:, None]
    with np.errstate(divide="ignore"):
        size_px = np.clip(sizes * _focal(camera) / dist, *BOX_SIZE_PX)
    return u, v, front, size_px


def clip_gt(plan: ClipPlan, camera: CameraModel, treeline: bool = True) -> pd.DataFrame:
    """MOTChallenge ground truth of a clip (columns of :data:`~.mot.GT_COLUMNS`, plus the exact
    centre ``u``, ``v``): boxes centred on the projection, only where it is inside the image."""
    u, v, front, size_px = _project_plan(plan, camera)
    keep = front & camera.in_fov(u, v)
    obj, frame = np.nonzero(keep)
    uu, vv, ww = u[keep], v[keep], size_px[keep]
    vis = camera.above_treeline(uu, vv) if treeline else np.ones(len(uu), dtype=bool)
    ids = np.array([o.id for o in plan.objects])
    cls = np.array([o.class_id for o in plan.objects])
    df = pd.DataFrame(
        {
            "frame": frame + 1,
            "id": ids[obj],
            "x": uu - ww / 2.0,
            "y": vv - ww / 2.0,
            "w": ww,
            "h": ww,
            "conf": vis.astype(int),
            "class": cls[obj],
            "visibility": vis.astype(float),
            "u": uu,
            "v": vv,
        }
    )
    return df.sort_values(["frame", "id"], kind="stable").reset_index(drop=True)


def _positions_frame(plan: ClipPlan) -> pd.DataFrame:
    pos = np.stack([o.positions for o in plan.objects])  # (n, F, 3)
    n, f = pos.shape[:2]
    return pd.DataFrame(
        {
            "frame": np.tile(np.arange(1, f + 1), n),
            "id": np.repeat([o.id for o in plan.objects], f),
            "e_m": pos[..., 0].reshape(-1),
            "n_m": pos[..., 1].reshape(-1),
            "u_m": pos[..., 2].reshape(-1),
        }
    ).sort_values(["frame", "id"], kind="stable")


def _csv_text(df: pd.DataFrame, decimals: dict[str, int]) -> str:
    """Deterministic CSV: fixed decimals per float column, NaN as empty, no '-0.0'."""
    cols = {}
    for c in df.columns:
        if c in decimals:
            vals = np.round(df[c].to_numpy(dtype=float), decimals[c]) + 0.0
            d = decimals[c]
            cols[c] = ["" if math.isnan(x) else f"{x:.{d}f}" for x in vals.tolist()]
        else:
            cols[c] = ["" if _missing(x) else str(x) for x in df[c].tolist()]
    lines = [",".join(df.columns)]
    lines += [",".join(r) for r in zip(*cols.values(), strict=True)]
    return "\n".join(lines) + "\n"


def _missing(x) -> bool:
    return x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x))


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------------- pixels


def sensor_base(camera: CameraModel, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(horizon, fpn), both float32 HxW: 0 at the top of the sky to 1 at the lowest elevation
    of the image, and the sensor's fixed-pattern noise (pixel + column, DN), shared by all clips
    of a dataset (a camera keeps its fixed pattern)."""
    vv, uu = np.mgrid[0 : camera.height, 0 : camera.width]
    _, el = camera.pixel_to_azel(uu.astype(float), vv.astype(float))
    el = np.nan_to_num(el, nan=float(np.nanmin(el)))
    horizon = (el.max() - el) / max(float(el.max() - el.min()), 1e-6)
    rng = np.random.default_rng([seed, _FPN])
    fpn = rng.normal(0.0, 0.6, (camera.height, camera.width))
    fpn += rng.normal(0.0, 0.4, (1, camera.width))
    return horizon.astype(np.float32), fpn.astype(np.float32)


def render_clip(
    plan: ClipPlan,
    camera: CameraModel,
    treeline: bool = True,
    base: tuple[np.ndarray, np.ndarray] | None = None,
) -> Iterator[np.ndarray]:
    """Yield the clip's N_FRAMES HxW uint8 frames (one buffer, overwritten for each frame).

    Sky: level + a gradient toward the horizon (LWIR sky radiance grows with airmass) + fixed
    pattern (``base`` from :func:`sensor_base`, computed if None); objects: Gaussians of FWHM =
    apparent size and peak ``amplitude_dn``; noise: two randomly offset views of a per-clip bank
    of Gaussian frames (N(0, noise_dn)), ~0.2 ms instead of 4 ms of fresh normals per frame;
    trees: the mask painted with a warm blurred texture.
    """
    h, w = camera.height, camera.width
    t_idx = TRAJECTORY_TYPES.index(plan.trajectory)
    rng = np.random.default_rng([plan.seed, t_idx, plan.index, _PIXELS])
    horizon, fpn = base if base is not None else sensor_base(camera, plan.seed)
    static = np.float32(plan.sky_level) + np.float32(plan.sky_gradient) * horizon + fpn
    m = _BANK_MARGIN
    bank = rng.standard_normal((_BANK_FRAMES, h + m, w + m), dtype=np.float32)
    bank *= np.float32(plan.noise_dn / math.sqrt(2.0))
    pick = rng.integers(0, _BANK_FRAMES, size=(N_FRAMES, 2))
    off = rng.integers(0, m + 1, size=(N_FRAMES, 4))
    mask = camera.mask if treeline else None
    if mask is not None and mask.any():
        texture = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 6.0)
        texture *= np.float32(6.0 / max(float(texture.std()), 1e-6))
        trees = (static + np.float32(plan.tree_contrast) + texture).astype(np.float32)
    else:
        mask = None
    u, v, front, size_px = _project_plan(plan, camera)
    sigma = sigma_for_size(size_px)
    amp = np.array([o.amplitude_dn for o in plan.objects])
    buf = np.empty((h, w), dtype=np.float32)
    out = np.empty((h, w), dtype=np.uint8)
    for f in range(N_FRAMES):
        a, b = pick[f]
        y0, x0, y1, x1 = off[f]
        np.add(bank[a, y0 : y0 + h, x0 : x0 + w], bank[b, y1 : y1 + h, x1 : x1 + w], out=buf)
        buf += static
        ok = front[:, f] & np.isfinite(u[:, f])
        if ok.any():
            draw_blobs(buf, u[ok, f], v[ok, f], sigma[ok, f], amp[ok])
        if mask is not None:
            np.copyto(buf, trees, where=mask)
        np.clip(buf, 0.0, 255.0, out=buf)
        np.rint(buf, out=buf)
        out[...] = buf
        yield out


# -------------------------------------------------------------------------------------- writing


def _index_rows(plan: ClipPlan, gt: pd.DataFrame) -> list[dict]:
    boxes = gt.groupby("id").size()
    visible = gt[gt["visibility"] > 0].groupby("id").size()
    rows = []
    for o in plan.objects:
        rows.append(
            {
                "clip": plan.relpath,
                "type": plan.trajectory,
                "clip_index": plan.index,
                "n_objects": len(plan.objects),
                "seed": plan.seed,
                "object_id": o.id,
                "kind": o.kind,
                "class": o.class_id,
                "speed_ms": o.speed_ms,
                "radius_m": o.radius_m,
                "chord_m": o.chord_m,
                "inflections": o.inflections,
                "size_m": o.size_m,
                "range_m": o.range_m,
                "amplitude_dn": o.amplitude_dn,
                "boxes": int(boxes.get(o.id, 0)),
                "visible_boxes": int(visible.get(o.id, 0)),
                "sky_level_dn": plan.sky_level,
                "noise_dn": plan.noise_dn,
            }
        )
    return rows


_INDEX_DECIMALS = {
    "speed_ms": 4,
    "radius_m": 4,
    "chord_m": 4,
    "size_m": 4,
    "range_m": 3,
    "amplitude_dn": 2,
    "sky_level_dn": 2,
    "noise_dn": 3,
}


def _seqinfo(plan: ClipPlan, camera: CameraModel) -> str:
    return (
        "[Sequence]\n"
        f"name={plan.trajectory}_{plan.name}\n"
        f"frameRate={FPS:g}\n"
        f"seqLength={N_FRAMES}\n"
        f"imWidth={camera.width}\n"
        f"imHeight={camera.height}\n"
        "video=video.mp4\n"
    )


def _write_clip(
    out: Path,
    seed: int,
    trajectory: str,
    index: int,
    camera: CameraModel,
    treeline: bool,
    base: tuple[np.ndarray, np.ndarray],
) -> list[dict]:
    """Plan, render and write one clip; returns its index rows (runs in worker processes)."""
    plan = plan_clip(seed, trajectory, index, camera, treeline)
    folder = out / plan.relpath
    gt = clip_gt(plan, camera, treeline)
    with SegmentWriter(folder / "video.mp4", FPS, camera.width, camera.height) as writer:
        for frame in render_clip(plan, camera, treeline, base):
            writer.write(frame)
    write_mot(folder / "gt" / "gt.txt", gt, kind="gt")
    _write_text(
        folder / "gt" / "positions.csv",
        _csv_text(_positions_frame(plan), {"e_m": 4, "n_m": 4, "u_m": 4}),
    )
    _write_text(folder / "seqinfo.ini", _seqinfo(plan, camera))
    return _index_rows(plan, gt)


def _dataset_doc(
    seed: int, camera: CameraModel, clips: int, types: Sequence[str], treeline: bool
) -> dict:
    return {
        "seed": int(seed),
        "frames": N_FRAMES,
        "fps": FPS,
        "clips_per_type": int(clips),
        "types": list(types),
        "treeline": bool(treeline),
        "classes": CLASS_IDS,
        "object_kinds": {k: {"class": c, "size_m": list(s)} for k, (c, s) in OBJECT_KINDS.items()},
        "speed_range_ms": list(SPEED_RANGE_MS),
        "radius_range_m": list(RADIUS_RANGE_M),
        "inflection_range": list(INFLECTION_RANGE),
        "start_size_px": list(START_SIZE_PX),
        "box_size_px": list(BOX_SIZE_PX),
        "pixel_convention": "OpenCV: pixel centres at integer coordinates; box x = u - w/2",
        "camera": {
            "id": camera.id,
            "width": camera.width,
            "height": camera.height,
            "K": camera.K.tolist(),
            "distortion": camera.dist.tolist(),
            "R_world_to_camera": camera.R.tolist(),
            "t": camera.t.tolist(),
            "orientation_deg": [float(a) for a in camera.orientation],
        },
    }


def generate_video_dataset(
    out: str | os.PathLike,
    n_clips: int = DEFAULT_CLIPS_PER_TYPE,
    seed: int = 0,
    camera: int | CameraModel = DEFAULT_CAMERA,
    site: SiteConfig | str | os.PathLike | None = None,
    *,
    types: Sequence[str] = TRAJECTORY_TYPES,
    treeline: bool = True,
    workers: int = 1,
) -> VideoDataset:
    """Write the synthetic video dataset (paper, "Synthetic Video Dataset") under ``out``.

    ``n_clips`` clips per trajectory type, each ``out/<type>/clip_NNNN/`` with ``video.mp4``
    (100 frames, 10 fps, 8-bit grey, :class:`~.writer.SegmentWriter`), ``gt/gt.txt``
    (MOTChallenge), ``gt/positions.csv`` (3D truth) and ``seqinfo.ini``; plus ``out/index.csv``
    (one row per trajectory) and ``out/dataset.json`` (camera model and generation parameters).
    ``camera``: a camera id of ``site`` at its nominal orientation, or any :class:`CameraModel`
    (e.g. re-pointed with ``with_orientation``). ``treeline`` paints the camera's mask over the
    sky and marks hidden boxes. ``workers`` > 1 renders clips in that many processes (same
    files: every clip has its own random streams). Existing files of the same names are replaced.
    """
    t0 = time.perf_counter()
    unknown = set(types) - set(TRAJECTORY_TYPES)
    if unknown:
        raise ValueError(f"unknown trajectory types {sorted(unknown)}; use {TRAJECTORY_TYPES}")
    if n_clips < 0:
        raise ValueError("n_clips must be >= 0")
    out = Path(out)
    cam = resolve_camera(camera, site)
    _ = cam.mask  # load once before pickling to workers
    base = sensor_base(cam, seed)
    jobs = [(t, i) for t in types for i in range(n_clips)]
    rows: list[dict] = []
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = [
                pool.submit(_write_clip, out, seed, t, i, cam, treeline, base) for t, i in jobs
            ]
            for fut in futures:
                rows += fut.result()
    else:
        for t, i in jobs:
            rows += _write_clip(out, seed, t, i, cam, treeline, base)
    index = pd.DataFrame(rows)
    if index.empty:
        index = pd.DataFrame(columns=["clip", "type", "inflections", "boxes", *_INDEX_DECIMALS])
    index["inflections"] = index["inflections"].astype("Int64")
    out.mkdir(parents=True, exist_ok=True)
    _write_text(out / INDEX_FILE, _csv_text(index, _INDEX_DECIMALS))
    doc = _dataset_doc(seed, cam, n_clips, types, treeline)
    _write_text(out / DATASET_FILE, json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return VideoDataset(
        root=out,
        seed=int(seed),
        camera_id=cam.id,
        clips_per_type=int(n_clips),
        types=tuple(types),
        treeline=treeline,
        index=index,
        n_boxes=int(index["boxes"].sum()) if len(index) else 0,
        elapsed_s=time.perf_counter() - t0,
    )


def video_dataset_main(out: Path, n_clips: int = DEFAULT_CLIPS_PER_TYPE, seed: int = 0) -> str:
    """CLI entry (``dalek dataset synthetic-videos``): the default camera, all cores; returns a
    one-paragraph summary to print."""
    workers = max(1, min(os.cpu_count() or 1, 8))
    return generate_video_dataset(Path(out), n_clips, seed, workers=workers).summary()
