"""The packaged site file describes the paper's Dalek; bad site files fail with clear errors."""

import tomllib

import pytest

from dalek_assets.site import DEFAULT_SITE_FILE, SiteConfigError, load_site, parse_site


def test_default_site_is_the_papers_dalek():
    site = load_site()
    assert site.timezone == "America/New_York"
    assert site.camera_ids == list(range(1, 9))
    for cam in site.cameras:
        assert (cam.width, cam.height) == (640, 512)
        assert cam.mask_path.is_file()
        if cam.id <= 7:
            assert cam.elevation_deg == 30.0
            assert cam.fov_deg == (50.0, 40.0)
            assert cam.azimuth_deg == pytest.approx((286 + 51.43 * (cam.id - 1)) % 360, abs=0.01)
        else:
            assert cam.elevation_deg == 90.0
            assert cam.fov_deg == (95.0, 72.0)
    assert site.archive.segment_seconds == 300 and site.archive.fps == 10.0


def _doc():
    return tomllib.loads(DEFAULT_SITE_FILE.read_text())


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["site"].pop("latitude_deg"), "site: missing required field 'latitude_deg'"),
        (lambda d: d["site"].update(latitude_deg=123.0), "site.latitude_deg"),
        (lambda d: d["site"].update(timezone="Mars/Olympus"), "unknown IANA timezone"),
        (lambda d: d["cameras"][2].update(K=[[1, 0], [0, 1]]), "cameras[id=3].K"),
        (lambda d: d["cameras"][0].update(mask="masks/nope.png"), "cameras[id=1].mask"),
        (lambda d: d["cameras"][1].update(id=1), "duplicate camera ids"),
        (lambda d: d["cameras"][4].update(distortion=[0.1, 0.2, 0.3]), "cameras[id=5].distortion"),
        (lambda d: d["cameras"][7].update(elevation_deg="up"), "cameras[id=8].elevation_deg"),
        (lambda d: d["archive"].update(pattern="{day}.mp4"), "archive.pattern"),
    ],
)
def test_bad_site_files_name_the_field(mutate, message):
    doc = _doc()
    mutate(doc)
    with pytest.raises(SiteConfigError) as err:
        parse_site(doc, DEFAULT_SITE_FILE)
    assert message in str(err.value)


def test_unreadable_site_file(tmp_path):
    bad = tmp_path / "site.toml"
    bad.write_text("[site\nname = 1")
    with pytest.raises(SiteConfigError, match="not valid TOML"):
        load_site(bad)
    with pytest.raises(SiteConfigError, match="does not exist"):
        load_site(tmp_path / "missing.toml")
