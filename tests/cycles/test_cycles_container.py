"""The Cycle container: validation, immutability, per-interval quantities, resampling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import cycles
from cycles import Cycle, CycleError


def simple() -> Cycle:
    return Cycle("s", [0.0, 1.0, 3.0, 4.0, 6.0], [0.0, 2.0, 4.0, 0.0, 0.0],
                 grade=[0.0, 0.01, 0.02, 0.0, 0.0], gear=[0, 1, 2, 1, 0])


def test_properties() -> None:
    c = simple()
    assert len(c) == 5 and c.n_steps == 4
    np.testing.assert_array_equal(c.dt_s, [1, 2, 1, 2])
    np.testing.assert_array_equal(c.acceleration_mps2, [2.0, 1.0, -4.0, 0.0])
    np.testing.assert_array_equal(c.mean_speed_mps_per_step, [1.0, 3.0, 2.0, 0.0])
    assert c.duration_s == 6.0
    assert c.distance_m == pytest.approx(1 + 6 + 2 + 0)
    assert c.distance_km == pytest.approx(0.009)
    assert c.max_speed_kmh == pytest.approx(14.4)
    assert c.mean_speed_kmh == pytest.approx(9 / 6 * 3.6)
    s = c.stats()
    assert s["idle fraction [-]"] == pytest.approx(2 / 6)
    assert s["mean moving speed [km/h]"] == pytest.approx(9 / 4 * 3.6)
    assert s["max acceleration [m/s2]"] == 2.0
    assert s["max deceleration [m/s2]"] == 4.0
    assert s["stops [-]"] == 1
    assert set(s) == {"duration [s]", "distance [km]", "max speed [km/h]", "mean speed [km/h]",
                      "mean moving speed [km/h]", "idle fraction [-]", "max acceleration [m/s2]",
                      "max deceleration [m/s2]", "stops [-]"}


def test_acceleration_is_forward_difference() -> None:
    c = cycles.load("WLTC3b")
    a = c.acceleration_mps2
    assert len(a) == len(c) - 1
    np.testing.assert_allclose(a, (c.speed_mps[1:] - c.speed_mps[:-1]) / (c.time_s[1:] - c.time_s[:-1]))


def test_nedc_stops() -> None:
    assert cycles.load("NEDC").stats()["stops [-]"] == 13


def test_frozen_and_read_only() -> None:
    c = simple()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.name = "x"  # type: ignore[misc]
    for arr in (c.time_s, c.speed_mps, c.grade, c.gear):
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0] = 1
    src = np.array([0.0, 1.0])
    c2 = Cycle("c", src, [0.0, 1.0])
    src[0] = -5.0  # the cycle holds a copy
    assert c2.time_s[0] == 0.0
    assert c.gear.dtype.kind == "i"


def test_equality() -> None:
    assert simple() == simple()
    assert simple() != Cycle("s", [0.0, 1.0], [0.0, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(time_s=[0, 1, 2], speed_mps=[0, 1]), "lengths must match"),
        (dict(time_s=[0], speed_mps=[0]), "at least 2"),
        (dict(time_s=[0, 1, 1], speed_mps=[0, 1, 0]), r"time_s\[2\] = 1.0 s is not after"),
        (dict(time_s=[0, np.nan], speed_mps=[0, 1]), "not finite"),
        (dict(time_s=[0, 1], speed_mps=[0, np.inf]), r"speed_mps\[1\] = inf m/s is not finite"),
        (dict(time_s=[0, 1], speed_mps=[0, -0.1]), "negative"),
        (dict(time_s=[0, 1], speed_mps=[0, 1], grade=[0, np.nan]), r"grade\[1\]"),
        (dict(time_s=[0, 1], speed_mps=[0, 1], grade=[0]), "grade has 1 samples"),
        (dict(time_s=[0, 1], speed_mps=[0, 1], gear=[0, 1.5]), r"gear\[1\] = .*1.5"),
        (dict(time_s=[0, 1], speed_mps=[0, 1], gear=[0, -1]), r"gear\[1\]"),
        (dict(time_s=[0, 1], speed_mps=["a", 1]), "not numeric"),
    ],
)
def test_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(CycleError, match=match):
        Cycle("bad", **kwargs)


def test_cycle_error_is_value_error() -> None:
    assert issubclass(CycleError, ValueError)


def test_resample_nedc() -> None:
    c = cycles.load("NEDC")
    f = c.resample(0.5)
    assert f.n_steps == 2 * c.n_steps and len(f) == 2361
    assert f.duration_s == c.duration_s
    assert abs(f.distance_m / c.distance_m - 1) < 1e-3
    np.testing.assert_allclose(f.dt_s, 0.5)
    # gear: zero-order hold of the value at the start of the original interval
    np.testing.assert_array_equal(f.gear[::2], c.gear)
    np.testing.assert_array_equal(f.gear[1::2], c.gear[:-1])
    g = c.resample(2.0)
    assert g.n_steps == c.n_steps // 2 and len(g) == 591
    assert abs(g.distance_m / c.distance_m - 1) < 1e-2


def test_resample_uneven_end_and_grade() -> None:
    c = simple().resample(4.0)
    np.testing.assert_array_equal(c.time_s, [0.0, 4.0, 6.0])
    np.testing.assert_allclose(c.speed_mps, [0.0, 0.0, 0.0])
    c = simple().resample(0.5)
    assert c.grade[1] == pytest.approx(0.005)
    assert c.gear.tolist()[:4] == [0, 0, 1, 1]


@pytest.mark.parametrize("dt", [0.0, -1.0, 7.0, float("nan")])
def test_resample_bad_step(dt: float) -> None:
    with pytest.raises(CycleError, match="dt_s"):
        simple().resample(dt)


def test_to_frame() -> None:
    df = simple().to_frame()
    assert list(df.columns) == ["time [s]", "speed [m/s]", "speed [km/h]", "grade [-]", "gear [-]"]
    assert df["speed [km/h]"].iloc[2] == pytest.approx(14.4)
    df = Cycle("x", [0, 1], [0, 1]).to_frame()
    assert list(df.columns) == ["time [s]", "speed [m/s]", "speed [km/h]"]
