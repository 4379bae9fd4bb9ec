"""Tick time of ``archive_sensor`` on a synthetic 100,000-file archive.

8 cameras x 213 days x 59 EMPTY placeholder files (not videos: the sensor only lists and stats
files) in the site's layout, in a temporary folder on the local disk, all aged past the settle
time. Measured through Dagster (``build_sensor_context`` + ``evaluate_tick``, resources built
each tick as in the daemon): the first tick (no cursor, empty warehouse: it requests the first
``max_requests_per_tick`` camera-days; here raised so that the whole archive is recorded), then
the median of repeated ticks with no change, in both scan modes (only the folders whose mtime
moved, and the full scan), a tick after one day folder gained a file, and the first tick on an
archive whose camera-days the warehouse already catalogues (placeholder ``video_segments``
partitions holding only the two columns the sensor reads). Prints the cursor size.

    nice .venv/bin/python benchmarks/sensor_scan.py [--cameras 8 --days 213 --files 59]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from datetime import date, timedelta
from pathlib import Path

import dagster as dg
import pyarrow as pa
import pyarrow.parquet as pq

from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
from dalek_assets.defs.sensors import ArchiveCursor, build_archive_sensor
from dalek_assets.warehouse.store import Warehouse


def build_archive(root: Path, cameras: int, days: int, files: int, mtime: float) -> list[Path]:
    """Empty files named as the recorder names them, one every 5 minutes from 05:00 UTC."""
    folders = []
    first = date(2024, 1, 1)
    for camera in range(1, cameras + 1):
        for d in range(days):
            day = first + timedelta(days=d)
            folder = root / f"cam{camera}" / day.isoformat()
            folder.mkdir(parents=True)
            for i in range(files):
                t = 5 * 60 + 5 * i
                name = f"cam{camera}_{day:%Y%m%d}T{t // 60:02d}{t % 60:02d}00Z.mp4"
                path = folder / name
                path.touch()
                os.utime(path, (mtime, mtime))
            os.utime(folder, (mtime, mtime))
            folders.append(folder)
    return folders


def catalogue(archive: Path, warehouse: Path, folders: list[Path]) -> None:
    """What ``video_segments`` would have catalogued (the two columns the sensor reads)."""
    wh = Warehouse(warehouse)
    for folder in folders:
        camera, day = int(folder.parent.name[3:]), date.fromisoformat(folder.name)
        files = sorted(p for p in folder.iterdir())
        table = pa.table({"source": [p.relative_to(archive).as_posix() for p in files],
                          "size_bytes": [p.stat().st_size for p in files]})
        path = wh.partition_path("video_segments", {"camera": camera, "day": day})
        path.parent.mkdir(parents=True)
        pq.write_table(table, path)


def tick(sensor, defs, resources, instance, cursor):
    ctx = dg.build_sensor_context(instance=instance, cursor=cursor, definitions=defs,
                                  resources=resources)
    t = time.perf_counter()
    data = sensor.evaluate_tick(ctx)
    return time.perf_counter() - t, data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--days", type=int, default=213)
    ap.add_argument("--files", type=int, default=59)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    from dalek_assets.definitions import build_definitions

    tmp = Path(tempfile.mkdtemp(prefix="sensor-scan-"))
    try:
        archive = tmp / "archive"
        old = time.time() - 3600
        t0 = time.perf_counter()
        folders = build_archive(archive, args.cameras, args.days, args.files, old)
        n_files = len(folders) * args.files
        print(f"archive: {args.cameras} cameras x {args.days} days x {args.files} files = "
              f"{n_files} empty files, {len(folders)} day folders, in {tmp} "
              f"(built in {time.perf_counter() - t0:.1f} s)")
        resources = {**default_resources(), "archive": ArchiveResource(root=str(archive)),
                     "warehouse": WarehouseResource(root=str(tmp / "warehouse"))}
        big = len(folders) + 1  # record the whole archive on the first tick
        partial = build_archive_sensor(max_requests_per_tick=big, full_scan_every=10**9)
        full = build_archive_sensor(max_requests_per_tick=big, full_scan_every=1)
        defs = build_definitions(resources)
        with dg.instance_for_test() as instance:
            s, first = tick(partial, defs, resources, instance, None)
            print(f"first tick (no cursor, nothing in the warehouse): {s:.3f} s, "
                  f"{len(first.run_requests)} camera-days requested")
            cursor = first.cursor
            size = len(cursor)
            per = size / len(folders)
            print(f"cursor: {size} characters ({per:.1f} per camera-day); "
                  f"{len(ArchiveCursor.decode(cursor).days)} camera-days")
            for label, sensor in (("changed folders only", partial), ("full scan", full)):
                times = []
                for _ in range(args.repeat):
                    s, data = tick(sensor, defs, resources, instance, cursor)
                    assert not data.run_requests, data.run_requests
                    times.append(s)
                print(f"no change, {label}: median {statistics.median(times):.3f} s "
                      f"(min {min(times):.3f}, max {max(times):.3f}; {args.repeat} ticks)\n"
                      f"  {data.skip_message}")
            target = folders[len(folders) // 2]
            extra = target / "cam0_extra.mp4"  # a bad name still belongs to the camera-day
            extra.touch()
            aged = time.time() - 120.5  # just past the settle time: after the previous scan
            os.utime(extra, (aged, aged))
            os.utime(target, (aged, aged))
            for label, sensor in (("changed folders only", partial), ("full scan", full)):
                s, data = tick(sensor, defs, resources, instance, cursor)
                keys = [r.partition_key for r in data.run_requests]
                print(f"one day folder changed, {label}: {s:.3f} s, requested {keys}")
            extra.unlink()
            os.utime(target, (old, old))
            t0 = time.perf_counter()
            catalogue(archive, tmp / "warehouse", folders)
            print(f"warehouse: {len(folders)} placeholder video_segments partitions (source and "
                  f"size_bytes only) written in {time.perf_counter() - t0:.1f} s")
            s, data = tick(partial, defs, resources, instance, None)
            print(f"first tick on an archive already catalogued: {s:.3f} s, "
                  f"{len(data.run_requests)} camera-days requested\n  {data.skip_message}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
