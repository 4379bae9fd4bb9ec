"""Benchmark dataset (a): the paper's hand-labeled set sampled midnight, noon and 6 PM videos."""

from zoneinfo import ZoneInfo

from dalek_assets.ingest.schedule import is_recording_expected
from dalek_assets.site import load_site
from dalek_assets.synthetic.archive import plan_archive


def test_labeled_preset_plans_the_midnight_noon_and_6pm_videos_of_every_camera():
    site = load_site()
    manifest = plan_archive("labeled", seed=3)
    tz = ZoneInfo("America/New_York")
    starts = {(r.camera, r.start_utc.astimezone(tz).strftime("%H:%M")) for r in manifest.records}
    assert {s for _, s in starts} == {"00:00", "12:00", "18:00"}
    assert {c for c, _ in starts} == set(range(1, 9))
    assert all(r.fault is None and r.frames == 3000 for r in manifest.records)
    # A camera whose sunshade schedule stops it at noon or 6 PM has no video then.
    for r in manifest.records:
        assert is_recording_expected(site, r.camera, r.start_utc)
    assert (1, "18:00") not in starts and (2, "18:00") in starts
