"""``dalek``: the command line of dalek-assets.

    dalek site [--json]                         the resolved site and camera models
    dalek simulate --preset demo --out DIR --seed N
    dalek sql "select ..." [--format table|csv|json]
    dalek detect VIDEO [--model M] --out det.txt
    dalek eval detection GT PRED [--iou 0.01] [--min-area A] [--json]
    dalek track det.txt --out tracks.txt        SORT (max-age 100, min-hits 3, IoU 0.3, scale 4)
    dalek eval tracking GT HYP [--iou 0.5] [--json]
    dalek dataset labeled-frames|synthetic-videos|chessboards --out DIR --seed N
    dalek dataset adsb-labels --out DIR [--cameras 1,2 --days D1,D2]   YOLO set from ADS-B
    dalek adsb project STATES... --site SITE.toml --out FILE.parquet
    dalek calibrate intrinsic DIR --camera N [--json] [--dry-run]
    dalek calibration list [--camera N --day D] | adopt CAMERA WEEK [--valid-from D]
    dalek thermal --paper [--json] | fit GRID.csv | simulate OUT.csv | tau | invert
    dalek adsb record [--source opensky|dump1090 ...]   live traffic -> ARCHIVE/opensky/
    dalek report adsb --out DIR                 acceptance / efficiency figures and tables
    dalek demo                                  simulate + materialize everything, then report
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from dalek_assets.paths import default_archive, default_warehouse
from dalek_assets.textfmt import format_table, jsonable


def cmd_site(args) -> int:
    from dalek_assets.calibration.report import site_report
    from dalek_assets.site import load_site

    report = site_report(load_site(args.site))
    if args.json:
        print(json.dumps(report, indent=2, default=jsonable))
        return 0
    s = report["site"]
    lat, lon = s["latitude_deg"], s["longitude_deg"]
    print(f"{s['name']}: {abs(lat):.5f} {'N' if lat >= 0 else 'S'}, "
          f"{abs(lon):.5f} {'E' if lon >= 0 else 'W'}, {s['height_m']:.1f} m, {s['timezone']}"
          f"  ({s['source']})")
    for cam in report["cameras"]:
        print(f"  camera {cam['id']}: az {cam['azimuth_deg']:7.2f}  el {cam['elevation_deg']:5.1f}"
              f"  roll {cam['roll_deg']:5.1f}  fov {cam['fov_deg'][0]:.0f}x{cam['fov_deg'][1]:.0f}"
              f"  mask {cam['mask_path']}")
    return 0


def cmd_simulate(args) -> int:
    from dalek_assets.synthetic.archive import simulate_archive

    manifest = simulate_archive(Path(args.out), args.preset, seed=args.seed, site=args.site)
    print(manifest.summary())
    return 0


def cmd_sql(args) -> int:
    from dalek_assets.warehouse.store import Warehouse

    names, rows = Warehouse(args.warehouse).query(args.query)
    if args.format == "json":
        print(json.dumps([dict(zip(names, map(jsonable, r), strict=True)) for r in rows]))
    elif args.format == "csv":
        writer = csv.writer(sys.stdout)
        writer.writerow(names)
        writer.writerows([[jsonable(v) for v in r] for r in rows])
    else:
        print(format_table(names, rows))
    return 0


def cmd_demo(args) -> int:
    from dalek_assets.demo import run_demo

    return run_demo(seed=args.seed, archive=Path(args.archive), warehouse=Path(args.warehouse))


def _sort_params(args):
    from dalek_assets.reconstruction.sort import SortParams

    return SortParams(max_age=args.max_age, min_hits=args.min_hits,
                      iou_threshold=args.iou_threshold, scale_factor=args.scale_factor)


def cmd_track(args) -> int:
    from dalek_assets.mot import read_mot, write_mot
    from dalek_assets.reconstruction.tracking import track_mot_detections

    dets = read_mot(args.detections, kind="det")
    hyp = track_mot_detections(dets, _sort_params(args))
    write_mot(args.out, hyp, kind="det")
    print(f"{len(dets)} detections in {dets['frame'].nunique() if len(dets) else 0} frames -> "
          f"{len(hyp)} track points in {hyp['id'].nunique()} tracks: {args.out}")
    return 0


def cmd_eval_tracking(args) -> int:
    from dalek_assets.mot import read_mot
    from dalek_assets.reconstruction.metrics import tracking_metrics

    m = tracking_metrics(read_mot(args.gt, kind="gt"), read_mot(args.hyp, kind="det"),
                         iou=args.iou).to_dict()
    if args.json:
        print(json.dumps(m, indent=2))
    else:
        print(format_table(["metric", "value"], [(k, round(v, 4) if isinstance(v, float) else v)
                                                 for k, v in m.items()]))
    return 0


def cmd_dataset(args) -> int:
    if args.kind == "labeled-frames":
        from dalek_assets.synthetic.archive import simulate_archive
        from dalek_assets.synthetic.labeling import label_archive

        manifest = simulate_archive(Path(args.out), "labeled", seed=args.seed, site=args.site)
        print(manifest.summary())
        lab = label_archive(args.out)
        print(f"ground truth (MOTChallenge, per segment): {Path(args.out) / 'truth'}; "
              f"{lab['labeled']} of {lab['boxes']} boxes labeled (conf = 1) by the labeler's "
              f"rule, decoded noise {lab['noise_dn_median']} DN (truth/labeling.json)")
    elif args.kind == "synthetic-videos":
        from dalek_assets.synthetic.video_dataset import video_dataset_main

        print(video_dataset_main(Path(args.out), n_clips=args.clips, seed=args.seed))
    else:
        from dalek_assets.synthetic.chessboard import chessboard_main

        print(chessboard_main(Path(args.out), n_views=args.views, seed=args.seed))
    return 0


def cmd_report_adsb(args) -> int:
    from dalek_assets.adsb.report import report_main

    print(report_main(Path(args.warehouse), Path(args.out)))
    return 0


def cmd_detect(args) -> int:
    from dalek_assets.reconstruction.detect_segment import detect_main

    print(detect_main(Path(args.video), Path(args.model) if args.model else None,
                      Path(args.out)))
    return 0


def cmd_eval_detection(args) -> int:
    from dalek_assets.reconstruction.detection_metrics import eval_detection_main

    print(eval_detection_main(Path(args.gt), Path(args.pred), args.iou, args.min_area,
                              args.json, Path(args.sweep) if args.sweep else None))
    return 0


def cmd_train_detector(args) -> int:
    try:
        from dalek_assets.training.train import train_detector_main
    except ImportError as exc:
        raise RuntimeError(
            f"training needs the train extra: pip install -e '.[train]' ({exc})"
        ) from exc
    print(train_detector_main(Path(args.out), args.frames, args.epochs, args.seed))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dalek", description=__doc__.split("\n")[0])
    parser.add_argument("--site", default=None, help="site TOML file (default: $DALEK_SITE or "
                        "the packaged Dalek site)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("site", help="print the resolved site and camera models")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_site)

    p = sub.add_parser("simulate", help="write a simulated raw video archive")
    p.add_argument("--preset", default="demo", help="demo, week, month or five-months")
    p.add_argument("--out", required=True, help="archive root folder")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("sql", help="run SQL read-only against the warehouse")
    p.add_argument("query")
    p.add_argument("--warehouse", default=str(default_warehouse()))
    p.add_argument("--format", choices=["table", "csv", "json"], default="table")
    p.set_defaults(func=cmd_sql)

    p = sub.add_parser("track", help="SORT over MOTChallenge detections (paper parameters)")
    p.add_argument("detections", help="MOTChallenge detections: frame,-1,x,y,w,h,score,...")
    p.add_argument("--out", required=True, help="MOTChallenge tracks file to write")
    p.add_argument("--max-age", type=int, default=100)
    p.add_argument("--min-hits", type=int, default=3)
    p.add_argument("--iou-threshold", type=float, default=0.3)
    p.add_argument("--scale-factor", type=float, default=4.0)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("detect", help="run the detector over a video segment or an archive")
    p.add_argument("video", help="a segment, or an archive folder (every segment under it)")
    p.add_argument("--model", default=None, help="YOLOv5-layout ONNX model (default: packaged)")
    p.add_argument("--out", required=True, help="MOTChallenge detections file to write (a "
                   "folder for an archive: <relative path>.txt per segment)")
    p.set_defaults(func=cmd_detect)

    p = sub.add_parser("eval", help="score detections or tracks against ground truth")
    ev = p.add_subparsers(dest="what", required=True)
    d = ev.add_parser("detection", help="TP/FP/FN, precision, recall, accuracy, F1 (paper)")
    d.add_argument("gt")
    d.add_argument("pred")
    d.add_argument("--iou", type=float, default=0.01, help="IoU for a match (paper: 0.01)")
    d.add_argument("--min-area", type=float, default=0.0, help="minimum box area, px^2")
    d.add_argument("--sweep", default=None, metavar="PNG",
                   help="also sweep the minimum box area 0-100 px^2: table + plot to PNG")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=cmd_eval_detection)
    t = ev.add_parser("tracking", help="CLEAR MOT and identity metrics")
    t.add_argument("gt", help="MOTChallenge ground truth (gt.txt)")
    t.add_argument("hyp", help="MOTChallenge tracker output")
    t.add_argument("--iou", type=float, default=0.5, help="IoU for a match (paper: 0.5)")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=cmd_eval_tracking)

    p = sub.add_parser("dataset", help="write a benchmark or training dataset")
    ds = p.add_subparsers(dest="kind", required=True)
    for kind, text in (("labeled-frames", "the labeled benchmark set (a) of the simulator"),
                       ("synthetic-videos", "the synthetic trajectory clips (b)"),
                       ("chessboards", "simulated chessboard views per camera")):
        q = ds.add_parser(kind, help=text)
        q.add_argument("--out", required=True)
        q.add_argument("--seed", type=int, default=0)
        if kind == "synthetic-videos":
            q.add_argument("--clips", type=int, default=180, help="clips per trajectory type")
        if kind == "chessboards":
            q.add_argument("--views", type=int, default=20, help="chessboard views per camera")
        q.set_defaults(func=cmd_dataset)
    from dalek_assets.adsb import labels as adsb_labels

    q = ds.add_parser("adsb-labels", help="YOLO training frames from ADS-B-matched detections")
    adsb_labels.add_arguments(q)
    q.set_defaults(func=adsb_labels.run)

    from dalek_assets.adsb import cli as adsb_cli
    from dalek_assets.adsb import recorder as adsb_recorder

    p = sub.add_parser("adsb", help="ADS-B tools")
    ad = p.add_subparsers(dest="adsb_command", required=True)
    q = ad.add_parser("project", help="state vectors through every camera (criteria 1-3)")
    adsb_cli.add_arguments(q)
    q.set_defaults(func=adsb_cli.run)
    q = ad.add_parser("record", help="append live OpenSky/dump1090 traffic to opensky/ files")
    adsb_recorder.add_arguments(q)
    q.set_defaults(func=adsb_recorder.run)

    from dalek_assets.calibration import intrinsic_cli, registry_cli

    p = sub.add_parser("calibrate", help="run a calibration procedure")
    cs = p.add_subparsers(dest="calibrate_command", required=True)
    q = cs.add_parser("intrinsic",
                      help="chessboard intrinsics of one camera -> a new calibrations version")
    intrinsic_cli.add_arguments(q)
    q.set_defaults(func=intrinsic_cli.run)

    p = sub.add_parser("calibration", help="calibration versions: list, adopt a weekly refit")
    registry_cli.add_arguments(p)

    from dalek_assets.calibration import thermal_cli

    p = sub.add_parser("thermal", help="thermal calibration and the paper's worked example")
    thermal_cli.add_arguments(p)

    from dalek_assets.census import limits_cli, review_cli

    p = sub.add_parser("review", help="the census review queue: export images + CSV, import labels")
    review_cli.add_arguments(p)

    p = sub.add_parser("limits", help="the outlier count's 95 %% CL upper limit (hepstats)")
    limits_cli.add_arguments(p)
    p.set_defaults(func=limits_cli.run)

    from dalek_assets import backfill

    p = sub.add_parser("backfill", help="backfill day / camera-day partitions as the UI does "
                                        "(GraphQL, or --in-process); --resume ID")
    backfill.add_arguments(p)
    p.set_defaults(func=backfill.run)

    p = sub.add_parser("report", help="write a report's figures and tables")
    rp = p.add_subparsers(dest="report", required=True)
    q = rp.add_parser("adsb", help="acceptance and efficiency of ADS-B aircraft (PNG + CSV)")
    q.add_argument("--out", required=True)
    q.add_argument("--warehouse", default=str(default_warehouse()))
    q.set_defaults(func=cmd_report_adsb)

    p = sub.add_parser("train-detector", help="train the default detector on simulated frames")
    p.add_argument("--out", default="dalek_assets/resources/models/detector.onnx")
    p.add_argument("--frames", type=int, default=10000)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--seed", type=int, default=20240101)
    p.set_defaults(func=cmd_train_detector)

    p = sub.add_parser("demo", help="simulate a small archive and materialize every asset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--archive", default=str(default_archive()))
    p.add_argument("--warehouse", default=str(default_warehouse()))
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except Exception as exc:  # a clear one-line error for people; tracebacks with DALEK_DEBUG
        import os

        if os.environ.get("DALEK_DEBUG"):
            raise
        print(f"dalek {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
