"""ADS-B and weather assets (paper, "ADS-B-Derived Real-World Dataset" and "Performance
Evaluations Using ADS-B-Equipped Aircraft").

* ``adsb_states`` / ``adsb_rejected`` (day, site-wide): the day's state vectors in the 10 km
  square (criterion 1), cleaned; rows a source could not parse are kept in ``adsb_rejected``.
* ``weather_hourly`` (day): the site's hourly weather, from the archive's files or Open-Meteo.
* ``adsb_projections`` (camera x day): every record through the camera, criteria 2-4, weather.
* ``adsb_matches`` (camera x day): recorded aircraft-frames matched to detections (criterion 5).

A day is the site's local day, as for the camera-days, so a camera-day reads the day partition
of the same name (``MultiToSingleDimensionPartitionMapping``). A record belongs to the day of
its position's time (``lastposupdate``).
"""

import hashlib
import json
import warnings
from datetime import date, timedelta

import dagster as dg
import numpy as np
import pandas as pd

from dalek_assets.adsb import acceptance as accept
from dalek_assets.adsb import plots as accept_plots
from dalek_assets.adsb.aircraft import read_aircraft_database
from dalek_assets.adsb.matching import aircraft_frames, match_detections
from dalek_assets.adsb.projection import project_states
from dalek_assets.adsb.recording import recorded_instants, recorded_segments
from dalek_assets.adsb.size_distribution import combine_size_distributions, size_distribution
from dalek_assets.adsb.sources import OpenSkyFiles, site_bbox
from dalek_assets.adsb.states import clean_states
from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.registry import CalibrationRegistry
from dalek_assets.defs.automation import CHUNKED, FOLLOW_UPSTREAM, PER_CAMERA_DAY, TRANSIENT_IO
from dalek_assets.defs.checks import RunChecks, partition_check_specs
from dalek_assets.defs.metadata import PartitionWrites, input_versions, lineage
from dalek_assets.defs.partitions import camera_day_partitions, day_partitions, split_camera_day
from dalek_assets.defs.resources import (
    AdsbResource,
    ArchiveResource,
    SiteResource,
    WarehouseResource,
    WeatherResource,
)
from dalek_assets.ingest.schedule import local_day_bounds, sunshade_closed_windows
from dalek_assets.reconstruction.detection_plots import markdown_image
from dalek_assets.warehouse.adsb_validation import (
    acceptance_binned_problems,
    acceptance_problems,
    adsb_daily_counts_problems,
    adsb_matches_problems,
    adsb_mosaic_problems,
    adsb_projections_problems,
    adsb_rejected_problems,
    adsb_size_distribution_problems,
    adsb_states_problems,
    weather_hourly_problems,
)
from dalek_assets.warehouse.tables import ADSB_MATCHES, ADSB_PROJECTIONS, WEATHER_COLUMNS
from dalek_assets.weather.files import weather_file
from dalek_assets.weather.hourly import empty_hourly, join_hourly

__all__ = ["acceptance_efficiency", "adsb_matches", "adsb_projections", "adsb_states",
           "weather_hourly"]

#: A camera-day reads the site-wide partition of its day (the mapping is Dagster "beta": its
#: warning says so at every import, which is noise for our users).
with warnings.catch_warnings():
    warnings.simplefilter("ignore", dg.BetaWarning)
    SAME_DAY = dg.MultiToSingleDimensionPartitionMapping(partition_dimension_name="day")


def _day_of_records(raw: pd.DataFrame, max_staleness_s: float) -> np.ndarray:
    """Unix time deciding each raw row's day: its position's time when that is a usable one,
    else the state vector's (so every row lands in exactly one day, stale ones included)."""
    t = raw["time"].to_numpy(dtype=float)
    lpu = raw["lastposupdate"].to_numpy(dtype=float)
    usable = np.isfinite(lpu) & (t - lpu <= max_staleness_s) & (lpu <= t + 1.0)
    return np.where(usable, lpu, t)


def _hour_files(source: OpenSkyFiles, times) -> np.ndarray:
    """The file name each state vector came from (the CLEAN STATES ``source`` column): the
    hour file of its ``time`` (OpenSky's hourly files hold their hour's vectors; the source
    reads each hour's file for the rows of that hour)."""
    hours, inverse = np.unique(np.asarray(times, dtype=np.int64) // 3600 * 3600,
                               return_inverse=True)
    paths = [source.hour_path(int(h)) for h in hours]
    return np.array([None if p is None else p.name for p in paths], dtype=object)[inverse]


def _rejected_of_day(rejected: pd.DataFrame, start, end) -> pd.DataFrame:
    """The rejected rows of the hour files that start inside the day ``[start, end)``: a
    day's window also reads the next day's first hour file (see :func:`_day_of_records`), and
    a file's unreadable rows have no usable time, so they belong to the day of the file's hour,
    once (else they would be in both days' partitions)."""
    hour = pd.to_datetime(rejected["file"].astype(str).str.extract(
        r"states_(\d{4}-\d{2}-\d{2}-\d{2})[^/\\]*$")[0], format="%Y-%m-%d-%H", utc=True)
    keep = hour.isna() | ((hour >= pd.Timestamp(start)) & (hour < pd.Timestamp(end)))
    return rejected[keep.to_numpy(dtype=bool)].reset_index(drop=True)


def _digest(files: dict[str, int]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()[:16]


def _states_files(cfg, archive_root, day: date, adsb: AdsbResource) -> dict[str, int]:
    """Name -> size of the files a day's ``adsb_states`` reads: its hours' state-vector files
    and the aircraft database (what the partition records as its input)."""
    start, end = local_day_bounds(day, cfg.tz)
    source = OpenSkyFiles(adsb.states_folder(archive_root))
    files = {}
    for hour in range(int(start.timestamp()) // 3600 * 3600,
                      int(end.timestamp() + adsb.max_staleness_s), 3600):
        path = source.hour_path(hour)
        if path is not None:
            files[path.name] = path.stat().st_size
    db = adsb.database_path(archive_root)
    if db is not None and db.is_file():
        files[db.name] = db.stat().st_size
    return files


def _weather_files(folder, day: date) -> dict[str, int]:
    paths = [weather_file(folder, day + timedelta(days=k)) for k in (-1, 0, 1)]
    return {p.name: p.stat().st_size for p in paths if p.is_file()}


@dg.multi_asset(
    specs=[
        dg.AssetSpec("adsb_states", kinds={"parquet"}, group_name="adsb",
                     description="The day's ADS-B state vectors inside the 10 km square centred "
                                 "on the site (criterion 1), de-duplicated and cleaned, positions "
                                 "at their own time, altitude and aircraft size."),
        dg.AssetSpec("adsb_rejected", kinds={"parquet"}, group_name="adsb",
                     description="State-vector rows the source could not parse: file, line, "
                                 "reason and the raw text (never silently dropped)."),
    ],
    check_specs=partition_check_specs("adsb_states", "adsb_rejected"),
    partitions_def=day_partitions,
    backfill_policy=CHUNKED,
    # the hourly files on shared storage, which the live recorder may be writing
    retry_policy=TRANSIENT_IO,
)
def adsb_states(context: dg.AssetExecutionContext, site: SiteResource, archive: ArchiveResource,
                warehouse: WarehouseResource, adsb: AdsbResource):
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    writes = PartitionWrites(context, "adsb_states", lin.code_version)
    rejected_writes = PartitionWrites(context, "adsb_rejected", lin.code_version)
    checks, rejected_checks = RunChecks("adsb_states"), RunChecks("adsb_rejected")
    folder = adsb.states_folder(archive.path)
    db_path = adsb.database_path(archive.path)
    db = read_aircraft_database(db_path) if db_path else None
    source = OpenSkyFiles(folder)
    bbox = site_bbox(cfg, adsb.half_side_m)
    totals: dict[str, int] = {}
    for key in context.partition_keys:
        day = date.fromisoformat(key)
        start, end = local_day_bounds(day, cfg.tz)
        # A position's state vector comes up to max_staleness_s after it (lastposupdate).
        batch = source.fetch(bbox, start.timestamp(), end.timestamp() + adsb.max_staleness_s)
        raw = batch.states
        when = _day_of_records(raw, adsb.max_staleness_s)
        raw = raw[(when >= start.timestamp()) & (when < end.timestamp())]
        states, drops = clean_states(raw, cfg, half_side_m=adsb.half_side_m,
                                     max_staleness_s=adsb.max_staleness_s, aircraft_db=db,
                                     source=_hour_files(source, raw["time"]))
        for note in batch.notes:
            context.log.info(f"{day}: {note}")
        rejected = _rejected_of_day(batch.rejected, start, end)
        if len(rejected):
            context.log.warning(f"{day}: {len(rejected)} malformed state-vector rows kept in "
                                f"adsb_rejected (e.g. {rejected['reason'].iloc[0]})")
        partition = {"day": day}
        drops = {k: int(v) for k, v in drops.items()}
        for k, v in {"rows_read": len(raw), "rows_kept": len(states),
                     "rows_rejected": len(rejected), **drops}.items():
            totals[k] = totals.get(k, 0) + v
        inputs = {"opensky_files": _digest(_states_files(cfg, archive.path, day, adsb))}
        writes.add(key, wh.write_partition("adsb_states", states, partition, lin, inputs=inputs),
                   rows_read=len(raw), drops=dg.MetadataValue.json(drops),
                   aircraft=int(states["icao24"].nunique()))
        rejected_writes.add(key, wh.write_partition(
            "adsb_rejected", rejected[["file", "line", "reason", "raw"]], partition, lin))
        checks.add(wh, key, partition, adsb_states_problems, start, end, adsb.half_side_m)
        rejected_checks.add(wh, key, partition, adsb_rejected_problems)
    meta = {"counts": dg.MetadataValue.json(totals), "source_folder": str(folder),
            "aircraft_database": str(db_path or "")}
    yield writes.result(checks.results(), **meta)
    yield rejected_writes.result(rejected_checks.results(), **meta)


@dg.asset(
    partitions_def=day_partitions,
    group_name="weather",
    kinds={"parquet"},
    check_specs=partition_check_specs("weather_hourly"),
    # Open-Meteo answers 429/5xx under load: the client retries a few times itself, the step
    # retries later with back-off (the client's cache keeps the days already fetched).
    retry_policy=TRANSIENT_IO,
    backfill_policy=CHUNKED,
)
def weather_hourly(context: dg.AssetExecutionContext, site: SiteResource,
                   archive: ArchiveResource, warehouse: WarehouseResource,
                   weather: WeatherResource):
    """The site's hourly temperature, relative humidity, precipitation, rain, cloud cover and
    visibility over the local day (Open-Meteo's variables), joined to every ADS-B record."""
    from dalek_assets.weather.provider import hourly_weather_for_day

    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    writes = PartitionWrites(context, "weather_hourly", lin.code_version)
    checks = RunChecks("weather_hourly")
    sources = {}
    for key in context.partition_keys:
        day = date.fromisoformat(key)
        rows, problems = hourly_weather_for_day(
            cfg, day, mode=weather.mode, folder=weather.weather_folder(archive.path),
            cache_path=weather.cache_path, api_key=weather.api_key)
        for p in problems:
            context.log.warning(f"{day}: {p}")
        sources[key] = ", ".join(sorted(set(rows["source"])))
        is_file = sources[key].startswith("file:")
        partition = {"day": day}
        inputs = {"weather_files": _digest(_weather_files(weather.weather_folder(archive.path),
                                                          day))} if is_file else {}
        writes.add(key, wh.write_partition("weather_hourly", rows, partition, lin,
                                           inputs=inputs),
                   weather_source=sources[key], problems=dg.MetadataValue.json(problems))
        checks.add(wh, key, partition, weather_hourly_problems, *local_day_bounds(day, cfg.tz))
    extra = {"weather_source": next(iter(sources.values()))} if len(sources) == 1 else {}
    return writes.result(checks.results(), **extra)


@dg.asset(
    partitions_def=camera_day_partitions,
    deps=[dg.AssetDep("adsb_states", partition_mapping=SAME_DAY),
          dg.AssetDep("weather_hourly", partition_mapping=SAME_DAY),
          dg.AssetDep("video_segments"), dg.AssetDep("detection_segments")],
    group_name="adsb",
    kinds={"parquet"},
    check_specs=partition_check_specs("adsb_projections"),
    backfill_policy=PER_CAMERA_DAY,
    automation_condition=FOLLOW_UPSTREAM,
)
def adsb_projections(context: dg.AssetExecutionContext, site: SiteResource,
                     warehouse: WarehouseResource):
    """Every in-range ADS-B record of the day through this camera's model: pixel position,
    range, azimuth/elevation, apparent size, and the paper's criteria 2 (in the field of view),
    3 (above the treeline) and 4 (recorded: an ok segment's non-FFC frame, shade open), with the
    hour's weather. ``calibration`` names the calibration versions in force that day (the
    ``calibrations`` table), which the partition also records as an input."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    registry = CalibrationRegistry(wh, cfg)
    used = {}
    writes = PartitionWrites(context, "adsb_projections", lin.code_version)
    checks = RunChecks("adsb_projections")
    counts = {"records": 0, "in_fov": 0, "viewable": 0, "recorded": 0}
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        states = wh.read_partition("adsb_states", {"day": day})
        model, calibration = registry.camera_model(camera, day)
        used[str(key)] = calibration
        proj = project_states(states, {camera: model})
        segs = recorded_segments(wh.read_partition("video_segments", partition),
                                 wh.read_partition("detection_segments", partition),
                                 cfg.archive.fps)
        rec, seg, frame = recorded_instants(proj["time"], segs,
                                            sunshade_closed_windows(cfg, camera, day))
        proj["recorded"], proj["segment"], proj["frame_index"] = rec, seg, frame
        try:
            hourly = wh.read_partition("weather_hourly", {"day": day})
        except FileNotFoundError:
            context.log.warning(f"{day}: no weather_hourly partition: weather columns are NaN")
            hourly = empty_hourly()
        joined = join_hourly(proj["time"], hourly)
        for c in WEATHER_COLUMNS:
            proj[c] = joined[c].to_numpy()
        proj["calibration"] = calibration
        proj["source"] = wh.source_of("adsb_states", {"day": day})
        proj = proj[list(ADSB_PROJECTIONS.names)]
        viewable = proj["in_fov"] & proj["above_treeline"]
        counts["records"] += len(proj)
        counts["in_fov"] += int(proj["in_fov"].sum())
        counts["viewable"] += int(viewable.sum())
        counts["recorded"] += int((viewable & proj["recorded"]).sum())
        inputs = {**input_versions(wh, partition, "adsb_projections"),
                  "calibration": calibration}
        writes.add(key, wh.write_partition("adsb_projections", proj, partition, lin,
                                           inputs=inputs), calibration=calibration)
        cam = cfg.camera(camera)
        checks.add(wh, key, partition, adsb_projections_problems, states, cam.width, cam.height)
    labels = sorted(set(used.values()))
    return writes.result(checks.results(), calibrations=dg.MetadataValue.json(labels),
                         record_counts=dg.MetadataValue.json(counts))


@dg.asset(
    partitions_def=camera_day_partitions,
    deps=[dg.AssetDep("adsb_projections"), dg.AssetDep("detections"), dg.AssetDep("tracks"),
          dg.AssetDep("detection_segments"), dg.AssetDep("video_segments")],
    group_name="adsb",
    kinds={"parquet"},
    check_specs=partition_check_specs("adsb_matches"),
    backfill_policy=PER_CAMERA_DAY,
    automation_condition=FOLLOW_UPSTREAM,
)
def adsb_matches(context: dg.AssetExecutionContext, site: SiteResource,
                 warehouse: WarehouseResource, adsb: AdsbResource):
    """One row per recorded aircraft-frame (criteria 1-4 at a frame's time): the ADS-B position
    interpolated to the frame, and the detection (and its track) it matched within the paper's
    ±5 s and 30 px (criterion 5), one-to-one per frame. The field of view and treeline at each
    frame are the calibration in force's, as in ``adsb_projections``."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    registry = CalibrationRegistry(wh, cfg)
    writes = PartitionWrites(context, "adsb_matches", lin.code_version)
    checks = RunChecks("adsb_matches")
    counts = {"aircraft_frames": 0, "matched": 0}
    for key in context.partition_keys:
        camera, day = split_camera_day(key)
        partition = {"camera": camera, "day": day}
        proj = wh.read_partition("adsb_projections", partition)
        segs = recorded_segments(wh.read_partition("video_segments", partition),
                                 wh.read_partition("detection_segments", partition),
                                 cfg.archive.fps)
        # One time threshold (criterion 5) for both uses: the interpolation of the ADS-B
        # position to a frame and the matching window.
        model, calibration = registry.camera_model(camera, day)
        frames = aircraft_frames(proj, segs, model, max_gap_s=adsb.match_dt_s)
        open_shade = np.ones(len(frames), dtype=bool)  # criterion 4: no sky behind a shade
        for a, b in sunshade_closed_windows(cfg, camera, day):
            t = frames["timestamp"]
            open_shade &= ~((t >= pd.Timestamp(a)) & (t < pd.Timestamp(b))).to_numpy()
        frames = frames[open_shade].reset_index(drop=True)
        det = wh.read_partition("detections", partition)
        tracks = wh.read_partition("tracks", partition)
        matches = match_detections(frames, proj, det, tracks, dt_s=adsb.match_dt_s,
                                   dist_px=adsb.match_dist_px)
        matches["source"] = wh.source_of("adsb_projections", partition)
        counts["aircraft_frames"] += len(matches)
        counts["matched"] += int(matches["matched"].sum())
        inputs = {**input_versions(wh, partition, "adsb_matches"), "calibration": calibration}
        writes.add(key, wh.write_partition("adsb_matches", matches, partition, lin,
                                           inputs=inputs))
        cam = cfg.camera(camera)
        checks.add(wh, key, partition, adsb_matches_problems, det["detection_id"],
                   tracks["track_id"], cam.width, cam.height, adsb.match_dist_px)
    frame_eff = counts["matched"] / counts["aircraft_frames"] if counts["aircraft_frames"] else 0.0
    return writes.result(checks.results(), **counts, frame_efficiency=round(frame_eff, 4))


def _camera_day_partitions(wh, table: str) -> dict[date, list[dict]]:
    days: dict[date, list[dict]] = {}
    for p in wh.partitions(table):
        day = p["day"] if isinstance(p["day"], date) else date.fromisoformat(str(p["day"]))
        days.setdefault(day, []).append({"camera": int(p["camera"]), "day": day})
    return days


def _read_all(wh, table: str, partitions: list[dict]) -> pd.DataFrame:
    frames = [wh.read_partition(table, p) for p in partitions]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _inputs_digest(wh, tables) -> dict[str, str]:
    """One digest per upstream table over all its partitions' data versions: an archive-wide
    result records what it was computed from."""
    out = {}
    for t in tables:
        versions = sorted(f"{p}:{(wh.partition_info(t, p) or {}).get('data_version')}"
                          for p in wh.partitions(t))
        out[t] = hashlib.sha256("\n".join(versions).encode()).hexdigest()[:16]
    return out


_ACCEPTANCE_SPECS = {
    "acceptance_efficiency": "The paper's sets of unique aircraft-days (in range, viewable, "
                             "recorded, detected), acceptance, efficiency and frame-level "
                             "efficiency with Poisson, binomial and Clopper-Pearson errors.",
    "acceptance_binned": "Acceptance and efficiency binned by distance, apparent size, length, "
                         "weather, camera and image position (fig:adsb_eff/size/weather/pos).",
    "adsb_daily_counts": "Average daily counts of each set by distance (fig:adsb_eff, upper "
                         "left).",
    "adsb_mosaic": "Per camera, detected / in range in 80 x 64 px bins (fig:adsb_mosaic).",
    "adsb_size_distribution": "Aircraft-days by real length and local hour (in range), and by "
                              "real length and apparent size (viewable): fig:adsb_size.",
}
_ACCEPTANCE_PROBLEMS = {
    "acceptance_efficiency": acceptance_problems,
    "acceptance_binned": acceptance_binned_problems,
    "adsb_daily_counts": adsb_daily_counts_problems,
    "adsb_mosaic": adsb_mosaic_problems,
    "adsb_size_distribution": adsb_size_distribution_problems,
}


@dg.multi_asset(
    specs=[dg.AssetSpec(name, description=text, kinds={"parquet"}, group_name="adsb",
                        deps=[dg.AssetDep("adsb_states"), dg.AssetDep("adsb_projections"),
                              dg.AssetDep("adsb_matches")])
           for name, text in _ACCEPTANCE_SPECS.items()],
    check_specs=partition_check_specs(*_ACCEPTANCE_SPECS),
)
def acceptance_efficiency(context: dg.AssetExecutionContext, site: SiteResource,
                          warehouse: WarehouseResource):
    """Archive-wide acceptance and detection efficiency of ADS-B aircraft over every
    materialized day (paper, "Performance Results"), computed a day at a time and summed."""
    cfg, wh, lin = site.load(), warehouse.get(), lineage(context)
    models = site_cameras(cfg)
    projected = _camera_day_partitions(wh, "adsb_projections")
    matched = _camera_day_partitions(wh, "adsb_matches")
    per_day, sizes, skipped = [], [], []
    for p in sorted(wh.partitions("adsb_states"), key=lambda p: str(p["day"])):
        day = p["day"] if isinstance(p["day"], date) else date.fromisoformat(str(p["day"]))
        if day not in projected:
            skipped.append(str(day))
            continue
        states = wh.read_partition("adsb_states", {"day": day})
        proj = _read_all(wh, "adsb_projections", projected[day])
        matches = _read_all(wh, "adsb_matches", matched.get(day, []))
        if matches.empty:
            matches = pd.DataFrame(columns=[*ADSB_MATCHES.names, "camera", "day"])
        per_day.append(accept.acceptance_efficiency(states, proj, matches, n_days=1,
                                                    cameras=models))
        sizes.append(size_distribution(states, proj, cfg.tz))
    if skipped:
        context.log.warning(f"{len(skipped)} day(s) with adsb_states but no adsb_projections "
                            f"left out (e.g. {skipped[0]})")
    if not per_day:
        raise dg.Failure("no day has both adsb_states and adsb_projections: materialize them "
                         "first")
    result = accept.combine(per_day)
    inputs = _inputs_digest(wh, ("adsb_states", "adsb_projections", "adsb_matches"))
    tables = {"acceptance_efficiency": result.summary, "acceptance_binned": result.binned,
              "adsb_daily_counts": result.daily, "adsb_mosaic": result.mosaic,
              "adsb_size_distribution": combine_size_distributions(sizes)}
    summary = result.summary.set_index("quantity")
    headline = {q: round(float(summary.loc[q, "value"]), 4) for q in
                ("acceptance", "efficiency", "frame_efficiency") if q in summary.index}
    pngs = {**accept_plots.figures(result), "adsb_size_distribution":
            accept_plots.fig_size_distribution(tables["adsb_size_distribution"])}
    figures = "\n\n".join(markdown_image(png, name) for name, png in pngs.items())
    for name, df in tables.items():
        writes = PartitionWrites(context, name, lin.code_version)
        writes.add(name, wh.write_partition(name, df, {}, lin, inputs=inputs))
        checks = RunChecks(name)
        checks.add(wh, name, {}, _ACCEPTANCE_PROBLEMS[name])
        extra = {"days": len(per_day), "diagnostics": dg.MetadataValue.json(result.diagnostics)}
        if name == "acceptance_efficiency":
            extra |= {**headline, "counts": dg.MetadataValue.json(
                {r.quantity: [int(r.k), int(r.n)] for r in result.summary.itertuples()}),
                "plots": dg.MetadataValue.md(figures)}
        yield writes.result(checks.results(), **extra)


def _files_check(asset: str, key: str, files_of, what: str) -> dg.AssetChecksDefinition:
    @dg.asset_check(asset=asset, name="inputs_unchanged", blocking=False,
                    description=f"Every partition was built from the {what} the archive holds "
                                "now, names and sizes (else: re-materialize the days listed).")
    def check(site: SiteResource, archive: ArchiveResource, warehouse: WarehouseResource,
              adsb: AdsbResource, weather: WeatherResource) -> dg.AssetCheckResult:
        cfg, wh = site.load(), warehouse.get()
        stale = []
        for p in wh.partitions(asset):
            day = p["day"] if isinstance(p["day"], date) else date.fromisoformat(str(p["day"]))
            recorded = ((wh.partition_info(asset, {"day": day}) or {}).get("inputs") or {})
            if key not in recorded:  # e.g. weather fetched from Open-Meteo: no files
                continue
            if recorded[key] != _digest(files_of(cfg, archive.path, day, adsb, weather)):
                stale.append(str(day))
        return dg.AssetCheckResult(
            passed=not stale, severity=dg.AssetCheckSeverity.WARN,
            description=f"{len(stale)} day(s) whose {what} changed" if stale else None,
            metadata={"partitions_checked": len(wh.partitions(asset)),
                      "stale_partitions": dg.MetadataValue.json(stale[:200]),
                      "stale_count": len(stale)})

    return check


adsb_states_inputs_unchanged = _files_check(
    "adsb_states", "opensky_files",
    lambda cfg, root, day, adsb, weather: _states_files(cfg, root, day, adsb),
    "state-vector files and aircraft database")
weather_hourly_inputs_unchanged = _files_check(
    "weather_hourly", "weather_files",
    lambda cfg, root, day, adsb, weather: _weather_files(weather.weather_folder(root), day),
    "weather files")
FILE_CHECKS = [adsb_states_inputs_unchanged, weather_hourly_inputs_unchanged]
