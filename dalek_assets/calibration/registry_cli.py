"""``dalek calibration list`` and ``dalek calibration adopt CAMERA WEEK``.

Adopting is the explicit, recorded step between a weekly refit and the projections (paper,
"Monitoring Camera Orientation Changes": the refit "can be used ... to trigger an alarm"; what
is done about it is a person's decision). ``adopt`` copies the refit's rotation into a new
extrinsic version of ``calibrations`` valid from the week's Monday (or ``--valid-from``; when the
refit found the day the camera moved, that day and the orientation after it), with
the refit partition, its data version, counts and pairs file as provenance, and lists the
camera-days whose projections and trajectories now use it (to re-materialize).
"""

from __future__ import annotations

import argparse
import json
from datetime import date, timedelta

import numpy as np

from dalek_assets.paths import default_warehouse

__all__ = ["add_arguments", "adopt", "run_adopt", "run_list", "stale_after"]

STALE_TABLES = ("adsb_projections", "adsb_matches", "trajectories")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="calibration_command", required=True)
    p = sub.add_parser("list", help="every calibration version and which is in force")
    p.add_argument("--camera", type=int)
    p.add_argument("--day", type=date.fromisoformat, help="show the versions in force that day")
    p.add_argument("--json", action="store_true")
    p.add_argument("--warehouse", default=str(default_warehouse()))
    # SUPPRESS: an unset --site here leaves the top-level ``dalek --site`` value alone.
    p.add_argument("--site", default=argparse.SUPPRESS)
    p.set_defaults(func=run_list)
    p = sub.add_parser("adopt", help="make a weekly refit the extrinsic calibration in force")
    p.add_argument("camera", type=int)
    p.add_argument("week", type=date.fromisoformat, help="the refit week's Monday (YYYY-MM-DD)")
    p.add_argument("--valid-from", type=date.fromisoformat, default=None,
                   help="first local day it applies to (default: the week's Monday)")
    p.add_argument("--note", default="", help="why (recorded with the version)")
    p.add_argument("--force", action="store_true",
                   help="adopt even if the refit started from another calibration than now")
    p.add_argument("--json", action="store_true")
    p.add_argument("--warehouse", default=str(default_warehouse()))
    p.add_argument("--site", default=argparse.SUPPRESS)
    p.set_defaults(func=run_adopt)


def _registry(args):
    from dalek_assets.calibration.registry import CalibrationRegistry
    from dalek_assets.site import load_site
    from dalek_assets.warehouse.store import Warehouse

    return CalibrationRegistry(Warehouse(args.warehouse), load_site(getattr(args, "site", None)))


def _summary(cal) -> dict:
    out = {"camera": cal.camera, "kind": cal.kind, "version": cal.version,
           "valid_from": cal.valid_from.isoformat(), "method": cal.method,
           "created_by": cal.created_by, "note": cal.note}
    if cal.kind == "extrinsic":
        out.update(az_deg=round(cal.az_deg, 4), el_deg=round(cal.el_deg, 4),
                   roll_deg=round(cal.roll_deg, 4))
    else:
        fx, _, cx, _, fy, cy, *_ = cal.K
        out.update(fx=round(fx, 3), fy=round(fy, 3), cx=round(cx, 3), cy=round(cy, 3),
                   rms_px=None if np.isnan(cal.rms_px) else round(cal.rms_px, 4))
    return out


def run_list(args) -> int:
    reg = _registry(args)
    reg.sync_site()  # the site file's version-0 rows, so SQL over `calibrations` lists them too
    rows = [_summary(v) for v in reg.versions(args.camera)]
    if args.day:
        for r in rows:
            r["in_force"] = reg.in_force(r["camera"], r["kind"], args.day).version == r["version"]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for r in rows:
        extra = " ".join(f"{k}={v}" for k, v in r.items()
                         if k not in ("camera", "kind", "version", "valid_from", "method"))
        print(f"camera {r['camera']} {r['kind']:9s} v{r['version']:<3d} from {r['valid_from']} "
              f"{r['method']:10s} {extra}")
    return 0


def adopt(reg, camera: int, week: date, valid_from: date | None = None, note: str = "",
          force: bool = False):
    """The new extrinsic version from the stored refit of (camera, week); raises ValueError
    when that refit has no orientation, or started from another calibration than the one in
    force now (it is stale: re-materialize it) unless ``force``. The errors stored are the
    refit's cluster-robust ones (the README's pulls)."""
    from dalek_assets.calibration.registry import new_extrinsic

    wh = reg.warehouse
    part = {"camera": camera, "week": week}
    try:
        row = wh.read_partition("extrinsic_refit", part).iloc[0]
    except FileNotFoundError as exc:
        raise ValueError(f"camera {camera} week {week}: no extrinsic_refit partition "
                         "(materialize it first)") from exc
    if row["status"] != "ok":
        raise ValueError(f"camera {camera} week {week}: the refit has no orientation "
                         f"({row['status']}: {row['message']})")
    info = wh.partition_info("extrinsic_refit", part) or {}
    sunday = week + timedelta(days=6)
    if not force and row["calibration"] != reg.label(camera, sunday):
        raise ValueError(f"camera {camera} week {week}: the refit started from "
                         f"{row['calibration']} but {reg.label(camera, sunday)} is in force now: "
                         "re-materialize the refit first (or --force)")
    R = np.asarray(row["rotation"], dtype=float).reshape(3, 3)
    errors = [row[f"{a}_err_cluster_deg"] for a in ("az", "el", "roll_abs")]
    frame = [float(row[f"{a}_deg"]) for a in ("pitch", "yaw", "roll")]
    change = row["change_day"] or None
    post = np.array([row[f"post_change_{a}_deg"] for a in ("pitch", "yaw", "roll")], float)
    if change:  # the camera moved that day: adopt where it points after the change, from then
        valid_from = valid_from or date.fromisoformat(change)
    if change and np.all(np.isfinite(post)):  # the days after it too few: the week fit was kept
        from dalek_assets.calibration.extrinsic import rotation_from_camera_angles

        R = rotation_from_camera_angles(post, np.asarray(row["rotation_ref"], float).reshape(3, 3))
        errors, frame = [float("nan")] * 3, [float(v) for v in post]
    in_force = reg.in_force(camera, "extrinsic", sunday)
    provenance = {
        "refit": {"camera": camera, "week": week.isoformat(),
                  "data_version": info.get("data_version"), "run_id": info.get("run_id"),
                  "calibration_used": row["calibration"], "n_aircraft": int(row["n_aircraft"]),
                  "n_points": int(row["n_points"]), "days": json.loads(row["days"] or "[]"),
                  "pairs": wh.source_of("extrinsic_refit_pairs", part),
                  "camera_frame_deg": frame,
                  "camera_frame_err_cluster_deg": [float(row[f"{a}_err_cluster_deg"])
                                                   for a in ("pitch", "yaw", "roll")],
                  "alarm": bool(row["alarm"]), "alarm_angles": row["alarm_angles"],
                  "change_day": change,
                  "orientation": "post-change split fit" if change and np.all(np.isfinite(post))
                  else ("post-change refit" if change else "week")},
        "replaces_in_force": f"e{in_force.version}",
    }
    center = reg.site_versions(camera)["extrinsic"]
    center_enu = -np.asarray(center.R).T @ np.asarray(center.translation, dtype=float)
    cal = new_extrinsic(camera, R, valid_from=valid_from or week, t=-R @ center_enu,
                        errors_deg=errors, rms_px=float(row["residual_rms_px"]),
                        provenance=provenance, note=note)
    return reg.add(cal)


def stale_after(reg, camera: int, since: date) -> dict[str, list[str]]:
    """Camera-days of the projecting tables that now have another calibration in force."""
    out = {}
    for table in STALE_TABLES:
        days = []
        for p in reg.warehouse.partitions(table):
            if int(p["camera"]) != camera or p["day"] < since:
                continue
            used = (reg.warehouse.partition_info(table, p) or {}).get("inputs", {}) or {}
            if used.get("calibration") != reg.label(camera, p["day"]):
                days.append(p["day"].isoformat())
        out[table] = days
    return out


def run_adopt(args) -> int:
    reg = _registry(args)
    try:
        saved = adopt(reg, args.camera, args.week, args.valid_from, args.note, args.force)
    except (ValueError, KeyError) as exc:
        print(f"dalek calibration adopt: {exc}")
        return 2
    stale = stale_after(reg, args.camera, saved.valid_from)
    doc = {**_summary(saved), "provenance": saved.provenance, "now_stale": stale}
    if args.json:
        print(json.dumps(doc, indent=1))
        return 0
    print(f"camera {saved.camera}: extrinsic v{saved.version} valid from {saved.valid_from} "
          f"(az {saved.az_deg:.3f}, el {saved.el_deg:.3f}, roll {saved.roll_deg:.3f} deg), "
          f"from the refit of week {args.week}; it replaces "
          f"{saved.provenance['replaces_in_force']}")
    for table, days in stale.items():
        if days:
            print(f"  {table}: {len(days)} camera-day(s) to re-materialize "
                  f"({days[0]} .. {days[-1]})")
    return 0
