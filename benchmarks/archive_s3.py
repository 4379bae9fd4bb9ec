"""The archive on S3: fetching one segment for decoding, and an ``archive_sensor`` tick.

Against moto's S3 server in a subprocess on loopback (so this process's memory is its own; the
figures say what the client costs, not what a real S3 or MinIO would take over a network):

1. :func:`~dalek_assets.ingest.archive_store.open_local` of one ``--mib`` object (random bytes):
   seconds, MiB/s and the growth of this process's peak RSS (the copy is streamed in 8 MiB
   chunks, so it must not grow with the object);
2. a sensor tick (``scan_tick``, no cursor) over ``--cameras`` x ``--days`` x ``--files`` EMPTY
   placeholder objects in the site's layout: seconds, and the ListObjectsV2 requests it sent
   (counted in the server's access log).

    nice .venv/bin/python benchmarks/archive_s3.py [--mib 256 --cameras 8 --days 20 --files 59]
"""

from __future__ import annotations

import argparse
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import pyarrow.fs as pafs

from dalek_assets.defs.sensors import SensorSettings, scan_tick
from dalek_assets.ingest.archive_store import open_local
from dalek_assets.site import load_site

BUCKET = "bench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mib", type=int, default=256)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--days", type=int, default=20)
    ap.add_argument("--files", type=int, default=59)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="archive-s3-") as tmp, open(
            Path(tmp) / "moto.log", "w") as log:
        return _run(args, log)


def _run(args, log) -> int:
    port = _free_port()
    server = subprocess.Popen([str(Path(sys.executable).parent / "moto_server"), "-H",
                               "127.0.0.1", "-p", str(port)], stdout=log, stderr=log)
    env = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "AWS_ACCESS_KEY_ID": "bench",
           "AWS_SECRET_ACCESS_KEY": "bench", "AWS_DEFAULT_REGION": "us-east-1"}
    os.environ.update(env)
    try:
        for _ in range(100):
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        fs = pafs.S3FileSystem(endpoint_override=f"127.0.0.1:{port}", scheme="http",
                               access_key="bench", secret_key="bench", region="us-east-1",
                               allow_bucket_creation=True)
        fs.create_dir(BUCKET)

        key = f"{BUCKET}/big/segment.mp4"
        block = os.urandom(1 << 20)
        with fs.open_output_stream(key) as out:
            for _ in range(args.mib):
                out.write(block)
        del block
        before = _peak_mib()
        t0 = time.perf_counter()
        with open_local(f"s3://{key}") as local:
            seconds = time.perf_counter() - t0
            assert local.stat().st_size == args.mib << 20
        print(f"open_local of a {args.mib} MiB object: {seconds:.2f} s "
              f"({args.mib / seconds:.0f} MiB/s), peak RSS {before:.0f} -> {_peak_mib():.0f} MiB")

        site = load_site()
        first = date(2024, 1, 10)
        keys = []
        for cam in range(1, args.cameras + 1):
            for d in range(args.days):
                day = first + timedelta(days=d)
                t = datetime(day.year, day.month, day.day, 12, tzinfo=UTC)
                for i in range(args.files):
                    start = t + timedelta(minutes=5 * i)
                    keys.append(site.archive.pattern.format(camera=cam, day=day, start=start))
        t0 = time.perf_counter()

        def put(k: str) -> None:
            with fs.open_output_stream(f"{BUCKET}/archive/{k}") as out:
                out.write(b"")

        with ThreadPoolExecutor(8) as pool:
            list(pool.map(put, keys))
        print(f"uploaded {len(keys)} placeholder objects in {time.perf_counter() - t0:.0f} s")
        log.flush()
        lists_before = Path(log.name).read_text().count("list-type=2")
        t0 = time.perf_counter()
        res = scan_tick(f"s3://{BUCKET}/archive", site.archive.pattern, site.tz, None,
                        SensorSettings(settle_seconds=0, max_requests_per_tick=10**6),
                        lambda key: "yes", now=time.time() + 1)
        seconds = time.perf_counter() - t0
        time.sleep(0.5)
        lists = Path(log.name).read_text().count("list-type=2") - lists_before
        print(f"sensor tick over {res.counts['files']} objects, "
              f"{res.counts['folders']} camera-days: {seconds:.2f} s, {lists} list requests, "
              f"{len(res.changes)} camera-days requested")
    finally:
        server.terminate()
        server.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
