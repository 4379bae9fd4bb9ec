"""The `dalek` command line as people and other tools use it (real subprocesses)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.warehouse.store import Lineage, Warehouse

DALEK = str(Path(sys.executable).parent / "dalek")


def run(*args, **kw):
    return subprocess.run([DALEK, *args], capture_output=True, text=True, **kw)


def test_site_json_has_the_camera_models():
    out = run("site", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["site"]["timezone"] == "America/New_York"
    cams = {c["id"]: c for c in report["cameras"]}
    assert sorted(cams) == list(range(1, 9))
    for cam in cams.values():
        R = np.array(cam["R_world_to_camera"])
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1)
        assert np.array(cam["K"]).shape == (3, 3) and len(cam["t"]) == 3
        assert len(cam["distortion"]) == 5 and Path(cam["mask_path"]).is_file()
        assert cam["resolution"] == [640, 512]
    # Camera 8 looks at the zenith: its optical axis (third row of R) is ENU up.
    assert np.allclose(np.array(cams[8]["R_world_to_camera"])[2], [0, 0, 1], atol=1e-9)
    assert cams[1]["fov_deg"] == [50.0, 40.0] and cams[8]["fov_deg"] == [95.0, 72.0]


def test_bad_site_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "site.toml"
    bad.write_text("[site]\nname = 'x'\n")
    out = run("--site", str(bad), "site")
    assert out.returncode == 1
    assert "missing required field 'latitude_deg'" in out.stderr
    assert "Traceback" not in out.stderr


def test_sql_formats_and_errors(tmp_path):
    wh = Warehouse(tmp_path / "wh")
    df = pd.DataFrame({"season": ["winter"], "segments_total": [2], "segments_ok": [2],
                       "segments_bad": [0], "recorded_s": [600.0],
                       "recorded_in_schedule_s": [600.0], "expected_s": [57600.0],
                       "efficiency": [600 / 57600], "status": ["recorded"], "reason": [""],
                       "source": ["x"]})
    wh.write_partition("recording_efficiency", df, {"camera": 1, "day": "2024-01-10"},
                       Lineage("r", "1"))
    q = "select camera, day, segments_ok from recording_efficiency"
    table = run("sql", q, "--warehouse", str(tmp_path / "wh"))
    assert table.returncode == 0, table.stderr
    assert "| camera | day        | segments_ok |" in table.stdout and "(1 row)" in table.stdout
    as_json = run("sql", q, "--warehouse", str(tmp_path / "wh"), "--format", "json")
    assert json.loads(as_json.stdout) == [{"camera": 1, "day": "2024-01-10", "segments_ok": 2}]
    as_csv = run("sql", q, "--warehouse", str(tmp_path / "wh"), "--format", "csv")
    assert as_csv.stdout.splitlines() == ["camera,day,segments_ok", "1,2024-01-10,2"]

    bad = run("sql", "select nope from recording_efficiency", "--warehouse",
              str(tmp_path / "wh"))
    assert bad.returncode == 1 and "nope" in bad.stderr and "Traceback" not in bad.stderr
    missing = run("sql", "select 1", "--warehouse", str(tmp_path / "none"))
    assert missing.returncode == 1 and "no warehouse" in missing.stderr
    assert not (tmp_path / "none").exists()


def test_track_and_eval_tracking_round_trip(tmp_path):
    # Two objects crossing the image; detections = ground truth with a missed frame.
    gt_rows, det_rows = [], []
    for f in range(1, 41):
        for oid, (x0, vx) in {1: (20.0, 4.0), 2: (400.0, -3.0)}.items():
            x = x0 + vx * f
            gt_rows.append(f"{f},{oid},{x:.3f},100.000,8.000,6.000,1,1,1.0")
            if not (oid == 1 and f == 20):
                det_rows.append(f"{f},-1,{x:.3f},100.000,8.000,6.000,0.900,-1,-1,-1")
    (tmp_path / "gt.txt").write_text("\n".join(gt_rows) + "\n")
    (tmp_path / "det.txt").write_text("\n".join(det_rows) + "\n")
    out = run("track", str(tmp_path / "det.txt"), "--out", str(tmp_path / "trk.txt"))
    assert out.returncode == 0, out.stderr
    assert "2 tracks" in out.stdout
    ev = run("eval", "tracking", str(tmp_path / "gt.txt"), str(tmp_path / "trk.txt"), "--json")
    assert ev.returncode == 0, ev.stderr
    m = json.loads(ev.stdout)
    assert m["gt"] == 80 and m["fp"] == 0 and m["ids"] == 0 and m["gt_trajectories"] == 2
    # The miss at frame 20 resets object 1's hit streak: frames 20-22 are not output.
    assert m["fn"] == 3 and m["fm"] == 1
    assert m["mota"] == 1 - 3 / 80
