"""Map2D interpolation and the CSV readers."""
from __future__ import annotations

import numpy as np
import pytest
from compdata import MAPS, raw_wide

from models.errors import VehicleDataError
from models.maps import Map2D, read_table_csv, read_wide_csv


@pytest.fixture
def small_map():
    # z = f(x, y) with distinct, non-bilinear values so that a wrong cell or weight shows.
    x = np.array([0.0, 1.0, 3.0])
    y = np.array([10.0, 20.0, 50.0, 60.0])
    z = np.array([[1.0, 4.0, 2.0, 8.0],
                  [3.0, -1.0, 5.0, 7.0],
                  [0.5, 9.0, 6.0, 2.0]])
    return Map2D(x, y, z)


def test_values_at_breakpoints_equal_table(small_map):
    X, Y = np.meshgrid(small_map.x, small_map.y, indexing="ij")
    np.testing.assert_array_equal(small_map(X, Y), small_map.z)


def test_bilinear_value_at_cell_midpoint(small_map):
    # cell x in [1, 3], y in [20, 50]: corners -1, 5, 9, 6 -> mean 4.75
    assert small_map(2.0, 35.0) == pytest.approx((-1 + 5 + 9 + 6) / 4, rel=1e-14)
    # off-centre point in cell x in [0, 1], y in [10, 20]: tx = 0.25, ty = 0.7
    tx, ty = 0.25, 0.7
    expected = (1 - tx) * ((1 - ty) * 1.0 + ty * 4.0) + tx * ((1 - ty) * 3.0 + ty * -1.0)
    assert small_map(0.25, 17.0) == pytest.approx(expected, rel=1e-14)


def test_linear_along_an_edge(small_map):
    # on the row x = 3, halfway between y = 50 and 60: (6 + 2) / 2
    assert small_map(3.0, 55.0) == pytest.approx(4.0, rel=1e-14)


def test_clamps_outside_grid(small_map):
    assert small_map(-5.0, 0.0) == pytest.approx(1.0)      # below both axes -> corner z[0, 0]
    assert small_map(10.0, 100.0) == pytest.approx(2.0)    # above both axes -> corner z[-1, -1]
    assert small_map(2.0, 100.0) == pytest.approx((7.0 + 2.0) / 2)   # clamp y only, interpolate x
    assert small_map(-1.0, 35.0) == pytest.approx((4.0 + 2.0) / 2)   # clamp x only


def test_broadcasting(small_map):
    out = small_map(np.array([[0.0], [3.0]]), np.array([10.0, 60.0]))
    np.testing.assert_array_equal(out, [[1.0, 8.0], [0.5, 2.0]])


def test_bad_shape_raises():
    with pytest.raises(VehicleDataError, match="shape"):
        Map2D(np.array([0.0, 1.0]), np.array([0.0, 1.0, 2.0]), np.zeros((3, 2)))


@pytest.mark.parametrize("x, y", [([0.0, 0.0, 1.0], [0.0, 1.0]), ([0.0, 1.0], [2.0, 1.0]), ([0.0], [0.0, 1.0])])
def test_non_increasing_axes_raise(x, y):
    with pytest.raises(VehicleDataError, match="increase strictly"):
        Map2D(np.array(x), np.array(y), np.zeros((len(x), len(y))))


def test_non_finite_values_raise():
    with pytest.raises(VehicleDataError, match="finite"):
        Map2D(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([[0.0, np.nan], [1.0, 2.0]]))


def test_read_wide_csv_matches_raw_file():
    m = read_wide_csv(MAPS / "FC_PRIUS_JPN_fuel.csv", "rad/s", "N m")
    x, y, z = raw_wide("FC_PRIUS_JPN_fuel.csv")
    np.testing.assert_array_equal(m.x, x)
    np.testing.assert_array_equal(m.y, y)
    np.testing.assert_array_equal(m.z, z)
    assert m.z.shape == (12, 12)
    assert m.z[0, 0] == 0.1513 and m.y[-1] == 101.971


def _write(tmp_path, text, name="map.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_wide_csv_wrong_unit_names_file(tmp_path):
    p = _write(tmp_path, "speed [rpm] \\ torque [N m],1,2\n100,0.1,0.2\n200,0.3,0.4\n")
    with pytest.raises(VehicleDataError, match=r"map\.csv.*rpm"):
        read_wide_csv(p, "rad/s", "N m")
    m = read_wide_csv(p, "rpm", "N m")   # the same file read with the units it states
    assert m(150.0, 1.5) == pytest.approx(0.25)


def test_read_wide_csv_missing_unit_names_file(tmp_path):
    p = _write(tmp_path, "speed \\ torque [N m],1,2\n100,0.1,0.2\n200,0.3,0.4\n")
    with pytest.raises(VehicleDataError, match=r"map\.csv.*no unit"):
        read_wide_csv(p, "rad/s", "N m")


def test_read_wide_csv_bad_first_cell_names_file(tmp_path):
    p = _write(tmp_path, "speed [rad/s],1,2\n100,0.1,0.2\n200,0.3,0.4\n")
    with pytest.raises(VehicleDataError, match=r"map\.csv"):
        read_wide_csv(p, "rad/s", "N m")


def test_read_wide_csv_non_numeric_and_non_increasing(tmp_path):
    p = _write(tmp_path, "speed [rad/s] \\ torque [N m],1,2\n100,0.1,x\n200,0.3,0.4\n")
    with pytest.raises(VehicleDataError, match=r"map\.csv.*non-numeric"):
        read_wide_csv(p, "rad/s", "N m")
    p = _write(tmp_path, "speed [rad/s] \\ torque [N m],1,2\n200,0.1,0.2\n100,0.3,0.4\n", "dec.csv")
    with pytest.raises(VehicleDataError, match="increase strictly"):
        read_wide_csv(p, "rad/s", "N m")


def test_read_table_csv(tmp_path):
    t = read_table_csv(MAPS / "ESS_NIMH6_module.csv")
    assert list(t) == ["soc [-]", "ocv [V]", "r_discharge [ohm]", "r_charge [ohm]"]
    assert t["soc [-]"].size == 11
    assert t["ocv [V]"][6] == 7.7294 and t["soc [-]"][6] == 0.6
    p = _write(tmp_path, "soc,ocv [V]\n0,7\n1,8\n", "tab.csv")
    with pytest.raises(VehicleDataError, match=r"tab\.csv.*no unit"):
        read_table_csv(p)
