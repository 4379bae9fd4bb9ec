"""The out-of-distribution labeled set (preset ``labeled-shifted``): every knob it turns is
really turned in the files it writes, and nothing changes for the default presets."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np

from dalek_assets.reconstruction.ffc import detect_ffc
from dalek_assets.synthetic.archive import shift_weather, simulate_archive
from dalek_assets.synthetic.labeling import decoded_noise
from dalek_assets.synthetic.presets import PRESETS, FFCParams, WeatherShift, preset_from_dict
from dalek_assets.synthetic.shifted import simulate_shifted
from dalek_assets.synthetic.weather import simulate_weather


def _decode(path):
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode()
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return fourcc, np.stack(frames)


def test_shifted_set_differs_where_it_says(tmp_path):
    kw = dict(cameras=[5], days=1, segment_seconds=12, hours=(18,))
    ffc = FFCParams(interval_s=4.0, colour_bgr=(0, 255, 0))
    shifted = simulate_shifted(tmp_path / "s", seed=4, ffc=ffc, **kw)
    base = simulate_archive(tmp_path / "b", "labeled", seed=4, pipeline_inputs=False, **kw)
    (rs,), (rb,) = [[r for r in m.records if r.has_file] for m in (shifted, base)]
    fs, bgr_s = _decode(tmp_path / "s" / rs.path)
    fb, bgr_b = _decode(tmp_path / "b" / rb.path)
    assert fs == "MJPG" and fb in ("FMP4", "mp4v")  # Motion JPEG vs MPEG-4 part 2
    grey_s = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in bgr_s]
    grey_b = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in bgr_b]
    assert decoded_noise(grey_s[:16]) > 2 * decoded_noise(grey_b[:16])  # noisier sensor
    # Another treeline: its own masks, different from the packaged ones.
    own = cv2.imread(str(tmp_path / "s" / "site" / "masks" / "cam5.png"), 0)
    packaged = cv2.imread(
        str(tmp_path / "s" / "site" / "masks" / "cam5.png").replace(
            str(tmp_path / "s" / "site"), "dalek_assets/resources"
        ),
        0,
    )
    assert own.shape == (512, 640) and (own != packaged).mean() > 0.01
    # The FFC square is green in a colour video, and found by colour.
    truth = np.zeros(len(bgr_s), bool)
    for first, n in rs.ffc:
        truth[first : first + n] = True
    flags, _ = detect_ffc(bgr_s)
    assert flags.tolist() == truth.tolist()
    assert truth.any()
    if truth.any():
        sq = bgr_s[truth][0, 15:45, 595:625].astype(int)
        assert (sq[..., 1] - np.maximum(sq[..., 0], sq[..., 2])).min() > 100
    # The preset (codec, weather shift, colour FFC) survives the manifest round trip.
    m = json.loads((tmp_path / "s" / "manifest.json").read_text())
    expected = dataclasses.replace(
        PRESETS["labeled-shifted"], cameras=(5,), n_days=1, segment_seconds=12, hours=(18,), ffc=ffc
    )
    assert preset_from_dict(m["params"]) == expected


def test_weather_shift_is_harsher_and_the_default_is_untouched():
    from dalek_assets.site import load_site

    site = load_site()
    days = PRESETS["labeled"].days[:1]
    w = simulate_weather(site, days, 4)
    assert shift_weather(w, WeatherShift()) is w
    h = shift_weather(w, PRESETS["labeled-shifted"].weather)
    assert (h["relative_humidity_2m"] >= w["relative_humidity_2m"]).all()
    assert (h["visibility"] <= w["visibility"]).all() and h["visibility"].mean() < w[
        "visibility"
    ].mean()
    assert (h["cloud_cover"] >= w["cloud_cover"]).all()
    assert h["precipitation"].sum() >= w["precipitation"].sum()
