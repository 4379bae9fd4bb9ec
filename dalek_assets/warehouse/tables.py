"""Column schemas of the warehouse tables.

Every partition file of a table is written with the same Arrow schema, so the DuckDB views over
thousands of files always agree on types (an empty partition is still a typed, zero-row file).
Lineage columns are appended to every table by the warehouse writer (see :data:`LINEAGE`).
"""

from __future__ import annotations

from datetime import date

import pandas as pd
import pyarrow as pa

UTC_TS = pa.timestamp("us", tz="UTC")

#: Partition keys and provenance carried by every row.
LINEAGE = [
    pa.field("dagster_run_id", pa.string()),
    pa.field("code_version", pa.string()),
    pa.field("materialized_at", UTC_TS),
]

CAMERA_DAY_KEYS = [pa.field("camera", pa.int16()), pa.field("day", pa.date32())]
DAY_KEYS = [pa.field("day", pa.date32())]

VIDEO_SEGMENTS = pa.schema(
    [
        pa.field("path", pa.string()),
        pa.field("file_name", pa.string()),
        pa.field("size_bytes", pa.int64()),
        pa.field("checksum_sha256", pa.string()),
        pa.field("start_utc", UTC_TS),
        pa.field("end_utc", UTC_TS),
        pa.field("frame_count", pa.int64()),
        pa.field("fps", pa.float64()),
        pa.field("width", pa.int32()),
        pa.field("height", pa.int32()),
        pa.field("codec", pa.string()),
        pa.field("duration_s", pa.float64()),
        pa.field("short", pa.bool_()),
        pa.field("status", pa.string()),
        pa.field("reason", pa.string()),
        pa.field("source", pa.string()),
    ]
)

RECORDING_EFFICIENCY = pa.schema(
    [
        pa.field("season", pa.string()),
        pa.field("segments_total", pa.int32()),
        pa.field("segments_ok", pa.int32()),
        pa.field("segments_bad", pa.int32()),
        pa.field("recorded_s", pa.float64()),
        pa.field("recorded_in_schedule_s", pa.float64()),
        pa.field("expected_s", pa.float64()),
        pa.field("efficiency", pa.float64()),
        pa.field("status", pa.string()),
        pa.field("reason", pa.string()),
        pa.field("source", pa.string()),
    ]
)

#: A box in pixels (x1, y1) top-left, (x2, y2) bottom-right, shared by detections and tracks.
BOX = [pa.field(name, pa.float32()) for name in ("x1", "y1", "x2", "y2")]

DETECTIONS = pa.schema(
    [
        pa.field("detection_id", pa.int64()),
        pa.field("segment", pa.string()),
        pa.field("frame_index", pa.int32()),
        pa.field("timestamp", UTC_TS),
        *BOX,
        pa.field("cx", pa.float32()),
        pa.field("cy", pa.float32()),
        pa.field("w", pa.float32()),
        pa.field("h", pa.float32()),
        pa.field("area", pa.float32()),
        pa.field("aspect", pa.float32()),
        pa.field("score", pa.float32()),
        pa.field("class_id", pa.int16()),
        pa.field("class_name", pa.string()),
        pa.field("masked", pa.bool_()),
        pa.field("ffc", pa.bool_()),
        pa.field("source", pa.string()),
    ]
)

DETECTION_SEGMENTS = pa.schema(
    [
        pa.field("segment", pa.string()),
        pa.field("start_utc", UTC_TS),
        pa.field("frames_expected", pa.int64()),
        pa.field("frames_read", pa.int64()),
        pa.field("ffc_frames", pa.int64()),
        # which frames (0-based): an FFC frame shows no sky, so no aircraft is recorded in it
        pa.field("ffc_frame_indices", pa.list_(pa.int32())),
        pa.field("ffc_dropped", pa.int64()),
        pa.field("decode_errors", pa.int64()),
        pa.field("detections", pa.int64()),
        pa.field("masked_detections", pa.int64()),
        pa.field("error", pa.string()),
        pa.field("model", pa.string()),
        pa.field("model_sha256", pa.string()),
        pa.field("source", pa.string()),
    ]
)

TRACKS = pa.schema(
    [
        pa.field("track_id", pa.int64()),
        pa.field("frame", pa.int64()),
        pa.field("segment", pa.string()),
        pa.field("frame_index", pa.int32()),
        pa.field("timestamp", UTC_TS),
        *BOX,
        pa.field("detection_id", pa.int64()),
        pa.field("masked", pa.bool_()),  # its detection touches the treeline mask
        pa.field("source", pa.string()),
    ]
)

TRAJECTORIES = pa.schema(
    [
        pa.field("track_id", pa.int64()),
        pa.field("points", pa.int32()),
        pa.field("sky_points", pa.int32()),  # sky_*: over the points outside the treeline mask
        pa.field("start_utc", UTC_TS),
        pa.field("end_utc", UTC_TS),
        pa.field("duration_s", pa.float64()),
        pa.field("path_length_px", pa.float64()),
        pa.field("sky_path_length_px", pa.float64()),
        pa.field("start_end_px", pa.float64()),
        pa.field("sky_start_end_px", pa.float64()),
        pa.field("mean_speed_px_s", pa.float64()),
        pa.field("path_length_deg", pa.float64()),
        pa.field("sky_path_length_deg", pa.float64()),
        pa.field("start_end_deg", pa.float64()),
        pa.field("sky_start_end_deg", pa.float64()),
        pa.field("mean_speed_deg_s", pa.float64()),
        pa.field("mean_area_px2", pa.float64()),
        pa.field("mean_area_deg2", pa.float64()),
        pa.field("calibration", pa.string()),  # the calibration versions of the degrees
        pa.field("source", pa.string()),
    ]
)

def _f64(*names: str) -> list[pa.Field]:
    return [pa.field(n, pa.float64()) for n in names]


#: Hourly weather (Open-Meteo variables and units: degC, %, mm, mm, %, m).
WEATHER_COLUMNS = ("temperature_2m", "relative_humidity_2m", "precipitation", "rain",
                   "cloud_cover", "visibility")

WEATHER_HOURLY = pa.schema(
    [pa.field("time", UTC_TS), *_f64(*WEATHER_COLUMNS), pa.field("source", pa.string())]
)

#: Clean ADS-B state vectors in range of the site (paper, criterion 1), positions at their own
#: time (``lastposupdate``); ``sv_time`` is the state vector's time.
ADSB_STATES = pa.schema(
    [
        pa.field("time", UTC_TS),
        pa.field("sv_time", UTC_TS),
        pa.field("icao24", pa.string()),
        pa.field("callsign", pa.string()),
        *_f64("lat", "lon", "alt_m"),
        pa.field("altitude_source", pa.string()),
        *_f64("velocity_ms", "heading_deg", "vertrate_ms"),
        pa.field("squawk", pa.string()),
        *_f64("east_m", "north_m", "up_m", "horizontal_range_m", "slant_range_m", "az_deg",
              "el_deg"),
        pa.field("typecode", pa.string()),
        *_f64("length_m", "wingspan_m"),
        pa.field("size_source", pa.string()),
        pa.field("source", pa.string()),
    ]
)

#: State-vector rows a source could not parse: kept, with why, never silently dropped.
ADSB_REJECTED = pa.schema(
    [
        pa.field("file", pa.string()),
        pa.field("line", pa.int64()),
        pa.field("reason", pa.string()),
        pa.field("raw", pa.string()),
    ]
)

#: One row per ADS-B record x camera: the record through the camera model in force that day
#: and the paper's criteria 2-4, with the hour's weather.
ADSB_PROJECTIONS = pa.schema(
    [
        pa.field("time", UTC_TS),
        pa.field("icao24", pa.string()),
        pa.field("callsign", pa.string()),
        pa.field("typecode", pa.string()),
        *_f64("lat", "lon", "alt_m"),
        pa.field("altitude_source", pa.string()),
        *_f64("heading_deg", "x", "y", "az_deg", "el_deg", "slant_range_m",
              "horizontal_range_m", "apparent_size_px", "length_m", "wingspan_m"),
        pa.field("in_fov", pa.bool_()),
        pa.field("above_treeline", pa.bool_()),
        pa.field("recorded", pa.bool_()),
        pa.field("segment", pa.string()),
        pa.field("frame_index", pa.int32()),
        *_f64(*WEATHER_COLUMNS),
        pa.field("calibration", pa.string()),
        pa.field("source", pa.string()),
    ]
)

#: One row per recorded aircraft-frame (criteria 1-4 at a frame time); ``matched`` is
#: criterion 5, with the detection and track it matched.
ADSB_MATCHES = pa.schema(
    [
        pa.field("segment", pa.string()),
        pa.field("frame_index", pa.int32()),
        pa.field("timestamp", UTC_TS),
        pa.field("icao24", pa.string()),
        pa.field("callsign", pa.string()),
        pa.field("typecode", pa.string()),
        *_f64("x", "y", "slant_range_m", "horizontal_range_m", "apparent_size_px", "length_m"),
        pa.field("detection_id", pa.int64()),
        pa.field("track_id", pa.int64()),
        *_f64("match_distance_px", "match_dt_s"),
        pa.field("matched", pa.bool_()),
        pa.field("source", pa.string()),
    ]
)

_RATIO_SUFFIXES = ("", "_sigma", "_sigma_binomial", "_cp_lo", "_cp_hi")


def _ratio(prefix: str) -> list[pa.Field]:
    """A ratio k/n with the paper's Poisson sigma, the binomial sigma and Clopper-Pearson."""
    return _f64(*(prefix + s for s in _RATIO_SUFFIXES))


def _i64(*names: str) -> list[pa.Field]:
    return [pa.field(n, pa.int64()) for n in names]


#: Archive-wide results of the ADS-B evaluation (paper, "Performance Results").
ACCEPTANCE_EFFICIENCY = pa.schema(
    [pa.field("quantity", pa.string()), pa.field("numerator", pa.string()),
     pa.field("denominator", pa.string()), *_i64("k", "n"), *_f64("value", "sigma",
     "sigma_binomial", "cp_lo", "cp_hi")]
)
ADSB_SETS = ("in_range", "viewable", "recorded", "detected")
ACCEPTANCE_BINNED = pa.schema(
    [pa.field("variable", pa.string()), pa.field("bin", pa.int32()),
     *_f64("lo", "hi", "center"), *_i64(*ADSB_SETS, "records_recorded", "frames",
                                         "frames_matched"),
     *_ratio("acceptance"), *_ratio("efficiency"), *_ratio("frame_efficiency")]
)
ADSB_DAILY_COUNTS = pa.schema(
    [pa.field("bin", pa.int32()), *_f64("lo_km", "hi_km"), pa.field("set", pa.string()),
     *_i64("aircraft", "days"), pa.field("per_day", pa.float64())]
)
ADSB_MOSAIC = pa.schema(
    [pa.field("camera", pa.int16()), pa.field("bin_x", pa.int32()), pa.field("bin_y", pa.int32()),
     *_f64("x_lo", "x_hi", "y_lo", "y_hi"), *_i64(*ADSB_SETS), *_ratio("fraction"),
     pa.field("mask_fraction", pa.float64())]
)

ADSB_SIZE_DISTRIBUTION = pa.schema(
    [pa.field("histogram", pa.string()), *_f64("x_lo", "x_hi", "y_lo", "y_hi"),
     pa.field("aircraft", pa.int64())]
)

#: One row per calibration version (paper, "Calibration"): intrinsic (K, distortion) or extrinsic
#: (rotation and translation world ENU -> camera) of a camera, valid from a local day on.
#: Version 0 of each kind is the site file; later versions come from ``dalek calibrate intrinsic``
#: and ``dalek calibration adopt``. ``provenance`` is JSON: images, weeks, matches, data versions.
CALIBRATION_KEYS = [pa.field("camera", pa.int16()), pa.field("kind", pa.string()),
                    pa.field("version", pa.int32())]
CALIBRATIONS = pa.schema(
    [
        pa.field("valid_from", pa.date32()),
        pa.field("method", pa.string()),
        pa.field("created_at", UTC_TS),
        pa.field("created_by", pa.string()),
        pa.field("width", pa.int32()),
        pa.field("height", pa.int32()),
        pa.field("K", pa.list_(pa.float64())),
        pa.field("distortion", pa.list_(pa.float64())),
        pa.field("intrinsic_errors", pa.list_(pa.float64())),  # std of fx, fy, cx, cy, dist...
        pa.field("rotation", pa.list_(pa.float64())),  # 9, row-major
        pa.field("translation", pa.list_(pa.float64())),  # 3, m
        *_f64("az_deg", "el_deg", "roll_deg", "az_err_deg", "el_err_deg", "roll_err_deg",
              "rms_px"),
        pa.field("provenance", pa.string()),
        pa.field("note", pa.string()),
    ]
)

CAMERA_WEEK_KEYS = [pa.field("camera", pa.int16()), pa.field("week", pa.date32())]
#: The weekly ADS-B refit of a camera's orientation (paper, "Monitoring Camera Orientation
#: Changes"): camera-frame angles of the change from the calibration in force, with errors.
EXTRINSIC_REFIT = pa.schema(
    [
        pa.field("status", pa.string()),
        pa.field("message", pa.string()),
        pa.field("days", pa.string()),  # JSON list of the local days whose detections it read
        *_f64(*(a + s for a in ("pitch", "yaw", "roll", "az", "el", "roll_abs")
                for s in ("_deg", "_err_deg", "_err_cluster_deg")),
              "ref_az_deg", "ref_el_deg", "ref_roll_deg"),
        pa.field("n_aircraft", pa.int32()),
        pa.field("n_points", pa.int32()),
        pa.field("n_inliers", pa.int32()),
        pa.field("residual_rms_px", pa.float64()),
        pa.field("iterations", pa.int32()),
        pa.field("converged", pa.bool_()),
        *_i64("n_states", "n_states_used", "n_baro_dropped", "n_far_dropped", "n_detections",
              "n_detections_used"),
        # within-week change detection: the day the camera moved ("" if none), the orientation
        # before it, after it (split fit), the week's mixture, the step's size and significance
        pa.field("change_day", pa.string()),
        *_f64(*(f"{w}_{a}_deg" for w in ("pre_change", "post_change", "week")
                for a in ("pitch", "yaw", "roll")),
              *(f"pre_change_{a}_err_cluster_deg" for a in ("pitch", "yaw", "roll")),
              "change_sigma", "change_jump_deg"),
        pa.field("daily", pa.string()),  # JSON: the per-day fits
        pa.field("rotation", pa.list_(pa.float64())),  # 9, row-major; null unless ok
        pa.field("rotation_ref", pa.list_(pa.float64())),  # the calibration in force
        *_f64("dt_s", "dist_px", "max_range_m"),
        pa.field("min_aircraft", pa.int32()),
        pa.field("geo_only", pa.bool_()),
        pa.field("loss", pa.string()),
        pa.field("loss_scale_px", pa.float64()),
        pa.field("calibration", pa.string()),
        pa.field("reference_version", pa.int32()),
        pa.field("alarm", pa.bool_()),
        pa.field("alarm_angles", pa.string()),
        pa.field("threshold_deg", pa.float64()),
        pa.field("source", pa.string()),
    ]
)
#: The (detection, ADS-B position) pairs a refit used: the provenance of its orientation.
EXTRINSIC_REFIT_PAIRS = pa.schema(
    [
        pa.field("detection_id", pa.int64()),
        pa.field("icao24", pa.string()),
        pa.field("timestamp", UTC_TS),
        *_f64("cx", "cy", "x_pred", "y_pred", "east_m", "north_m", "up_m", "slant_range_m",
              "match_dt_s", "residual_px"),
        pa.field("inlier", pa.bool_()),
    ]
)

CAMERA_MONTH_KEYS = [pa.field("camera", pa.int16()), pa.field("month", pa.date32())]
#: The census of trajectories (paper, "Toy Outlier Search"): one row per trajectory of a
#: hemispherical camera (1-7) in a local month; ``month`` is the month's first day. A
#: trajectory the census cannot use keeps its row with ``included`` false and the ``reason``.
#: ``metric``/``value``: the outlier metric (sinuosity by default) of the spline-smoothed path.
TRAJECTORY_CENSUS = pa.schema(
    [
        pa.field("trajectory_id", pa.int64()),  # the track_id of `tracks` / `trajectories`
        pa.field("day", pa.date32()),
        pa.field("points", pa.int32()),
        pa.field("sky_points", pa.int32()),
        pa.field("start_utc", UTC_TS),
        pa.field("end_utc", UTC_TS),
        pa.field("included", pa.bool_()),
        pa.field("reason", pa.string()),  # "" when included
        *_f64("raw_path_length_px", "raw_start_end_px", "path_length_px", "start_end_px"),
        pa.field("metric", pa.string()),
        pa.field("value", pa.float64()),
        pa.field("source", pa.string()),
    ]
)
#: Held-out log-likelihood of each density model of log(metric) (tab:log_likelihood_comparison).
CENSUS_DENSITY = pa.schema(
    [
        pa.field("model", pa.string()),
        pa.field("bandwidth", pa.float64()),  # in log(metric) units; NaN for the Gaussian
        pa.field("log_likelihood", pa.float64()),
        *_i64("n_train", "n_test", "seed"),
        pa.field("best", pa.bool_()),
    ]
)
#: The paper's three sinuosity bands and how many included trajectories fall in each.
CENSUS_BANDS = pa.schema(
    [
        pa.field("band", pa.string()),
        *_f64("lo", "hi"),
        pa.field("trajectories", pa.int64()),
        pa.field("fraction", pa.float64()),
    ]
)
#: The trajectories above the census threshold: the review queue.
FLAGGED_TRAJECTORIES = pa.schema(
    [
        pa.field("camera", pa.int16()),
        pa.field("day", pa.date32()),
        pa.field("trajectory_id", pa.int64()),
        pa.field("metric", pa.string()),
        *_f64("value", "threshold"),
        pa.field("band", pa.string()),
    ]
)
#: Manual review labels, append-only: one partition per imported file (``batch``), so a changed
#: label is a new row and the history stays; the label in force is the latest ``reviewed_at``.
REVIEW_KEYS = [pa.field("batch", pa.string())]
REVIEW = pa.schema(
    [
        pa.field("trajectory_id", pa.int64()),
        pa.field("camera", pa.int16()),
        pa.field("day", pa.date32()),
        pa.field("category", pa.string()),
        pa.field("callsign", pa.string()),
        pa.field("automatic", pa.bool_()),  # pre-filled from an ADS-B match, not by a person
        pa.field("reviewer", pa.string()),
        pa.field("reviewed_at", UTC_TS),
        pa.field("note", pa.string()),
        pa.field("source_file", pa.string()),
        pa.field("line", pa.int32()),
    ]
)
#: The counting experiment and its limit (paper, "Likelihood Analysis"): one row per named
#: quantity (N^obs, N_flag, N_s^obs, alpha, N_b, N_s, the limits ...), value and uncertainty.
OUTLIER_LIMIT = pa.schema(
    [
        pa.field("name", pa.string()),
        *_f64("value", "uncertainty"),
        pa.field("note", pa.string()),
    ]
)

#: table name -> (partition key fields, data fields)
TABLES: dict[str, tuple[list[pa.Field], pa.Schema]] = {
    "video_segments": (CAMERA_DAY_KEYS, VIDEO_SEGMENTS),
    "recording_efficiency": (CAMERA_DAY_KEYS, RECORDING_EFFICIENCY),
    "detections": (CAMERA_DAY_KEYS, DETECTIONS),
    "detection_segments": (CAMERA_DAY_KEYS, DETECTION_SEGMENTS),
    "tracks": (CAMERA_DAY_KEYS, TRACKS),
    "trajectories": (CAMERA_DAY_KEYS, TRAJECTORIES),
    "weather_hourly": (DAY_KEYS, WEATHER_HOURLY),
    "adsb_states": (DAY_KEYS, ADSB_STATES),
    "adsb_rejected": (DAY_KEYS, ADSB_REJECTED),
    "adsb_projections": (CAMERA_DAY_KEYS, ADSB_PROJECTIONS),
    "adsb_matches": (CAMERA_DAY_KEYS, ADSB_MATCHES),
    "acceptance_efficiency": ([], ACCEPTANCE_EFFICIENCY),
    "acceptance_binned": ([], ACCEPTANCE_BINNED),
    "adsb_daily_counts": ([], ADSB_DAILY_COUNTS),
    "adsb_mosaic": ([], ADSB_MOSAIC),
    "adsb_size_distribution": ([], ADSB_SIZE_DISTRIBUTION),
    "calibrations": (CALIBRATION_KEYS, CALIBRATIONS),
    "extrinsic_refit": (CAMERA_WEEK_KEYS, EXTRINSIC_REFIT),
    "extrinsic_refit_pairs": (CAMERA_WEEK_KEYS, EXTRINSIC_REFIT_PAIRS),
    "trajectory_census": (CAMERA_MONTH_KEYS, TRAJECTORY_CENSUS),
    "census_density": ([], CENSUS_DENSITY),
    "census_bands": ([], CENSUS_BANDS),
    "flagged_trajectories": ([], FLAGGED_TRAJECTORIES),
    "review": (REVIEW_KEYS, REVIEW),
    "outlier_limit": ([], OUTLIER_LIMIT),
}


def full_schema(table: str) -> pa.Schema:
    """Partition keys + data columns + lineage, the schema of every file of ``table``."""
    keys, data = TABLES[table]
    return pa.schema([*keys, *data, *LINEAGE])


def placeholder_rows(table: str, n: int) -> pd.DataFrame:
    """``n`` rows of every data column of ``table`` with a fixed value of each column's type
    (tests and benchmarks that need well-typed rows, not meaningful ones)."""
    def value(t: pa.DataType):
        if pa.types.is_string(t):
            return "x"
        if pa.types.is_boolean(t):
            return False
        if pa.types.is_integer(t):
            return 1
        if pa.types.is_floating(t):
            return 1.0
        if pa.types.is_timestamp(t):
            return pd.Timestamp("2024-01-01", tz="UTC")
        if pa.types.is_list(t):
            return []
        if pa.types.is_date(t):
            return date(2024, 1, 1)
        raise TypeError(f"{table}: no placeholder for type {t}")

    return pd.DataFrame({f.name: [value(f.type)] * n for f in TABLES[table][1]})
