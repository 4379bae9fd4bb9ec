"""The weekly extrinsic refit of one camera-week THROUGH THE REAL DETECTOR (slow, not in CI).

Paper, "Monitoring Camera Orientation Changes". ``benchmarks/extrinsic_refit.py`` and
``tests/test_refit_truth.py`` draw detections from the truth through a stated noise model; this
renders a short archive instead (``synthetic/archive.py simulate_archive``: one camera, one ISO
week, short segments at the traffic-rich local hours, ``slot_choice="traffic"``, no file
faults, the ``month`` preset's drift), materializes the site-day and camera-day assets with
Dagster (ADS-B states, the packaged ONNX detector's detections), and refits from the
warehouse's ``detections`` + ``adsb_states`` with the pipeline's ``refit_orientation``. For
comparison it refits the same recorded frames with detections drawn from the truth
(``refit_detections``, every frame, the default noise model). Prints, per ``max_range_m``:
status, aircraft, points, residual RMS, camera-frame angles with both errors, the truth (the
true daily rotations weighted by the pairs per day) and |fit - truth|; and the timings.

Measured on simulated data, in distribution (the renderer the packaged detector trained on).

    nice .venv/bin/python benchmarks/extrinsic_refit_detector.py [--camera 5]
        [--week 2024-01-15] [--hours 14 15 16 17 18 19] [--segments-per-hour 4]
        [--segment-seconds 60] [--seed 0] [--workdir DIR [--reuse]]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import site_cameras
from dalek_assets.calibration.refit import RefitConfig, orientation_alarm, refit_orientation
from dalek_assets.calibration.rotation import rotation_angle_deg
from dalek_assets.synthetic.presets import FaultRates, get_preset
from dalek_assets.synthetic.refit_detections import (
    DetectionNoise,
    mean_rotation,
    pair_days,
    simulate_month,
    true_rotation,
)

NO_FAULTS = FaultRates(gap_per_day=0.0, missing=0.0, empty=0.0, truncated=0.0, corrupt=0.0)


def _materialize(archive: Path, warehouse: Path, cameras, days) -> float:
    """The site-day and camera-day assets (ADS-B, weather, detections ...), one run each."""
    import dagster as dg

    from dalek_assets.definitions import build_definitions
    from dalek_assets.defs.partitions import camera_day_key, camera_day_partitions, day_partitions
    from dalek_assets.defs.resources import ArchiveResource, WarehouseResource, default_resources
    from dalek_assets.demo import QUIET

    resources = {**default_resources(), "archive": ArchiveResource(root=str(archive)),
                 "warehouse": WarehouseResource(root=str(warehouse))}
    defs = build_definitions(resources)
    assets = [*defs.assets, *defs.asset_checks]

    def of(pdef):
        return dg.AssetSelection.assets(
            *[a for a in defs.assets if getattr(a, "partitions_def", None) == pdef])

    runs = [(of(day_partitions), d.isoformat()) for d in days]
    runs += [(of(camera_day_partitions), str(camera_day_key(c, d))) for c in cameras
             for d in days]
    t = time.perf_counter()
    with dg.instance_for_test() as instance:
        for selection, key in runs:
            result = dg.materialize(assets, selection=selection, partition_key=key,
                                    instance=instance, resources=defs.resources,
                                    run_config=QUIET)
            if not result.success:
                raise RuntimeError(f"materialization of {key} failed")
    return time.perf_counter() - t


def _row(label, res, truth_of_day, days, range_m, seconds) -> dict:
    row = {"detections": label, "range_km": range_m / 1000, "status": res.status,
           "change_day": getattr(res, "change_day", None),
           "n_aircraft": res.n_aircraft, "n_points": res.n_points,
           "rms_px": res.residual_rms_px, "refit_s": seconds}
    for i, n in enumerate(("pitch", "yaw", "roll")):
        row[f"{n}_deg"] = res.angles_deg[i]
        row[f"{n}_err"] = res.errors_deg[i]
        row[f"{n}_err_cl"] = res.errors_cluster_deg[i]
    if res.status == "ok":
        per_day = pd.Series(pair_days(res.pairs)).value_counts()
        w = [int(per_day.get(d, 0)) for d in days]
        truth = mean_rotation([truth_of_day[d] for d in days], w)
        import cv2

        om = np.degrees(cv2.Rodrigues(truth @ res.R_ref.T)[0].ravel())
        for i, n in enumerate(("pitch", "yaw", "roll")):
            row[f"truth_{n}"] = om[i]
        row["error_deg"] = rotation_angle_deg(res.R, truth)
        row["alarm"] = bool(orientation_alarm(res))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--camera", type=int, default=5)
    ap.add_argument("--week", type=date.fromisoformat, default=date(2024, 1, 15))
    ap.add_argument("--hours", type=int, nargs="+", default=[14, 15, 16, 17, 18, 19])
    ap.add_argument("--segments-per-hour", type=int, default=4)
    ap.add_argument("--segment-seconds", type=int, default=60)
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ranges", type=float, nargs="*", default=[2000.0, 5000.0, 10_000.0])
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--reuse", action="store_true",
                    help="refit only, from an earlier run's --workdir")
    args = ap.parse_args(argv)
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 40)
    from dalek_assets.site import load_site
    from dalek_assets.synthetic.archive import simulate_archive
    from dalek_assets.warehouse.store import Warehouse

    site = load_site()
    preset = dataclasses.replace(
        get_preset("month"), name="refit-detector", cameras=(args.camera,),
        first_day=args.week, n_days=args.days, hours=tuple(args.hours),
        segments_per_hour=args.segments_per_hour, segment_seconds=args.segment_seconds,
        slot_choice="traffic", faults=NO_FAULTS)
    days = preset.days
    root = args.workdir or Path(tempfile.mkdtemp(prefix="refit-detector-"))
    archive, warehouse = root / "archive", root / "warehouse"
    if args.reuse and (warehouse / "detections").is_dir():
        from dalek_assets.synthetic.archive import load_manifest

        manifest, sim_s, mat_s = load_manifest(archive), float("nan"), float("nan")
        print(f"reusing {root} (rendered and materialized earlier)")
    else:
        t = time.perf_counter()
        manifest = simulate_archive(archive, preset, seed=args.seed, overwrite=True)
        sim_s = time.perf_counter() - t
        print(manifest.summary())
        print(f"rendered in {sim_s:.0f} s ({root})")
        mat_s = _materialize(archive, warehouse, preset.cameras, days)
        print(f"materialized ADS-B + detections in {mat_s:.0f} s")
    wh = Warehouse(warehouse)
    states = pd.concat([wh.read_partition("adsb_states", {"day": d}) for d in days],
                       ignore_index=True)
    det = pd.concat([wh.read_partition("detections", {"camera": args.camera, "day": d})
                     for d in days], ignore_index=True)
    t = time.perf_counter()
    drawn = simulate_month(preset, args.seed, site, DetectionNoise(frame_step=1))
    drawn_s = time.perf_counter() - t
    drawn_det = drawn.week_detections(args.camera, days)
    print(f"{len(states)} adsb_states rows; {len(det)} detections of the real detector, "
          f"{len(drawn_det)} drawn from the truth ({drawn_s:.0f} s)")
    truth = {d: true_rotation(site, args.camera, d, args.seed, preset) for d in days}
    model = site_cameras(site)[args.camera]
    rows = []
    for r in args.ranges:
        cfg = RefitConfig(max_range_m=r)
        for label, d in (("real detector", det), ("truth + noise", drawn_det)):
            t = time.perf_counter()
            res = refit_orientation(states, d, model, cfg, timezone=str(site.tz))
            rows.append(_row(label, res, truth, days, r, time.perf_counter() - t))
            print(f"  {label} at {r / 1000:g} km: {res.status}: {res.message}")
    print(pd.DataFrame(rows).round(4).to_string(index=False))
    print(f"timing: render {sim_s:.0f} s, materialize {mat_s:.0f} s "
          f"({manifest.summary().splitlines()[1].strip()}), truth route {drawn_s:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
