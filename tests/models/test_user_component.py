"""A new component is written once: a user's electric machine with a polynomial loss model
(not shipped), defined here as a record type and three compiled functions registered with
:func:`models.physics.machine.register_machine`, runs under DP, ECMS, the thermostat and the
forward model without any change of a kernel; the losses every path books are the user's
polynomial, computed independently here in numpy."""
from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass, replace

import numpy as np
import pytest
from numba import njit

import ems
import models
from models.components.electric_machine import ElectricMachine
from models.forward import ForwardModel
from models.physics.machine import register_machine

#: P_loss = c0 + c_speed w^2 + c_torque T^2 [W]; |T| <= min(T_peak, P_peak / |w|)
PolyRecord = namedtuple("PolyRecord", "c0 c_speed c_torque peak_torque peak_power min_speed max_speed")


@njit
def poly_loss(m, w, t):
    return m.c0 + m.c_speed * w * w + m.c_torque * t * t


@njit
def poly_max_torque(m, w):
    aw = abs(w)
    return min(m.peak_torque, m.peak_power / aw) if aw > 0 else m.peak_torque


@njit
def poly_min_torque(m, w):
    return -poly_max_torque(m, w)


register_machine(PolyRecord, poly_loss, poly_max_torque, poly_min_torque)


@dataclass(frozen=True)
class PolyMachine(ElectricMachine):
    name: str = "polynomial machine"
    c0: float = 150.0
    c_speed: float = 2e-3
    c_torque: float = 0.12
    peak_torque: float = 200.0
    peak_power: float = 30e3
    min_speed_rad_s: float = 0.0
    max_speed_rad_s: float = 1200.0
    inertia_kgm2: float = 0.03

    @property
    def record(self) -> PolyRecord:
        return PolyRecord(self.c0, self.c_speed, self.c_torque, self.peak_torque, self.peak_power,
                          self.min_speed_rad_s, self.max_speed_rad_s)


def poly_loss_numpy(m: PolyMachine, w, t):
    """The same polynomial, independently, in numpy."""
    w, t = np.asarray(w), np.asarray(t)
    return m.c0 + m.c_speed * w ** 2 + m.c_torque * t ** 2


@pytest.fixture(scope="module")
def problem():
    base = models.load_vehicle("parallel_hev")
    veh = replace(base, name="parallel_hev with a polynomial machine", motor=PolyMachine())
    return ems.Problem(vehicle=veh, cycle="ECE", soc_init=0.6)


def test_component_methods_evaluate_the_users_functions():
    m = PolyMachine()
    w, t = np.array([0.0, 100.0, 500.0]), np.array([10.0, -50.0, 40.0])
    np.testing.assert_allclose(m.loss(w, t), poly_loss_numpy(m, w, t), rtol=1e-14)
    np.testing.assert_allclose(m.electric_power(w, t), t * w + poly_loss_numpy(m, w, t), rtol=1e-14)
    np.testing.assert_allclose(m.max_torque(w), [200.0, 200.0, 60.0], rtol=1e-14)
    assert m.limit_violations(500.0, 61.0)[1] and not m.limit_violations(500.0, 59.0)[1]


@pytest.mark.parametrize("strategy", ["dp", "ecms", "thermostat"])
def test_strategies_book_the_users_losses(problem, strategy):
    res = ems.strategy(strategy).solve(problem)
    assert res.status in ("ok", "soc_target_missed")
    op = res.trajectory.operation
    w, t = np.asarray(op.motor_speed_rad_s), np.asarray(op.motor_torque_Nm)
    np.testing.assert_allclose(op.motor_loss_W, poly_loss_numpy(PolyMachine(), w, t), rtol=1e-9, atol=1e-9)
    assert np.all(np.abs(t) <= np.minimum(200.0, 30e3 / np.maximum(np.abs(w), 1e-300)) + 1e-6)
    # the thermostat may drive electrically
    assert 0 <= res.fuel_g < 200 and (strategy == "thermostat" or res.fuel_g > 0)


def test_forward_model_runs_the_users_machine(problem):
    policy = ems.ECMS().controller(problem)
    run = ForwardModel(problem.vehicle, problem.cycle).simulate(policy, 0.6)
    assert np.max(np.abs(run.speed_error_kmh())) < 2.5
    assert abs(run.books["relative_residual"]) < 1e-9
