"""MOTChallenge text I/O (dalek_assets.mot): round trips, tolerance, clear errors."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dalek_assets.mot import (
    CLASS_IDS,
    DET_COLUMNS,
    GT_COLUMNS,
    MOTFormatError,
    read_mot,
    write_mot,
)


def _gt() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "frame": [2, 1, 1, 3],
            "id": [1, 2, 1, 2],
            "x": [10.12345, 20.0, -3.2, 600.5],
            "y": [5.5, 6.25, 7.0, -0.00001],
            "w": [2.0, 3.5, 12.25, 4.0],
            "h": [2.0, 3.5, 12.25, 4.0],
            "conf": [1, 1, 0, 1],
            "class": [CLASS_IDS["airplane"], CLASS_IDS["bird"], 1, 2],
            "visibility": [1.0, 0.5, 0.0, 1.0],
        }
    )


def test_class_ids_are_the_project_mapping():
    assert CLASS_IDS == {
        "airplane": 1, "bird": 2, "flock": 3, "cloud": 4, "leaf": 5, "moon": 6, "rotorcraft": 7,
    }


def test_gt_round_trip_sorted_fixed_decimals(tmp_path):
    path = write_mot(tmp_path / "gt" / "gt.txt", _gt(), kind="gt")
    lines = path.read_text().splitlines()
    assert lines[0] == "1,1,-3.200,7.000,12.250,12.250,0,1,0.000"
    assert lines[1] == "1,2,20.000,6.250,3.500,3.500,1,2,0.500"
    assert lines[3] == "3,2,600.500,0.000,4.000,4.000,1,2,1.000"  # no "-0.000"
    back = read_mot(path)
    assert list(back.columns) == list(GT_COLUMNS)
    assert back["frame"].dtype == np.int64 and back["class"].dtype == np.int64
    want = _gt().sort_values(["frame", "id"]).reset_index(drop=True)
    np.testing.assert_allclose(back[["x", "y", "w", "h"]], want[["x", "y", "w", "h"]], atol=5e-4)
    assert back["id"].tolist() == want["id"].tolist()
    assert back["visibility"].tolist() == want["visibility"].tolist()
    # Writing what was read gives the same bytes (deterministic formatting).
    again = write_mot(tmp_path / "again.txt", back)
    assert again.read_bytes() == path.read_bytes()


def test_det_round_trip_and_sequences(tmp_path):
    rows = [(1, -1, 1.0, 2.0, 3.0, 4.0, 0.91234), (2, 5, 1.5, 2.5, 3.5, 4.5, 0.5)]
    path = write_mot(tmp_path / "det.txt", rows, kind="det")
    assert path.read_text().splitlines()[0] == "1,-1,1.000,2.000,3.000,4.000,0.912,-1,-1,-1"
    back = read_mot(path)
    assert list(back.columns) == list(DET_COLUMNS)
    assert back["conf"].tolist() == [0.912, 0.5]
    assert read_mot(path, kind="det").equals(back)


def test_reader_is_tolerant(tmp_path):
    path = tmp_path / "mixed.txt"
    path.write_text(
        "# a comment\n\n"
        "1, 3, 10, 20, 5, 6\n"  # 6 columns, spaces after commas
        "  \n"
        "2 4 11 21 5 6 0.7\n"  # whitespace separated, 7 columns
        "3,5,12,22,5,6,0.8,-1,-1,-1\n"  # 10 columns
    )
    df = read_mot(path)
    assert list(df.columns) == list(DET_COLUMNS)
    assert df["frame"].tolist() == [1, 2, 3]
    assert df["conf"].tolist() == [1.0, 0.7, 0.8]  # missing conf -> 1
    gt8 = tmp_path / "gt8.txt"
    gt8.write_text("1,1,0,0,2,2,1,7\n2,1,0,0,2,2,1,7,0.25\n")
    g = read_mot(gt8)
    assert list(g.columns) == list(GT_COLUMNS)
    assert g["visibility"].tolist() == [1.0, 0.25] and g["class"].tolist() == [7, 7]
    empty = tmp_path / "empty.txt"
    empty.write_text("\n\n")
    assert read_mot(empty, kind="gt").empty and list(read_mot(empty, kind="gt").columns) == list(
        GT_COLUMNS
    )


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("1,2,3,4,5", "6-10"),
        ("1,2,3,4,5,6,7,8,9,10,11", "6-10"),
        ("1,2,abc,4,5,6,1,1,1", "not a number"),
        ("0,2,3,4,5,6,1,1,1", "frame"),
        ("1.5,2,3,4,5,6,1,1,1", "frame"),
        ("1,2,3,4,5,6,1,1.5,1", "class"),
        ("1,2,3,nan,5,6,1,1,1", "non-finite"),
    ],
)
def test_malformed_line_names_its_number(tmp_path, line, why):
    path = tmp_path / "bad.txt"
    path.write_text("1,1,0,0,2,2,1,1,1\n\n" + line + "\n")
    with pytest.raises(MOTFormatError, match=rf"bad\.txt:3: .*{why}"):
        read_mot(path)


def test_writer_rejects_bad_rows(tmp_path):
    with pytest.raises(ValueError, match="1-based"):
        write_mot(tmp_path / "a.txt", _gt().assign(frame=0), kind="gt")
    with pytest.raises(ValueError, match="9"):
        write_mot(tmp_path / "b.txt", [(1, 1, 0, 0, 2, 2, 1)], kind="gt")
    with pytest.raises(ValueError, match="finite"):
        write_mot(tmp_path / "c.txt", _gt().assign(x=np.nan))
