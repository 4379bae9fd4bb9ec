"""The out-of-distribution labeled set: the ``labeled-shifted`` preset on another treeline.

The packaged detector's training frames (:mod:`dalek_assets.training.data`) share the renderer,
the mp4v codec and the labeler with the ``labeled`` preset, so its score there is an
in-distribution figure; the paper's 0.737 / 0.627 is a synthetic-trained model on *real*
frames. This set moves everything the simulator can move without new physics: the codec
(Motion JPEG in the mp4 container; this opencv-python-headless has no H.264 encoder), sensor
noise, vignetting, sky level and gain, the weather mix, the FFC square drawn in colour (colour
video) and the treeline (another horizon-profile seed, with its own masks, as a deployment at
another site would draw them). See :data:`~dalek_assets.synthetic.presets.PRESETS`.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from dalek_assets.calibration.treeline import write_masks
from dalek_assets.site import DEFAULT_SITE_FILE, load_site
from dalek_assets.synthetic.archive import Manifest, simulate_archive

__all__ = ["SHIFTED_PRESET", "SHIFTED_TREELINE_SEED", "shifted_site", "simulate_shifted"]

SHIFTED_PRESET = "labeled-shifted"
SHIFTED_TREELINE_SEED = 7  # the packaged masks use DEFAULT_TREELINE_SEED (20240507)


def shifted_site(folder: str | os.PathLike, treeline_seed: int = SHIFTED_TREELINE_SEED) -> Path:
    """A copy of the default site file under ``folder`` with treeline masks rendered from
    ``treeline_seed``; returns the new site file (point ``DALEK_SITE`` at it to use its masks)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    site_file = folder / DEFAULT_SITE_FILE.name
    shutil.copyfile(DEFAULT_SITE_FILE, site_file)
    schedule = load_site(DEFAULT_SITE_FILE).sunshade_schedule_path
    shutil.copyfile(schedule, folder / schedule.name)
    write_masks(load_site(DEFAULT_SITE_FILE), folder / "masks", treeline_seed)
    return site_file


def simulate_shifted(out: str | os.PathLike, seed: int, *, days: int | None = None,
                     treeline_seed: int = SHIFTED_TREELINE_SEED, **kwargs) -> Manifest:
    """Render the ``labeled-shifted`` preset under ``out`` (its site, masks included, in
    ``out/site``); label it with :func:`~dalek_assets.synthetic.labeling.label_archive`."""
    out = Path(out)
    site = load_site(shifted_site(out / "site", treeline_seed))
    return simulate_archive(out, SHIFTED_PRESET, seed=seed, site=site, days=days,
                            pipeline_inputs=kwargs.pop("pipeline_inputs", False), **kwargs)
