"""Code versions that move when what decides an asset's output moves.

Dagster marks a partition stale ("code version changed") when the asset's ``code_version`` differs
from the one recorded with the partition's materialization. A hand-written ``"1"`` never moves,
so after the pixel-centre change and the new detector every old partition looked fresh. Here a
stage's version is *derived*, never typed:

* the source of the science modules the stage calls, and of every ``dalek_assets`` module they
  import (the transitive closure, found by reading their ``import`` statements), hashed as their
  abstract syntax tree with docstrings removed — so editing a comment, a docstring or the layout
  does not re-run a five-month backfill, while any change to code does;
* the warehouse schema module (a new column changes every partition file);
* the files the stage reads as configuration: the site TOML (camera models, masks, schedule),
  the packaged sunshade table and treeline masks, the detector model file (its sha256);
* the resource configuration that changes results (SORT parameters, the detector's thresholds).

Why derived rather than a per-module constant that a test forces one to bump: a forgotten bump is
exactly the failure this replaces, and a test that pins a hash has to be edited on every change
anyway, which teaches people to edit it without thinking. The cost of a derived version is that a
refactor that keeps results identical still marks partitions stale; that errs on the safe side,
and the partition's data version then shows whether the re-materialized content really changed.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path

PACKAGE = "dalek_assets"
#: Modules never followed: the orchestration layer itself and the simulator (ground truth only).
_NOT_FOLLOWED = (f"{PACKAGE}.defs", f"{PACKAGE}.synthetic", f"{PACKAGE}.cli", f"{PACKAGE}.demo",
                 f"{PACKAGE}.definitions", f"{PACKAGE}.training")
SCHEMA_MODULE = f"{PACKAGE}.warehouse.tables"
#: The archive-wide outputs of the acceptance_efficiency multi-asset (one code version).
ACCEPTANCE_TABLES = ("acceptance_efficiency", "acceptance_binned", "adsb_daily_counts",
                     "adsb_mosaic", "adsb_size_distribution")

#: The science modules each asset's function calls (the roots of its closure).
STAGE_MODULES: dict[str, tuple[str, ...]] = {
    "video_segments": ("dalek_assets.ingest.catalog",),
    "recording_efficiency": ("dalek_assets.ingest.efficiency",),
    "detections": ("dalek_assets.reconstruction.camera_day_detections",
                   "dalek_assets.reconstruction.detection_plots",
                   "dalek_assets.calibration.camera"),
    "tracks": ("dalek_assets.reconstruction.tracking", "dalek_assets.ingest.schedule"),
    "trajectories": ("dalek_assets.reconstruction.trajectories",
                     "dalek_assets.calibration.camera", "dalek_assets.calibration.registry"),
    "adsb_states": ("dalek_assets.adsb.states", "dalek_assets.adsb.sources",
                    "dalek_assets.adsb.statevectors", "dalek_assets.adsb.aircraft"),
    "weather_hourly": ("dalek_assets.weather.provider",),
    "adsb_projections": ("dalek_assets.adsb.projection", "dalek_assets.adsb.recording",
                         "dalek_assets.weather.hourly", "dalek_assets.ingest.schedule",
                         "dalek_assets.calibration.registry"),
    "adsb_matches": ("dalek_assets.adsb.matching", "dalek_assets.adsb.recording",
                     "dalek_assets.ingest.schedule", "dalek_assets.calibration.registry"),
    "extrinsic_refit": ("dalek_assets.calibration.refit", "dalek_assets.calibration.extrinsic",
                        "dalek_assets.calibration.plots", "dalek_assets.calibration.registry",
                        "dalek_assets.warehouse.calibration_validation"),
    "acceptance_efficiency": ("dalek_assets.adsb.acceptance", "dalek_assets.adsb.plots",
                              "dalek_assets.adsb.size_distribution"),
    "trajectory_census": ("dalek_assets.census.census", "dalek_assets.warehouse.census_validation"),
    "census_models": ("dalek_assets.census.counts", "dalek_assets.census.density",
                      "dalek_assets.census.density_plots", "dalek_assets.census.threshold",
                      "dalek_assets.warehouse.census_validation"),
    "outlier_limit": ("dalek_assets.census.counts", "dalek_assets.census.limits",
                      "dalek_assets.census.brazil", "dalek_assets.census.review",
                      "dalek_assets.warehouse.census_validation"),
}
#: The archive-wide outputs of the census_models multi-asset (one code version).
CENSUS_MODEL_TABLES = ("census_density", "census_bands", "flagged_trajectories")


def _module_file(name: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(name)
    except ImportError:  # ``from module import function``: not a submodule
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _imports(name: str, tree: ast.Module, is_package: bool) -> set[str]:
    """``dalek_assets`` modules imported by module ``name`` (absolute and relative imports)."""
    found: set[str] = set()
    package = name if is_package else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found.add(module)
            # ``from package import module`` names a submodule.
            found.update(f"{module}.{a.name}" for a in node.names)
    return {m for m in found if m == PACKAGE or m.startswith(PACKAGE + ".")}


def _strip_docstrings(tree: ast.Module) -> ast.Module:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(
                    getattr(body[0], "value", None), ast.Constant) and isinstance(
                    body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


#: Parsing the ~60 modules' ASTs is ~0.7 s of every process that loads the code location (the
#: code server and every run worker), so each module's result is kept on disk, keyed by a hash
#: of the module's name and exact source bytes, of this deriving module's own source and of the
#: Python version (``ast.dump`` differs between versions): content-addressed, so never stale.
_CACHE_FILE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") \
    / "dalek-assets" / "code-versions.json"
_SALT = hashlib.sha256(Path(__file__).read_bytes()
                       + repr(sys.version_info[:2]).encode()).hexdigest().encode()
_used: dict[str, list] = {}


@cache
def _disk_cache() -> dict[str, list]:
    try:
        loaded = json.loads(_CACHE_FILE.read_text())
    except (OSError, ValueError):
        return {}
    return loaded if isinstance(loaded, dict) else {}


def _save_disk_cache() -> None:
    """Write this process's entries (atomic replace; a cache that cannot be written is skipped)."""
    if _used == _disk_cache():
        return
    tmp = None
    try:
        _CACHE_FILE.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=_CACHE_FILE.parent, delete=False) as fh:
            tmp = Path(fh.name)
            json.dump(_used, fh)
        os.replace(tmp, _CACHE_FILE)
    except OSError:
        pass
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)  # gone after the replace; left over after a failure


@cache
def _parsed(name: str) -> tuple[str, frozenset[str]] | None:
    """(hash of the docstring-free AST, imported package modules) of one module."""
    path = _module_file(name)
    if path is None:
        return None
    source = path.read_bytes()
    key = hashlib.sha256(_SALT + f"\0{name}\0{path.name}\0".encode() + source).hexdigest()
    hit = _disk_cache().get(key)
    if hit is None:
        tree = ast.parse(source, filename=str(path))
        imports = _imports(name, tree, path.name == "__init__.py")
        hit = [hashlib.sha256(ast.dump(_strip_docstrings(tree)).encode()).hexdigest(),
               sorted(imports)]
    _used[key] = hit
    return hit[0], frozenset(hit[1])


def module_closure(roots: Iterable[str]) -> list[str]:
    """The root modules and every ``dalek_assets`` module they import, transitively."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen or name.startswith(_NOT_FOLLOWED):
            continue
        parsed = _parsed(name)
        if parsed is None:  # a package without code, or a name that is not a module
            continue
        seen.add(name)
        todo.extend(parsed[1])
    return sorted(seen)


def source_fingerprint(roots: Iterable[str]) -> dict[str, str]:
    """Module name -> hash of its code, over the closure of ``roots``."""
    return {m: _parsed(m)[0] for m in module_closure(roots)}


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stage_version(stage: str, config: Mapping[str, object] | None = None) -> str:
    """The code version of ``stage``: 12 hex digits over its code closure and ``config``.

    ``config``: whatever else decides the output (file hashes, resource parameters), JSON-able.
    """
    parts = {
        "code": source_fingerprint([*STAGE_MODULES[stage], SCHEMA_MODULE]),
        "config": dict(config or {}),
    }
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def site_fingerprint(site_path: str | Path | None) -> dict[str, str]:
    """Hashes of the site file and of the files it names (sunshade table, treeline masks)."""
    from dalek_assets.site import load_site

    cfg = load_site(site_path or None)
    files = {"site": cfg.source, "sunshade": cfg.sunshade_schedule_path,
             **{f"mask{c.id}": c.mask_path for c in cfg.cameras}}
    return {k: file_sha256(p) for k, p in sorted(files.items())}


def asset_code_versions(resources: Mapping[str, object]) -> dict[str, str]:
    """Asset name -> code version, for the resources a code location is defined with."""
    from dalek_assets.defs.resources import (
        AdsbResource,
        CensusResource,
        LimitResource,
        RefitResource,
        WeatherResource,
        resolved,
    )

    site, detector, tracker = resources["site"], resources["detector"], resources["tracker"]
    site_fp = site_fingerprint(resolved(site.path))
    model = Path(resolved(detector.model_path) or detector.path())
    detect_cfg = {
        "site": site_fp,
        "model_sha256": file_sha256(model) if model.is_file() else f"missing:{model}",
        "conf_threshold": detector.conf_threshold,
        "iou_threshold": detector.iou_threshold,
    }
    sort_cfg = {"site": site_fp, "sort": [tracker.max_age, tracker.min_hits,
                                          tracker.iou_threshold, tracker.scale_factor]}
    versions = {
        "video_segments": stage_version("video_segments", {"site": site_fp}),
        "recording_efficiency": stage_version("recording_efficiency", {"site": site_fp}),
        "detections": stage_version("detections", detect_cfg),
        "tracks": stage_version("tracks", sort_cfg),
        "trajectories": stage_version("trajectories", {"site": site_fp}),
    }
    versions["detection_segments"] = versions["detections"]
    adsb = resources.get("adsb") or AdsbResource()
    weather = resources.get("weather") or WeatherResource()
    states_cfg = {"site": site_fp, "half_side_m": adsb.half_side_m,
                  "max_staleness_s": adsb.max_staleness_s}
    versions["adsb_states"] = stage_version("adsb_states", states_cfg)
    versions["adsb_rejected"] = versions["adsb_states"]
    versions["weather_hourly"] = stage_version("weather_hourly", {"mode": weather.mode})
    versions["adsb_projections"] = stage_version("adsb_projections", {"site": site_fp})
    versions["adsb_matches"] = stage_version("adsb_matches", {
        "site": site_fp, "dt_s": adsb.match_dt_s, "dist_px": adsb.match_dist_px})
    refit = resources.get("refit") or RefitResource()
    versions["extrinsic_refit"] = stage_version("extrinsic_refit", {
        "site": site_fp, **refit.model_dump()})
    versions["extrinsic_refit_pairs"] = versions["extrinsic_refit"]
    for name in ACCEPTANCE_TABLES:
        versions[name] = stage_version("acceptance_efficiency", states_cfg)
    census = (resources.get("census") or CensusResource()).model_dump()
    # the per-trajectory census does not use the density models' or the threshold's settings
    per_trajectory = {k: census[k] for k in ("min_points", "metric", "chord_floor_px",
                                             "smoothing", "sigma_px")}
    versions["trajectory_census"] = stage_version("trajectory_census", per_trajectory)
    for name in CENSUS_MODEL_TABLES:
        versions[name] = stage_version("census_models", census)
    limits = (resources.get("limits") or LimitResource()).model_dump()
    versions["outlier_limit"] = stage_version("outlier_limit", {**census, **limits})
    _save_disk_cache()
    return versions
