"""The rendered sky: truth boxes on the true projection, real contrast, trees in front, blank
frames behind a closed sunshade, the Moon, apparent sizes (paper: "Performance Evaluations Using
ADS-B-Equipped Aircraft", "The Dalek Infrared Camera Array")."""

import dataclasses
import gzip
import io
from datetime import UTC, date, datetime

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration.geodesy import site_frame
from dalek_assets.ingest.probe import iter_frames
from dalek_assets.ingest.schedule import expected_windows, sunshade_closed_windows
from dalek_assets.mot import read_mot
from dalek_assets.site import load_site
from dalek_assets.synthetic.archive import CameraSky, flights_of_day, simulate_archive
from dalek_assets.synthetic.orientation import true_camera_model
from dalek_assets.synthetic.presets import PRESETS, FaultRates, SceneParams
from dalek_assets.synthetic.render import (
    aircraft_tracks,
    camera_view,
    project_tracks,
    render_frames,
)
from dalek_assets.synthetic.scene import SampledTrack, SkyScene, WeatherTable

SITE = load_site()
SEED = 3
DAY = date(2024, 1, 15)
NO_FAULTS = FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0)
# Camera 5 (SE) sees the evening approach lane; at 06 h local in winter its sunshade is closed
# (07-14 h on the fixed UTC-4 clock) while it records (off only 07-13 h local).
SMALL = dict(cameras=[5], days=1, hours=(6, 18), segments_per_hour=2, segment_seconds=20,
             faults=NO_FAULTS)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    out = tmp_path_factory.mktemp("rendered")
    m = simulate_archive(out, "demo", seed=SEED, **SMALL)
    segments = pd.read_csv(out / "truth" / "segments.csv", keep_default_na=False)
    objects = pd.read_csv(out / "truth" / "objects.csv", keep_default_na=False)
    return out, m, segments, objects


def _true_start(row) -> float:
    return datetime.fromisoformat(row.true_start_utc.replace("Z", "+00:00")).timestamp()


def _airplane_rows(out, segments, objects):
    """(segment row, gt rows of airplanes with their trajectory id)."""
    for seg in segments.itertuples():
        gt = read_mot(out / seg.gt)
        ap = gt[gt["class"] == 1].merge(objects[["id", "trajectory_id"]], on="id")
        yield seg, ap


def test_every_airplane_box_is_centred_on_its_true_projection(archive):
    out, m, segments, objects = archive
    preset = m.preset_config()
    tracks = {
        a.trajectory_id: a
        for a in aircraft_tracks(flights_of_day(SITE, DAY, SEED), site_frame(SITE), DAY, SEED)
    }
    with gzip.open(out / "truth" / "aircraft_positions.csv.gz", "rt") as fh:
        truth = pd.read_csv(io.StringIO(fh.read()), dtype={"icao24": str})
    checked = 0
    for seg, ap in _airplane_rows(out, segments, objects):
        model = true_camera_model(SITE, seg.camera, DAY, SEED, preset)
        t = _true_start(seg) + (ap["frame"].to_numpy() - 1) / m.fps  # clock error included
        cx = ap["x"].to_numpy() + ap["w"].to_numpy() / 2
        cy = ap["y"].to_numpy() + ap["h"].to_numpy() / 2
        for tid in np.unique(ap["trajectory_id"]):
            sel = ap["trajectory_id"].to_numpy() == tid
            u, v, front = model.geodetic_to_pixel(*tracks[tid].flight.positions_at(t[sel]))
            assert front.all()
            assert np.abs(cx[sel] - u).max() <= 0.5 and np.abs(cy[sel] - v).max() <= 0.5
            # The written truth track, interpolated the same way, lands there too.
            tr = truth[truth["trajectory_id"] == tid]
            ts = tr["time"].to_numpy()
            lat, lon, h = (np.interp(t[sel], ts, tr[c].to_numpy()) for c in ("lat", "lon", "h"))
            u2, v2, _ = model.geodetic_to_pixel(lat, lon, h)
            assert np.abs(cx[sel] - u2).max() <= 0.5 and np.abs(cy[sel] - v2).max() <= 0.5
            checked += int(sel.sum())
    assert checked >= 200, checked
    # Boxes: at least 2 px, the apparent size of the approach traffic a few pixels (paper 1-6).
    rows = pd.concat([ap for _, ap in _airplane_rows(out, segments, objects)])
    assert rows["w"].min() >= 2.0 and (rows["w"] == rows["h"]).all()
    assert 2.5 < rows["w"].max() < 8


def test_rendered_airplane_is_brighter_than_its_background(archive):
    out, _, segments, objects = archive
    contrast = []
    for seg, ap in _airplane_rows(out, segments, objects):
        vis = ap[(ap["visibility"] == 1.0) & (ap["w"] > 3.0)]  # approach traffic, in clear sky
        if vis.empty:
            continue
        want = {int(f) - 1: r for f, r in zip(vis["frame"], vis.itertuples(), strict=True)}
        for i, frame in iter_frames(out / seg.path):
            r = want.get(i)
            if r is None:
                continue
            f = frame.astype(float)
            c, rr = int(round(r.x + r.w / 2)), int(round(r.y + r.h / 2))
            half = int(np.ceil(r.w / 2))
            box = f[rr - half : rr + half + 1, c - half : c + half + 1]
            ring = f[rr - half - 8 : rr + half + 9, c - half - 8 : c + half + 9]
            contrast.append(box.max() - np.median(ring))
    contrast = np.asarray(contrast)
    assert contrast.size >= 50, contrast.size
    assert contrast.min() > 5.0 and np.median(contrast) > 20.0, np.percentile(contrast, [0, 50])


def test_closed_sunshade_frames_are_blank_and_show_nothing(archive):
    out, m, segments, objects = archive
    closed = sunshade_closed_windows(SITE, 5, DAY)
    recording = expected_windows(SITE, 5, DAY)
    assert any(a < d and c < b for a, b in closed for c, d in recording)  # UTC-4 vs local
    shut = segments[segments["closed_frames"] > 0]
    assert len(shut) == 2 and (shut["closed_frames"] == shut["frames"]).all()
    level = m.preset_config().scene.blank_level
    for seg in shut.itertuples():
        rec = next(r for r in m.records if r.path == seg.path)
        paused = {f for a, n in rec.ffc for f in range(a, a + n)}
        for i, frame in iter_frames(out / seg.path):
            body = frame[60:, :].astype(float)  # below the FFC square
            assert abs(body.mean() - level) < 3 and body.std() < 3, i
            if i not in paused:
                assert frame[10:50, 590:630].mean() < level + 10
        gt = read_mot(out / seg.gt)
        assert (gt["visibility"] == 0).all()  # objects there, but nothing is shown
    live = segments[segments["closed_frames"] == 0]
    for seg in live.itertuples():
        _, frame = next(iter_frames(out / seg.path))
        assert frame[:200].mean() > level + 30  # the sky, not the shade


def _view(camera, day=DAY, preset=PRESETS["demo"]):
    model = true_camera_model(SITE, camera, day, SEED, preset)
    sky = CameraSky(camera=camera, level=100.0, vignetting=0.15, noise_std=1.5)
    return camera_view(model, sky, SEED, preset.sky, preset.scene)


def test_objects_below_the_treeline_are_hidden_and_marked():
    view = _view(2)
    model = view.model
    col = 320
    treetop = int(np.argmax(model.mask[:, col]))  # first tree row from the top
    assert 150 < treetop < 500
    # A bird 60 m away dropping straight down the image column, from sky into the trees.
    n = 40
    times = 1.7e9 + np.arange(n) / 10.0
    rows = np.linspace(treetop - 30, min(treetop + 30, 511), n)
    rays = model.pixel_to_enu_ray(np.full(n, float(col)), rows)
    bird = SampledTrack(
        trajectory_id=1, cls="bird", t0=times[0], t1=times[-1], size_m=0.6, amplitude=60.0,
        times=times, enu=60.0 * rays,
    )
    proj = project_tracks(model, [bird], times, sky_integral=view.sky_integral)
    assert proj.frame.size == n
    hidden = model.mask[np.round(proj.v).astype(int), col]
    assert (proj.visibility[~hidden] > 0.5).any() and (proj.visibility[hidden] < 1).all()
    lowest_top = max(int(np.argmax(model.mask[:, c])) for c in range(col - 12, col + 13))
    deep = proj.v - proj.h / 2 > lowest_top + 1  # the whole box inside the trees
    assert deep.any() and (proj.visibility[deep] == 0).all()
    # Pixels: where the bird is hidden the frame is exactly the frame without it.
    kw = dict(scene=SceneParams())
    with_bird = list(render_frames(view, [bird], times[0], n, 10.0, np.random.default_rng(1),
                                   **kw))
    without = list(render_frames(view, [], times[0], n, 10.0, np.random.default_rng(1), **kw))
    for i in range(n):
        u, v = int(round(proj.u[i])), int(round(proj.v[i]))
        if deep[i]:
            assert np.array_equal(with_bird[i], without[i])
        elif proj.visibility[i] == 1.0:
            assert int(with_bird[i][v, u]) > int(without[i][v, u]) + 15


def test_moon_only_at_night_only_on_cameras_1_and_4():
    scene = SkyScene(SITE, SEED, SceneParams())
    night = datetime(2024, 1, 25, 23, 30, tzinfo=UTC).timestamp()  # full Moon rising, 18:30 EST
    day = datetime(2024, 1, 25, 17, 0, tzinfo=UTC).timestamp()
    assert [t.cls for t in scene.objects(night, night + 2, 5, classes=("moon",))] == []
    (moon,) = scene.objects(night, night + 2, 4, classes=("moon",))
    assert np.isnan(moon.positions(np.array([day]))).all()  # the daytime Moon is not drawn
    view = _view(4, date(2024, 1, 25))
    times = night + np.arange(5) / 10.0
    proj = project_tracks(view.model, [moon], times, sky_integral=view.sky_integral)
    assert proj.frame.size == 5 and (proj.visibility == 1).all()
    assert 5 < proj.w[0] < 8  # 0.52 deg
    frames = list(render_frames(view, [moon], times[0], 5, 10.0, np.random.default_rng(0)))
    u, v = int(round(proj.u[0])), int(round(proj.v[0]))
    assert int(frames[0][v, u]) > int(np.median(frames[0][v - 30 : v + 30, u + 20])) + 40


class _LineFlight:
    """A straight, level flight through one ENU point (only what AircraftTrack needs)."""

    def __init__(self, p_enu, heading_deg, speed, typecode):
        from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES

        frame = site_frame(SITE)
        self.t = 1.7e9 + np.arange(-30.0, 31.0)
        h = np.radians(heading_deg)
        enu = np.asarray(p_enu) + (self.t - 1.7e9)[:, None] * speed * [np.sin(h), np.cos(h), 0]
        self.lat, self.lon, self.alt_geo_m = frame.enu_to_geodetic(enu)
        self.heading = np.full(self.t.size, float(heading_deg))
        self.typecode, self.icao24, self.callsign = typecode, "abc123", "TEST1"
        self.size_m = AIRCRAFT_TYPES[typecode].size_m

    def positions_at(self, times):
        t = np.asarray(times, dtype=float)
        return tuple(np.interp(t, self.t, a) for a in (self.lat, self.lon, self.alt_geo_m))


def test_apparent_size_is_the_projected_length_or_span():
    """Paper: a 50 m airliner at 10 km covers ~3 px; max of projected length and wingspan."""
    from dalek_assets.synthetic.aircraft_types import AIRCRAFT_TYPES

    model = true_camera_model(SITE, 5, DAY, SEED, PRESETS["demo"])
    az = np.radians(model.orientation[0])
    el = np.radians(25.0)
    p = 10_000.0 * np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
    f = float(np.sqrt(model.K[0, 0] * model.K[1, 1]))
    b763 = AIRCRAFT_TYPES["B763"]
    sizes = {}
    for name, heading in (("broadside", np.degrees(az) + 90.0), ("nose-on", np.degrees(az))):
        (tr,) = aircraft_tracks([_LineFlight(p, heading, 100.0, "B763")], site_frame(SITE),
                                DAY, SEED)
        t = np.array([1.7e9])
        sizes[name] = float(tr.apparent_px(model, tr.positions(t), t)[0])
    # Broadside: the 54.9 m fuselage at 10 km, ~3.9 px (a 50 m airliner: ~3.5 px).
    assert sizes["broadside"] == pytest.approx(b763.length_m / 10_000 * f, rel=0.06)
    # Nose-on the fuselage is foreshortened (by sin 25 deg), the 47.6 m wingspan remains.
    assert sizes["nose-on"] == pytest.approx(b763.wingspan_m / 10_000 * f, rel=0.06)


def test_clouds_follow_cloud_cover():
    hours = pd.date_range(datetime(2024, 1, 15, tzinfo=UTC), periods=48, freq="h")

    def clouds(cover):
        w = WeatherTable(pd.DataFrame({"time": hours, "cloud_cover": float(cover)}))
        scene = SkyScene(SITE, SEED, SceneParams(), w)
        t0 = datetime(2024, 1, 15, 12, tzinfo=UTC).timestamp()
        return scene.objects(t0, t0 + 6 * 3600, classes=("cloud",))

    assert clouds(0) == []
    few, many = clouds(25), clouds(100)
    assert len(many) > 2 * len(few) > 0
    assert np.mean([c.size_m for c in many]) > 1.3 * np.mean([c.size_m for c in few])


def test_render_is_reproducible_and_seeded():
    view = _view(2)
    scene = SkyScene(SITE, SEED, dataclasses.replace(SceneParams(), birds_per_hour=5000.0))
    t0 = datetime(2024, 1, 15, 12, 10, tzinfo=UTC).timestamp()
    tracks = scene.objects(t0, t0 + 3, 2)
    a = list(render_frames(view, tracks, t0, 30, 10.0, np.random.default_rng(9)))
    b = list(render_frames(view, tracks, t0, 30, 10.0, np.random.default_rng(9)))
    c = list(render_frames(view, tracks, t0, 30, 10.0, np.random.default_rng(10)))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    # Trees are warmer than the sky above them.
    mask = view.model.mask
    assert a[0][mask].mean() > a[0][~mask].mean() + 10
