"""Warehouse writes while a user holds ``dalek.duckdb`` open read-write (issue 9, item 5).

Times ``Warehouse.write_partition`` of a 1-row ``recording_efficiency`` partition

* with the catalogue free (the table's view exists);
* while another process holds a read-write ``duckdb.connect`` on the catalogue, for a table whose
  view exists (the write opens no DuckDB file) and for a table without one (the write waits
  ``view_wait_s`` and leaves the view pending);

then the first query after the user lets go (it creates the pending view). Figures only.

    python benchmarks/warehouse_lock.py [--writes 10]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time

from dalek_assets.warehouse.store import Lineage, Warehouse
from dalek_assets.warehouse.tables import placeholder_rows

LIN = Lineage("bench", "1")
HOLD = ("import duckdb, sys; c = duckdb.connect(sys.argv[1]); print('held', flush=True); "
        "sys.stdin.read()")


def time_writes(wh: Warehouse, table: str, n: int, first_day: int) -> tuple[list[float], bool]:
    times, pending = [], False
    for i in range(n):
        t0 = time.perf_counter()
        res = wh.write_partition(table, placeholder_rows(table, 1), {"camera": 1, "day":
                                 f"2024-02-{first_day + i:02d}"}, LIN)
        times.append(time.perf_counter() - t0)
        pending = pending or res.view_pending
    return times, pending


def report(label: str, times: list[float], pending: bool) -> None:
    print(f"{label:58s} median {1e3 * statistics.median(times):7.1f} ms  "
          f"max {1e3 * max(times):7.1f} ms  view pending: {pending}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--writes", type=int, default=10)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as root:
        wh = Warehouse(root)
        wh.write_partition("recording_efficiency", placeholder_rows("recording_efficiency", 1),
                           {"camera": 1, "day": "2024-01-01"}, LIN)
        report("catalogue free, view exists", *time_writes(wh, "recording_efficiency",
                                                            args.writes, 1))
        user = subprocess.Popen([sys.executable, "-c", HOLD, str(wh.db_path)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            assert user.stdout.readline().strip() == "held"
            report("user holds it read-write, view exists",
                   *time_writes(wh, "recording_efficiency", args.writes, 15))
            report(f"user holds it read-write, no view yet (view_wait_s {wh.view_wait_s})",
                   *time_writes(wh, "detection_segments", args.writes, 1))
        finally:
            user.stdin.close()
            user.wait()
        t0 = time.perf_counter()
        (n,), = wh.query("select count(*) from detection_segments")[1]
        print(f"first query after the user lets go: {time.perf_counter() - t0:.2f} s, "
              f"{n} rows of detection_segments")


if __name__ == "__main__":
    main()
