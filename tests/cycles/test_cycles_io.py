"""CSV reading/writing and the error messages for bad files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import cycles
from cycles import Cycle, CycleError, read_csv, write_csv


def put(tmp_path: Path, text: str, name: str = "my.csv", bom: bool = False) -> Path:
    p = tmp_path / name
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8"))
    return p


def test_round_trip(tmp_path: Path) -> None:
    c = Cycle("x", [0.0, 0.5, 1.7, 3.0], [0.0, 1 / 3, 2.123456789012345, 0.0],
              grade=[0.0, 0.01, -0.02, 0.0], gear=[0, 1, 2, 0])
    p = write_csv(c, tmp_path / "x.csv")
    back = read_csv(p)
    assert back.name == "x"
    for f in ("time_s", "speed_mps", "grade", "gear"):
        np.testing.assert_array_equal(getattr(back, f), getattr(c, f))
    kmh = read_csv(write_csv(c, tmp_path / "y.csv", speed_unit="km/h"))
    np.testing.assert_allclose(kmh.speed_mps, c.speed_mps, rtol=1e-15, atol=1e-15)


def test_round_trip_shipped(tmp_path: Path) -> None:
    c = cycles.load("NEDC")
    back = read_csv(write_csv(c, tmp_path / "n.csv"), name="NEDC")
    np.testing.assert_array_equal(back.speed_mps, c.speed_mps)
    np.testing.assert_array_equal(back.gear, c.gear)


def test_units_conversion(tmp_path: Path) -> None:
    p = put(tmp_path,
            "# a comment\n\n Time [ MIN ] , Speed[MPH], grade [%], GEAR\n0,0,1,0\n0.5,10,2,1\n# mid\n1,20,0,2\n",
            bom=True)
    c = read_csv(p, name="u")
    np.testing.assert_allclose(c.time_s, [0, 30, 60])
    np.testing.assert_allclose(c.speed_mps, [0, 4.4704, 8.9408])
    np.testing.assert_allclose(c.grade, [0.01, 0.02, 0.0])
    assert c.gear.tolist() == [0, 1, 2]
    c = read_csv(put(tmp_path, "time [h],speed [km/h],grade [rad],phase\n0,36,0.1,a\n0.001,72,0,b\n", "h.csv"))
    np.testing.assert_allclose(c.time_s, [0, 3.6])
    np.testing.assert_allclose(c.speed_mps, [10, 20])
    assert c.grade[0] == pytest.approx(np.tan(0.1))


def test_load_path(tmp_path: Path) -> None:
    p = put(tmp_path, "time [s],speed [m/s]\n0,0\n1,1\n", "mine.csv")
    assert cycles.load(p).name == "mine"
    assert cycles.load(str(p)).distance_m == 0.5


def rx(*parts: str) -> str:
    return ".*".join(re.escape(s) for s in parts)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", ("my.csv", "line 1", "empty", "time [s],speed [km/h]")),
        ("# only a comment\n", ("my.csv", "line 2", "empty")),
        ("time [s],velocity [m/s]\n0,0\n1,1\n",
         ("my.csv", "line 1", "missing required column", "'speed [m/s|km/h|mph]'", "found columns",
          "'velocity [m/s]'")),
        ("time [s],speed [kph]\n0,0\n1,1\n", ("my.csv", "line 1", "speed [kph]", "unknown unit 'kph'",
                                             "m/s, km/h, mph")),
        ("time,speed [m/s]\n0,0\n1,1\n", ("my.csv", "line 1", "'time'", "no unit", "s, min, h")),
        ("time [s],speed [m/s],grade [deg]\n0,0,0\n1,1,0\n", ("line 1", "unknown unit 'deg'", "-, %, rad")),
        ("time [s],speed [m/s],speed [km/h]\n0,0,0\n1,1,1\n", ("line 1", "duplicates")),
        ("time [s],speed [m/s]\n0,0\n1,abc\n", ("my.csv", "line 3", "speed [m/s]", "'abc'", "not a number")),
        ("time [s],speed [m/s]\n0,0\n\n1,\n", ("my.csv", "line 4", "speed [m/s]", "empty")),
        ("time [s],speed [m/s]\n0,0\n1,nan\n", ("my.csv", "line 3", "'nan'", "not finite")),
        ("time [s],speed [m/s]\n0,0\ninf,1\n", ("my.csv", "line 3", "time [s]", "'inf'", "not finite")),
        ("time [s],speed [km/h]\n0,0\n1,-2.5\n", ("my.csv", "line 3", "speed -2.5 km/h", "must be >= 0")),
        ("# c\ntime [s],speed [km/h]\n" + "".join(f"{t},1\n" for t in range(13)) + "12.0,3\n",
         ("cycle file '", "my.csv', line 16: time 12.0 s is not after the previous 12 s "
                          "(time must increase strictly)")),
        ("time [s],speed [m/s]\n0,0\n", ("my.csv", "line 2", "1 data row", "at least 2")),
        ("time [s],speed [m/s]\n", ("my.csv", "line 1", "0 data row", "at least 2")),
        ("time [s],speed [m/s],gear [-]\n0,0,0\n1,1,2.5\n", ("my.csv", "line 3", "gear '2.5'", "integer >= 0")),
        ("time [s],speed [m/s],gear [-]\n0,0,0\n1,1,-1\n", ("my.csv", "line 3", "gear '-1'", "integer >= 0")),
        ("time [s],speed [m/s]\n0,0\n1,1,3\n", ("my.csv", "line 3", "3 cells", "2 columns")),
    ],
)
def test_bad_files(tmp_path: Path, text: str, expected: tuple[str, ...]) -> None:
    p = put(tmp_path, text)
    with pytest.raises(CycleError, match=rx(*expected)):
        read_csv(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CycleError, match=rx("nothere.csv", "file not found")):
        read_csv(tmp_path / "nothere.csv")


def test_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "bin.csv"
    p.write_bytes(b"time [s],speed [m/s]\n0,\xff\n")
    with pytest.raises(CycleError, match=rx("bin.csv", "not UTF-8")):
        read_csv(p)


def test_write_bad_unit(tmp_path: Path) -> None:
    with pytest.raises(CycleError, match="unknown speed unit"):
        write_csv(Cycle("x", [0, 1], [0, 1]), tmp_path / "x.csv", speed_unit="knots")
