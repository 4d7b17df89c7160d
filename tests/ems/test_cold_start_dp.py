"""Dynamic programming with the engine's warm-up (ems.cold_start)."""
import numpy as np
import pytest

import ems
from ems import cold_start as cs
from ems.errors import ProblemError


@pytest.fixture(scope="module")
def prius_ece():
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    return p, ems.DynamicProgramming().solve(p)


def test_a_warm_schedule_without_heat_value_is_the_warm_problem(prius_ece):
    p, hot = prius_ece
    n = p.n_steps
    th = p.vehicle.thermal.thermostat_C
    warm = ems.Problem(vehicle=p.vehicle, cycle=p.cycle, soc_init=0.6,
                       warm_up=cs.WarmUp(np.full(n, th), np.zeros(n)))
    a, b = p.table(101), warm.table(101)
    np.testing.assert_array_equal(a.fuel_g, b.fuel_g)
    assert ems.DynamicProgramming().solve(warm).fuel_g == hot.fuel_g


def test_the_heat_value_is_the_cold_fuel_saved_per_joule_of_heat(prius_ece):
    """lambda_k against a brute force: a joule of heat added at step k, the trace again, the
    trajectory's cold fuel (its operating points held)."""
    p, hot = prius_ece
    veh = p.vehicle
    w, t, f, dt, _ = cs._trajectory_point(hot)  # (the Prius: no shift, every step engaged)
    temp, cold = cs.temperature_trace(veh, w, t, f, dt, 23.0, 23.0)
    lam = cs.heat_value(veh, w, t, f, dt, temp)
    th, e = veh.thermal, veh.engine
    for k in (10, 60, 120):
        dq = 2e3  # J of heat: a fuel power of dq / (x_c dt) more in step k
        x = th.step_C(temp[k], cold[k] * e.lhv_J_per_g + dq / (th.coolant_heat_share * dt[k]), 23.0, dt[k])
        total = 0.0
        for j in range(k + 1, len(dt)):
            c = th.cold_fuel_rate(e, w[j], t[j], f[j], x)
            total += c * dt[j]
            x = th.step_C(x, c * e.lhv_J_per_g, 23.0, dt[j])
        saved = (np.sum(cold[k + 1:] * dt[k + 1:]) - total) / dq
        assert lam[k] == pytest.approx(saved, rel=0.01), k
    assert np.all(lam >= 0) and lam[0] > lam[-10]


def test_the_fixed_point_converges_and_is_no_worse_cold_than_the_warm_optimum(prius_ece):
    p, hot = prius_ece
    sol = cs.solve(p, iterations=6)
    h = sol.history
    assert len(h) >= 2
    assert abs(h["cold fuel [g]"].iloc[-1] / h["cold fuel [g]"].iloc[-2] - 1) < 1e-2
    hot_cold = cs.cold_fuel_g(p.vehicle, hot, 23.0, 23.0)
    assert h["cold fuel [g]"].iloc[0] == pytest.approx(hot_cold)
    assert sol.cold_fuel_g <= hot_cold * 1.002
    assert sol.cold_fuel_g > 1.05 * hot.fuel_g  # the ECE from 23 deg C: the engine never warms
    assert sol.result.success


def test_bad_warm_ups_are_refused_before_any_work(prius_ece):
    p, _ = prius_ece
    with pytest.raises(ProblemError, match="warm_up.temperature_C: \\(3,\\) values, needs 195"):
        ems.Problem(vehicle="prius", cycle="ECE", warm_up=cs.WarmUp(np.zeros(3), np.zeros(3)))
    import models

    bare = models.vehicle.from_dict({k: v for k, v in p.vehicle.data.items() if k != "engine_thermal"})
    with pytest.raises(ProblemError, match="no \\[engine_thermal\\] section"):
        cs.solve(ems.Problem(vehicle=bare, cycle="ECE"))
