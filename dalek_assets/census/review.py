"""The review queue: a CSV of flagged trajectories for a person to label, and its import.

Paper, "Manual Examination of High-Sinuosity Trajectories": every trajectory flagged by the
high-sinuosity criterion is looked at by a person and put in one of the categories of
fig:orientation (:data:`CATEGORIES`); the count of "ambiguous" ones is the counting experiment's
N_s^obs ("Likelihood Analysis").

- :func:`export_review` writes, per camera-day of ``flagged_trajectories``, the two daily summary
  images (:mod:`dalek_assets.census.review_images`) and one CSV to fill in (:data:`CSV_COLUMNS`).
  A trajectory already labelled shows its label in force; otherwise one with an ADS-B match
  (``adsb_matches`` rows with its ``track_id`` and ``matched``) is pre-filled "airplane" with the
  callsign and ``automatic`` true.
- :func:`import_review` validates the whole file before anything is stored (all-or-nothing):
  see :func:`validate_file`. A valid file becomes one new partition of the append-only ``review``
  table (key ``batch`` = import time + the file's content hash), written atomically by
  :meth:`Warehouse.write_partition`. Earlier batches are never touched, so a changed label is a
  new row and the history stays; the label in force is the latest (:func:`labels_in_force`).
  Rows with an empty category are "not reviewed yet" and skipped; rows identical to the label in
  force (category, callsign, automatic, note) are skipped as unchanged, so re-exporting and
  re-importing does not pile up copies. Importing a file whose content hash (file bytes and the
  ``--reviewer`` default) is already a batch stores nothing: the batch is already there.
- ``automatic`` is stored true only for "airplane": a person who changes a pre-filled airplane
  to anything else makes it a manual label (automatic false) whatever the column says, and
  its reviewer is ``--reviewer`` (the line is refused without one), never the pre-filled "ads-b".
- A changed label whose reviewer column still names who gave the label in force is credited to
  ``--reviewer`` when one is given (the export fills the column in for context).
- Concurrent reviews: the export records, per row, the batch of the label in force
  (``in_force_batch``). A row that changes a label is refused when the label in force has
  changed since the export (someone else's later import would otherwise be silently undone);
  export again. A CSV without the column (made by hand) is not checked.
"""

from __future__ import annotations

import csv
import hashlib
import io
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import UTC, date, datetime
from pathlib import Path

import pandas as pd

from dalek_assets.ids import BLOCK
from dalek_assets.warehouse.store import Lineage, Warehouse
from dalek_assets.warehouse.tables import REVIEW

__all__ = ["CATEGORIES", "CSV_COLUMNS", "ExportResult", "ImportResult", "ReviewFileError",
           "export_review", "import_review", "labels_in_force", "review_history",
           "validate_file"]

#: The paper's categories (fig:orientation), as stored (lower case).
CATEGORIES = ("leaf", "moon", "clouds", "airplane", "birds", "flocks", "rotorcraft", "ambiguous")
#: Columns of the exported CSV. Import needs REQUIRED; the others are optional, and the
#: informative ones (short_id ... summary_image) are not stored.
CSV_COLUMNS = ("trajectory_id", "camera", "day", "short_id", "band", "metric", "value",
               "category", "callsign", "automatic", "reviewer", "note", "points_image",
               "summary_image", "in_force_batch")
REQUIRED = ("trajectory_id", "camera", "day", "category")
AUTOMATIC_REVIEWER = "ads-b"
CSV_NAME = "review.csv"
_TRUE, _FALSE = {"true", "1", "yes", "y", "t"}, {"false", "0", "no", "n", "f", ""}
_LABEL = ("category", "callsign", "automatic", "note")


class ReviewFileError(ValueError):
    """A review CSV that cannot be imported; ``errors``: one line each, naming the CSV line."""

    def __init__(self, path, errors: list[str]):
        self.errors = errors
        super().__init__(f"{path}: {len(errors)} error(s), nothing stored:\n" + "\n".join(errors))


@dataclass
class ExportResult:
    csv_path: Path | None
    rows: int
    prefilled: int  # automatic airplanes from ADS-B
    labelled: int  # with a label already in force
    images: list[Path] = field(default_factory=list)


@dataclass
class ImportResult:
    batch: str
    stored: int
    not_reviewed: int
    unchanged: int
    automatic: int
    already_imported: bool = False
    categories: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        if self.already_imported:
            return (f"already imported as batch {self.batch} (same content): nothing stored")
        cats = ", ".join(f"{k} {v}" for k, v in sorted(self.categories.items())) or "none"
        return (f"batch {self.batch}: {self.stored} labels stored ({cats}; {self.automatic} "
                f"automatic), {self.unchanged} unchanged (same as the label in force, skipped), "
                f"{self.not_reviewed} not reviewed yet (empty category, skipped)")


# ----------------------------------------------------------------------------- reading
def _id_camera_day(tid: int) -> tuple[int, date]:
    """Camera and local day that a trajectory id encodes (``dalek_assets.ids``)."""
    return tid // 10**15, datetime.strptime(str((tid // BLOCK) % 10**8), "%Y%m%d").date()


def _review_rows(wh: Warehouse) -> pd.DataFrame:
    frames = [wh.read_partition("review", p) for p in wh.partitions("review")]
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=["batch", *REVIEW.names])
    df = pd.concat(frames, ignore_index=True)
    return df.sort_values(["reviewed_at", "batch", "line"], kind="stable").reset_index(drop=True)


def labels_in_force(wh: Warehouse) -> pd.DataFrame:
    """One row per labelled trajectory: its latest label (``review`` columns and ``batch``)."""
    df = _review_rows(wh)
    return df.groupby("trajectory_id", sort=True).tail(1).sort_values(
        "trajectory_id").reset_index(drop=True)


def review_history(wh: Warehouse, trajectory_id: int) -> pd.DataFrame:
    """Every label a trajectory was given, oldest first (the last is the one in force)."""
    df = _review_rows(wh)
    return df[df["trajectory_id"] == int(trajectory_id)].reset_index(drop=True)


def _adsb_callsigns(wh: Warehouse, camera: int, day: date) -> dict[int, str]:
    """track_id -> its most frequent callsign over its matched ADS-B frames."""
    part = {"camera": camera, "day": day}
    if not wh.has_partition("adsb_matches", part):
        return {}
    m = wh.read_partition("adsb_matches", part, columns=["track_id", "callsign", "matched"])
    m = m[m["matched"].fillna(False).astype(bool) & m["track_id"].notna()]
    out = {}
    for tid, g in m.groupby("track_id"):
        calls = g["callsign"].fillna("").str.strip()
        calls = calls[calls != ""]
        out[int(tid)] = calls.value_counts().index[0] if len(calls) else ""
    return out


# ----------------------------------------------------------------------------- export
def export_review(wh: Warehouse, out_dir, camera: int | None = None, day: date | None = None,
                  images: bool = True) -> ExportResult:
    """Write ``review.csv`` and each camera-day's two images for the flagged trajectories."""
    from dalek_assets.census.review_images import image_names, render_camera_day, short_id

    out_dir = Path(out_dir)
    if not wh.has_partition("flagged_trajectories", {}):
        raise FileNotFoundError("flagged_trajectories is not in the warehouse: materialize it "
                                "first (the census, its density and threshold)")
    flagged = wh.read_partition("flagged_trajectories", {})
    if camera is not None:
        flagged = flagged[flagged["camera"] == int(camera)]
    if day is not None:
        flagged = flagged[flagged["day"] == day]
    if flagged.empty:
        return ExportResult(None, 0, 0, 0)
    flagged = flagged.sort_values(["camera", "day", "trajectory_id"])
    in_force = labels_in_force(wh).set_index("trajectory_id")
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, written, prefilled, labelled = [], [], 0, 0
    for (cam, d), g in flagged.groupby(["camera", "day"], sort=True):
        cam = int(cam)
        points_png, summary_png = image_names(cam, d)
        if images:
            s = render_camera_day(wh, cam, d, g["trajectory_id"], out_dir)
            written += [s.points_png, s.summary_png]
        adsb = _adsb_callsigns(wh, cam, d)
        for r in g.itertuples():
            tid = int(r.trajectory_id)
            row = {"trajectory_id": tid, "camera": cam, "day": d.isoformat(),
                   "short_id": short_id(tid), "band": r.band, "metric": r.metric,
                   "value": f"{r.value:.4f}", "category": "", "callsign": "",
                   "automatic": "", "reviewer": "", "note": "",
                   "points_image": points_png, "summary_image": summary_png,
                   "in_force_batch": ""}
            if tid in in_force.index:
                lab = in_force.loc[tid]
                row.update(category=lab["category"], callsign=lab["callsign"] or "",
                           automatic="true" if lab["automatic"] else "false",
                           reviewer=lab["reviewer"] or "", note=lab["note"] or "",
                           in_force_batch=lab["batch"])
                labelled += 1
            elif tid in adsb:
                row.update(category="airplane", callsign=adsb[tid], automatic="true",
                           reviewer=AUTOMATIC_REVIEWER, note="ADS-B match")
                prefilled += 1
            rows.append(row)
    csv_path = out_dir / CSV_NAME
    pd.DataFrame(rows, columns=list(CSV_COLUMNS)).to_csv(csv_path, index=False)
    return ExportResult(csv_path, len(rows), prefilled, labelled, written)


# ----------------------------------------------------------------------------- import
def _known_ids(wh: Warehouse, camera_days) -> set[int]:
    known: set[int] = set()
    for cam, d in camera_days:
        part = {"camera": cam, "day": d}
        if wh.has_partition("trajectories", part):
            known |= set(wh.read_arrow("trajectories", part, columns=["track_id"])
                         .column(0).to_pylist())
    return known


def _parse_row(values: dict[str, str], n: int, default_reviewer: str | None, errors) -> dict | None:
    """One CSV record -> a ``review`` row (or None for an empty category); errors appended."""
    bad = len(errors)
    try:
        tid = int(values["trajectory_id"])
        cam_of_id, day_of_id = _id_camera_day(tid)
    except ValueError:
        errors.append(f"line {n}: trajectory_id {values['trajectory_id']!r} is not a "
                      "trajectory id")
        return None
    try:
        camera = int(values["camera"])
        if camera != cam_of_id:
            errors.append(f"line {n}: camera {camera} but trajectory {tid} is camera {cam_of_id}")
    except ValueError:
        errors.append(f"line {n}: camera {values['camera']!r} is not an integer")
    try:
        day = date.fromisoformat(values["day"])
        if day != day_of_id:
            errors.append(f"line {n}: day {day} but trajectory {tid} is of {day_of_id}")
    except ValueError:
        errors.append(f"line {n}: day {values['day']!r} is not a date (YYYY-MM-DD)")
    sid = values.get("short_id", "")
    if sid and sid != str(tid % BLOCK):
        errors.append(f"line {n}: short_id {sid} does not match trajectory {tid} "
                      f"({tid % BLOCK}): a row moved?")
    automatic = values.get("automatic", "").lower()
    if automatic not in _TRUE | _FALSE:
        errors.append(f"line {n}: automatic {values['automatic']!r} is not true/false")
    category = values["category"].lower()
    if category and category not in CATEGORIES:
        errors.append(f"line {n}: unknown category {values['category']!r} "
                      f"(one of {', '.join(CATEGORIES)})")
    reviewer = values.get("reviewer", "") or default_reviewer or ""
    automatic_ok = automatic in _TRUE and category == "airplane"
    if automatic_ok and not reviewer:
        reviewer = AUTOMATIC_REVIEWER
    elif not automatic_ok and reviewer == AUTOMATIC_REVIEWER:
        # a person changed an ADS-B pre-fill: the label is theirs, not "ads-b"'s
        reviewer = default_reviewer or ""
    if category and not reviewer:
        errors.append(f"line {n}: no reviewer (fill the column or pass --reviewer)")
    if len(errors) > bad or not category:
        return {"trajectory_id": tid, "category": ""}
    return {"trajectory_id": tid, "camera": cam_of_id, "day": day_of_id, "category": category,
            "callsign": values.get("callsign", ""), "automatic": automatic_ok,
            "reviewer": reviewer, "note": values.get("note", ""), "line": n,
            "_exported_batch": values.get("in_force_batch")}


def validate_file(wh: Warehouse, path, reviewer: str | None = None) -> tuple[list[dict], int]:
    """Check the whole file; returns (labelled rows, rows with an empty category).

    Errors (each naming its CSV line; line 1 is the header): a missing required column or an
    unknown one, a record with the wrong number of fields, a trajectory id that is not an
    integer id or not in the warehouse's ``trajectories``, a camera or day that is malformed or
    not the id's own, a short_id that is not the id's, an unknown category, an ``automatic``
    that is not true/false, a labelled row without a reviewer (column or ``reviewer``), and a
    trajectory on more than one line (every line named). Raises :class:`ReviewFileError`.
    """
    text = Path(path).read_text(encoding="utf-8-sig")
    reader = csv.reader(io.StringIO(text, newline=""))
    errors: list[str] = []
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ReviewFileError(path, ["line 1: empty file (no header)"]) from None
    missing = [c for c in REQUIRED if c not in header]
    unknown = [c for c in header if c not in CSV_COLUMNS]
    dup_cols = sorted({c for c in header if header.count(c) > 1})
    if missing or unknown or dup_cols:
        msg = "line 1: " + "; ".join(
            [f"missing column(s) {', '.join(missing)}"] * bool(missing)
            + [f"unknown column(s) {', '.join(unknown)}"] * bool(unknown)
            + [f"repeated column(s) {', '.join(dup_cols)}"] * bool(dup_cols))
        raise ReviewFileError(path, [msg])
    parsed: list[dict] = []
    lines_of: dict[int, list[int]] = defaultdict(list)
    start = 2
    for record in reader:
        n, start = start, reader.line_num + 1
        if not any(v.strip() for v in record):
            continue  # a blank line
        if len(record) != len(header):
            errors.append(f"line {n}: {len(record)} fields, the header has {len(header)}")
            continue
        row = _parse_row({h: v.strip() for h, v in zip(header, record, strict=True)}, n,
                         reviewer, errors)
        if row is not None:
            lines_of[row["trajectory_id"]].append(n)
            row["_line"] = n
            parsed.append(row)
    for tid, lines in lines_of.items():
        if len(lines) > 1:
            errors.append(f"lines {', '.join(map(str, lines))}: trajectory {tid} appears "
                          f"{len(lines)} times (one row per trajectory)")
    known = _known_ids(wh, sorted({_id_camera_day(t) for t in lines_of}))
    for row in parsed:
        if row["trajectory_id"] not in known:
            errors.append(f"line {row['_line']}: unknown trajectory id {row['trajectory_id']} "
                          "(not in the warehouse's trajectories)")
    if errors:
        errors.sort(key=lambda e: int(e.split()[1].rstrip(":,")))
        raise ReviewFileError(path, errors)
    labelled = [r for r in parsed if r["category"]]
    return labelled, len(parsed) - len(labelled)


def _same(stored, new) -> bool:
    if isinstance(new, bool):
        return bool(stored) == new
    return ("" if stored is None or pd.isna(stored) else str(stored)) == new


def _content_hash(path, reviewer: str | None) -> str:
    h = hashlib.sha256(Path(path).read_bytes())
    h.update(b"\0reviewer=" + (reviewer or "").encode())
    return h.hexdigest()[:12]


def import_review(wh: Warehouse, path, reviewer: str | None = None,
                  now: datetime | None = None) -> ImportResult:
    """Validate ``path`` (:func:`validate_file`) and append its labels as one ``review`` batch."""
    rows, not_reviewed = validate_file(wh, path, reviewer)
    digest = _content_hash(path, reviewer)
    for p in wh.partitions("review"):
        if p["batch"].endswith("-" + digest):
            return ImportResult(p["batch"], 0, not_reviewed, 0, 0, already_imported=True)
    now = now or datetime.now(UTC)
    batch = f"{now:%Y%m%dT%H%M%S}Z-{digest}"
    in_force = labels_in_force(wh).set_index("trajectory_id")
    new, conflicts = [], []
    for r in rows:
        tid, exported = r["trajectory_id"], r.pop("_exported_batch", None)
        old = in_force.loc[tid] if tid in in_force.index else None
        if old is not None and all(_same(old[k], r[k]) for k in _LABEL):
            continue
        current = "" if old is None else str(old["batch"])
        if exported is not None and exported != current:  # None: a CSV without the column
            conflicts.append(
                f"line {r['_line']}: trajectory {tid} was labelled {old['category']!r} by "
                f"{old['reviewer']} (batch {current}) after this file was exported "
                f"(from {exported or 'no label'}): export again and redo this row"
                if old is not None else
                f"line {r['_line']}: trajectory {tid} had a label when this file was exported "
                f"(batch {exported}) and has none now: export again")
        if (old is not None and reviewer and not r["automatic"]
                and r["reviewer"] == old["reviewer"] != reviewer):
            r["reviewer"] = reviewer  # the exported column named who gave the old label
        new.append(r)
    if conflicts:
        raise ReviewFileError(path, conflicts)
    df = pd.DataFrame(new, columns=[*REVIEW.names, "_line"]).drop(columns="_line")
    df["reviewed_at"] = pd.Timestamp(now)
    df["source_file"] = str(Path(path).resolve())
    wh.write_partition("review", df, {"batch": batch},
                       Lineage(run_id=f"review-import-{batch}", code_version="review:csv"),
                       inputs={"file": digest})
    return ImportResult(batch, len(df), not_reviewed, len(rows) - len(df),
                        int(df["automatic"].sum()) if len(df) else 0,
                        categories=df["category"].value_counts().to_dict())
