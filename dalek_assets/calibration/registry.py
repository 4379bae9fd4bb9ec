"""Calibrations as versioned data: the ``calibrations`` table (paper, "Calibration").

The paper stores the intrinsic calibration "in the camera configuration file" and refits the
extrinsic rotation weekly from ADS-B aircraft ("Monitoring Camera Orientation Changes"). A
refit that is only ever a file edit loses which projections used which numbers, so every
calibration is a row of the warehouse table ``calibrations`` keyed by (camera, kind, version):

* kind ``intrinsic`` (K, distortion, image size) or ``extrinsic`` (rotation world ENU -> camera,
  translation, the (az, el, roll) it means, errors);
* version 0 of each kind is the site file (method ``site``), derived from it whenever it is read,
  so an edited site file is the new base (its rows are (re)written to the table by every
  ``add`` and by ``dalek calibration list``); later versions are added by ``dalek calibrate
  intrinsic`` and ``dalek calibration adopt`` and are never rewritten;
* ``valid_from`` (a local day): a calibration is a piecewise-constant function of time. On a day
  D the version **in force** is the one with the latest ``valid_from <= D``, the highest version
  among equal days (a later decision about the same day wins). So adopting the refit of an old
  week changes that period only, not the weeks after a newer adoption.

Version numbers are claimed under an exclusive lock on ``calibrations/.lock``, and each version is
its own Parquet file written atomically by the warehouse, so two adoptions never collide and a
reader never sees half a version. A stage that projects records :meth:`CalibrationRegistry.label`
(``"cam3:i0+e2"``) and the versions' content hash in its lineage, so adopting a calibration marks
exactly the partitions after its ``valid_from`` as changed.
"""

from __future__ import annotations

import getpass
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import UTC, date, datetime

import numpy as np
import pandas as pd

from dalek_assets.calibration.camera import CameraModel, moved_mask
from dalek_assets.calibration.rotation import orientation_from_rotation
from dalek_assets.warehouse.tables import CALIBRATIONS

__all__ = [
    "KINDS",
    "Calibration",
    "CalibrationRegistry",
    "new_extrinsic",
    "new_intrinsic",
]

KINDS = ("intrinsic", "extrinsic")
TABLE = "calibrations"
#: ``valid_from`` of the site file's versions: before any archive day.
SITE_VALID_FROM = date(1970, 1, 1)
_NAN = float("nan")


def _floats(values) -> tuple[float, ...]:
    if values is None:
        return ()
    return tuple(float(v) for v in np.asarray(values, dtype=float).reshape(-1))


@dataclass(frozen=True, eq=False)
class Calibration:
    """One version of one kind of a camera's calibration (a row of ``calibrations``)."""

    camera: int
    kind: str
    valid_from: date
    method: str
    version: int | None = None
    width: int | None = None
    height: int | None = None
    K: tuple[float, ...] = ()
    distortion: tuple[float, ...] = ()
    intrinsic_errors: tuple[float, ...] = ()
    rotation: tuple[float, ...] = ()
    translation: tuple[float, ...] = ()
    az_deg: float = _NAN
    el_deg: float = _NAN
    roll_deg: float = _NAN
    az_err_deg: float = _NAN
    el_err_deg: float = _NAN
    roll_err_deg: float = _NAN
    rms_px: float = _NAN
    provenance: dict = field(default_factory=dict)
    note: str = ""
    created_at: datetime | None = None
    created_by: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"calibration kind must be one of {KINDS}, not {self.kind!r}")
        if self.kind == "intrinsic" and (len(self.K) != 9 or not self.width or not self.height):
            raise ValueError("an intrinsic calibration needs K (3x3), width and height")
        if self.kind == "extrinsic" and len(self.rotation) != 9:
            raise ValueError("an extrinsic calibration needs a 3x3 rotation")

    @property
    def label(self) -> str:
        """``i<version>`` or ``e<version>``."""
        return f"{self.kind[0]}{self.version}"

    @property
    def R(self) -> np.ndarray:
        return np.asarray(self.rotation, dtype=float).reshape(3, 3)

    @property
    def K_matrix(self) -> np.ndarray:
        return np.asarray(self.K, dtype=float).reshape(3, 3)

    def content_hash(self) -> str:
        """Hash of the numbers a projection uses (not the provenance or timestamps)."""
        doc = [self.camera, self.kind, self.version, self.valid_from.isoformat(), self.width,
               self.height, self.K, self.distortion, self.rotation, self.translation]
        return hashlib.sha256(json.dumps(doc).encode()).hexdigest()[:12]

    def row(self) -> dict:
        """The ``calibrations`` data columns of this version."""
        return {
            "valid_from": self.valid_from, "method": self.method,
            "created_at": pd.Timestamp(self.created_at or datetime.now(UTC)),
            "created_by": self.created_by, "width": self.width, "height": self.height,
            "K": list(self.K), "distortion": list(self.distortion),
            "intrinsic_errors": list(self.intrinsic_errors), "rotation": list(self.rotation),
            "translation": list(self.translation), "az_deg": self.az_deg, "el_deg": self.el_deg,
            "roll_deg": self.roll_deg, "az_err_deg": self.az_err_deg,
            "el_err_deg": self.el_err_deg, "roll_err_deg": self.roll_err_deg,
            "rms_px": self.rms_px, "provenance": json.dumps(self.provenance, sort_keys=True,
                                                            default=str),
            "note": self.note,
        }

    @classmethod
    def from_row(cls, row) -> Calibration:
        def tup(v):
            return () if v is None else _floats(list(v))

        def num(v):
            return _NAN if v is None or pd.isna(v) else float(v)

        def opt_int(v):
            return None if v is None or pd.isna(v) else int(v)

        created = row["created_at"]
        return cls(
            camera=int(row["camera"]), kind=str(row["kind"]), version=int(row["version"]),
            valid_from=pd.Timestamp(row["valid_from"]).date(), method=str(row["method"]),
            width=opt_int(row["width"]), height=opt_int(row["height"]), K=tup(row["K"]),
            distortion=tup(row["distortion"]), intrinsic_errors=tup(row["intrinsic_errors"]),
            rotation=tup(row["rotation"]), translation=tup(row["translation"]),
            az_deg=num(row["az_deg"]), el_deg=num(row["el_deg"]), roll_deg=num(row["roll_deg"]),
            az_err_deg=num(row["az_err_deg"]), el_err_deg=num(row["el_err_deg"]),
            roll_err_deg=num(row["roll_err_deg"]), rms_px=num(row["rms_px"]),
            provenance=json.loads(row["provenance"] or "{}"), note=str(row["note"] or ""),
            created_at=None if pd.isna(created) else pd.Timestamp(created).to_pydatetime(),
            created_by=str(row["created_by"] or ""),
        )


def new_intrinsic(camera: int, K, dist, width: int, height: int, *, valid_from: date,
                  rms_px: float = _NAN, errors=None, method: str = "chessboard",
                  provenance: dict | None = None, note: str = "") -> Calibration:
    """An intrinsic calibration to :meth:`CalibrationRegistry.add` (version assigned there)."""
    return Calibration(camera=int(camera), kind="intrinsic", valid_from=valid_from,
                       method=method, width=int(width), height=int(height), K=_floats(K),
                       distortion=_floats(dist), intrinsic_errors=_floats(errors),
                       rms_px=float(rms_px), provenance=dict(provenance or {}), note=note)


def new_extrinsic(camera: int, R, *, valid_from: date, t=(0.0, 0.0, 0.0), errors_deg=None,
                  rms_px: float = _NAN, method: str = "adsb-refit",
                  provenance: dict | None = None, note: str = "") -> Calibration:
    """An extrinsic calibration (rotation world ENU -> camera, translation in m); ``errors_deg``
    are the (az, el, roll) errors where defined."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    az, el, roll = orientation_from_rotation(R)
    err = list(errors_deg) if errors_deg is not None else [_NAN] * 3
    return Calibration(camera=int(camera), kind="extrinsic", valid_from=valid_from,
                       method=method, rotation=_floats(R), translation=_floats(t),
                       az_deg=float(az), el_deg=float(el), roll_deg=float(roll),
                       az_err_deg=float(err[0]), el_err_deg=float(err[1]),
                       roll_err_deg=float(err[2]), rms_px=float(rms_px),
                       provenance=dict(provenance or {}), note=note)


class CalibrationRegistry:
    """The ``calibrations`` table of a warehouse, with the site file as version 0."""

    def __init__(self, warehouse, site):
        self.warehouse = warehouse
        self.site = site
        self._stored: list[Calibration] | None = None
        self._models: dict[tuple, CameraModel] = {}

    # ------------------------------------------------------------------ the site file
    def _site_hash(self) -> str:
        return hashlib.sha256(self.site.source.read_bytes()).hexdigest()[:12]

    def site_versions(self, camera: int) -> dict[str, Calibration]:
        """Version 0 of each kind: the site file's numbers for ``camera``."""
        cfg = self.site.camera(int(camera))
        model = CameraModel.from_config(cfg, self.site)
        prov = {"site_file": str(self.site.source), "site_sha256": self._site_hash()}
        intr = replace(new_intrinsic(cfg.id, cfg.K, cfg.distortion, cfg.width, cfg.height,
                                     valid_from=SITE_VALID_FROM, method="site",
                                     provenance=prov), version=0)
        extr = replace(new_extrinsic(cfg.id, model.R, t=model.t, valid_from=SITE_VALID_FROM,
                                     method="site", provenance=prov), version=0,
                       az_deg=float(cfg.azimuth_deg), el_deg=float(cfg.elevation_deg),
                       roll_deg=float(cfg.roll_deg))
        return {"intrinsic": intr, "extrinsic": extr}

    def sync_site(self) -> list[str]:
        """Write (or rewrite, when the site file changed) the version-0 rows, so the DuckDB
        view lists them; returns what was written."""
        written = []
        for camera in self.site.camera_ids:
            for kind, cal in self.site_versions(camera).items():
                part = {"camera": camera, "kind": kind, "version": 0}
                try:
                    old = self.warehouse.read_partition(TABLE, part)
                    same = json.loads(old["provenance"].iloc[0]).get("site_sha256") == \
                        cal.provenance["site_sha256"]
                except FileNotFoundError:
                    same = False
                if not same:
                    self._write(cal)
                    written.append(f"cam{camera}:{cal.label}")
        return written

    # ------------------------------------------------------------------ stored versions
    def _write(self, cal: Calibration) -> None:
        from dalek_assets.warehouse.store import Lineage

        part = {"camera": cal.camera, "kind": cal.kind, "version": cal.version}
        lin = Lineage(run_id="", code_version=f"calibrations:{cal.method}")
        self.warehouse.write_partition(TABLE, pd.DataFrame([cal.row()])[CALIBRATIONS.names],
                                       part, lin)
        self._stored = None
        self._models.clear()

    def stored(self) -> list[Calibration]:
        """Every version written to the table (version 0 rows excluded: they are derived)."""
        if self._stored is None:
            out = []
            for part in self.warehouse.partitions(TABLE):
                if int(part["version"]) == 0:
                    continue
                df = self.warehouse.read_partition(TABLE, part)
                out.extend(Calibration.from_row(r) for r in df.to_dict("records"))
            self._stored = sorted(out, key=lambda c: (c.camera, c.kind, c.version))
        return self._stored

    def versions(self, camera: int | None = None, kind: str | None = None) -> list[Calibration]:
        """Version 0 (the site file) and every stored version, by (camera, kind, version)."""
        cams = self.site.camera_ids if camera is None else [int(camera)]
        out = []
        for c in cams:
            base = self.site_versions(c)
            for k in (KINDS if kind is None else (kind,)):
                out.append(base[k])
                out.extend(v for v in self.stored() if v.camera == c and v.kind == k)
        return out

    def get(self, camera: int, kind: str, version: int) -> Calibration:
        for v in self.versions(camera, kind):
            if v.version == int(version):
                return v
        raise KeyError(f"camera {camera} has no {kind} calibration version {version}")

    def in_force(self, camera: int, kind: str, day: date) -> Calibration:
        """The version of ``kind`` valid on local ``day`` (see the module docstring)."""
        valid = [v for v in self.versions(camera, kind) if v.valid_from <= day]
        return max(valid, key=lambda v: (v.valid_from, v.version))

    @contextmanager
    def _lock(self) -> Iterator[None]:
        """``calibrations/.lock``; in object storage it holds on one host only (S3 has no lock),
        so adopt calibrations from one host there."""
        with self.warehouse.lock(f"{TABLE}/.lock"):
            yield

    def add(self, cal: Calibration, created_by: str | None = None) -> Calibration:
        """Store ``cal`` as the next version of its camera and kind; returns it numbered."""
        if int(cal.camera) not in self.site.camera_ids:
            raise ValueError(f"camera {cal.camera} is not in the site file")
        with self._lock():
            self._stored = None
            self.sync_site()
            numbers = [v.version for v in self.stored()
                       if v.camera == cal.camera and v.kind == cal.kind]
            version = max(numbers, default=0) + 1
            saved = replace(cal, version=version, created_at=datetime.now(UTC),
                            created_by=created_by or _user())
            self._write(saved)
        return saved

    # ------------------------------------------------------------------ models in force
    def label(self, camera: int, day: date) -> str:
        """``cam<id>:i<v>+e<v>@<hash>``: which versions a stage used on ``day``."""
        i = self.in_force(camera, "intrinsic", day)
        e = self.in_force(camera, "extrinsic", day)
        h = hashlib.sha256((i.content_hash() + e.content_hash()).encode()).hexdigest()[:8]
        return f"cam{int(camera)}:{i.label}+{e.label}@{h}"

    def camera_model(self, camera: int, day: date) -> tuple[CameraModel, str]:
        """The camera as calibrated on ``day`` and its :meth:`label`. The treeline mask (drawn
        in the site file's image) is moved with any change of rotation from the site file, as
        the trees stay where they are when the camera turns."""
        i = self.in_force(camera, "intrinsic", day)
        e = self.in_force(camera, "extrinsic", day)
        key = (int(camera), i.version, e.version, i.content_hash(), e.content_hash())
        if key not in self._models:
            cfg = self.site.camera(int(camera))
            site_model = CameraModel.from_config(cfg, self.site)
            model = replace(site_model, K=i.K_matrix, dist=np.asarray(i.distortion),
                            width=i.width, height=i.height, mask_array=None)
            if e.version != 0:
                model = model.with_rotation(e.R)
            if i.version != 0 or e.version != 0:
                model = model.with_mask(moved_mask(site_model, model))
            self._models[key] = model
        return self._models[key], self.label(camera, day)


def _user() -> str:
    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no passwd entry in some containers
        return os.environ.get("USER", "unknown")
