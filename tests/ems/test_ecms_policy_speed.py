"""The ECMS policy's grid by ``Powertrain.decision_row`` gives the decisions of ``Powertrain.evaluate``, bit for bit.

:class:`ems.ecms.EcmsPolicy` evaluates its decision grid (engine speed choices and brake
shares included) at the actual demand by the compiled :meth:`Powertrain.decision_row` (as the
DP policy does);
``policy.compiled = False`` makes it evaluate through ``Powertrain.evaluate``. Checked:
the rows fed to :func:`ems.ecms.decide` and the decisions on random demands of every hybrid,
and whole closed-loop ECE runs (tuned ECMS and A-ECMS) with identical time series and books.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import ems
import models
from models.forward import ForwardModel
from models.topologies.base import StepDemand

HYBRIDS = [n for n in models.vehicle_names() if models.load_vehicle(n).topology != "conventional"]


def same(a, b) -> bool:
    return bool(np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True))


def demand(w, tq, gear, dt=1.0):
    a = np.asarray
    return StepDemand(time_s=a(0.0), dt_s=a(dt), speed_mps=a(w * 0.3), acceleration_mps2=a(0.0),
                      wheel_speed_rad_s=a(w), wheel_torque_Nm=a(tq), gear=a(gear), wheel_acceleration_rad_s2=a(0.0))


def policies(strategy, problem):
    fast = strategy.controller(problem)
    ref = copy.copy(fast)  # the same tuned policy (simulate resets its state) ...
    ref.compiled = False  # ... evaluating through Powertrain.evaluate
    return fast, ref


@pytest.mark.parametrize("name", HYBRIDS)
def test_rows_and_decisions_equal_the_reference(name):
    problem = ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)
    fast, ref = policies(ems.ECMS(), problem)
    n_gears = getattr(getattr(problem.vehicle.powertrain, "transmission", None), "n_gears", 0) or 0
    rng = np.random.default_rng(7)
    for _ in range(150):
        w = float(rng.choice([0.0, rng.uniform(0.1, 120.0)]))
        tq = float(rng.uniform(-1500.0, 1500.0))
        gear = int(rng.integers(0, n_gears + 1)) if n_gears else -1
        d = demand(w, tq, gear)
        a, b = fast._evaluate(d), ref._evaluate(d)
        for x, y in zip(a, b):
            assert same(x, y)
        soc = float(rng.uniform(0.3, 0.8))
        state = {"soc": soc, "engine_on": bool(rng.random() < 0.5), "speed_mps": w * 0.3, "time_s": 0.0}
        assert fast(0.0, state, d) == ref(0.0, state, d)
        assert fast.last.index == ref.last.index
    assert fast.compiled  # the compiled decision row was taken


@pytest.mark.parametrize("strategy", [ems.ECMS(), ems.AdaptiveECMS()], ids=["ecms", "aecms"])
@pytest.mark.parametrize("name", ["prius", "parallel_hev", "series_hev"])
def test_closed_loop_compiled_policy_equals_reference(name, strategy, assert_same_run):
    problem = ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)
    runs = []
    for pol in policies(strategy, problem):
        runs.append(ForwardModel(problem.vehicle, problem.cycle).simulate(pol, 0.6))
    assert_same_run(*runs)
