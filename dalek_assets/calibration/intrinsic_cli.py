"""``dalek calibrate intrinsic DIR --camera N [--json] [--dry-run]``: a chessboard calibration.

Paper, "Intrinsic Calibration": the lab procedure of :mod:`dalek_assets.calibration.intrinsic`
over the images of DIR (png, jpg, jpeg, tif, tiff, bmp; 8- or 16-bit; sorted by name), against
camera N of the site file. Prints the views used and rejected (named, with the reason), the
per-view and total reprojection RMS, fx, fy, cx, cy and the fitted distortion with their
standard errors, and the change from the intrinsic calibration in force on ``--valid-from`` (the
site file's, or a later version of the ``calibrations`` table) in px and %, plus how far a pixel
moves between the two. Without ``--dry-run`` it adds the result as the next intrinsic version of
the camera (valid from ``--valid-from``), with the images' names and sha256, the rejections,
the per-view RMS and the OpenCV settings as provenance. Bad input (no folder, no images, an
image of another size, fewer than 3 views with a board) exits 1 with a one-line message.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import date, datetime
from pathlib import Path

import cv2

from dalek_assets.calibration import intrinsic as intr
from dalek_assets.paths import default_warehouse

__all__ = ["add_arguments", "run"]

ERROR_ORDER = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def _pattern(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"pattern must be COLSxROWS, e.g. 9x6: {text!r}") from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"pattern needs at least 2x2 inner corners: {text!r}")
    return cols, rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``dalek calibrate intrinsic``."""
    parser.add_argument("dir", type=Path, help="folder of chessboard images of one camera")
    parser.add_argument("--camera", type=int, required=True, help="camera id of the site file")
    parser.add_argument("--json", action="store_true", help="one JSON document on stdout")
    parser.add_argument("--dry-run", action="store_true",
                        help="calibrate and report, write nothing to the warehouse")
    parser.add_argument("--pattern", type=_pattern, default=intr.DEFAULT_PATTERN,
                        metavar="COLSxROWS", help="inner corners per row x per column "
                        "(default 9x6)")
    parser.add_argument("--square-mm", type=float, default=intr.DEFAULT_SQUARE_M * 1000.0,
                        help="square side in mm (default 50; scales the board poses only)")
    parser.add_argument("--valid-from", type=date.fromisoformat, default=None,
                        metavar="YYYY-MM-DD", help="first local day the new version applies to "
                        "(default: today at the site)")
    parser.add_argument("--dist-model", choices=list(intr.DIST_MODELS),
                        default=intr.DEFAULT_DIST_MODEL, help="distortion coefficients fitted "
                        "(default k1k2: the site file's model; the others are fixed at 0)")
    parser.add_argument("--detector", choices=list(intr.DETECTORS),
                        default=intr.DEFAULT_DETECTOR, help="corner detector (default auto: "
                        "findChessboardCorners, findChessboardCornersSB where it fails)")
    parser.add_argument("--outlier-factor", type=float, default=intr.OUTLIER_FACTOR,
                        help="reject a view whose RMS is above this x the median "
                        "(default 3) ...")
    parser.add_argument("--outlier-floor-px", type=float, default=intr.OUTLIER_FLOOR_PX,
                        help="... and above this many px (default 0.5)")
    parser.add_argument("--note", default="", help="recorded with the new version")
    parser.add_argument("--warehouse", default=str(default_warehouse()),
                        help="warehouse root (default: $DALEK_WAREHOUSE or data/warehouse)")
    # SUPPRESS: an unset --site here leaves the top-level ``dalek --site`` value alone.
    parser.add_argument("--site", default=argparse.SUPPRESS,
                        help="site TOML (default: $DALEK_SITE, else the packaged site)")


def _reference(args, site, day: date):
    """The intrinsic calibration in force on ``day``: registry (site file = version 0)."""
    from dalek_assets.calibration.registry import CalibrationRegistry
    from dalek_assets.warehouse.store import Warehouse

    reg = CalibrationRegistry(Warehouse(args.warehouse), site)
    return reg, reg.in_force(args.camera, "intrinsic", day)


def calibrate_intrinsic(args) -> dict:
    """Calibrate, compare, write unless ``dry_run``; the report as one JSON-able document."""
    from dalek_assets.site import load_site

    site = load_site(getattr(args, "site", None))
    cam = site.camera(args.camera)
    day = args.valid_from or datetime.now(site.tz).date()
    res = intr.calibrate_folder(
        args.dir, cam.width, cam.height, args.pattern, args.square_mm / 1000.0,
        dist_model=args.dist_model, detector=args.detector,
        outlier_factor=args.outlier_factor, outlier_floor_px=args.outlier_floor_px)
    reg, ref = _reference(args, site, day)
    change = intr.compare_intrinsics(res, ref.K_matrix, ref.distortion)
    params = {name: {"value": c["new"], "std": res.std.get(name), "in_force": c["ref"],
                     "change": c["delta"], "change_pct": c["delta_pct"]}
              for name, c in change["parameters"].items()}
    doc = {
        "camera": cam.id, "folder": res.folder, "images": len(res.files),
        "views_used": res.n_views, "views_rejected": len(res.rejected),
        "used": list(res.used), "rejected": res.rejected,
        "per_view_rms_px": res.per_view_rms_px, "rms_px": res.rms_px,
        "parameters": params, "K": res.K.tolist(), "distortion": res.dist.tolist(),
        "shift_px": change["shift_px"], "coverage": res.coverage,
        "in_force": {"version": ref.version, "valid_from": ref.valid_from.isoformat(),
                     "method": ref.method},
        "valid_from": day.isoformat(), "pattern": list(res.pattern),
        "square_mm": res.square_m * 1000.0, "dist_model": res.dist_model,
        "detector": res.detector, "flags": intr.flag_names(res.flags),
        "rounds": res.rounds, "opencv": cv2.__version__,
        "dry_run": bool(args.dry_run), "written": None,
    }
    if not args.dry_run:
        from dalek_assets.calibration.registry import new_intrinsic

        prov = res.provenance()
        prov.update(intrinsic_errors=f"std of {', '.join(ERROR_ORDER)}; 0 = not fitted",
                    compared_with=f"i{ref.version}")
        errors = [res.std.get(n, 0.0) for n in ERROR_ORDER]
        saved = reg.add(new_intrinsic(cam.id, res.K, res.dist, cam.width, cam.height,
                                      valid_from=day, rms_px=res.rms_px, errors=errors,
                                      method="chessboard", provenance=prov, note=args.note))
        doc["written"] = {"version": saved.version, "valid_from": saved.valid_from.isoformat(),
                          "label": f"cam{cam.id}:{saved.label}",
                          "warehouse": str(Path(args.warehouse).resolve())}
    return doc


def _fmt_num(name: str, v: float | None, signed: bool = False) -> str:
    if v is None:
        return "-"
    fmt = "{:+.4f}" if signed else "{:.4f}"
    if name.startswith(("k", "p")):
        fmt = "{:+.6f}" if signed else "{:.6f}"
    return fmt.format(v)


def _text(doc: dict) -> str:
    from dalek_assets.textfmt import format_table

    lines = [f"camera {doc['camera']}: {doc['images']} images in {doc['folder']} "
             f"({doc['pattern'][0]}x{doc['pattern'][1]} inner corners, {doc['square_mm']:g} mm "
             f"squares, detector {doc['detector']}, distortion {doc['dist_model']})",
             f"views used {doc['views_used']}, rejected {doc['views_rejected']}"]
    lines += [f"  rejected {name}: {why}" for name, why in doc["rejected"].items()]
    lines.append(format_table(["view", "rms_px"], [(n, f"{e:.4f}")
                                                   for n, e in doc["per_view_rms_px"].items()]))
    lines.append(f"total reprojection RMS {doc['rms_px']:.4f} px ({doc['rounds']} fit"
                 f"{'s' if doc['rounds'] != 1 else ''})")
    f = doc["in_force"]
    ref = f"i{f['version']} ({f['method']}, from {f['valid_from']})"
    rows = []
    for name, p in doc["parameters"].items():
        unit = " px" if name in ("fx", "fy", "cx", "cy") else ""
        pct = "-" if p["change_pct"] is None else f"{p['change_pct']:+.3f} %"
        rows.append((name, _fmt_num(name, p["value"]), _fmt_num(name, p["std"]),
                     _fmt_num(name, p["in_force"]), _fmt_num(name, p["change"], True) + unit,
                     pct))
    lines.append(format_table(["parameter", "value", "std_err", f"in force {ref}", "change",
                               "change_%"], rows))
    lines.append(f"the boards cover {100 * doc['coverage']:.1f} % of the image")
    s = doc["shift_px"]
    if s:
        cov = "" if s["max_covered"] is None else f", up to {s['max_covered']:.2f} px inside it"
        lines.append(f"a pixel of the calibration in force moves by up to {s['max']:.2f} px "
                     f"(RMS {s['rms']:.2f} px{cov}) through the new one")
    if doc["written"]:
        w = doc["written"]
        lines.append(f"wrote intrinsic version {w['version']} of camera {doc['camera']} "
                     f"({w['label']}), valid from {w['valid_from']}, to {w['warehouse']}")
    else:
        lines.append("dry run: nothing written")
    return "\n".join(lines)


def run(args) -> int:
    """``dalek calibrate intrinsic``: 0 on success, 1 with a message on bad input."""
    try:
        doc = calibrate_intrinsic(args)
    except (intr.CalibrationError, FileNotFoundError, KeyError, ValueError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"dalek calibrate intrinsic: error: {msg}", file=sys.stderr)
        return 1
    print(json.dumps(doc, indent=1) if args.json else _text(doc))
    return 0
