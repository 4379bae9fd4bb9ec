"""Rendering the synthetic sky of one camera, frame by frame, through its TRUE camera model.

Paper, "The Dalek Infrared Camera Array" (8-bit 640x512 frames at 10 fps, trees in the lower part
of every field of view, the FFC square, sunshade closures) and "Performance Evaluations Using
ADS-B-Equipped Aircraft" (aircraft of 1-6 px; "we take the maximum between the projected width
and projected length"; contrast falls with range, humidity, precipitation and poor visibility).

A frame at time t (the segment's nominal start + its clock error + i / fps, see
:mod:`.orientation`) is, in this order:

1. the static sky of the camera-day: per-camera level with radial vignetting and fixed-pattern
   noise (pixel and column FPN; :func:`static_sky`), with the treeline painted in where the TRUE
   treeline mask is set: warmer than the sky, with a texture fixed to the world (a sum of plane
   waves in azimuth/elevation, so it moves with the mask when the camera is re-pointed);
2. temporal sensor noise: the sum of two randomly offset views of a per-camera bank of noise
   frames, two saturating uint8 adds (what makes the writer run at the encoder's speed; see
   :mod:`.archive` for why the noise stays at 1-2 DN);
3. the objects in view, drawn into a float layer and composited only where the TRUE mask is sky,
   i.e. the trees are painted over anything behind them: point objects (aircraft, birds, leaves,
   the Moon) with :func:`~.blobs.draw_blobs`, clouds as pre-made sprites scaled to their
   apparent size.

Point objects: the apparent size s is the projection of the object's size at its range (for
aircraft: nose/tail and wing tips at the interpolated heading, projected through the camera
model, the larger of the two pixel distances). A real sensor blurs a sub-pixel object over ~1 px,
so the blob is drawn with FWHM sqrt(s^2 + psf^2) and its peak scaled by s^2 / (s^2 + psf^2)
(the same flux spread wider: tiny objects are faint), psf = ``SceneParams.psf_px``; the truth box
stays honest (see :mod:`.truth`). Peak contrast = the object's DN x ``ir_contrast_factor`` of the
hour's humidity, precipitation, visibility and temperature at the object's range (the Moon: the
path through a 2 km water-vapour scale height at its elevation, 2 km / sin(el)).

Frames while the sunshade is closed but the camera records (winter closures are on a fixed
UTC-4 clock, recording_off on local time:
:func:`~dalek_assets.ingest.schedule.sunshade_closed_windows`) are a uniform dark level plus
noise. During an FFC pause the last frame freezes with the bright
square in the top-right corner, as before; with ``FFCParams.colour_bgr`` set (a colour camera)
that frozen frame is HxWx3 BGR with the square in colour, for a colour
:class:`~.writer.SegmentWriter` (the other frames stay HxW grey).

Speed: per chunk of frames (default a whole 5-minute segment) every object's track is evaluated
and projected for all frame times in one vectorised call, so the per-frame loop only splats the
patches of the objects in view; memory does not grow with the segment length (frames are
yielded one at a time, truth is handed out per chunk).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import date
from functools import lru_cache

import cv2
import numpy as np

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.calibration.geodesy import LocalFrame
from dalek_assets.synthetic.blobs import draw_blobs, sigma_for_size
from dalek_assets.synthetic.presets import FFCParams, SceneParams, SkyParams
from dalek_assets.synthetic.scene import (
    FlockTrack,
    MoonTrack,
    Track,
    WeatherTable,
    trajectory_id,
)

__all__ = [
    "AircraftTrack",
    "CameraView",
    "Projection",
    "TruthChunk",
    "aircraft_amplitude",
    "aircraft_tracks",
    "camera_view",
    "cloud_sprites",
    "noise_bank",
    "project_tracks",
    "render_frames",
    "static_sky",
]

# Random streams shared with archive.py (fixed pattern, noise bank), then this module's own.
_FPN, _BANK = 3, 4
_TREES, _SPRITES, _AIRCRAFT = 51, 52, 53
_BANK_FRAMES = 8
_BANK_MARGIN = 16
_NOISE_OFFSET = 16
_N_SPRITES = 16
_SPRITE_PX = 96
_MIN_BOX_PX = 2.0
_MAX_CLOUD_DRAW_PX = 640
_MAX_BLOB_PX = 64.0  # a blob is never drawn wider (FWHM) than this
_SPRITE_CACHE = 8  # resized cloud sprites kept per chunk
_ATMOSPHERE_M = 2000.0  # water-vapour scale height: the "range" of the Moon at the zenith
_UNION_AREA = 40_000  # composite all patches of a frame at once when their union is this small


# ------------------------------------------------------------------------------ static images


def static_sky(sky, width: int, height: int, params: SkyParams, seed: int) -> np.ndarray:
    """A camera's static sky (float32 DN): level x radial vignetting + pixel and column FPN.

    ``sky`` is a :class:`~.archive.CameraSky` (level, vignetting, camera).
    """
    rng = np.random.default_rng([seed, _FPN, sky.camera])
    y = (np.arange(height, dtype=np.float32) - (height - 1) / 2) / (height / 2)
    x = (np.arange(width, dtype=np.float32) - (width - 1) / 2) / (width / 2)
    r2 = (y[:, None] ** 2 + x[None, :] ** 2) / 2.0  # 1 at the corners
    base = sky.level * (1.0 - sky.vignetting * r2)
    base += rng.normal(0.0, params.fpn_std, (height, width)).astype(np.float32)
    base += rng.normal(0.0, params.column_fpn_std, (1, width)).astype(np.float32)
    return base.astype(np.float32)


def noise_bank(sky, width: int, height: int, seed: int) -> np.ndarray:
    """uint8 bank of temporal-noise frames, N(0, noise_std / sqrt 2) + offset, with a margin so
    that a random offset view of it still covers the frame."""
    rng = np.random.default_rng([seed, _BANK, sky.camera])
    m = _BANK_MARGIN
    bank = rng.standard_normal((_BANK_FRAMES, height + m, width + m), dtype=np.float32)
    bank *= sky.noise_std / math.sqrt(2.0)
    bank += _NOISE_OFFSET
    return np.clip(np.rint(bank), 0, 255).astype(np.uint8)


def _lowered(base: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(base - 2 * _NOISE_OFFSET), 0, 255).astype(np.uint8)


def _tree_texture(model: CameraModel, seed: int, camera: int) -> np.ndarray:
    """World-fixed bark/crown texture (DN, mean 0) at each pixel: plane waves in (az, el)."""
    rng = np.random.default_rng([seed, _TREES, camera, 0])
    h, w = model.height, model.width
    v, u = np.mgrid[0:h, 0:w].astype(float)
    az, el = model.pixel_to_azel(u, v)
    az = np.nan_to_num(az).astype(np.float32)
    el = np.nan_to_num(el).astype(np.float32)
    tex = np.zeros((h, w), np.float32)
    n = 24
    wavelength = np.exp(rng.uniform(np.log(0.25), np.log(4.0), n))  # deg
    theta = rng.uniform(0, np.pi, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    amp = wavelength**0.7
    amp *= 5.0 / math.sqrt(float(np.sum(amp**2) / 2.0))  # ~5 DN RMS
    for k in range(n):
        ka = np.float32(2 * np.pi / wavelength[k] * math.cos(theta[k]))
        ke = np.float32(2 * np.pi / wavelength[k] * math.sin(theta[k]))
        tex += np.float32(amp[k]) * np.cos(ka * az + ke * el + np.float32(phase[k]))
    return tex


@dataclass(frozen=True, eq=False)
class CameraView:
    """What is static for one camera on one local day: its TRUE model, the static sky with the
    treeline painted in, the closed-sunshade image, the noise bank, the sky mask (1 = sky) and
    its integral image (visibility of a box in O(1))."""

    camera: int
    model: CameraModel
    low: np.ndarray
    blank_low: np.ndarray
    bank: np.ndarray
    sky: np.ndarray = field(repr=False)
    sky_integral: np.ndarray = field(repr=False)
    seed: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.low.shape


def camera_view(
    model: CameraModel,
    sky,
    seed: int,
    sky_params: SkyParams | None = None,
    scene: SceneParams | None = None,
) -> CameraView:
    """Build the :class:`CameraView` of a (true) camera model; ``sky`` is its CameraSky."""
    sky_params = sky_params or SkyParams()
    scene = scene or SceneParams()
    h, w = model.height, model.width
    base = static_sky(sky, w, h, sky_params, seed)
    mask = np.asarray(model.mask)
    if mask.any():
        rng = np.random.default_rng([seed, _TREES, sky.camera, 1])
        tree_level = sky.level + rng.uniform(*scene.tree_dn)
        trees = tree_level + _tree_texture(model, seed, sky.camera)
        # Crowns catch the sky's cold: the first few rows below the tree tops are a bit darker.
        dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)
        trees -= 6.0 * np.exp(-dist / 3.0)
        base = np.where(mask, trees + (base - sky.level), base).astype(np.float32)
    fpn = static_sky(dataclasses.replace(sky, level=0.0, vignetting=0.0), w, h, sky_params, seed)
    skyf = (~mask).astype(np.float32)
    return CameraView(
        camera=int(sky.camera),
        model=model,
        low=_lowered(base),
        blank_low=_lowered(scene.blank_level + fpn),
        bank=noise_bank(sky, w, h, seed),
        sky=skyf,
        sky_integral=cv2.integral(skyf, sdepth=cv2.CV_64F),
        seed=int(seed),
    )


@lru_cache(maxsize=4)
def cloud_sprites(seed: int) -> np.ndarray:
    """(_N_SPRITES, 96, 96) float32 cloud shapes in [0, 1]: lumpy noise in a soft ellipse."""
    out = np.empty((_N_SPRITES, _SPRITE_PX, _SPRITE_PX), np.float32)
    n = _SPRITE_PX
    y, x = (np.mgrid[0:n, 0:n].astype(np.float32) - (n - 1) / 2) / (n / 2)
    for k in range(_N_SPRITES):
        rng = np.random.default_rng([seed, _SPRITES, k])
        lumps = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), 6)
        lumps /= np.abs(lumps).max() + 1e-6
        fine = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), 2)
        fine /= np.abs(fine).max() + 1e-6
        r = np.sqrt(x * x + y * y) * (1.0 + 0.25 * lumps)
        env = np.clip(1.0 - r**2, 0.0, 1.0) ** 1.5
        out[k] = np.clip(env * (0.75 + 0.2 * lumps + 0.05 * fine), 0.0, None)
        out[k] /= out[k].max()
    return out


# ------------------------------------------------------------------------------ aircraft


@dataclass(frozen=True, eq=False)
class AircraftTrack(Track):
    """A simulated flight (:mod:`.traffic`) as a renderable track: ``positions`` from the
    flight's ``positions_at`` (WGS 84, ellipsoidal) in the site's ENU frame; apparent size from
    the projected nose-tail and wing-tip distances at the interpolated heading."""

    flight: object = field(default=None, repr=False)
    frame: LocalFrame | None = field(default=None, repr=False)
    length_m: float = 0.0
    wingspan_m: float = 0.0
    icao24: str = ""
    callsign: str = ""
    typecode: str = ""

    def positions(self, t: np.ndarray) -> np.ndarray:
        lat, lon, h = self.flight.positions_at(np.asarray(t, dtype=float))
        return self.frame.geodetic_to_enu(lat, lon, h)

    def heading_rad(self, t: np.ndarray) -> np.ndarray:
        ft = np.asarray(self.flight.t, dtype=float)
        hd = np.unwrap(np.radians(np.asarray(self.flight.heading, dtype=float)))
        return np.interp(t, ft, hd)

    def apparent_px(self, model: CameraModel, enu: np.ndarray, t: np.ndarray) -> np.ndarray:
        hd = self.heading_rad(t)
        fwd = np.stack([np.sin(hd), np.cos(hd), np.zeros_like(hd)], axis=-1)
        right = np.stack([np.cos(hd), -np.sin(hd), np.zeros_like(hd)], axis=-1)
        sizes = []
        for axis, length in ((fwd, self.length_m), (right, self.wingspan_m)):
            half = 0.5 * length * axis
            u0, v0, _ = model.enu_to_pixel(enu + half)
            u1, v1, _ = model.enu_to_pixel(enu - half)
            sizes.append(np.hypot(u1 - u0, v1 - v0))
        px = np.fmax(sizes[0], sizes[1])
        pinhole = self.size_m / np.linalg.norm(enu, axis=-1) * math.sqrt(
            model.K[0, 0] * model.K[1, 1]
        )
        # Far outside the field of view the distortion polynomial blows the end points apart;
        # there (and where they do not project) the pinhole size is used instead.
        return np.where(np.isfinite(px) & (px <= 1.5 * pinhole), px, pinhole)


def _flight_key(flight, day: date, index: int) -> tuple[int, int]:
    """(generation block, k) of a flight's trajectory id, from its ``flight_id``."""
    from dalek_assets.synthetic.traffic import LANES

    fid = str(getattr(flight, "flight_id", "") or "")
    try:
        start, lane, k = fid[:10], fid[11:].rsplit("-", 1)[0], int(fid.rsplit("-", 1)[1])
        return date.fromisoformat(start).toordinal(), 1000 * LANES.index(lane) + k
    except (ValueError, IndexError):
        return day.toordinal(), index


def aircraft_amplitude(seed: int, trajectory_id: int, dn: tuple[float, float]) -> float:
    """Peak DN of an aircraft at contrast 1: seeded per aircraft (engine heat, skin, aspect)."""
    rng = np.random.default_rng([int(seed), _AIRCRAFT, int(trajectory_id)])
    return float(rng.uniform(*dn))


def aircraft_tracks(
    flights: Sequence, frame: LocalFrame, day: date, seed: int, scene: SceneParams | None = None
) -> list[AircraftTrack]:
    """Renderable tracks of flights (:func:`~.traffic.simulate_flights` of local ``day``):
    class ``rotorcraft`` for helicopter types, else ``airplane``. The trajectory id comes from
    the flight's ``flight_id`` (``<start day>-<lane>-<k>``): ``class * 10**12 + start day
    ordinal * 10**5 + lane * 1000 + k``, so a flight across midnight keeps its id on both days
    (flights without a flight_id: ``day`` and their index in the list)."""
    from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES

    scene = scene or SceneParams()
    out = []
    for k, fl in enumerate(flights):
        typ = AIRCRAFT_TYPES.get(fl.typecode)
        cls = "rotorcraft" if typ is not None and typ.category == "rotorcraft" else "airplane"
        size = float(fl.size_m)
        tid = trajectory_id(cls, *_flight_key(fl, day, k))
        t = np.asarray(fl.t, dtype=float)
        out.append(
            AircraftTrack(
                trajectory_id=tid,
                cls=cls,
                t0=float(t[0]),
                t1=float(t[-1]),
                size_m=size,
                amplitude=aircraft_amplitude(seed, tid, scene.aircraft_dn),
                flight=fl,
                frame=frame,
                length_m=float(typ.length_m) if typ is not None else size,
                wingspan_m=float(typ.wingspan_m) if typ is not None else size,
                icao24=str(fl.icao24),
                callsign=str(fl.callsign).strip(),
                typecode=str(fl.typecode),
            )
        )
    return out


# ------------------------------------------------------------------------------ projection


@dataclass(eq=False)
class Projection:
    """Image-plane truth of tracks over a chunk of frame times, as flat arrays with one entry
    per (track, frame) where the object's box overlaps the image, sorted by (frame, track).

    ``track``: index into ``tracks``; ``frame``: index into ``times``; ``u, v``: box centre (the
    projection of the truth position); ``w, h``: truth box size; ``size``: apparent size (px,
    unclamped); ``peak``/``sigma``: what is drawn (peak 0: not drawn, e.g. flocks);
    ``visibility``: fraction of the in-image box not hidden by the treeline; ``range_m``.
    Memory is proportional to the objects in view, not to tracks x frames.
    """

    tracks: list[Track]
    times: np.ndarray
    track: np.ndarray
    frame: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray
    h: np.ndarray
    size: np.ndarray
    peak: np.ndarray
    sigma: np.ndarray
    visibility: np.ndarray
    range_m: np.ndarray

    FIELDS = ("u", "v", "w", "h", "size", "peak", "sigma", "visibility", "range_m")

    def of(self, track_index: int) -> dict[str, np.ndarray]:
        """The entries of one track (``frame`` and every field), in frame order."""
        sel = self.track == track_index
        return {"frame": self.frame[sel], **{f: getattr(self, f)[sel] for f in self.FIELDS}}


def _box_visibility(view_int: np.ndarray, x0, y0, x1, y1, width: int, height: int):
    """Fraction of sky pixels in the pixel rectangles covering boxes [x0, x1) x [y0, y1)."""
    c0 = np.clip(np.floor(x0 + 0.5), 0, width - 1).astype(np.intp)
    r0 = np.clip(np.floor(y0 + 0.5), 0, height - 1).astype(np.intp)
    c1 = np.clip(np.ceil(x1 + 0.5), 1, width).astype(np.intp)
    r1 = np.clip(np.ceil(y1 + 0.5), 1, height).astype(np.intp)
    c1 = np.maximum(c1, c0 + 1)
    r1 = np.maximum(r1, r0 + 1)
    s = view_int[r1, c1] - view_int[r0, c1] - view_int[r1, c0] + view_int[r0, c0]
    return np.clip(s / ((r1 - r0) * (c1 - c0)), 0.0, 1.0)


def _contrast(weather: WeatherTable, t: np.ndarray, range_m: np.ndarray) -> np.ndarray:
    from dalek_assets.synthetic.weather import ir_contrast_factor

    rh = weather.at("relative_humidity_2m", t)
    pr = weather.at("precipitation", t)
    vis = weather.at("visibility", t)
    temp = weather.at("temperature_2m", t)
    r = np.where(np.isfinite(range_m), range_m, 1.0)
    c = np.asarray(ir_contrast_factor(rh, pr, vis, r, temperature_c=temp), dtype=float)
    return np.broadcast_to(c, r.shape)


def _overlaps_image(u, v, bw, bh, width: int, height: int) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(u)
            & (u + bw / 2 > -0.5)
            & (u - bw / 2 < width - 0.5)
            & (v + bh / 2 > -0.5)
            & (v - bh / 2 < height - 0.5)
        )


def project_tracks(
    model: CameraModel,
    tracks: Sequence[Track],
    times: np.ndarray,
    *,
    weather: WeatherTable | None = None,
    scene: SceneParams | None = None,
    sky_integral: np.ndarray | None = None,
    draw: bool = True,
) -> Projection:
    """Evaluate and project every track at ``times`` through ``model`` (one call per track, over
    the frames of its life only).

    Flocks (:class:`FlockTrack`) get the bounding box of their in-image members (who must be in
    ``tracks`` too); ``draw=False`` skips the contrast model (truth only).
    """
    scene = scene or SceneParams()
    weather = weather or WeatherTable(None)
    W, H = model.width, model.height
    times = np.asarray(times, dtype=float)
    t_first, t_last = float(times[0]), float(times[-1])
    index = {id(tr): i for i, tr in enumerate(tracks)}
    parts: list[dict[str, np.ndarray]] = []
    members: dict[int, dict[str, np.ndarray]] = {}
    flocks = []
    for i, tr in enumerate(tracks):
        if isinstance(tr, FlockTrack):
            flocks.append(i)
            continue
        if not tr.overlaps(t_first, t_last):
            continue
        cols = np.flatnonzero((times >= tr.t0) & (times <= tr.t1))
        if cols.size == 0:
            continue
        tt = times[cols]
        enu = tr.positions(tt)
        u, v, _ = model.enu_to_pixel(enu)
        # Cheap cull before the size: far outside the image (generous margin for clouds).
        margin = 2.0 * max(W, H) if tr.kind == "cloud" else 0.25 * max(W, H)
        with np.errstate(invalid="ignore"):
            near = np.isfinite(u) & (u > -margin) & (u < W + margin)
            near &= (v > -margin) & (v < H + margin)
        if not near.any():
            continue
        cols, tt, enu, u, v = cols[near], tt[near], enu[near], u[near], v[near]
        rng_m = np.linalg.norm(enu, axis=-1)
        size = np.asarray(tr.apparent_px(model, enu, tt), dtype=float)
        if tr.kind == "cloud":
            bw, bh = size, size / tr.aspect
        else:
            bw = bh = np.maximum(size, _MIN_BOX_PX)
        keep = _overlaps_image(u, v, bw, bh, W, H)
        if tr.parent is not None:
            members[i] = {"frame": cols[keep], "u": u[keep], "v": v[keep], "w": bw[keep],
                          "h": bh[keep], "range_m": rng_m[keep]}
        if not keep.any():
            continue
        cols, tt, u, v, bw, bh = cols[keep], tt[keep], u[keep], v[keep], bw[keep], bh[keep]
        size, rng_m, enu = size[keep], rng_m[keep], enu[keep]
        peak, sigma = np.zeros(cols.size), np.ones(cols.size)
        if draw and tr.kind in ("point", "cloud"):
            path = rng_m
            if isinstance(tr, MoonTrack):
                path = _ATMOSPHERE_M / np.clip(enu[:, 2] / rng_m, 0.1, 1.0)
            amp = tr.amplitude_at(tt) * _contrast(weather, tt, path)
            if tr.kind == "point":
                s2, p2 = size * size, scene.psf_px**2
                peak = amp * s2 / (s2 + p2)
                sigma = sigma_for_size(np.minimum(np.sqrt(s2 + p2), _MAX_BLOB_PX))
            else:
                peak = np.asarray(amp, dtype=float)
        parts.append({"track": np.full(cols.size, i), "frame": cols, "u": u, "v": v, "w": bw,
                      "h": bh, "size": size, "peak": peak, "sigma": sigma, "range_m": rng_m})
    for i in flocks:
        mem = [members[index[id(m)]] for m in tracks[i].members if index.get(id(m)) in members]
        mem = [m for m in mem if m["frame"].size]
        if not mem:
            continue
        f = np.concatenate([m["frame"] for m in mem])
        x0 = np.concatenate([m["u"] - m["w"] / 2 for m in mem])
        x1 = np.concatenate([m["u"] + m["w"] / 2 for m in mem])
        y0 = np.concatenate([m["v"] - m["h"] / 2 for m in mem])
        y1 = np.concatenate([m["v"] + m["h"] / 2 for m in mem])
        rr = np.concatenate([m["range_m"] for m in mem])
        cols, inv, cnt = np.unique(f, return_inverse=True, return_counts=True)
        bx0 = np.full(cols.size, np.inf)
        by0 = np.full(cols.size, np.inf)
        bx1 = np.full(cols.size, -np.inf)
        by1 = np.full(cols.size, -np.inf)
        np.minimum.at(bx0, inv, x0)
        np.minimum.at(by0, inv, y0)
        np.maximum.at(bx1, inv, x1)
        np.maximum.at(by1, inv, y1)
        rng_m = np.bincount(inv, weights=rr) / cnt
        bw, bh = bx1 - bx0, by1 - by0
        parts.append({"track": np.full(cols.size, i), "frame": cols, "u": (bx0 + bx1) / 2,
                      "v": (by0 + by1) / 2, "w": bw, "h": bh, "size": np.maximum(bw, bh),
                      "peak": np.zeros(cols.size), "sigma": np.ones(cols.size),
                      "range_m": rng_m})
    if parts:
        flat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    else:
        flat = {k: np.zeros(0) for k in ("track", "frame", *Projection.FIELDS)}
    order = np.lexsort((flat["track"], flat["frame"]))
    flat = {k: a[order] for k, a in flat.items()}
    if sky_integral is None:
        skyf = (~np.asarray(model.mask)).astype(np.float32)
        sky_integral = cv2.integral(skyf, sdepth=cv2.CV_64F)
    x0, y0 = flat["u"] - flat["w"] / 2, flat["v"] - flat["h"] / 2
    vis = _box_visibility(sky_integral, x0, y0, x0 + flat["w"], y0 + flat["h"], W, H)
    return Projection(
        tracks=list(tracks),
        times=times,
        track=flat["track"].astype(np.intp),
        frame=flat["frame"].astype(np.intp),
        u=flat["u"], v=flat["v"], w=flat["w"], h=flat["h"], size=flat["size"],
        peak=flat["peak"], sigma=flat["sigma"], visibility=vis, range_m=flat["range_m"],
    )


# ------------------------------------------------------------------------------ frames


def _frame_flags(
    t_start: float, n_frames: int, fps: float, ffc: Sequence[tuple[int, int]],
    closed: Sequence[tuple[float, float]],
) -> tuple[np.ndarray, np.ndarray]:
    paused = np.zeros(n_frames, dtype=bool)
    for first, count in ffc:
        paused[first : first + count] = True
    shut = np.zeros(n_frames, dtype=bool)
    if closed:
        t = t_start + np.arange(n_frames) / fps
        for a, b in closed:
            shut |= (t >= a) & (t < b)
    return paused, shut


def _composite(frame: np.ndarray, layer: np.ndarray, sky: np.ndarray, y0, y1, x0, x1) -> None:
    """frame[box] += layer[box] on sky pixels (rounded, saturated); then clear the layer."""
    lay = layer[y0:y1, x0:x1]
    lay *= sky[y0:y1, x0:x1]
    lay += frame[y0:y1, x0:x1]
    lay += 0.5
    np.clip(lay, 0.0, 255.0, out=lay)
    frame[y0:y1, x0:x1] = lay.astype(np.uint8)
    lay[:] = 0.0


@dataclass(eq=False)
class TruthChunk:
    """Truth of the frames ``first .. first + n - 1`` (0-based): the projection and the flags."""

    first: int
    projection: Projection
    paused: np.ndarray
    closed: np.ndarray


def render_frames(
    view: CameraView,
    tracks: Sequence[Track],
    t_start: float,
    n_frames: int,
    fps: float,
    rng: np.random.Generator,
    *,
    ffc: Sequence[tuple[int, int]] = (),
    ffc_params: FFCParams | None = None,
    closed: Sequence[tuple[float, float]] = (),
    weather: WeatherTable | None = None,
    scene: SceneParams | None = None,
    sink: Callable[[TruthChunk], None] | None = None,
    chunk_frames: int = 3000,
) -> Iterator[np.ndarray]:
    """Yield ``n_frames`` HxW uint8 frames of ``view``'s camera starting at true time
    ``t_start`` (Unix s), one at a time; ``sink`` receives each chunk's truth before its frames.

    ``ffc``: FFC pauses (first_frame, n_frames); ``closed``: sunshade-closed windows (Unix s)
    during which the frames are blank. Yielded arrays must not be modified (an FFC pause yields
    the same array several times). FFC frames are HxWx3 BGR when ``ffc_params.colour_bgr``
    is set.
    """
    ffc_params = ffc_params or FFCParams()
    scene = scene or SceneParams()
    weather = weather or WeatherTable(None)
    h, w = view.shape
    m = _BANK_MARGIN
    bank, sky = view.bank, view.sky
    paused, shut = _frame_flags(t_start, n_frames, fps, ffc, closed)
    size, margin = ffc_params.size, ffc_params.margin
    layer = np.zeros((h, w), np.float32)
    sprites = cloud_sprites(view.seed)
    last: np.ndarray | None = None
    frozen: np.ndarray | None = None
    for first in range(0, n_frames, chunk_frames):
        n = min(chunk_frames, n_frames - first)
        times = t_start + (first + np.arange(n)) / fps
        live = [tr for tr in tracks if tr.overlaps(times[0], times[-1])]
        proj = None  # the previous chunk's projection is freed before the next is made
        proj = project_tracks(
            view.model, live, times, weather=weather, scene=scene,
            sky_integral=view.sky_integral,
        )
        if sink is not None:
            sink(TruthChunk(first, proj, paused[first : first + n], shut[first : first + n]))
        drawn = np.flatnonzero(proj.peak != 0.0)
        is_cloud = np.array([tr.kind == "cloud" for tr in live], dtype=bool)
        cloud = is_cloud[proj.track[drawn]] if drawn.size else np.zeros(0, bool)
        pts, cls_ = drawn[~cloud], drawn[cloud]
        pts_start = np.searchsorted(proj.frame[pts], np.arange(n + 1))
        cls_start = np.searchsorted(proj.frame[cls_], np.arange(n + 1))
        pick = rng.integers(0, bank.shape[0], size=(n, 2))
        off = rng.integers(0, m + 1, size=(n, 4))
        resized: dict[tuple[int, int, int], np.ndarray] = {}
        for i in range(n):
            g = first + i
            if paused[g]:
                if frozen is None:
                    frozen = (last if last is not None else view.low).copy()
                    if ffc_params.colour_bgr is not None:  # a colour camera: a BGR frame
                        frozen = cv2.cvtColor(frozen, cv2.COLOR_GRAY2BGR)
                        fill = np.asarray(ffc_params.colour_bgr, np.uint8)
                    else:
                        fill = ffc_params.level
                    frozen[margin : margin + size, w - margin - size : w - margin] = fill
                yield frozen
                continue
            frozen = None
            a, b = pick[i]
            y0, x0, y1, x1 = off[i]
            base = view.blank_low if shut[g] else view.low
            frame = cv2.add(base, bank[a, y0 : y0 + h, x0 : x0 + w])
            cv2.add(frame, bank[b, y1 : y1 + h, x1 : x1 + w], dst=frame)
            if not shut[g]:
                _draw_objects(
                    frame, layer, sky, proj, pts[pts_start[i] : pts_start[i + 1]],
                    cls_[cls_start[i] : cls_start[i + 1]], sprites, resized,
                )
            last = frame
            yield frame


def _snap(px: float) -> int:
    """Pixel size rounded onto a 3 % geometric grid."""
    step = math.log(1.03)
    return max(2, int(round(math.exp(round(math.log(px) / step) * step))))


def _draw_objects(frame, layer, sky, proj, pts, clouds, sprites, resized):
    """Splat the point objects (entries ``pts`` of ``proj``) and clouds of one frame."""
    h, w = frame.shape
    rects = []
    if pts.size:
        u, v = proj.u[pts], proj.v[pts]
        s, a = proj.sigma[pts], proj.peak[pts]
        draw_blobs(layer, u, v, s, a)
        r = np.ceil(3.0 * s).astype(int) + 1
        fu, fv = np.floor(u).astype(int), np.floor(v).astype(int)
        x0 = np.clip(fu - r, 0, w)
        x1 = np.clip(fu + r + 2, 0, w)
        y0 = np.clip(fv - r, 0, h)
        y1 = np.clip(fv + r + 2, 0, h)
        rects.extend(zip(y0.tolist(), y1.tolist(), x0.tolist(), x1.tolist(), strict=True))
    for j in clouds.tolist():
        tr = proj.tracks[proj.track[j]]
        # Drawn sizes snap to a 3 % geometric grid, so a slowly growing cloud is re-scaled
        # only every few seconds (the truth box keeps the exact size).
        bw = _snap(min(max(proj.w[j], 2.0), _MAX_CLOUD_DRAW_PX))
        bh = _snap(min(max(proj.h[j], 2.0), _MAX_CLOUD_DRAW_PX))
        key = (tr.sprite, bw, bh)
        spr = resized.get(key)
        if spr is None:
            if len(resized) >= _SPRITE_CACHE:
                resized.clear()
            spr = cv2.resize(sprites[tr.sprite % len(sprites)], (bw, bh),
                             interpolation=cv2.INTER_LINEAR)
            resized[key] = spr
        cx0 = int(round(proj.u[j] - bw / 2))
        cy0 = int(round(proj.v[j] - bh / 2))
        x0, y0 = max(cx0, 0), max(cy0, 0)
        x1, y1 = min(cx0 + bw, w), min(cy0 + bh, h)
        if x0 >= x1 or y0 >= y1:
            continue
        patch = spr[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0]
        layer[y0:y1, x0:x1] += np.float32(proj.peak[j]) * patch
        rects.append((y0, y1, x0, x1))
    rects = [r for r in rects if r[0] < r[1] and r[2] < r[3]]
    if not rects:
        return
    arr = np.asarray(rects)
    y0, x0 = arr[:, 0].min(), arr[:, 2].min()
    y1, x1 = arr[:, 1].max(), arr[:, 3].max()
    area = (arr[:, 1] - arr[:, 0]) * (arr[:, 3] - arr[:, 2])
    if len(rects) == 1 or (y1 - y0) * (x1 - x0) <= max(_UNION_AREA, 2 * int(area.sum())):
        _composite(frame, layer, sky, y0, y1, x0, x1)
        return
    for r in rects:  # the layer is cleared as it goes, so overlaps are not added twice
        _composite(frame, layer, sky, *r)
