"""MOTChallenge text files: ground truth and detections/hypotheses, read and written.

Paper, "Benchmark for SORT on the Synthetic Video Dataset": SORT is scored with the standard
MOTChallenge metrics (MOTA, MOTP, IDF1, ...), so the synthetic video dataset writes its truth,
and the tracking stage its detections and hypotheses, in MOTChallenge's comma-separated format:

* ground truth (``gt/gt.txt``): ``frame,id,x,y,w,h,conf,class,visibility``
* detections / tracker output: ``frame,id,x,y,w,h,conf,-1,-1,-1`` (id = -1 for raw detections;
  the three -1 are the unused world coordinates)

``frame`` is 1-based; (x, y) is the box's top-left corner, (w, h) its size, in this project's
pixel convention (OpenCV's: pixel centres at integer coordinates, so a box centred on the
projection (u, v) has x = u - w/2), not MOTChallenge's Matlab 1-based one. IoU-based scores do
not depend on that choice as long as truth and hypotheses share it, which they do here. In ground
truth ``conf`` is MOTChallenge's "consider" flag (1 = score this box, 0 = ignore it) and
``visibility`` the visible fraction in [0, 1].

Writing is deterministic (rows sorted by frame then id, fixed decimals, no "-0.000"), so equal
inputs give byte-identical files. Reading is tolerant: blank lines and ``#`` comments are skipped,
fields may be separated by commas and/or spaces, and any 6-10 columns are accepted (missing
trailing columns take MOTChallenge's defaults); a malformed line raises :class:`MOTFormatError`
naming the file and line number.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "CLASS_IDS",
    "CLASS_NAMES",
    "DET_COLUMNS",
    "GT_COLUMNS",
    "MOTFormatError",
    "read_mot",
    "write_mot",
]

#: Object classes of the Dalek pipeline (shared with the sky renderer and the tracking stage).
CLASS_IDS: dict[str, int] = {
    "airplane": 1,
    "bird": 2,
    "flock": 3,
    "cloud": 4,
    "leaf": 5,
    "moon": 6,
    "rotorcraft": 7,
}
CLASS_NAMES: dict[int, str] = {v: k for k, v in CLASS_IDS.items()}

GT_COLUMNS = ("frame", "id", "x", "y", "w", "h", "conf", "class", "visibility")
DET_COLUMNS = ("frame", "id", "x", "y", "w", "h", "conf")

_DECIMALS = 3
_SPLIT = re.compile(r"[,\s]+")
_INT_COLS = ("frame", "id", "class")


class MOTFormatError(ValueError):
    """A MOTChallenge file line that cannot be parsed (the message names file and line)."""


def _kind_of(rows, kind: str | None) -> str:
    if kind is not None:
        if kind not in ("gt", "det"):
            raise ValueError(f"kind must be 'gt' or 'det', got {kind!r}")
        return kind
    if isinstance(rows, pd.DataFrame):
        return "gt" if {"class", "visibility"} & set(rows.columns) else "det"
    raise ValueError("kind=None needs a DataFrame (or pass kind='gt' / 'det')")


def _as_frame(rows, kind: str) -> pd.DataFrame:
    """Rows (DataFrame, mappings or sequences in column order) -> DataFrame of ``kind``."""
    cols = GT_COLUMNS if kind == "gt" else DET_COLUMNS
    if isinstance(rows, pd.DataFrame):
        df = rows
    else:
        rows = list(rows)
        if rows and isinstance(rows[0], Mapping):
            df = pd.DataFrame(rows)
        else:
            allowed = {9} if kind == "gt" else {6, 7, 10}
            bad = {len(r) for r in rows} - allowed
            if bad:
                raise ValueError(f"{kind} rows need {sorted(allowed)} values each, got {bad}")
            width = min(len(cols), *(len(r) for r in rows)) if rows else len(cols)
            df = pd.DataFrame([tuple(r)[:width] for r in rows], columns=list(cols[:width]))
    defaults = {"conf": 1.0, "class": -1, "visibility": 1.0}
    out = {}
    for c in cols:
        if c in df.columns:
            out[c] = df[c].to_numpy()
        elif c in defaults:
            out[c] = np.full(len(df), defaults[c])
        else:
            raise ValueError(f"{kind} rows lack column {c!r}")
    return pd.DataFrame(out)


def _fmt(values: np.ndarray, decimals: int) -> list[str]:
    v = np.round(np.asarray(values, dtype=float), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    if not np.all(np.isfinite(v)):
        raise ValueError("MOT rows must be finite")
    return [f"{x:.{decimals}f}" for x in v.tolist()]


def _ints(values: np.ndarray, name: str) -> list[str]:
    v = np.asarray(values, dtype=float)
    if not np.all(v == np.round(v)):
        raise ValueError(f"MOT column {name!r} must hold integers")
    return [str(int(x)) for x in v.tolist()]


def write_mot(
    path: str | os.PathLike,
    rows: pd.DataFrame | Iterable[Sequence | Mapping],
    kind: str | None = None,
) -> Path:
    """Write ground truth (``kind='gt'``) or detections/hypotheses (``'det'``) to ``path``.

    ``rows``: a DataFrame with the columns of :data:`GT_COLUMNS` / :data:`DET_COLUMNS` (extra
    columns ignored; missing ``conf``/``class``/``visibility`` default to 1/-1/1), or mappings,
    or sequences in column order. ``kind=None`` infers it from a DataFrame's columns. Rows are
    sorted by (frame, id); boxes and scores get 3 decimals. The file is written atomically.
    """
    kind = _kind_of(rows, kind)
    df = _as_frame(rows, kind)
    frames = np.asarray(df["frame"], dtype=float)
    if len(df) and frames.min() < 1:
        raise ValueError("MOT frames are 1-based: got a frame < 1")
    order = np.lexsort((np.asarray(df["id"], dtype=float), frames))
    df = df.iloc[order]
    fields = [_ints(df["frame"], "frame"), _ints(df["id"], "id")]
    fields += [_fmt(df[c], _DECIMALS) for c in ("x", "y", "w", "h")]
    if kind == "gt":
        fields += [_ints(df["conf"], "conf"), _ints(df["class"], "class")]
        fields.append(_fmt(df["visibility"], _DECIMALS))
    else:
        fields.append(_fmt(df["conf"], _DECIMALS))
        fields += [["-1"] * len(df)] * 3
    text = "".join(",".join(parts) + "\n" for parts in zip(*fields, strict=True))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def _empty(kind: str) -> pd.DataFrame:
    cols = GT_COLUMNS if kind == "gt" else DET_COLUMNS
    return _typed(pd.DataFrame({c: np.zeros(0) for c in cols}))


def _typed(df: pd.DataFrame) -> pd.DataFrame:
    for c in df.columns:
        df[c] = df[c].astype(np.int64 if c in _INT_COLS else np.float64)
    return df


def read_mot(path: str | os.PathLike, kind: str = "auto") -> pd.DataFrame:
    """Read a MOTChallenge file into a DataFrame (int frame/id/class, float boxes).

    ``kind='gt'`` gives :data:`GT_COLUMNS` (missing conf/class/visibility -> 1/-1/1), ``'det'``
    gives :data:`DET_COLUMNS` (columns 8-10, the unused world coordinates, are dropped; missing
    conf -> 1). ``'auto'`` picks ``'gt'`` when the file's lines have 8 or 9 columns and ``'det'``
    for 6, 7 or 10 (MOT15-style 10-column ground truth therefore reads as 'det'). Frames must be
    integers >= 1; any other problem raises :class:`MOTFormatError` with the line number.
    """
    path = Path(path)
    rows: list[list[float]] = []
    linenos: list[int] = []
    widths: set[int] = set()
    with path.open() as fh:
        for lineno, raw in enumerate(fh, start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            parts = [p for p in _SPLIT.split(line) if p]
            if not 6 <= len(parts) <= 10:
                raise MOTFormatError(
                    f"{path}:{lineno}: expected 6-10 comma-separated values, got {len(parts)}: "
                    f"{line!r}"
                )
            try:
                vals = [float(p) for p in parts]
            except ValueError as exc:
                raise MOTFormatError(f"{path}:{lineno}: not a number ({exc}): {line!r}") from None
            if not all(np.isfinite(vals)):
                raise MOTFormatError(f"{path}:{lineno}: non-finite value: {line!r}")
            if vals[0] != int(vals[0]) or vals[1] != int(vals[1]) or vals[0] < 1:
                raise MOTFormatError(
                    f"{path}:{lineno}: frame must be an integer >= 1 and id an integer: {line!r}"
                )
            rows.append(vals)
            linenos.append(lineno)
            widths.add(len(vals))
    if kind == "auto":
        kind = "gt" if widths and widths <= {8, 9} else "det"
    elif kind not in ("gt", "det"):
        raise ValueError(f"kind must be 'auto', 'gt' or 'det', got {kind!r}")
    if kind == "gt":
        for vals, lineno in zip(rows, linenos, strict=True):
            if len(vals) >= 8 and vals[7] != int(vals[7]):
                raise MOTFormatError(f"{path}:{lineno}: class must be an integer, got {vals[7]}")
    if not rows:
        return _empty(kind)
    full = np.full((len(rows), 10), np.nan)
    for i, r in enumerate(rows):
        full[i, : len(r)] = r
    cols = GT_COLUMNS if kind == "gt" else DET_COLUMNS
    data = {c: full[:, i] for i, c in enumerate(cols)}
    defaults = {"conf": 1.0, "class": -1.0, "visibility": 1.0}
    for c, d in defaults.items():
        if c in data:
            data[c] = np.where(np.isnan(data[c]), d, data[c])
    return _typed(pd.DataFrame(data))
