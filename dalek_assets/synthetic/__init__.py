"""Synthetic data for the Dalek pipeline: a noise-sky simulator of the raw video archive.

:func:`simulate_archive` writes an archive laid out like the real one (paper, section "The Dalek
Infrared Camera Array") with the real archive's faults, and a ``manifest.json`` of what it wrote
so that the ingest can be checked against the truth.
"""

from dalek_assets.synthetic.archive import (
    FAULTS,
    MANIFEST_FILE,
    CameraSky,
    Gap,
    Manifest,
    SegmentRecord,
    load_manifest,
    plan_archive,
    simulate_archive,
)
from dalek_assets.synthetic.presets import PRESETS, FaultRates, FFCParams, Preset, SkyParams
from dalek_assets.synthetic.writer import SegmentWriter

__all__ = [
    "FAULTS",
    "MANIFEST_FILE",
    "PRESETS",
    "CameraSky",
    "FFCParams",
    "FaultRates",
    "Gap",
    "Manifest",
    "Preset",
    "SegmentRecord",
    "SegmentWriter",
    "SkyParams",
    "load_manifest",
    "plan_archive",
    "simulate_archive",
]
