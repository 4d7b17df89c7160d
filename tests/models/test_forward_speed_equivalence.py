"""The one-point paths of the forward model give what the array paths give, bit for bit.

* :meth:`Powertrain.point` equals :meth:`Powertrain.evaluate` at one scalar step, on random
  operating points of every shipped vehicle (standstill, traction, braking; engine on and
  off; the explicit controls the forward model uses: series engine point, power-split engine
  speed, CVT ratio, gear).
* :meth:`Powertrain.row` (the DP policy's grid at one step) equals ``evaluate`` of the
  control grid, and :meth:`Battery.step_point` and the battery row equal ``Battery.step``.
* The whole closed loop: the DP policy's grid by ``Powertrain.row`` and by
  ``Powertrain.evaluate`` give the same time series, books and counts on the ECE for every
  vehicle.
"""
from __future__ import annotations

from functools import cache

import numpy as np
import pytest

import ems
import models
from models.forward import ForwardModel
from models.physics.battery import soc_next_row
from models.physics.point import O_BUS, POINT_FIELDS
from models.topologies.base import StepDemand

VEHICLES = models.vehicle_names()


@cache
def vehicle(name):
    return models.load_vehicle(name)


def step(w, tq, gear, dt=0.1):
    a = np.asarray
    return StepDemand(time_s=a(0.0), dt_s=a(dt), speed_mps=a(0.0), acceleration_mps2=a(0.0), wheel_speed_rad_s=a(w),
                      wheel_torque_Nm=a(tq), gear=a(gear), wheel_acceleration_rad_s2=a(0.0))


def same(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.array_equal(a, b, equal_nan=True))


def random_controls(pt, rng):
    if pt.kind == "parallel":
        c = {"engine_power_W": float(rng.choice([0.0, rng.uniform(0, 60e3), -1.0]))}
        if pt.is_cvt and rng.random() < 0.2:
            c["cvt_ratio"] = float(rng.uniform(0.3, 3.0))
        if not pt.is_cvt and rng.random() < 0.2:
            c["gear"] = int(rng.integers(0, 7))
        return c
    if pt.kind == "series":
        if rng.random() < 0.3:
            return {"engine_speed_rad_s": float(rng.uniform(0, 600)), "engine_torque_Nm": float(rng.uniform(-10, 120))}
        return {"genset_power_W": float(rng.choice([0.0, rng.uniform(0, 50e3), -1.0]))}
    if pt.kind == "power_split":
        c = {"engine_power_W": float(rng.choice([0.0, rng.uniform(0, 60e3)]))}
        if rng.random() < 0.3:
            c["engine_speed_rad_s"] = float(rng.uniform(50, 600))
        return c
    return {"gear": int(rng.integers(0, 7))} if rng.random() < 0.2 else {}


@pytest.mark.parametrize("name", VEHICLES)
def test_point_equals_evaluate(name):
    veh = vehicle(name)
    pt = veh.powertrain
    rng = np.random.default_rng(7)
    manual = pt.kind == "conventional" or (pt.kind == "parallel" and not pt.is_cvt)
    for _ in range(1500):
        v = 0.0 if rng.random() < 0.15 else float(rng.uniform(0, 40))
        w = v / veh.chassis.wheel_radius_m
        tq = 0.0 if rng.random() < 0.1 else float(rng.uniform(-3000, 3000))
        gear = int(rng.integers(-1, 7)) if manual else -1
        ctrl = random_controls(pt, rng)
        ref = pt.evaluate(step(w, tq, gear), ctrl)
        fast = pt.point(w, tq, gear, ctrl)
        for f in POINT_FIELDS:
            assert same(getattr(fast, f), getattr(ref, f)), (f, w, tq, gear, ctrl)


@pytest.mark.parametrize("name", [n for n in VEHICLES if vehicle(n).battery is not None])
def test_row_and_battery_equal_evaluate(name):
    veh = vehicle(name)
    pt, b = veh.powertrain, veh.battery
    key = pt.power_control
    powers = np.ascontiguousarray(pt.control_grid(41)[key], dtype=float)
    rng = np.random.default_rng(3)
    manual = pt.kind == "parallel" and not pt.is_cvt
    for _ in range(60):
        v = 0.0 if rng.random() < 0.15 else float(rng.uniform(0, 40))
        w, tq = v / veh.chassis.wheel_radius_m, float(rng.uniform(-3000, 3000))
        gear = int(rng.integers(0, 6)) if manual else -1
        soc = float(rng.uniform(b.soc_min - 0.02, b.soc_max + 0.02))
        ref = pt.evaluate(step(w, tq, gear, dt=1.0), {key: powers}, soc=soc)
        rows = pt.row(w, tq, gear, powers)
        for i, f in enumerate(POINT_FIELDS[:-1]):
            assert same(rows[:, i], np.broadcast_to(getattr(ref, f), powers.shape)), f
        soc_next, flags = np.empty(powers.size), np.empty(powers.size, dtype=np.int64)
        soc_next_row(b.record, soc, np.ascontiguousarray(rows[:, O_BUS]), 1.0, soc_next, flags)
        assert same(soc_next, ref.soc_next)
        assert np.array_equal(rows[:, -1].astype(np.int64) | flags, ref.infeasible)
        for p in rows[::7, O_BUS]:
            one, arr = b.step_point(soc, p, 0.1), b.step(soc, p, 0.1)
            for f, g in (("current", "current_A"), ("voltage", "voltage_V"), ("soc_next", "soc_next"),
                         ("loss", "loss_W"), ("stored_power", "stored_power_W")):
                assert same(getattr(one, f), getattr(arr, g)), f


class SharedDP(ems.DynamicProgramming):
    """Default DP with its backward recursion computed once per problem."""

    _tables = {}

    def backward(self, problem, start_price_g=0.0):
        key = (id(problem), start_price_g)
        if key not in self._tables:
            self._tables[key] = (problem, super().backward(problem, start_price_g))
        return self._tables[key][1]


@pytest.mark.parametrize("name", VEHICLES)
def test_closed_loop_row_equals_evaluate(name, assert_same_run):
    """The whole ECE in closed loop with the DP policy: its grid by ``Powertrain.row`` against
    ``Powertrain.evaluate``, bit for bit."""
    problem = ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)
    dp = SharedDP()
    runs = []
    for by_row in (True, False):
        policy = dp.controller(problem)
        if not by_row and hasattr(policy, "_powers"):
            policy._powers = None  # the DP policy's grid through Powertrain.evaluate
        runs.append(ForwardModel(problem.vehicle, problem.cycle).simulate(policy, 0.6))
    assert_same_run(*runs)
