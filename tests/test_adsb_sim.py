"""Simulated OpenSky state vectors (paper, "ADS-B-Derived Real-World Dataset"): the faults the
paper quotes, honest latency, the real sample's file format, and the aircraft database."""

from __future__ import annotations

import csv
import gzip
from datetime import UTC, date, datetime, time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dalek_assets.calibration.geodesy import site_frame
from dalek_assets.site import load_site
from dalek_assets.synthetic.adsb import (
    AIRCRAFT_DB_COLUMNS,
    STATE_VECTOR_COLUMNS,
    AdsbFaults,
    adsb_state_vectors,
    read_state_vector_files,
    write_aircraft_database,
    write_state_vector_files,
)
from dalek_assets.synthetic.aircraft_types import KT
from dalek_assets.synthetic.traffic import simulate_flights

SITE = load_site()
DAY = date(2024, 1, 16)
SAMPLE = Path(__file__).resolve().parents[2] / "shared" / "data" / "opensky"
SAMPLE_FILES = sorted(SAMPLE.glob("states_*.csv.gz"))
REAL_DB_HEADER = (
    "icao24,registration,manufacturericao,manufacturername,model,typecode,serialnumber,"
    "linenumber,icaoaircrafttype,operator,operatorcallsign,operatoricao,operatoriata,owner,"
    "testreg,registered,reguntil,status,built,firstflightdate,seatconfiguration,engines,modes,"
    "adsb,acars,notes,categoryDescription"
)
needs_sample = pytest.mark.skipif(not SAMPLE_FILES, reason="shared OpenSky sample not present")


@pytest.fixture(scope="module")
def flights():
    return simulate_flights(SITE, DAY, seed=0)


@pytest.fixture(scope="module")
def vectors(flights) -> pd.DataFrame:
    return adsb_state_vectors(flights, seed=0)


def _evening(flights):
    """Flights starting 17:00-18:00 local: a small, busy slice for the file tests."""
    a = datetime.combine(DAY, time(17), tzinfo=SITE.tz).timestamp()
    return [f for f in flights if a <= f.start < a + 3600]


def test_columns_and_dtypes(vectors):
    assert tuple(vectors.columns) == STATE_VECTOR_COLUMNS
    assert vectors["time"].dtype == np.int64
    for c in ("lat", "lon", "velocity", "heading", "vertrate", "baroaltitude", "geoaltitude",
              "lastposupdate", "lastcontact"):
        assert vectors[c].dtype == np.float64, c
    for c in ("onground", "alert", "spi"):
        assert vectors[c].dtype == bool
    assert vectors["callsign"].dropna().str.len().eq(8).all()
    assert vectors["squawk"].dropna().str.fullmatch("[0-7]{4}").all()
    assert vectors["icao24"].str.fullmatch("[0-9a-f]{6}").all()
    keys = vectors[["time", "icao24"]]
    assert keys.equals(keys.sort_values(["time", "icao24"], kind="stable"))


def test_fault_statistics(vectors):
    """Over a day: 13 % +- 3 % of intervals > 2 s, 0.2 +- 0.05 s latency, ~1 % duplicates."""
    dup = vectors.duplicated()
    assert 0.005 < dup.mean() < 0.02
    rows = vectors[~dup]
    dt = rows.groupby("icao24")["time"].diff().dropna()
    frac = float((dt > 2).mean())
    latency = float((rows["time"] - rows["lastposupdate"]).mean())
    print(f"\n{len(vectors)} state vectors, intervals > 2 s: {frac:.3f}, mean latency "
          f"{latency:.3f} s, duplicates {dup.mean():.4f}")
    assert abs(frac - 0.13) <= 0.03
    assert abs(latency - 0.2) <= 0.05
    assert dt.max() <= 10 and dt.min() >= 1
    assert (rows["lastcontact"] >= rows["lastposupdate"]).all()
    assert (rows["lastcontact"] <= rows["time"]).all()
    air = rows[~rows["onground"]]
    for c, lo, hi in (("callsign", 0.01, 0.06), ("squawk", 0.01, 0.06), ("vertrate", 0.02, 0.1),
                      ("velocity", 0.003, 0.04), ("geoaltitude", 0.2, 0.5)):
        assert lo < air[c].isna().mean() < hi, c
    ground = rows[rows["onground"]]
    assert len(ground) > 100
    assert ground["baroaltitude"].isna().all() and ground["geoaltitude"].isna().all()
    assert 0.2 < ground["velocity"].notna().mean() < 0.6


def test_position_is_true_at_lastposupdate(flights, vectors):
    """Latency is honest: interpolating the truth at lastposupdate reproduces the report (to
    its 6-decimal rounding); at ``time`` it is off by the distance flown in the latency."""
    by_icao = {f.icao24: f for f in flights}
    frame = site_frame(SITE)
    sample = vectors.drop_duplicates().sample(3000, random_state=1)
    err_pos, err_time = [], []
    for icao, grp in sample.groupby("icao24"):
        f = by_icao[icao]
        rep = frame.geodetic_to_enu(grp["lat"].to_numpy(), grp["lon"].to_numpy(),
                                    f.positions_at(grp["lastposupdate"].to_numpy())[2])
        at_pos = frame.geodetic_to_enu(*f.positions_at(grp["lastposupdate"].to_numpy()))
        at_time = frame.geodetic_to_enu(*f.positions_at(grp["time"].to_numpy()))
        err_pos.append(np.linalg.norm(rep - at_pos, axis=1))
        err_time.append(np.linalg.norm(rep - at_time, axis=1))
    err_pos, err_time = np.concatenate(err_pos), np.concatenate(err_time)
    assert err_pos.max() < 0.2
    assert err_time.mean() > 5.0


def test_quantisation_like_adsb(vectors):
    v = vectors["velocity"].dropna() / KT
    assert np.allclose(v, np.round(v), atol=0.02)
    vr = vectors["vertrate"].dropna() / (64 * 0.3048 / 60)
    assert np.allclose(vr, np.round(vr), atol=0.02)
    alt = vectors["baroaltitude"].dropna() / (25 * 0.3048)
    assert np.allclose(alt, np.round(alt), atol=0.01)


def test_files_deterministic_and_seeded(flights, tmp_path):
    some = _evening(flights)
    assert len(some) > 10
    a = write_state_vector_files(adsb_state_vectors(some, seed=0), tmp_path / "a")
    b = write_state_vector_files(adsb_state_vectors(some, seed=0), tmp_path / "b")
    c = write_state_vector_files(adsb_state_vectors(some, seed=1), tmp_path / "c")
    assert [p.name for p in a] == [p.name for p in b] and len(a) >= 2
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(a, b, strict=True))
    assert any(p.read_bytes() != q.read_bytes() for p, q in zip(a, c, strict=False))
    for p in a:  # each file holds exactly its UTC hour
        hour = datetime.strptime(p.name, "states_%Y-%m-%d-%H.csv.gz").replace(tzinfo=UTC)
        df = pd.read_csv(p)
        assert (df["time"] // 3600 == int(hour.timestamp()) // 3600).all()


@needs_sample
def test_file_format_matches_real_sample(flights, tmp_path):
    paths = write_state_vector_files(adsb_state_vectors(_evening(flights), 0), tmp_path)
    with gzip.open(SAMPLE_FILES[0], "rb") as fh:
        real_header = fh.readline()
    ours = gzip.decompress(paths[0].read_bytes())
    lines = ours.split(b"\r\n")
    assert lines[0] + b"\r\n" == real_header
    assert lines[-1] == b"" and all(b"\n" not in ln for ln in lines)
    rows = list(csv.reader(ln.decode() for ln in lines[1:-1]))
    assert all(len(r) == 16 for r in rows)
    assert {r[8] for r in rows} <= {"true", "false"} and {r[9] for r in rows} == {"false"}
    assert all(len(r[7]) in (0, 8) for r in rows)  # callsign padded like the sample
    assert all(r[11] == "" or r[11].isdigit() for r in rows)  # squawk as an integer


def test_read_back_our_files(flights, tmp_path):
    df = adsb_state_vectors(_evening(flights), seed=0)
    paths = write_state_vector_files(df, tmp_path)
    back = read_state_vector_files(paths)
    pd.testing.assert_frame_equal(back, df.reset_index(drop=True))
    pd.testing.assert_frame_equal(read_state_vector_files(tmp_path), back)


@needs_sample
def test_read_real_sample(vectors):
    real = read_state_vector_files(SAMPLE_FILES)
    assert len(real) == 284_505
    assert real.dtypes.equals(vectors.dtypes)
    assert real["geoaltitude"].isna().all()
    assert real["icao24"].nunique() == 213
    assert real["squawk"].dropna().str.len().eq(4).all()
    assert real["onground"].any() and not real["alert"].any()


def test_aircraft_database(flights, tmp_path):
    a = write_aircraft_database(flights, tmp_path / "a.csv")
    b = write_aircraft_database(list(reversed(flights)), tmp_path / "b.csv")
    assert a.read_bytes() == b.read_bytes()
    other = write_aircraft_database(simulate_flights(SITE, DAY, seed=1), tmp_path / "c.csv")
    assert other.read_bytes() != a.read_bytes()
    assert a.read_text().splitlines()[0].replace('"', "") == REAL_DB_HEADER
    db = pd.read_csv(a, dtype=str, keep_default_na=False)
    assert tuple(db.columns) == AIRCRAFT_DB_COLUMNS
    assert len(db) == len({f.icao24 for f in flights}) == db["icao24"].nunique()
    row = db.set_index("icao24").loc[flights[0].icao24]
    assert row["typecode"] == flights[0].typecode
    assert row["registration"] == flights[0].registration
    assert (db["manufacturername"] != "").all() and (db["categoryDescription"] != "").all()


def test_faults_configurable(flights):
    some = _evening(flights)
    clean = adsb_state_vectors(some, 0, AdsbFaults(
        gap_fraction=0.0, missing_field=0.0, missing_velocity=0.0, duplicate_fraction=0.0,
        no_geoaltitude=0.0, ground_velocity=1.0))
    assert not clean.duplicated().any()
    assert clean.groupby("icao24")["time"].diff().dropna().eq(1).all()
    air = clean[~clean["onground"]]
    assert air[["callsign", "squawk", "velocity", "vertrate", "geoaltitude"]].notna().all().all()
    none = adsb_state_vectors(some, 0, AdsbFaults(no_geoaltitude=1.0))
    assert none["geoaltitude"].isna().all()  # like the real sample
    with pytest.raises(ValueError):
        AdsbFaults(gap_s=(2, 5))
