"""Asset checks: what a partition must satisfy (blocking, run inside the materialization) and
whether a partition's inputs are still the ones it was built from (a freshness check).

The blocking checks ``schema``, ``keys`` and ``ranges`` are evaluated on the partition *as
stored*, right after it is written, by the pure functions of
:mod:`dalek_assets.warehouse.validation`; a failure stops the run before a downstream asset of
the same run reads the partition. ``inputs_unchanged`` (warning) compares the data version of
every upstream partition recorded in a partition's file with the upstream's current one, over
the whole warehouse, so a re-ingested day whose detections were not rebuilt shows up; it runs
with each materialization and on its own from the UI (*Checks > Execute*).
"""

from __future__ import annotations

from collections.abc import Callable

import dagster as dg

from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.ingest.archive import list_segments
from dalek_assets.ingest.archive_store import ArchiveRoot
from dalek_assets.warehouse.store import Warehouse
from dalek_assets.warehouse.validation import schema_problems, stale_partitions

PARTITION_CHECKS = {
    "schema": "Stored columns and types are the table's; every row carries its partition keys.",
    "keys": "Ids unique and inside the camera-day's id block; references resolve upstream.",
    "ranges": "Boxes inside the image, scores in [0, 1], times inside the local day, "
              "non-negative counts, durations and efficiencies.",
}

#: asset -> the upstream tables whose partitions it is built from (same camera-day): what each
#: partition records as its inputs, and what ``inputs_unchanged`` compares.
UPSTREAM = {
    "recording_efficiency": ("video_segments",),
    "detections": ("video_segments",),
    "detection_segments": ("video_segments",),
    "tracks": ("detections", "video_segments"),
    "trajectories": ("tracks",),
    # a camera-day also records the site-wide partitions of its day (adsb_states, weather)
    "adsb_projections": ("adsb_states", "weather_hourly", "video_segments",
                         "detection_segments"),
    "adsb_matches": ("adsb_projections", "detections", "tracks", "detection_segments"),
}


def partition_check_specs(*assets: str) -> list[dg.AssetCheckSpec]:
    return [dg.AssetCheckSpec(name, asset=asset, blocking=True, description=description)
            for asset in assets for name, description in PARTITION_CHECKS.items()]


class RunChecks:
    """Problems of every partition a run wrote, per check, reported once at the end of the run."""

    def __init__(self, asset: str):
        self.asset = asset
        self.partitions = 0
        self.problems: dict[str, list[str]] = {name: [] for name in PARTITION_CHECKS}

    def add(self, wh: Warehouse, partition_key: str, partition: dict,
            problems_of: Callable[..., dict[str, list[str]]], *args, **kwargs) -> None:
        """Check one partition as stored (read once): its schema here, and
        ``problems_of(rows, *args, **kwargs)`` (the ``keys`` and ``ranges`` problems)."""
        self.partitions += 1
        stored = wh.read_arrow(self.asset, partition)
        df = stored.to_pandas()
        found = {"schema": schema_problems(self.asset, stored.schema, df, partition),
                 **problems_of(df, *args, **kwargs)}
        for name, items in found.items():
            self.problems[name] += [f"{partition_key}: {p}" for p in items]

    def results(self) -> list[dg.AssetCheckResult]:
        return [
            dg.AssetCheckResult(
                asset_key=self.asset, check_name=name, passed=not items,
                severity=dg.AssetCheckSeverity.ERROR,
                description=items[0] if items else None,
                metadata={"partitions_checked": self.partitions, "problem_count": len(items),
                          "problems": dg.MetadataValue.json(items[:50])},
            )
            for name, items in self.problems.items()
        ]


#: Assets that project through a camera model: their partitions also record the calibration
#: versions in force (``calibrations``), so an adopted calibration shows them as stale.
CALIBRATED = ("adsb_projections", "adsb_matches", "trajectories")


def _inputs_unchanged(asset: str) -> dg.AssetChecksDefinition:
    upstream = UPSTREAM[asset]
    also = " and calibration" if asset in CALIBRATED else ""

    @dg.asset_check(asset=asset, name="inputs_unchanged", blocking=False,
                    description=f"Every partition was built from the current {', '.join(upstream)}"
                                f" partitions{also} (else: re-materialize the partitions listed).")
    def check(site: SiteResource, warehouse: WarehouseResource) -> dg.AssetCheckResult:
        from dalek_assets.calibration.registry import CalibrationRegistry

        wh = warehouse.get()
        current = None
        if asset in CALIBRATED:
            registry = CalibrationRegistry(wh, site.load())

            def current(p):
                return {"calibration": registry.label(int(p["camera"]), p["day"])}
        stale = stale_partitions(wh, asset, upstream, current)
        return dg.AssetCheckResult(
            passed=not stale, severity=dg.AssetCheckSeverity.WARN,
            description=(f"{len(stale)} partition(s) built from inputs that have changed since"
                         if stale else None),
            metadata={"partitions_checked": len(wh.partitions(asset)),
                      "stale_partitions": dg.MetadataValue.json(stale[:200]),
                      "stale_count": len(stale)},
        )

    return check


@dg.asset_check(asset="video_segments", name="inputs_unchanged", blocking=False,
                description="The archive still holds exactly the files (names and sizes) each "
                            "partition catalogued (else: re-materialize the partitions listed).")
def video_segments_inputs_unchanged(site: SiteResource, archive: ArchiveResource,
                                    warehouse: WarehouseResource) -> dg.AssetCheckResult:
    cfg, wh, store = site.load(), warehouse.get(), ArchiveRoot(archive.root)
    stale = []
    for partition in wh.partitions("video_segments"):
        stored = wh.read_arrow("video_segments", partition,
                               columns=["source", "size_bytes"]).to_pydict()
        then = dict(zip(stored["source"], stored["size_bytes"], strict=True))
        now = {}
        if store.is_dir():
            for found in list_segments(store.root, cfg.archive.pattern, partition["camera"],
                                       partition["day"], tz=cfg.tz):
                now[store.relative(found.path)] = store.size(found.path, found.size)
        if now != then:
            changed = sorted(set(now.items()) ^ set(then.items()))
            stale.append({"camera": int(partition["camera"]), "day": str(partition["day"]),
                          "files_changed": [f for f, _ in changed][:10]})
    return dg.AssetCheckResult(
        passed=not stale, severity=dg.AssetCheckSeverity.WARN,
        description=f"{len(stale)} camera-day(s) whose archive folder changed" if stale else None,
        metadata={"partitions_checked": len(wh.partitions("video_segments")),
                  "stale_partitions": dg.MetadataValue.json(stale[:200]),
                  "stale_count": len(stale)},
    )


def freshness_checks() -> list[dg.AssetChecksDefinition]:
    return [video_segments_inputs_unchanged, *(_inputs_unchanged(a) for a in UPSTREAM)]
