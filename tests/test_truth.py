"""Ground truth beside the archive: layout, MOT format, ids, orientation, clock errors, and
byte-identical reproducibility (paper: "Benchmark for SORT on the Synthetic Video Dataset",
"Monitoring Camera Orientation Changes")."""

import dataclasses
import gzip
import hashlib
import io
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration.camera import CameraModel
from dalek_assets.calibration.rotation import rotation_angle_deg, world_to_camera_rotation
from dalek_assets.mot import CLASS_IDS, read_mot, write_mot
from dalek_assets.site import load_site
from dalek_assets.synthetic.archive import MANIFEST_FILE, simulate_archive
from dalek_assets.synthetic.orientation import (
    segment_time_error,
    true_camera_model,
    true_orientation,
)
from dalek_assets.synthetic.presets import PRESETS, FaultRates, OrientationParams
from dalek_assets.synthetic.truth import orientation_table

SITE = load_site()
NO_FAULTS = FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0)
# Camera 5 at 18 h local: the evening approach lane; short segments keep it quick.
SMALL = dict(cameras=[5], days=1, hours=(18,), segments_per_hour=2, segment_seconds=8)


def _digests(root: Path, folders=("truth", "opensky", "weather", "cam5")) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for f in folders
        for p in sorted((root / f).rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("truth")
    a = simulate_archive(root / "a", "demo", seed=5, **SMALL)
    b = simulate_archive(root / "b", "demo", seed=5, **SMALL)
    c = simulate_archive(root / "c", "demo", seed=6, **SMALL)
    return root, (a, b, c)


def test_same_seed_byte_identical_truth_adsb_weather_video(runs):
    root, (a, b, _) = runs
    da, db = _digests(root / "a"), _digests(root / "b")
    assert da == db
    names = set(da)
    for must in ("truth/classes.csv", "truth/objects.csv", "truth/segments.csv",
                 "truth/orientation.csv", "truth/aircraft_positions.csv.gz",
                 "opensky/aircraft_database.csv", "weather/2024-01-15.json"):
        assert must in names, must
    assert any(n.startswith("opensky/states_2024-01-15-") for n in names)
    assert sum(n.endswith(".gt.txt") for n in names) == len(a.files()) == 2


def test_different_seed_differs(runs):
    root, _ = runs
    da, dc = _digests(root / "a"), _digests(root / "c")
    for name in ("truth/objects.csv", "truth/segments.csv", "truth/orientation.csv",
                 "truth/aircraft_positions.csv.gz", "opensky/aircraft_database.csv",
                 "weather/2024-01-15.json"):
        assert da[name] != dc[name], name
    states = sorted(n for n in da if n.startswith("opensky/states_"))
    assert any(da[n] != dc.get(n) for n in states)


def test_truth_layout_and_formats(runs):
    root, (m, _, _) = runs
    truth = root / "a" / "truth"
    # Nothing but the camera folders and the manifest in the pipeline's view of the archive.
    assert sorted(p.name for p in (root / "a").iterdir()) == [
        "cam5", MANIFEST_FILE, "opensky", "truth", "weather"
    ]
    assert not list((root / "a" / "cam5").rglob("*.txt"))
    classes = pd.read_csv(truth / "classes.csv")
    assert dict(zip(classes["name"], classes["class_id"], strict=True)) == CLASS_IDS
    assert CLASS_IDS == {"airplane": 1, "bird": 2, "flock": 3, "cloud": 4, "leaf": 5,
                         "moon": 6, "rotorcraft": 7}
    objects = pd.read_csv(truth / "objects.csv", keep_default_na=False)
    segments = pd.read_csv(truth / "segments.csv", keep_default_na=False)
    assert objects["id"].is_unique and objects["id"].is_monotonic_increasing
    assert len(segments) == len(m.records)
    assert "airplane" in set(objects["class"])
    seen = []
    for seg in segments.itertuples():
        assert seg.gt == f"truth/cam5/2024-01-15/{Path(seg.path).stem}.gt.txt"
        path = root / "a" / seg.gt
        text = path.read_text()
        gt = read_mot(path, kind="gt")
        # The MOT writer of the project writes the very same bytes (sorted, 3 decimals).
        write_mot(root / "rewritten.txt", gt, kind="gt")
        assert (root / "rewritten.txt").read_text() == text
        assert (gt["conf"] == 1).all() and gt["frame"].between(1, seg.frames).all()
        assert gt["visibility"].between(0, 1).all() and (gt["w"] >= 2).all()
        mine = objects[objects["segment"] == Path(seg.path).stem]
        assert set(gt["id"]) == set(mine["id"])
        merged = gt.merge(mine[["id", "class_id", "first_frame", "last_frame", "frames"]],
                          on="id")
        assert (merged["class"] == merged["class_id"]).all()
        per = gt.groupby("id")["frame"].agg(["min", "max", "size"])
        exp = mine.set_index("id")[["first_frame", "last_frame", "frames"]]
        assert (per.to_numpy() == exp.loc[per.index].to_numpy()).all()
        seen += list(gt["id"].unique())
        # Clock: the frames show start + error, |error| <= 2 s, as the manifest start says.
        start = datetime.fromisoformat(seg.start_utc.replace("Z", "+00:00"))
        shown = datetime.fromisoformat(seg.true_start_utc.replace("Z", "+00:00"))
        assert abs(seg.time_error_s) <= 2.0
        assert shown - start == timedelta(seconds=seg.time_error_s)
    assert sorted(seen) == sorted(objects["id"])
    # Aircraft: typecode / icao24 filled in; their truth tracks are in the positions file.
    ac = objects[objects["class"].isin(["airplane", "rotorcraft"])]
    assert (ac["icao24"] != "").all() and (ac["typecode"] != "").all()
    with gzip.open(truth / "aircraft_positions.csv.gz", "rt") as fh:
        pos = pd.read_csv(io.StringIO(fh.read()), dtype={"icao24": str})
    assert set(ac["trajectory_id"]) <= set(pos["trajectory_id"])
    assert pos.groupby("trajectory_id")["time"].is_monotonic_increasing.all()
    orient = pd.read_csv(truth / "orientation.csv")
    assert len(orient) == len(m.cameras) * len(m.days)


def test_flock_members_point_to_their_flock_and_ids_are_unique():
    """Several cameras and days: object ids unique archive-wide, trajectory ids shared."""
    from dalek_assets.synthetic.scene import FlockTrack, SkyScene

    scene = SkyScene(SITE, 1, PRESETS["demo"].scene)
    t0 = datetime(2024, 1, 15, 12, tzinfo=UTC).timestamp()
    objs = scene.objects(t0, t0 + 3 * 3600)
    tids = [o.trajectory_id for o in objs]
    assert len(set(tids)) == len(tids)
    flocks = [o for o in objs if isinstance(o, FlockTrack)]
    assert flocks
    for f in flocks:
        assert all(m.parent == f.trajectory_id and m.cls == "bird" for m in f.members)
    # The same hour's objects, asked for on their own, are the same objects (seeded per hour).
    again = SkyScene(SITE, 1, PRESETS["demo"].scene).objects(t0 + 3600, t0 + 3601)
    first = {o.trajectory_id: o for o in objs}
    for o in again:
        if o.cls in ("bird", "leaf") and o.trajectory_id in first:
            assert np.array_equal(o.enu, first[o.trajectory_id].enu)


def test_true_orientation_drift_and_step():
    month = PRESETS["month"]
    step_cam, step_day = month.orientation.step_camera, month.orientation.step_day
    assert (step_cam, step_day) == (3, 9)
    days = month.days
    for cam in SITE.camera_ids:
        nominal = CameraModel.from_config(SITE.camera(cam), SITE)
        R = [world_to_camera_rotation(*true_orientation(SITE, cam, d, 0, month)) for d in days]
        jumps = [rotation_angle_deg(R[i + 1], R[i]) for i in range(len(R) - 1)]
        offset = [rotation_angle_deg(r, nominal.R) for r in R]
        if cam == step_cam:
            assert jumps[step_day - 1] == pytest.approx(1.5, abs=0.02)  # day 10 vs day 9
            jumps.pop(step_day - 1)
            assert min(offset[step_day:]) > 1.2  # past the 1-degree alarm from then on
        assert max(jumps) < 0.02  # smooth: hundredths of a degree a day
        # The slow drift: about 0.2 deg over the month at most, never zero.
        assert 0.0 < rotation_angle_deg(R[-1], R[0]) - (1.5 if cam == step_cam else 0) < 0.25
        assert max(offset[:step_day]) < 0.3
    # Reproducible, seed-dependent, independent of which days are simulated.
    d = date(2024, 1, 20)
    assert true_orientation(SITE, 1, d, 0, month) == true_orientation(SITE, 1, d, 0, month)
    assert true_orientation(SITE, 1, d, 0, month) != true_orientation(SITE, 1, d, 1, month)
    p = OrientationParams()
    assert true_orientation(SITE, 1, d, 0, p, first_day=date(2023, 11, 1)) == \
        true_orientation(SITE, 1, d, 0, month)
    # The treeline moves with the stepped camera (the trees stay where they are).
    before = true_camera_model(SITE, 3, days[step_day - 1], 0, month)
    after = true_camera_model(SITE, 3, days[step_day], 0, month)
    assert np.allclose(after.R, world_to_camera_rotation(*true_orientation(
        SITE, 3, days[step_day], 0, month)))
    assert (before.mask != after.mask).mean() > 0.005
    table = orientation_table(SITE, month, 0, [3])
    rows = pd.read_csv(io.StringIO(table))
    assert len(rows) == 31 and rows["rotation_deg"].iloc[step_day] > 1.4


def test_clock_errors_are_seeded_per_segment():
    starts = [datetime(2024, 1, 15, 5, tzinfo=UTC) + timedelta(minutes=5 * k) for k in range(50)]
    errs = [segment_time_error(0, 1, s, PRESETS["demo"]) for s in starts]
    assert max(map(abs, errs)) <= 2.0 and len(set(errs)) == len(errs)
    assert errs == [segment_time_error(0, 1, s, PRESETS["demo"]) for s in starts]
    assert errs != [segment_time_error(1, 1, s, PRESETS["demo"]) for s in starts]
    off = dataclasses.replace(PRESETS["demo"].orientation, timestamp_error_s=0.0)
    assert segment_time_error(0, 1, starts[0], off) == 0.0
