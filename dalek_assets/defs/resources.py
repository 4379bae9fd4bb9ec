"""Resources: which site file, which raw archive, which warehouse, which detector and which SORT
parameters a run uses.

A deployment configures them without code through environment variables, read by Dagster as
``dg.EnvVar`` when a run starts (and shown as such under *Deployment > Resources* in the UI):
``DALEK_SITE``, ``DALEK_ARCHIVE``, ``DALEK_WAREHOUSE`` and ``DALEK_DETECTOR_MODEL``. The code
location only asks whether a variable is set, to choose between the variable and the project's
default (``data/archive``, ``data/warehouse`` in the repository, the packaged site file and
model); the value itself is never captured when the code is imported.
"""

from __future__ import annotations

import os
from pathlib import Path

import dagster as dg

from dalek_assets.ingest.archive_store import ArchiveRoot, is_remote
from dalek_assets.paths import (
    ARCHIVE_ENV_VAR,
    WAREHOUSE_ENV_VAR,
    default_archive,
    default_warehouse,
)
from dalek_assets.reconstruction.detect_segment import default_model_path
from dalek_assets.reconstruction.detector import OnnxDetector, execution_providers
from dalek_assets.reconstruction.sort import SortParams
from dalek_assets.site import SITE_ENV_VAR, SiteConfig, load_site
from dalek_assets.warehouse.store import Warehouse

DETECTOR_ENV_VAR = "DALEK_DETECTOR_MODEL"
PROVIDERS_ENV_VAR = "DALEK_DETECTOR_PROVIDERS"
OPEN_METEO_KEY_ENV_VAR = "OPEN_METEO_API_KEY"


class SiteResource(dg.ConfigurableResource):
    """The site configuration file; empty ``path`` means the packaged default."""

    path: str = ""

    def load(self) -> SiteConfig:
        return load_site(self.path or None)


class ArchiveResource(dg.ConfigurableResource):
    """Root of the raw video archive (``cam<N>/<YYYY-MM-DD>/*.mp4``): a folder, or object
    storage ``s3://bucket/prefix`` (:mod:`dalek_assets.ingest.archive_store`; endpoint and
    credentials from the standard AWS variables)."""

    root: str

    @property
    def path(self) -> Path:
        """The root as a local folder (the OpenSky and weather files' default parent)."""
        return Path(self.root)

    @property
    def location(self) -> str | Path:
        """What the segment readers take: the folder, or the normalised ``s3://`` URI."""
        return ArchiveRoot(self.root).root


class WarehouseResource(dg.ConfigurableResource):
    """Root folder of the Parquet warehouse and its DuckDB catalogue."""

    root: str

    def get(self) -> Warehouse:
        return Warehouse(self.root)


class DetectorResource(dg.ConfigurableResource):
    """The detector: any YOLO-layout ONNX file (empty = the packaged model).

    ``providers``: onnxruntime execution providers, comma-separated, best first (empty = the
    CPU); ``CUDAExecutionProvider,CPUExecutionProvider`` for a GPU worker (onnxruntime-gpu).
    Not part of the code version: the algorithm is the same, and any numerical difference shows
    in the data versions.
    """

    model_path: str = ""
    conf_threshold: float | None = None  # None: the model's own (metadata), else YOLOv5's 0.25
    iou_threshold: float = 0.45
    batch_size: int = 4
    providers: str = ""

    def path(self) -> Path:
        return Path(self.model_path) if self.model_path else default_model_path()

    def load(self) -> OnnxDetector:
        path = self.path()
        if not path.is_file():
            raise dg.Failure(f"no detector model at {path}: run `dalek train-detector` or set "
                             f"{DETECTOR_ENV_VAR} / the detector resource's model_path to a "
                             "YOLO ONNX export")
        try:
            providers = execution_providers(self.providers.split(","))
        except ValueError as exc:  # say which setting asked for it
            raise dg.Failure(f"detector providers {self.providers!r} "
                             f"({PROVIDERS_ENV_VAR}): {exc}") from exc
        try:
            return OnnxDetector(path, conf_threshold=self.conf_threshold,
                                iou_threshold=self.iou_threshold, batch_size=self.batch_size,
                                providers=providers)
        except ValueError as exc:
            if "could not start" not in str(exc):
                raise
            raise dg.Failure(f"detector providers {self.providers!r} "
                             f"({PROVIDERS_ENV_VAR}): {exc}") from exc


class TrackerResource(dg.ConfigurableResource):
    """SORT parameters; defaults are the paper's (max_age 100, min_hits 3, IoU 0.3, scale 4)."""

    max_age: int = 100
    min_hits: int = 3
    iou_threshold: float = 0.3
    scale_factor: float = 4.0

    def params(self) -> SortParams:
        return SortParams(self.max_age, self.min_hits, self.iou_threshold, self.scale_factor)


class AdsbResource(dg.ConfigurableResource):
    """Where the day's ADS-B state vectors come from, and how they are cleaned and matched.

    ``folder``: OpenSky historical hourly files (CSV, CSV.gz, Parquet); empty = the archive's
    ``opensky/`` (where the live recorder appends). ``aircraft_database``: OpenSky's
    ``aircraftDatabase.csv``; empty = ``aircraft_database.csv`` in that folder when present.
    The thresholds are the paper's (criterion 1: a 10 km square; criterion 5: 5 s, 30 px).
    """

    folder: str = ""
    aircraft_database: str = ""
    half_side_m: float = 5000.0
    max_staleness_s: float = 15.0
    match_dt_s: float = 5.0
    match_dist_px: float = 30.0

    def states_folder(self, archive_root: Path) -> Path:
        return Path(self.folder) if self.folder else _local_under(archive_root, "opensky")

    def database_path(self, archive_root: Path) -> Path | None:
        if self.aircraft_database:
            return Path(self.aircraft_database)
        default = self.states_folder(archive_root) / "aircraft_database.csv"
        return default if default.is_file() else None


class RefitResource(dg.ConfigurableResource):
    """The weekly extrinsic refit's thresholds (paper, "Monitoring Camera Orientation Changes"):
    ADS-B positions within +-``dt_s`` of a frame, box centre within ``dist_px`` of the aircraft's
    pixel track, aircraft within ``max_range_m`` (slant) of the site, at least ``min_aircraft``
    aircraft before an orientation is computed; the alarm when a camera-frame angle moved more
    than ``alarm_threshold_deg`` from the calibration in force. ``geo_only``: barometric
    altitudes take no part (see the README's measured reason)."""

    dt_s: float = 5.0
    dist_px: float = 20.0
    max_range_m: float = 2000.0
    min_aircraft: int = 20
    geo_only: bool = True
    alarm_threshold_deg: float = 1.0

    def config(self):
        from dalek_assets.calibration.refit import RefitConfig

        return RefitConfig(dt_s=self.dt_s, dist_px=self.dist_px, max_range_m=self.max_range_m,
                           min_aircraft=self.min_aircraft, geo_only=self.geo_only)


class CensusResource(dg.ConfigurableResource):
    """The census and its outlier selection (paper, "Toy Outlier Search"): trajectories with at
    least ``min_points`` (sky) points, spline-smoothed (``smoothing`` "spline", the box-centre
    noise ``sigma_px`` setting how much), the outlier ``metric`` by name (sinuosity, whose chord
    floor is ``chord_floor_px``), the density models' held-out split (``test_fraction``,
    ``seed``) and fixed bandwidth, and the threshold: the ``threshold_percentile`` of the metric,
    or ``threshold_value`` when set (> 0)."""

    min_points: int = 4
    metric: str = "sinuosity"
    chord_floor_px: float = 1.0
    smoothing: str = "spline"
    sigma_px: float = 1.0
    seed: int = 20240101
    test_fraction: float = 0.2
    fixed_bandwidth: float = 0.1
    threshold_percentile: float = 75.0
    threshold_value: float = 0.0

    def config(self):
        from dalek_assets.census.census import CensusConfig

        params = (("chord_floor_px", self.chord_floor_px),) if self.metric == "sinuosity" else ()
        return CensusConfig(min_points=self.min_points, metric=self.metric,
                            metric_params=params, smoothing=self.smoothing,
                            sigma_px=self.sigma_px)


class LimitResource(dg.ConfigurableResource):
    """The counting experiment's systematic inputs (paper, "Likelihood Analysis"): detection
    recall (the sinuosity uncertainty), the path-length uncertainty of a sawtooth, the
    uncertainty on the ambiguous fraction, and the pipeline efficiency; the confidence level and
    the likelihood (``model``: "gaussian" reproduces the paper, "poisson" is hepstats' counting
    example, see the README)."""

    recall: float = 0.63
    length_err: float = 0.50
    alpha_err: float = 0.10
    efficiency: float = 0.80
    efficiency_err: float = 0.20
    cl: float = 0.95
    model: str = "gaussian"


class WeatherResource(dg.ConfigurableResource):
    """Hourly weather: ``mode`` "auto" reads the archive's ``weather/<day>.json`` when it exists
    (the simulator writes them) and asks Open-Meteo otherwise; "files" or "open-meteo" force one.
    ``cache_path``: requests-cache's file (empty: none). ``api_key``: Open-Meteo's commercial
    key, set it with ``dg.EnvVar`` (never logged)."""

    mode: str = "auto"
    folder: str = ""
    cache_path: str = ""
    api_key: str = ""

    def weather_folder(self, archive_root: Path) -> Path:
        return Path(self.folder) if self.folder else _local_under(archive_root, "weather")


def _local_under(archive_root: Path, name: str) -> Path:
    """``archive_root/name``, which must be local: the OpenSky and weather readers do not read
    object storage, so an ``s3://`` archive needs their resource's ``folder`` set."""
    if is_remote(archive_root):
        raise ValueError(f"the archive {archive_root} is object storage, whose {name}/ files "
                         f"are not read from there: set the {name} resource's folder to a "
                         "local copy")
    return Path(archive_root) / name


def _env_or(name: str, default: str) -> str | dg.EnvVar:
    """``dg.EnvVar(name)`` where the variable is set (resolved by Dagster at run time)."""
    return dg.EnvVar(name) if os.environ.get(name) else default


def default_resources() -> dict[str, dg.ConfigurableResource]:
    return {
        "site": SiteResource(path=_env_or(SITE_ENV_VAR, "")),
        "archive": ArchiveResource(root=_env_or(ARCHIVE_ENV_VAR, str(default_archive()))),
        "warehouse": WarehouseResource(root=_env_or(WAREHOUSE_ENV_VAR,
                                                    str(default_warehouse()))),
        "detector": DetectorResource(model_path=_env_or(DETECTOR_ENV_VAR, ""),
                                     providers=_env_or(PROVIDERS_ENV_VAR, "")),
        "tracker": TrackerResource(),
        "adsb": AdsbResource(),
        "refit": RefitResource(),
        "census": CensusResource(),
        "limits": LimitResource(),
        "weather": WeatherResource(api_key=_env_or(OPEN_METEO_KEY_ENV_VAR, "")),
    }


def resolved(value) -> str:
    """The value a resource field will have at run time (an ``EnvVar`` read now)."""
    return value.get_value("") if isinstance(value, dg.EnvVar) else value
