"""The month backfill twice: locally, and on Dask + S3 + PostgreSQL (issue 13, Must show 2).

The same simulated archive (the sampled ``month`` preset of ``benchmarks/month_backfill.py``, its
``--days``) and the same ``launchPartitionBackfill`` over GraphQL (the site's days, the cheap
camera-day assets of every camera-day, the detection chain of the 8 camera-days of one day), on
two stacks, each a real ``dagster dev`` (webserver + daemon, queued runs):

* **local**: the project's ``dagster.yaml`` (SQLite instance), ``in_process`` executor, the
  warehouse in a folder;
* **distributed**: ``deploy/dagster-postgres.yaml`` on a throwaway PostgreSQL server
  (``tests/pgserver.py``), ``DALEK_EXECUTOR=dask`` with ``DALEK_DASK_ADDRESS`` at a
  ``distributed.LocalCluster`` of 2 worker processes (one thread each) started here, and the
  warehouse at ``s3://`` on moto's S3 server on loopback (``tests/s3server.py``'s settings).
  The archive stays the same local folder, so ``video_segments.path`` is the same string.

Then every partition of every table of both warehouses is compared by its data version (the
content hash of its rows less the run-specific lineage columns) and its row count: PASS when the
two sets of partitions are the same and every pair is equal. Exit status 1 on FAIL.

    nice .venv/bin/python benchmarks/distributed_backfill.py [--days 31] [--archive DIR]
        [--out benchmarks/out/distributed_backfill.txt]
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

import month_backfill as mb  # noqa: E402  (the same archive and backfill)

from dalek_assets import backfill  # noqa: E402
from dalek_assets.devserver import dagster_dev  # noqa: E402
from dalek_assets.warehouse.store import Warehouse  # noqa: E402
from dalek_assets.warehouse.tables import TABLES  # noqa: E402


def run_backfill(project: Path, env: dict[str, str], n: int, log: Path) -> tuple[str, float]:
    """Launch the backfill on a ``dagster dev`` in ``project``; (final status, seconds)."""
    with dagster_dev(project, env, log=log) as dev:
        client = backfill.GraphQL(dev.url)
        t0 = time.monotonic()
        params = dict(mb.launch_params(n), title="distributed equality")
        launched = client(backfill.LAUNCH, p=params)["launchPartitionBackfill"]
        if launched["__typename"] != "LaunchBackfillSuccess":
            raise SystemExit(f"backfill not launched: {launched}")
        status, per_asset, failed = backfill.follow(client, launched["backfillId"],
                                                    backfill.ProgressBar())
        c = backfill.total(per_asset)
        status = (f"{status}: {c.materialized}/{c.targeted} asset partitions materialized, "
                  f"{c.failed} failed, {len(failed)} failed runs")
        return status, time.monotonic() - t0


def versions(wh: Warehouse) -> dict[tuple[str, str], tuple[str, int]]:
    """(table, partition) -> (data version, rows) of every partition file of ``wh``."""
    out = {}
    for table in TABLES:
        for part in wh.partitions(table):
            info = wh.partition_info(table, part)
            key = "|".join(str(part[k]) for k in sorted(part))
            out[(table, key)] = (info["data_version"], info["rows"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--days", type=int, default=mb.DAYS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--archive", type=Path,
                    help="a simulated archive to reuse (else simulated into the work folder)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/out/distributed_backfill.txt")
    args = ap.parse_args()
    from distributed import LocalCluster

    from tests.pgserver import postgres_server
    from tests.s3server import BUCKET, REGION

    rep, n = mb.Report(), args.days
    start = time.monotonic()
    rep.say("machine: {} cores, load average {:.1f} {:.1f} {:.1f} at the start".format(
        os.cpu_count(), *os.getloadavg()))
    work = Path(tempfile.mkdtemp(prefix="dalek-distributed-"))
    archive = args.archive or work / "archive"
    if args.archive is None:
        from dalek_assets.synthetic.archive import simulate_archive

        t = time.monotonic()
        simulate_archive(archive, "month", seed=args.seed, days=n, overwrite=True, **mb.SAMPLE)
        rep.say(f"archive: preset `month` sampled as benchmarks/month_backfill.py ({n} days, "
                f"seed {args.seed}), simulated in {time.monotonic() - t:.0f} s")
    want = mb.requested(n)
    rep.say(f"backfill: {sum(len(v) for v in want.values())} asset partitions requested")

    # --- local: SQLite instance, in-process executor, warehouse folder
    local = work / "local"
    (local / "project").mkdir(parents=True)
    shutil.copy(ROOT / "dagster.yaml", local / "project" / "dagster.yaml")
    env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": str(local / "warehouse"),
           "DALEK_EXECUTOR": "in_process"}
    status, local_s = run_backfill(local / "project", env, n, local / "dagster-dev.log")
    rep.say(f"local (SQLite, in_process, folder warehouse): {status} in {local_s:.0f} s")

    # --- distributed: PostgreSQL instance, Dask LocalCluster, S3 warehouse
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # no line per S3 request
    dist = work / "distributed"
    (dist / "project").mkdir(parents=True)
    shutil.copy(ROOT / "deploy" / "dagster-postgres.yaml", dist / "project" / "dagster.yaml")
    moto = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    moto.start()
    try:
        host, port = moto.get_host_and_port()
        s3 = {"AWS_ENDPOINT_URL": f"http://{host}:{port}", "AWS_ACCESS_KEY_ID": "testing",
              "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": REGION,
              "AWS_REGION": REGION}
        import pyarrow.fs as pafs

        pafs.S3FileSystem(endpoint_override=s3["AWS_ENDPOINT_URL"], access_key="testing",
                          secret_key="testing", region=REGION,
                          allow_bucket_creation=True).create_dir(BUCKET)
        uri = f"s3://{BUCKET}/distributed-backfill"
        with postgres_server() as pg:
            db = pg.create_database()
            env = {"DALEK_ARCHIVE": str(archive), "DALEK_WAREHOUSE": uri, **s3,
                   **db.dagster_env()}
            os.environ.update(env)  # the Dask worker processes inherit it
            with LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                              host="127.0.0.1", dashboard_address=None) as cluster:
                env.update(DALEK_EXECUTOR="dask", DALEK_DASK_ADDRESS=cluster.scheduler_address)
                status, dist_s = run_backfill(dist / "project", env, n,
                                              dist / "dagster-dev.log")
                rep.say(f"distributed (PostgreSQL, Dask LocalCluster of 2 worker processes at "
                        f"{cluster.scheduler_address}, warehouse {uri} on moto): {status} in "
                        f"{dist_s:.0f} s")
            with db.connect() as con, con.cursor() as cur:
                cur.execute("select count(*) from runs")
                runs = cur.fetchone()[0]
            rep.check(runs > 0, f"the distributed runs are in PostgreSQL ({runs} runs)")
            pg.drop_database(db.db_name)
        a, b = versions(Warehouse(local / "warehouse")), versions(Warehouse(uri))
    finally:
        moto.stop()

    rep.say(f"partitions: local {len(a)}, distributed {len(b)}")
    rep.check(set(a) == set(b), "the same partitions in both warehouses"
              + (f" (only local: {sorted(set(a) - set(b))[:4]}, only distributed: "
                 f"{sorted(set(b) - set(a))[:4]})" if set(a) != set(b) else ""))
    differ = sorted(k for k in set(a) & set(b) if a[k] != b[k])
    rep.check(not differ, f"every partition has the same data version and rows "
              f"({len(set(a) & set(b)) - len(differ)}/{len(set(a) & set(b))} equal)"
              + (f"; differ: {differ[:4]}" if differ else ""))
    per_table: dict[str, int] = {}
    for table, _ in a:
        per_table[table] = per_table.get(table, 0) + 1
    rep.say("    " + ", ".join(f"{t} {k}" for t, k in sorted(per_table.items())))
    rows = sum(r for _, r in a.values())
    rep.say(f"    {rows} rows in all")
    rep.say(f"script: {time.monotonic() - start:.0f} s wall")
    rep.say(f"RESULT: {'FAIL' if rep.failed else 'PASS'}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(rep.lines) + "\n")
    shutil.rmtree(work, ignore_errors=True)
    return 1 if rep.failed else 0


if __name__ == "__main__":
    sys.exit(main())
