"""``dalek review export DIR [--camera C --day D]`` and ``dalek review import FILE``.

The manual examination of the flagged trajectories (paper, "Manual Examination of
High-Sinuosity Trajectories"): export writes the daily summary images and the CSV to fill in;
import validates the filled CSV as a whole and appends it to the ``review`` table
(:mod:`dalek_assets.census.review`). Wire with ``add_arguments(sub.add_parser("review", ...))``;
each sub-command's ``func`` is :func:`run`.
"""

from __future__ import annotations

import argparse
from datetime import date

from dalek_assets.paths import default_warehouse

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="review_command", required=True)
    p = sub.add_parser("export", help="daily summary images + a CSV of flagged trajectories")
    p.add_argument("dir", help="folder to write the images and review.csv into")
    p.add_argument("--camera", type=int, default=None)
    p.add_argument("--day", type=date.fromisoformat, default=None, help="local day YYYY-MM-DD")
    p.add_argument("--no-images", action="store_true", help="write the CSV only")
    p.add_argument("--warehouse", default=str(default_warehouse()))
    p.set_defaults(func=run)
    p = sub.add_parser("import", help="validate a filled review CSV and store its labels")
    p.add_argument("file")
    p.add_argument("--reviewer", default=None,
                   help="who reviewed (for rows whose reviewer column is empty)")
    p.add_argument("--warehouse", default=str(default_warehouse()))
    p.add_argument("--no-record", action="store_true",
                   help="do not record the import as a materialization of the `review` asset "
                        "in the project's Dagster instance")
    p.set_defaults(func=run)


def _record(res) -> None:
    """A materialization of the external ``review`` asset in the project's instance (or
    ``$DAGSTER_HOME``'s), so the UI shows ``outlier_limit`` as stale after new labels."""
    import dagster as dg

    from dalek_assets.instance import project_instance

    with project_instance() as instance:
        instance.report_runless_asset_event(dg.AssetMaterialization(
            asset_key="review", description="dalek review import",
            metadata={"batch": res.batch, "stored": res.stored, "unchanged": res.unchanged,
                      "not_reviewed": res.not_reviewed, "automatic": res.automatic,
                      "categories": dg.MetadataValue.json(res.categories)}))


def run(args: argparse.Namespace) -> int:
    from dalek_assets.census import review
    from dalek_assets.warehouse.store import Warehouse

    wh = Warehouse(args.warehouse)
    if args.review_command == "export":
        try:
            res = review.export_review(wh, args.dir, camera=args.camera, day=args.day,
                                       images=not args.no_images)
        except FileNotFoundError as e:
            print(f"dalek review export: {e}")
            return 1
        if res.csv_path is None:
            print("no flagged trajectories for that selection: nothing written")
            return 0
        for path in res.images:
            print(f"wrote {path}")
        print(f"wrote {res.csv_path}: {res.rows} flagged trajectories "
              f"({res.labelled} with a label in force, {res.prefilled} pre-filled 'airplane' "
              "from ADS-B matches, automatic)")
        print("fill in 'category' (" + ", ".join(review.CATEGORIES) + "), then: "
              f"dalek review import {res.csv_path} --reviewer NAME")
        return 0
    try:
        res = review.import_review(wh, args.file, reviewer=args.reviewer)
    except review.ReviewFileError as e:
        print(f"dalek review import: {args.file} refused, nothing stored "
              f"({len(e.errors)} error(s)):")
        for line in e.errors:
            print(f"  {line}")
        return 2
    except (FileNotFoundError, UnicodeDecodeError) as e:
        print(f"dalek review import: {e}")
        return 2
    print(res.summary())
    if not res.already_imported and not args.no_record:
        try:
            _record(res)
        except Exception as e:  # the labels are stored; the UI's lineage is a convenience
            print(f"warning: the import was not recorded in the Dagster instance: {e}")
    return 0
