"""Intrinsic calibration (paper, "Intrinsic Calibration") on the simulator's chessboard sets,
read from disk as a lab's folder would be: the truth is recovered, bad views are rejected and
named, bad input is a clear error, and ``dalek calibrate intrinsic`` reports and writes a
version of the ``calibrations`` table that is in force from its valid-from day."""

from __future__ import annotations

import json
import shutil
from datetime import date
from pathlib import Path

import cv2
import numpy as np
import pytest

from dalek_assets.calibration.intrinsic import (
    CalibrationError,
    calibrate_folder,
    load_views,
    to_gray8,
)
from dalek_assets.calibration.registry import CalibrationRegistry
from dalek_assets.site import load_site
from dalek_assets.synthetic.chessboard import write_chessboard_set
from dalek_assets.warehouse.store import Warehouse

SITE = load_site()
CAMERAS = (3, 8)  # a hemispherical camera and the zenith one (strongest distortion)
SEED = 0


class _Sets(dict):
    """camera -> its 20-view set, rendered on first use (about 4 s each), once per module and
    worker (xdist spreads the tests: a worker renders only the cameras its tests need)."""

    def __init__(self, root: Path):
        super().__init__()
        self.root = root

    def __missing__(self, cam: int) -> Path:
        self[cam] = self.root / f"cam{cam}"
        write_chessboard_set(self[cam], cam, seed=SEED, site=SITE)
        return self[cam]


class _Results(dict):
    def __init__(self, sets: _Sets):
        super().__init__()
        self.sets = sets

    def __missing__(self, cam: int):
        self[cam] = calibrate_folder(self.sets[cam], 640, 512)
        return self[cam]


@pytest.fixture(scope="module")
def sets(tmp_path_factory) -> _Sets:
    return _Sets(tmp_path_factory.mktemp("chessboards"))


@pytest.fixture(scope="module")
def results(sets) -> _Results:
    return _Results(sets)


def _copy(src: Path, dst: Path, n: int) -> Path:
    dst.mkdir(parents=True)
    for p in sorted(src.glob("view_*.png"))[:n]:
        shutil.copy(p, dst / p.name)
    return dst


@pytest.mark.parametrize("cam", CAMERAS)
def test_recovers_the_truth(results, sets, cam):
    res, truth = results[cam], json.loads((sets[cam] / "truth.json").read_text())
    K = np.array(truth["K"])
    dfx, dfy = 100 * (res.fx / K[0, 0] - 1), 100 * (res.fy / K[1, 1] - 1)
    dcx, dcy = res.cx - K[0, 2], res.cy - K[1, 2]
    print(f"\ncam{cam}: {res.n_views}/20 views, rejected {res.rejected}; fx {dfx:+.3f} % "
          f"fy {dfy:+.3f} %, cx {dcx:+.3f} px cy {dcy:+.3f} px, k1 {res.dist[0]:.5f} "
          f"(truth {truth['distortion'][0]}), RMS {res.rms_px:.4f} px, std {res.std}")
    assert abs(dfx) < 0.5 and abs(dfy) < 0.5
    assert abs(dcx) < 1.0 and abs(dcy) < 1.0
    assert res.rms_px < 0.3
    assert res.n_views >= 15 and len(res.used) + len(res.rejected) == 20
    assert set(res.per_view_rms_px) == set(res.used) and max(res.per_view_rms_px.values()) < 0.3
    # The site model's coefficients only: k1, k2 fitted, p1 = p2 = k3 = 0 held.
    assert list(res.std) == ["fx", "fy", "cx", "cy", "k1", "k2"]
    assert np.all(res.dist[2:] == 0.0)
    assert abs(res.dist[0] - truth["distortion"][0]) < 0.005
    # Standard errors are honest to within a few sigma on this idealised set.
    for name, true in (("fx", K[0, 0]), ("fy", K[1, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
        assert 0 < res.std[name] < 1.0
        assert abs(res.parameters()[name] - true) < 5 * res.std[name], name
    # Every corner used sits on the rendered truth (either of OpenCV's corner orders).
    files = [v["file"] for v in truth["views"]]
    for view, found in zip(truth["views"], res.corners, strict=True):
        if view["file"] in res.used:
            pts = np.array(view["image_points"])
            assert min(np.abs(found - pts).max(), np.abs(found[::-1] - pts).max()) < 0.5
    assert list(res.files) == files and all(len(h) == 64 for h in res.files.values())


def test_bad_views_rejected_and_named(sets, tmp_path):
    d = _copy(sets[3], tmp_path / "lab", 8)
    cv2.imwrite(str(d / "blank.png"), np.full((512, 640), 117, np.uint8))
    (d / "corrupt.png").write_bytes(np.random.default_rng(1).bytes(4000))
    noise = np.random.default_rng(2).integers(20000, 30000, (512, 640)).astype(np.uint16)
    cv2.imwrite(str(d / "noise.tif"), noise)
    (d / "notes.txt").write_text("not an image")
    # A bent board: found, but its corners are no plane through any lens (2 px warp).
    img = cv2.imread(str(d / "view_003.png"), cv2.IMREAD_GRAYSCALE)
    yy, xx = np.mgrid[0:512, 0:640].astype(np.float32)
    bent = cv2.remap(img, xx + 2 * np.sin(yy * np.float32(2 * np.pi / 80)),
                     yy + 2 * np.cos(xx * np.float32(2 * np.pi / 90)), cv2.INTER_LINEAR)
    cv2.imwrite(str(d / "view_003.png"), bent)
    res = calibrate_folder(d, 640, 512)
    assert set(res.rejected) == {"blank.png", "corrupt.png", "noise.tif", "view_003.png"}
    assert res.rejected["blank.png"] == "blank (no contrast)"
    assert res.rejected["corrupt.png"].startswith("unreadable")
    assert res.rejected["noise.tif"].startswith("board not found")
    assert res.rejected["view_003.png"].startswith("outlier: per-view RMS")
    assert res.n_views == 7 and res.rounds == 2 and "notes.txt" not in res.files
    assert res.rms_px < 0.1


def test_wrong_size_is_an_error_naming_the_file(sets, tmp_path):
    d = _copy(sets[3], tmp_path / "lab", 4)
    cv2.imwrite(str(d / "small.png"), np.zeros((256, 320), np.uint8))
    with pytest.raises(CalibrationError, match=r"small\.png: 320x256 pixels.*640x512"):
        calibrate_folder(d, 640, 512)


def test_sixteen_bit_images_give_the_8_bit_result(sets, tmp_path):
    """A Boson's raw 16-bit frames (a board spans ~6000 counts here) are stretched per image."""
    d8 = _copy(sets[3], tmp_path / "b8", 6)
    d16 = tmp_path / "b16"
    d16.mkdir()
    for i, p in enumerate(sorted(d8.glob("*.png"))):
        img16 = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).astype(np.uint16) * 23 + 21000
        cv2.imwrite(str(d16 / (p.stem + (".tif" if i % 2 else ".png"))), img16)
    assert all(v.image.dtype == np.uint8 for v in load_views(d16, 640, 512))
    r8, r16 = calibrate_folder(d8, 640, 512), calibrate_folder(d16, 640, 512)
    assert r16.n_views == r8.n_views == 6
    for a, b in zip(r8.corners, r16.corners, strict=True):
        assert np.abs(a - b).max() < 0.05
    assert abs(r16.fx / r8.fx - 1) < 1e-4
    assert to_gray8(np.full((4, 4), 5000, np.uint16)) is None


def test_too_few_views_and_bad_folders(sets, tmp_path):
    with pytest.raises(CalibrationError, match="no such folder"):
        calibrate_folder(tmp_path / "missing", 640, 512)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("x")
    with pytest.raises(CalibrationError, match="no images"):
        calibrate_folder(tmp_path / "empty", 640, 512)
    d = _copy(sets[3], tmp_path / "two", 2)
    cv2.imwrite(str(d / "zblank.png"), np.zeros((512, 640), np.uint8))
    with pytest.raises(CalibrationError, match=r"only 2 of 3 views usable.*zblank\.png: blank"):
        calibrate_folder(d, 640, 512)


def dalek(argv: list[str]) -> int:
    """``dalek ARGV`` through the real command line."""
    from dalek_assets import cli

    return cli.main(argv)


def test_cli_json_dry_run_writes_nothing(sets, results, tmp_path, capsys):
    wh = tmp_path / "warehouse"
    rc = dalek(["calibrate", "intrinsic", str(sets[8]), "--camera", "8", "--json", "--dry-run",
                "--warehouse", str(wh)])
    assert rc == 0 and not wh.exists()
    doc = json.loads(capsys.readouterr().out)
    res = results[8]
    assert doc["dry_run"] is True and doc["written"] is None
    assert doc["views_used"] == res.n_views and doc["rejected"] == res.rejected
    assert doc["per_view_rms_px"] == pytest.approx(res.per_view_rms_px)
    assert doc["rms_px"] == pytest.approx(res.rms_px)
    p = doc["parameters"]
    assert set(p) == {"fx", "fy", "cx", "cy", "k1", "k2"}
    assert p["fx"]["value"] == pytest.approx(res.fx) and p["fx"]["std"] == res.std["fx"]
    assert p["fx"]["in_force"] == pytest.approx(SITE.camera(8).K[0, 0])
    assert p["fx"]["change_pct"] == pytest.approx(100 * (res.fx / SITE.camera(8).K[0, 0] - 1))
    assert doc["in_force"]["version"] == 0 and doc["in_force"]["method"] == "site"
    assert doc["flags"] == ["CALIB_ZERO_TANGENT_DIST", "CALIB_FIX_K3"]
    # Inside the boards the new model matches the truth (the site file) closely.
    assert doc["shift_px"]["max_covered"] < 0.5 and 0.2 < doc["coverage"] < 1


def test_cli_writes_a_version_in_force_from_its_day(sets, results, tmp_path, capsys):
    wh = tmp_path / "warehouse"
    day = date(2024, 1, 10)
    rc = dalek(["calibrate", "intrinsic", str(sets[3]), "--camera", "3", "--warehouse", str(wh),
                "--valid-from", day.isoformat(), "--note", "lab, Jan 2024"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "total reprojection RMS" in out and "wrote intrinsic version 1 of camera 3" in out
    reg = CalibrationRegistry(Warehouse(wh), SITE)
    assert reg.in_force(3, "intrinsic", date(2024, 1, 9)).version == 0
    cal = reg.in_force(3, "intrinsic", day)
    res = results[3]
    assert (cal.version, cal.method, cal.valid_from, cal.note) == (1, "chessboard", day,
                                                                   "lab, Jan 2024")
    np.testing.assert_allclose(cal.K_matrix, res.K)
    np.testing.assert_allclose(cal.distortion, res.dist)
    assert cal.rms_px == pytest.approx(res.rms_px)
    assert cal.intrinsic_errors[:6] == pytest.approx([res.std[n] for n in
                                                      ("fx", "fy", "cx", "cy", "k1", "k2")])
    prov = cal.provenance
    assert [i["file"] for i in prov["images"]] == sorted(res.files)
    assert prov["images"][0]["sha256"] == res.files["view_000.png"]
    assert prov["rejected"] == res.rejected and prov["opencv"] == cv2.__version__
    assert prov["pattern"] == [9, 6] and prov["square_mm"] == 50.0
    assert prov["flags"] == ["CALIB_ZERO_TANGENT_DIST", "CALIB_FIX_K3"]
    assert (prov["dist_model"], prov["detector"]) == ("k1k2", "auto")
    assert prov["outlier_rule"].startswith("per-view RMS > 3 x median and > 0.5 px")
    assert set(prov["per_view_rms_px"]) == set(res.used)
    # The camera model of a later day uses it; other cameras keep the site file's.
    model, label = reg.camera_model(3, date(2024, 2, 1))
    np.testing.assert_allclose(model.K, res.K)
    assert label.startswith("cam3:i1+e0")
    assert reg.in_force(8, "intrinsic", day).version == 0


def test_cli_bad_input_exits_1_with_a_message(sets, tmp_path, capsys):
    rc = dalek(["calibrate", "intrinsic", str(tmp_path / "nope"), "--camera", "3",
                "--dry-run", "--warehouse", str(tmp_path / "wh")])
    assert rc == 1 and "no such folder" in capsys.readouterr().err
    d = _copy(sets[3], tmp_path / "lab", 3)
    cv2.imwrite(str(d / "small.png"), np.zeros((256, 320), np.uint8))
    rc = dalek(["calibrate", "intrinsic", str(d), "--camera", "3", "--dry-run",
                "--warehouse", str(tmp_path / "wh")])
    assert rc == 1 and "small.png: 320x256" in capsys.readouterr().err
    rc = dalek(["calibrate", "intrinsic", str(d), "--camera", "42", "--dry-run"])
    assert rc == 1 and "camera 42 is not in site" in capsys.readouterr().err
