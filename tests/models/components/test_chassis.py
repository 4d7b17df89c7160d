"""Chassis road load against an independent per-interval calculation."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import cycles
from models.components.chassis import Chassis, road_load
from models.errors import VehicleDataError

M, CD, A, CR, R, J, RHO, G = 1635.0, 0.306, 2.22, 0.0064, 0.3175, 3.26, 1.2, 9.81


@pytest.fixture(scope="module")
def chassis():
    return Chassis(mass_kg=M, drag_coefficient=CD, frontal_area_m2=A, rolling_coefficient=CR,
                   wheel_radius_m=R, wheel_inertia_kgm2=J, air_density_kgpm3=RHO)


@pytest.fixture(scope="module")
def nedc():
    return cycles.load("NEDC")


def hand_energies(cycle, m=M, cd=CD, area=A, cr=CR, r=R, j=J, rho=RHO, g=G):
    """Plain loop over the intervals: mean speed, forward-difference acceleration."""
    t = [float(v) for v in cycle.time_s]
    v = [float(x) for x in cycle.speed_mps]
    e = dict(traction_J=0.0, braking_J=0.0, aero_J=0.0, rolling_J=0.0, grade_J=0.0, inertia_J=0.0)
    for k in range(len(t) - 1):
        dt = t[k + 1] - t[k]
        vm = 0.5 * (v[k] + v[k + 1])
        a = (v[k + 1] - v[k]) / dt
        f_in = (m + j / r ** 2) * a
        f_aero = 0.5 * rho * cd * area * vm * vm if vm > 0 else 0.0
        f_roll = m * g * cr if vm > 0 else 0.0
        p = (f_in + f_aero + f_roll) * vm
        if p > 0:
            e["traction_J"] += p * dt
        else:
            e["braking_J"] -= p * dt
        e["aero_J"] += f_aero * vm * dt
        e["rolling_J"] += f_roll * vm * dt
        e["inertia_J"] += f_in * vm * dt
    return e


def test_nedc_energies_match_hand_calculation(chassis, nedc):
    e = road_load(chassis, nedc).energy_breakdown()
    ref = hand_energies(nedc)
    assert set(e) == set(ref)
    for key, val in ref.items():
        assert e[key] == pytest.approx(val, rel=1e-9, abs=1e-6), key
    assert round(e["traction_J"] / 3.6e6, 2) == 1.23                    # kWh, the chassis docstring example
    # rolling energy is m g c_r times the distance covered (NEDC about 11.0 km)
    dist = float(np.sum(np.diff(nedc.time_s) * 0.5 * (nedc.speed_mps[1:] + nedc.speed_mps[:-1])))
    assert e["rolling_J"] == pytest.approx(M * G * CR * dist, rel=1e-12)
    assert 10.9e3 < dist < 11.1e3


def test_energy_identity_and_zero_kinetic_change(chassis, nedc):
    e = road_load(chassis, nedc).energy_breakdown()
    lhs = e["traction_J"] - e["braking_J"]
    rhs = e["aero_J"] + e["rolling_J"] + e["grade_J"] + e["inertia_J"]
    assert lhs == pytest.approx(rhs, rel=1e-9)
    assert nedc.speed_mps[0] == 0 and nedc.speed_mps[-1] == 0
    assert abs(e["inertia_J"]) < 1e-9 * e["traction_J"]
    assert e["grade_J"] == 0.0


def test_wheel_quantities(chassis, nedc):
    rl = road_load(chassis, nedc)
    np.testing.assert_allclose(rl.wheel_speed_rad_s, rl.speed_mps / R, rtol=1e-14)
    np.testing.assert_allclose(rl.wheel_torque_Nm, rl.force_N * R, rtol=1e-14)
    np.testing.assert_allclose(rl.power_W, rl.wheel_torque_Nm * rl.wheel_speed_rad_s, rtol=1e-12, atol=1e-9)
    assert rl.dt_s.size == len(nedc.time_s) - 1
    assert chassis.equivalent_mass_kg == pytest.approx(M + J / R ** 2)   # 1667.3 kg


def _cruise(v=20.0, grade=None):
    return cycles.Cycle(name="cruise", time_s=np.arange(0, 101.0), speed_mps=np.full(101, v), grade=grade)


def test_constant_speed_force(chassis):
    rl = road_load(chassis, _cruise())
    expected = 0.5 * RHO * CD * A * 20.0 ** 2 + M * G * CR               # 163.05 + 102.66 N
    np.testing.assert_allclose(rl.force_N, expected, rtol=1e-14)
    np.testing.assert_array_equal(rl.inertia_N, 0.0)
    e = rl.energy_breakdown()
    assert e["traction_J"] == pytest.approx(expected * 20.0 * 100.0, rel=1e-12)
    assert e["braking_J"] == 0.0


def test_head_wind(chassis):
    windy = dataclasses.replace(chassis, head_wind_mps=5.0)
    rl = road_load(windy, _cruise())
    np.testing.assert_allclose(rl.aero_N, 0.5 * RHO * CD * A * 25.0 ** 2, rtol=1e-14)
    tail = dataclasses.replace(chassis, head_wind_mps=-25.0)         # tail wind faster than the car pushes it
    np.testing.assert_allclose(road_load(tail, _cruise()).aero_N, -0.5 * RHO * CD * A * 5.0 ** 2, rtol=1e-14)


def test_grade(chassis):
    flat = road_load(chassis, _cruise())
    hill = road_load(chassis, _cruise(grade=np.full(101, 0.02)))
    theta = math.atan(0.02)
    np.testing.assert_allclose(hill.grade_N, M * G * math.sin(theta), rtol=1e-14)    # 320.7 N
    np.testing.assert_allclose(hill.rolling_N, M * G * math.cos(theta) * CR, rtol=1e-14)
    np.testing.assert_allclose(hill.force_N - flat.force_N,
                               M * G * (math.sin(theta) + CR * (math.cos(theta) - 1)), rtol=1e-12)
    e = hill.energy_breakdown()
    assert e["grade_J"] == pytest.approx(M * G * math.sin(theta) * 2000.0, rel=1e-12)   # 2 km climbed at 2 %


def test_speed_dependent_rolling(chassis):
    c1 = dataclasses.replace(chassis, rolling_speed_coefficient_spm=1e-4)
    np.testing.assert_allclose(road_load(c1, _cruise()).rolling_N, M * G * (CR + 1e-4 * 20.0), rtol=1e-14)


@pytest.mark.parametrize("field, value, match", [
    ("mass_kg", -1.0, r"chassis\.mass_kg = -1\.0"),
    ("drag_coefficient", float("nan"), r"chassis\.drag_coefficient = nan"),
    ("rolling_coefficient", 0.5, r"chassis\.rolling_coefficient = 0\.5"),
    ("wheel_radius_m", 0.0, r"chassis\.wheel_radius_m = 0\.0"),
    ("drag_coefficient", 3.0, r"chassis\.drag_coefficient = 3\.0"),
    ("wheel_inertia_kgm2", -2.0, r"chassis\.wheel_inertia_kgm2 = -2\.0"),
    ("mass_kg", "1635", r"chassis\.mass_kg = '1635'"),
])
def test_invalid_chassis(chassis, field, value, match):
    with pytest.raises(VehicleDataError, match=match):
        dataclasses.replace(chassis, **{field: value})
