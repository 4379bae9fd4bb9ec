"""The review queue (paper, "Manual Examination of High-Sinuosity Trajectories") on a real,
tiny simulated archive materialized by the pipeline (video, detector, SORT, ADS-B matches):
export / import round trip, refusal of bad files, history, ADS-B pre-fill, idempotent
re-import, and the two daily summary images."""

import argparse
import csv
import shutil
from datetime import date

import cv2
import dagster as dg
import numpy as np
import pandas as pd
import pytest
from filelock import FileLock

from dalek_assets.census import review_cli
from dalek_assets.census.review import (
    CATEGORIES,
    ReviewFileError,
    export_review,
    import_review,
    labels_in_force,
    review_history,
)
from dalek_assets.census.review_images import (
    HEADER_H,
    MARGIN,
    SCALE,
    image_names,
    render_camera_day,
)
from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.demo import QUIET
from dalek_assets.synthetic.archive import simulate_archive
from dalek_assets.synthetic.presets import FaultRates
from dalek_assets.warehouse.store import Lineage, Warehouse

DAY = date(2024, 1, 15)
NO_FAULTS = FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0)


def _materialize(root):
    """Archive -> warehouse: the day's ADS-B and weather, then the camera-day's video,
    detections, tracks, trajectories and ADS-B matches (the assets the review reads)."""
    from dalek_assets.defs.adsb_assets import (
        adsb_matches,
        adsb_projections,
        adsb_states,
        weather_hourly,
    )
    from dalek_assets.defs.detection_assets import detections
    from dalek_assets.defs.ingest_assets import video_segments
    from dalek_assets.defs.tracking_assets import tracks, trajectories

    manifest = simulate_archive(root / "archive", "demo", seed=7, cameras=[1], days=1,
                                hours=(12,), segments_per_hour=2, segment_seconds=20,
                                faults=NO_FAULTS)
    assert tuple(manifest.days) == (DAY,)
    resources = {**default_resources(), "archive": ArchiveResource(root=str(root / "archive")),
                 "warehouse": WarehouseResource(root=str(root / "wh"))}
    with dg.instance_for_test() as instance:
        for assets, key in (([adsb_states, weather_hourly], DAY.isoformat()),
                            ([video_segments, detections, tracks, trajectories,
                              adsb_projections, adsb_matches], f"1|{DAY}")):
            assert dg.materialize(assets, partition_key=key, instance=instance,
                                  resources=resources, run_config=QUIET).success


@pytest.fixture(scope="module")
def built(tmp_path_factory, worker_id):
    """The warehouse, built once per test session (xdist workers share it under a file lock),
    plus flagged_trajectories written here: every trajectory of 4 points or more."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if worker_id != "master" else base) / "review-warehouse"
    with FileLock(str(root) + ".lock"):
        if not (root / "done").exists():
            shutil.rmtree(root, ignore_errors=True)
            _materialize(root)
            wh = Warehouse(root / "wh")
            traj = wh.read_partition("trajectories", {"camera": 1, "day": DAY})
            traj = traj[traj["points"] >= 4]
            value = (traj["path_length_px"] / traj["start_end_px"]).fillna(1.0)
            flagged = pd.DataFrame({
                "camera": 1, "day": DAY, "trajectory_id": traj["track_id"],
                "metric": "sinuosity", "value": value, "threshold": 1.0,
                "band": np.where(value > 3.0, ">3.0", "(1.2, 3.0]")})
            wh.write_partition("flagged_trajectories", flagged, {}, Lineage("test", "test"))
            (root / "done").touch()
    wh = Warehouse(root / "wh")
    flagged = wh.read_partition("flagged_trajectories", {})
    m = wh.read_partition("adsb_matches", {"camera": 1, "day": DAY})
    m = m[m["matched"].fillna(False).astype(bool)]
    matched = {int(t): c for t, c in zip(m["track_id"], m["callsign"], strict=True)
               if t in set(flagged["trajectory_id"])}
    assert len(flagged) >= 4 and matched, "the archive needs flagged and ADS-B-matched tracks"
    return root / "wh", flagged, matched


@pytest.fixture(autouse=True)
def dagster_home(tmp_path, monkeypatch):
    """`dalek review import` records a materialization: in a private instance here."""
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "dagster_home"))
    (tmp_path / "dagster_home").mkdir()
    return tmp_path / "dagster_home"


@pytest.fixture
def wh(built, tmp_path):
    """A private copy of the warehouse, so each test starts with no labels."""
    shutil.copytree(built[0], tmp_path / "wh")
    return Warehouse(tmp_path / "wh")


def _cli(argv):
    parser = argparse.ArgumentParser()
    review_cli.add_arguments(parser)
    args = parser.parse_args(argv)
    return args.func(args)


def _read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _write(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _snapshot(wh):
    return {p.relative_to(wh.root): p.read_bytes() for p in (wh.root / "review").rglob("*")
            if p.is_file()} if (wh.root / "review").exists() else {}


def _fill(rows, matched):
    """A person's review: the ADS-B airplanes kept, the others labelled in turn."""
    others = iter(["birds", "clouds", "ambiguous", "leaf", "flocks", "moon", "rotorcraft"] * 9)
    for r in rows:
        if int(r["trajectory_id"]) not in matched:
            r["category"] = next(others)
    return rows


def test_export_prefills_airplanes_from_adsb(built, wh, tmp_path, capsys):
    _, flagged, matched = built
    assert _cli(["export", str(tmp_path / "out"), "--warehouse", str(wh.root)]) == 0
    out = capsys.readouterr().out
    assert f"{len(flagged)} flagged trajectories" in out and "summary.png" in out
    rows = _read(tmp_path / "out" / "review.csv")
    assert sorted(int(r["trajectory_id"]) for r in rows) == sorted(flagged["trajectory_id"])
    auto = {int(r["trajectory_id"]): r for r in rows if r["automatic"] == "true"}
    assert set(auto) == set(matched)
    assert all(r["category"] == "airplane" and r["callsign"] == matched[t]
               for t, r in auto.items())
    assert all(r["category"] == "" for r in rows if int(r["trajectory_id"]) not in matched)
    assert all(int(r["short_id"]) == int(r["trajectory_id"]) % 10**7 for r in rows)
    for name in image_names(1, DAY):
        img = cv2.imread(str(tmp_path / "out" / name))
        assert img is not None and img.shape[0] > 1000 and img.std() > 10
    assert _cli(["export", str(tmp_path / "one"), "--camera", "1", "--day", DAY.isoformat(),
                 "--no-images", "--warehouse", str(wh.root)]) == 0
    assert len(_read(tmp_path / "one" / "review.csv")) == len(rows)
    assert [p.name for p in (tmp_path / "one").iterdir()] == ["review.csv"]
    # --camera/--day that select nothing write nothing
    assert _cli(["export", str(tmp_path / "none"), "--camera", "2", "--warehouse",
                 str(wh.root)]) == 0
    assert not (tmp_path / "none").exists()


def test_round_trip_and_history(built, wh, tmp_path, capsys):
    _, flagged, matched = built
    export_review(wh, tmp_path / "a", images=False)
    rows = _fill(_read(tmp_path / "a" / "review.csv"), matched)
    _write(tmp_path / "a" / "review.csv", rows)
    assert _cli(["import", str(tmp_path / "a" / "review.csv"), "--reviewer", "ada",
                 "--warehouse", str(wh.root)]) == 0
    assert f"{len(rows)} labels stored" in capsys.readouterr().out
    with dg.DagsterInstance.get() as instance:  # the private $DAGSTER_HOME of this test
        event = instance.get_latest_materialization_event(dg.AssetKey("review"))
    assert event.asset_materialization.metadata["stored"].value == len(rows)
    force = labels_in_force(wh).set_index("trajectory_id")
    assert len(force) == len(flagged)
    for r in rows:
        lab = force.loc[int(r["trajectory_id"])]
        assert lab["category"] == r["category"]
        assert bool(lab["automatic"]) == (int(r["trajectory_id"]) in matched)
        assert lab["reviewer"] == ("ads-b" if lab["automatic"] else "ada")
    # the export shows the labels in force; a person turns one ADS-B airplane into birds
    export_review(wh, tmp_path / "b", images=False)
    again = _read(tmp_path / "b" / "review.csv")
    assert [r["category"] for r in again] == [r["category"] for r in rows]
    plane = next(int(r["trajectory_id"]) for r in again if r["automatic"] == "true")
    for r in again:
        if int(r["trajectory_id"]) == plane:
            r.update(category="birds", reviewer="bob", note="a hawk, not the aircraft")
    _write(tmp_path / "b" / "review.csv", again)
    res = import_review(wh, tmp_path / "b" / "review.csv")
    assert (res.stored, res.unchanged) == (1, len(again) - 1)
    hist = review_history(wh, plane)
    assert list(hist["category"]) == ["airplane", "birds"]
    assert list(hist["automatic"]) == [True, False]  # the person's label is not automatic
    assert list(hist["reviewer"]) == ["ads-b", "bob"]
    assert labels_in_force(wh).set_index("trajectory_id").loc[plane, "category"] == "birds"
    assert len(labels_in_force(wh)) == len(flagged)


def test_reimport_is_idempotent_and_empty_categories_skipped(built, wh, tmp_path, capsys):
    _, flagged, matched = built
    export_review(wh, tmp_path, images=False)
    rows = _read(tmp_path / "review.csv")
    rows[0]["category"] = rows[0]["category"] or "clouds"
    _write(tmp_path / "review.csv", rows)
    first = import_review(wh, tmp_path / "review.csv", reviewer="ada")
    blank = sum(1 for r in rows if not r["category"])
    assert first.not_reviewed == blank and first.stored == len(rows) - blank
    assert _cli(["import", str(tmp_path / "review.csv"), "--reviewer", "ada",
                 "--warehouse", str(wh.root)]) == 0
    assert "already imported as batch " + first.batch in capsys.readouterr().out
    assert [p["batch"] for p in wh.partitions("review")] == [first.batch]
    _, n = wh.query("select count(*) from review")
    assert n[0][0] == first.stored


def test_bad_file_is_refused_with_its_lines_and_nothing_stored(built, wh, tmp_path, capsys):
    _, flagged, matched = built
    export_review(wh, tmp_path, images=False)
    good = _fill(_read(tmp_path / "review.csv"), matched)
    _write(tmp_path / "good.csv", good)
    import_review(wh, tmp_path / "good.csv", reviewer="ada")
    before, force = _snapshot(wh), labels_in_force(wh)
    bad = [dict(r) for r in good]
    base = int(bad[0]["trajectory_id"]) // 10**7 * 10**7
    bad[0].update(trajectory_id=str(base + 999_999), short_id="999999")  # line 2: unknown id
    bad[1]["category"] = "ufo"  # line 3
    bad.append(dict(bad[2], category="clouds"))  # duplicate of line 4
    bad[3]["day"] = "2024-13-01"  # line 5: malformed date
    _write(tmp_path / "bad.csv", bad)
    assert _cli(["import", str(tmp_path / "bad.csv"), "--reviewer", "ada",
                 "--warehouse", str(wh.root)]) == 2
    out = capsys.readouterr().out
    assert "refused, nothing stored" in out
    assert f"line 2: unknown trajectory id {base + 999_999}" in out
    assert "line 3: unknown category 'ufo'" in out
    assert f"lines 4, {len(bad) + 1}: trajectory {bad[2]['trajectory_id']} appears 2" in out
    assert "line 5: day '2024-13-01' is not a date" in out
    assert _snapshot(wh) == before
    pd.testing.assert_frame_equal(labels_in_force(wh), force)
    # a wrong header is refused on line 1; a category-less unreviewed row needs no reviewer
    (tmp_path / "cols.csv").write_text("trajectory_id,camera,day,categroy\n")
    with pytest.raises(ReviewFileError, match="line 1: missing column.*category.*unknown "
                                              "column.*categroy"):
        import_review(wh, tmp_path / "cols.csv")
    # a stale file (exported before "good" was imported) may not undo the newer label
    stale = [dict(good[0], category="leaf", reviewer="bo", automatic="",
                  in_force_batch="")]
    _write(tmp_path / "stale.csv", stale)
    with pytest.raises(ReviewFileError, match="line 2: trajectory .* was labelled .* after "
                                              "this file was exported"):
        import_review(wh, tmp_path / "stale.csv")
    assert _snapshot(wh) == before
    export_review(wh, tmp_path / "fresh", images=False)
    fresh = {r["trajectory_id"]: r for r in _read(tmp_path / "fresh" / "review.csv")}
    one = [dict(fresh[good[0]["trajectory_id"]], category="Moon", reviewer="", automatic="")]
    _write(tmp_path / "noreviewer.csv", one)
    with pytest.raises(ReviewFileError, match="line 2: no reviewer"):
        import_review(wh, tmp_path / "noreviewer.csv")
    assert _snapshot(wh) == before
    res = import_review(wh, tmp_path / "noreviewer.csv", reviewer="cy")  # "Moon" -> moon
    assert res.categories == {"moon": 1} and "moon" in CATEGORIES
    # a changed label still naming the previous reviewer is credited to --reviewer
    export_review(wh, tmp_path / "fresh2", images=False)
    again = {r["trajectory_id"]: r for r in _read(tmp_path / "fresh2" / "review.csv")}
    row = again[good[0]["trajectory_id"]]
    assert row["reviewer"] == "cy" and row["category"] == "moon"
    _write(tmp_path / "by_dee.csv", [dict(row, category="clouds")])
    import_review(wh, tmp_path / "by_dee.csv", reviewer="dee")
    latest = labels_in_force(wh).set_index("trajectory_id").loc[int(row["trajectory_id"])]
    assert (latest["category"], latest["reviewer"]) == ("clouds", "dee")


def _frames(path, indices):
    """The frames ``indices`` of a video, read here with OpenCV directly."""
    cap, out, i = cv2.VideoCapture(str(path)), {}, 0
    while len(out) < len(indices):
        ok, frame = cap.read()
        assert ok
        if i in indices:
            out[i] = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        i += 1
    cap.release()
    return out


def test_summary_background_and_insets(built, wh, tmp_path):
    _, flagged, _ = built
    # Every frame of this tiny archive has a detection: no empty frame, the header says so.
    none = render_camera_day(wh, 1, DAY, flagged["trajectory_id"], tmp_path / "a")
    assert none.background is None and none.background_frames == []
    # Take the detections off frames 40-179 of the second segment: those become empty.
    segs = wh.read_partition("video_segments", {"camera": 1, "day": DAY}).sort_values("start_utc")
    seg = segs.iloc[1]
    det = wh.read_partition("detections", {"camera": 1, "day": DAY})
    off = (det["segment"] == seg["file_name"]) & det["frame_index"].between(40, 179)
    keep = det.loc[~off].drop(columns=["camera", "day", "dagster_run_id", "code_version",
                                       "materialized_at"])
    wh.write_partition("detections", keep, {"camera": 1, "day": DAY}, Lineage("t", "t"))
    ffc = set(wh.read_partition("detection_segments", {"camera": 1, "day": DAY}).set_index(
        "segment").loc[seg["file_name"], "ffc_frame_indices"])
    longest = wh.read_partition("trajectories", {"camera": 1, "day": DAY}).sort_values(
        "start_end_px")["track_id"].iloc[-1]
    s = render_camera_day(wh, 1, DAY, [longest], tmp_path / "b")
    used = [i for name, i in s.background_frames]
    empty = [i for i in range(40, 180) if i not in ffc]
    assert {name for name, _ in s.background_frames} == {seg["file_name"]}
    assert len(used) == 100 and set(used) <= set(empty) and used[0] == empty[0] \
        and used[-1] == empty[-1]  # spread over all the empty frames
    frames = _frames(seg["path"], set(used))
    np.testing.assert_allclose(s.background, np.mean([frames[i] for i in used], axis=0))
    # The insets: the start/middle/end detections, cut from their own frames, drawn where
    # they were taken, inside a green ring.
    img = cv2.imread(str(s.summary_png))
    tracks = wh.read_partition("tracks", {"camera": 1, "day": DAY})
    pts = tracks[tracks["track_id"] == longest].sort_values("frame")
    assert [c.which for c in s.crops] == ["start", "middle", "end"]
    for crop, row in zip(s.crops, [pts.iloc[0], pts.iloc[len(pts) // 2], pts.iloc[-1]],
                         strict=True):
        assert (crop.segment, crop.frame_index) == (row["segment"], row["frame_index"])
        path = segs.set_index("file_name").loc[crop.segment, "path"]
        frame = _frames(path, {crop.frame_index})[crop.frame_index]
        np.testing.assert_array_equal(crop.pixels, cv2.getRectSubPix(
            frame, (2 * crop.half + 1,) * 2, (crop.cx, crop.cy)))
        x = int(round(crop.cx * SCALE)) + MARGIN
        y = int(round(crop.cy * SCALE)) + HEADER_H + MARGIN
        assert img[y - 2:y + 3, x - 2:x + 3].max() > 200  # the object, stretched, at its place
        ring = img[y - 60:y + 61, x - 60:x + 61].reshape(-1, 3)
        assert ((ring == (0, 255, 0)).all(axis=1)).sum() > 100


def test_a_changed_adsb_prefill_is_not_credited_to_adsb(built, wh, tmp_path):
    """A person who turns a pre-filled airplane into birds and leaves the pre-filled reviewer
    column ("ads-b") is the reviewer: --reviewer is used, and without it the line is refused."""
    _, _, matched = built
    export_review(wh, tmp_path, images=False)
    rows = _read(tmp_path / "review.csv")
    k = next(i for i, r in enumerate(rows) if r["automatic"] == "true")
    assert rows[k]["reviewer"] == "ads-b"
    rows[k]["category"] = "birds"  # automatic and reviewer columns left as exported
    _write(tmp_path / "review.csv", rows)
    with pytest.raises(ReviewFileError, match=f"line {k + 2}: no reviewer"):
        import_review(wh, tmp_path / "review.csv")
    import_review(wh, tmp_path / "review.csv", reviewer="bob")
    lab = labels_in_force(wh).set_index("trajectory_id").loc[int(rows[k]["trajectory_id"])]
    assert (lab["category"], bool(lab["automatic"]), lab["reviewer"]) == ("birds", False, "bob")
