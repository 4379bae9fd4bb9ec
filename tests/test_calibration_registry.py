"""The calibrations table: versions, the version in force, models and lineage (real warehouse)."""

from __future__ import annotations

import multiprocessing as mp
from datetime import date

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.registry import (
    CalibrationRegistry,
    new_extrinsic,
    new_intrinsic,
)
from dalek_assets.calibration.rotation import rotation_angle_deg, world_to_camera_rotation
from dalek_assets.site import load_site
from dalek_assets.warehouse.store import Lineage, Warehouse
from dalek_assets.warehouse.validation import stale_partitions

SITE = load_site()


def _rot(camera: int, d_az: float) -> np.ndarray:
    c = SITE.camera(camera)
    return world_to_camera_rotation(c.azimuth_deg + d_az, c.elevation_deg, c.roll_deg)


@pytest.fixture
def registry(tmp_path):
    return CalibrationRegistry(Warehouse(tmp_path / "wh"), SITE)


def test_site_file_is_version_zero(registry):
    model, label = registry.camera_model(3, date(2024, 1, 5))
    site = site_cameras(SITE)[3]
    assert np.array_equal(model.R, site.R) and np.array_equal(model.K, site.K)
    assert label.startswith("cam3:i0+e0@")
    e0 = registry.in_force(3, "extrinsic", date(2024, 1, 5))
    assert (e0.version, e0.method) == (0, "site")
    assert e0.az_deg == SITE.camera(3).azimuth_deg


def test_versions_in_force_are_piecewise_in_time(registry):
    v1 = registry.add(new_extrinsic(3, _rot(3, 1.5), valid_from=date(2024, 1, 8)))
    v2 = registry.add(new_extrinsic(3, _rot(3, 0.5), valid_from=date(2024, 2, 5)))
    # a late adoption for an earlier period changes that period only
    v3 = registry.add(new_extrinsic(3, _rot(3, 1.4), valid_from=date(2024, 1, 15)))
    assert [v.version for v in (v1, v2, v3)] == [1, 2, 3]

    def version(day):
        return registry.in_force(3, "extrinsic", day).version

    assert version(date(2024, 1, 7)) == 0
    assert version(date(2024, 1, 8)) == 1
    assert version(date(2024, 1, 20)) == 3
    assert version(date(2024, 2, 10)) == 2
    # equal valid_from: the later decision wins
    v4 = registry.add(new_extrinsic(3, _rot(3, 1.45), valid_from=date(2024, 1, 15)))
    assert version(date(2024, 1, 20)) == v4.version == 4
    # other cameras are untouched
    assert registry.in_force(2, "extrinsic", date(2024, 2, 10)).version == 0


def test_model_in_force_turns_camera_and_moves_mask(registry):
    registry.add(new_extrinsic(3, _rot(3, 1.5), valid_from=date(2024, 1, 8)))
    before, label0 = registry.camera_model(3, date(2024, 1, 7))
    after, label1 = registry.camera_model(3, date(2024, 1, 9))
    assert label0 != label1 and "+e1@" in label1
    assert rotation_angle_deg(after.R, before.R) == pytest.approx(1.5, abs=1e-9)
    assert after.orientation[0] == pytest.approx(SITE.camera(3).azimuth_deg + 1.5)
    # the trees stay in the world: a direction behind the treeline (or clear of it) for the site
    # file's camera is so for the turned one too, at the pixel where that one sees it
    rng = np.random.default_rng(3)
    u, v = rng.uniform(0, 639, 4000), rng.uniform(0, 511, 4000)
    rays = before.pixel_to_enu_ray(u, v)
    uv = after.ray_to_pixel(rays @ after.R.T)
    inside = (uv[:, 0] > 1) & (uv[:, 0] < 638) & (uv[:, 1] > 1) & (uv[:, 1] < 510)
    was = before.mask[np.rint(v).astype(int), np.rint(u).astype(int)][inside]
    now = after.mask[np.rint(uv[inside, 1]).astype(int), np.rint(uv[inside, 0]).astype(int)]
    assert inside.sum() > 3000 and was.any() and (~was).any()
    assert (was == now).mean() > 0.99  # the rest: nearest-pixel rounding on the mask's edge
    assert not np.array_equal(after.mask, before.mask)


def test_intrinsic_version_changes_the_model(registry):
    cam = SITE.camera(1)
    K = np.array(cam.K, dtype=float)
    K[0, 0] *= 1.01
    registry.add(new_intrinsic(1, K, cam.distortion, cam.width, cam.height,
                               valid_from=date(2024, 1, 1), rms_px=0.12,
                               provenance={"images": ["a.png"]}))
    model, label = registry.camera_model(1, date(2024, 1, 2))
    assert model.K[0, 0] == pytest.approx(K[0, 0]) and "i1+e0" in label
    assert registry.camera_model(1, date(2023, 12, 31))[0].K[0, 0] == pytest.approx(cam.K[0, 0])


def test_table_is_queryable_and_round_trips(registry):
    saved = registry.add(new_extrinsic(5, _rot(5, -0.3), valid_from=date(2024, 1, 8),
                                       errors_deg=(0.01, 0.02, 0.03), rms_px=1.2,
                                       provenance={"refit": {"week": "2024-01-08"}}),
                         created_by="tester")
    again = CalibrationRegistry(registry.warehouse, SITE).get(5, "extrinsic", saved.version)
    assert np.allclose(again.R, saved.R) and again.provenance == saved.provenance
    assert (again.created_by, again.az_err_deg, again.rms_px) == ("tester", 0.01, 1.2)
    cols, rows = registry.warehouse.query(
        "select camera, kind, version, method from calibrations order by camera, kind, version")
    assert (5, "extrinsic", 1, "adsb-refit") in rows
    assert sum(r[2] == 0 for r in rows) == 2 * len(SITE.cameras)  # the site file, both kinds


def _add_many(root: str, n: int) -> list[int]:
    reg = CalibrationRegistry(Warehouse(root), load_site())
    return [reg.add(new_extrinsic(4, _rot(4, 0.01 * i), valid_from=date(2024, 1, 1))).version
            for i in range(n)]


def test_concurrent_adds_get_distinct_versions(tmp_path):
    root = str(tmp_path / "wh")
    with mp.get_context("fork").Pool(2) as pool:
        got = pool.starmap(_add_many, [(root, 4), (root, 4)])
    versions = sorted(v for part in got for v in part)
    assert versions == list(range(1, 9))


def test_bad_calibrations_are_refused(registry):
    with pytest.raises(ValueError, match="kind"):
        new_extrinsic(1, np.eye(3), valid_from=date(2024, 1, 1)).__class__(
            camera=1, kind="thermal", valid_from=date(2024, 1, 1), method="x")
    with pytest.raises(ValueError, match="not in the site file"):
        registry.add(new_extrinsic(9, np.eye(3), valid_from=date(2024, 1, 1)))
    with pytest.raises(ValueError, match="plain name"):
        registry.warehouse.partition_dir("calibrations",
                                         {"camera": 1, "kind": "../x", "version": 1})


def test_adopted_calibration_marks_projecting_partitions_stale(registry):
    wh = registry.warehouse
    day = date(2024, 1, 9)
    part = {"camera": 3, "day": day}
    lin = Lineage(run_id="r", code_version="c")
    from dalek_assets.warehouse.tables import placeholder_rows

    wh.write_partition("tracks", placeholder_rows("tracks", 1), part, lin)
    inputs = {"tracks": wh.partition_info("tracks", part)["data_version"],
              "calibration": registry.label(3, day)}
    wh.write_partition("trajectories", placeholder_rows("trajectories", 1), part, lin,
                       inputs=inputs)

    def current(p):
        return {"calibration": registry.label(int(p["camera"]), p["day"])}

    assert stale_partitions(wh, "trajectories", ["tracks"], current) == []
    registry.add(new_extrinsic(3, _rot(3, 1.5), valid_from=date(2024, 1, 8)))
    stale = stale_partitions(wh, "trajectories", ["tracks"], current)
    assert len(stale) == 1 and "calibration" in stale[0]["inputs"][0]
    assert pd.Timestamp(stale[0]["day"]).date() == day
