"""The engine restart restriction (ems.restart): checked input, DP's exact minimum off-time
and start budget, the causal strategies' hold and where it gives way."""
import math

import numpy as np
import pytest

import ems
from ems.dp.kernels import transitions
from ems.restart import ALLOWANCE, held, off_before_starts, parameters, start_budget

DP = dict(soc_points=201, control_points=41)


@pytest.mark.parametrize("spec, message", [
    ({"min_off_s": -1}, "engine_restart min_off_s = -1 must be a number 0.0 to 600.0 s"),
    ({"min_off_s": 601}, "engine_restart min_off_s = 601"),
    ({"starts_per_km": 0}, "engine_restart starts_per_km = 0 must be a number > 0"),
    ({"starts_per_km": "2"}, "engine_restart starts_per_km = '2'"),
    ({"min_of_s": 5}, "give min_off_s [s] and/or starts_per_km"),
    ({"soc_reserve": 0.5}, "give min_off_s [s] and/or starts_per_km"),
    ({"min_off_s": 5, "soc_reserve": 0.95}, "engine_restart soc_reserve = 0.95 must lie in the SOC window"),
])
def test_a_bad_restriction_is_refused_when_the_problem_is_made(spec, message):
    with pytest.raises(ems.ProblemError, match=message.replace("[", r"\[").replace("]", r"\]")):
        ems.Problem(vehicle="prius", cycle="ECE", engine_restart=spec)


def test_the_mode_machine_holds_the_engine_off_for_n_off_steps():
    nxt, started = transitions(1, 3, False)  # modes: 0 off, 1 on, 2 and 3 held off for 1 and 2 steps
    assert nxt[:, 0].tolist() == [0, 2, 3, 0]  # off: 1 -> 2 -> 3 -> 0
    assert nxt[:, 1].tolist() == [1, 1, -1, -1]  # on: a start only from mode 0
    assert started[:, 1].tolist() == [True, False, False, False]
    nxt, started = transitions(1, 3, True)  # where turning it on is no start from rest: allowed
    assert nxt[:, 1].tolist() == [1, 1, 1, 1]
    nxt, _ = transitions(1, 1, False)  # no minimum off-time: the two-mode machine
    assert nxt.tolist() == [[0, 1], [0, 1]]


def test_off_times_before_starts_are_counted_from_the_last_turn_off():
    on = np.array([0, 1, 1, 0, 0, 1, 0, 1, 0, 0, 0, 1], bool)
    rest = np.ones(on.size, bool)
    rest[7] = False  # a refuel of a turning engine: no start
    assert off_before_starts(on, rest, 1.0).tolist() == [math.inf, 2.0, 3.0]


def test_the_causal_hold_counts_off_time_and_the_start_budget():
    p = ems.Problem(vehicle="prius", cycle="NEDC", engine_restart={"min_off_s": 10, "starts_per_km": 0.5})
    par = parameters(p)
    soc = 0.6
    assert held(par, 9.0, 0.0, 0.0, soc) and not held(par, 10.0, 0.0, 0.0, soc)
    assert not held(par, 10.0, 0.0, 0.0, soc)  # the first start is allowed (the allowance)
    assert held(par, 10.0, 1.0, 1.9, soc)  # 1 + 0.5 x 1.9 km: no second start before 2 km
    assert not held(par, 10.0, 1.0, 2.0, soc)
    assert not held(par, 0.0, 5.0, 0.0, p.restart_reserve_soc - 1e-6)  # below the reserve it gives way
    assert start_budget(p) == pytest.approx(0.5 * 11.0132, rel=1e-4)  # NEDC: 11.013 km


@pytest.fixture(scope="module")
def insight_ece():
    return [ems.Problem(vehicle="insight", cycle="ECE", engine_restart=r) for r in (None, {"min_off_s": 36},
                                                                                    {"min_off_s": 90})]


def test_dp_keeps_the_minimum_off_time_exactly(insight_ece):
    free, r36, r90 = (ems.DynamicProgramming(**DP).solve(p) for p in insight_ece)
    assert free.success and r36.success and r90.success
    assert free.shortest_off_before_start_s < 36  # the restriction binds ...
    assert r36.shortest_off_before_start_s >= 36  # ... and is kept
    assert r36.info["engine_modes"] == 1 + 1 + 35  # off, on, held for 1..35 steps (dt = 1 s)
    assert r90.engine_starts == 1  # the ECE's stops are shorter than 90 s: one start only
    assert r90.fuel_g > r36.fuel_g > free.fuel_g - 0.01 * free.fuel_g  # (DP's grid error about 1 %)


@pytest.mark.slow
def test_dp_kernel_and_numpy_core_agree_with_held_modes(insight_ece):
    p = ems.Problem(vehicle="insight", cycle="ECE", engine_restart={"min_off_s": 36}, soc_window=(0.45, 0.75))
    kw = dict(soc_points=121, control_points=21, boundary="none", engine_state=True)
    a = ems.DynamicProgramming(backend="numba", **kw).backward(p)
    b = ems.DynamicProgramming(backend="numpy", **kw).backward(p)
    fa, fb = np.isfinite(a.cost_to_go), np.isfinite(b.cost_to_go)
    assert np.array_equal(fa, fb)
    assert np.allclose(a.cost_to_go[fa], b.cost_to_go[fb], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_dp_prices_starts_until_the_budget_holds():
    base = ems.Problem(vehicle="prius", cycle="NEDC")
    free = ems.DynamicProgramming(**DP).solve(base)
    tight = ems.Problem(vehicle="prius", cycle="NEDC", engine_restart={"starts_per_km": 0.5})
    res = ems.DynamicProgramming(**DP).solve(tight)
    assert free.engine_starts > start_budget(tight)  # the budget binds
    assert res.success and res.engine_starts <= start_budget(tight)
    assert res.info["start_price [g]"] > 0 and res.info["start_price_solves [-]"] > 1
    assert res.fuel_g > free.fuel_g  # fewer starts cost fuel here
    loose = ems.Problem(vehicle="prius", cycle="NEDC", engine_restart={"starts_per_km": 5.0})
    same = ems.DynamicProgramming(**DP).solve(loose)  # a budget that does not bind: no price, the same plan
    assert same.info["start_price [g]"] == 0.0 and same.fuel_g == pytest.approx(free.fuel_g, rel=1e-12)


def test_dp_bounds_what_the_price_search_may_miss_under_a_budget(insight_ece):
    """On the ECE the Insight's optimum starts 3 to 4 times (the grid); with a budget of 2 the
    price per start jumps from plans of 3 starts to plans of 1 (the Lagrangian gap): the plan
    keeps the budget, and the dual bound lies below every plan within it (the 36 s minimum
    off-time's 2 starts are one such plan), so the result says how much it may miss."""
    # r36's plan comes from another state space (the held modes), so the comparison with the dual
    # bound needs DP's grid error (about 1 % at 201 x 41) below their distance: a finer grid
    fine = dict(soc_points=401, control_points=101)
    free, r36 = (ems.DynamicProgramming(**fine).solve(p) for p in insight_ece[:2])
    two = ems.Problem(vehicle="insight", cycle="ECE",
                      engine_restart={"starts_per_km": 2 / float(insight_ece[0].cycle.distance_km)})
    res = ems.DynamicProgramming(**fine).solve(two)
    assert free.engine_starts > 2 and r36.engine_starts == 2 and res.engine_starts <= 2
    bound, cost = res.info["start_budget_bound [g]"], res.info["dp_cost [g]"]
    # every 2-start plan lies above the bound, r36's (another state space) within DP's grid
    # error (measured 0.12 % below it at 401 x 101)
    assert bound <= cost and bound <= 1.005 * r36.info["dp_cost [g]"]
    assert res.info["start_budget_gap [%]"] == pytest.approx(100 * (cost - bound) / cost)
    assert res.info["start_budget_gap [%]"] > 1 and "may cost up to" in res.message
    assert "start_budget_gap [%]" not in r36.info  # no budget, no gap
    # the closed-loop controller takes the tables the solve's price search found (no second search)
    dp = ems.DynamicProgramming(**fine)
    again = dp.solve(two)
    assert again.fuel_g == res.fuel_g
    dp._optimal = None  # a second price search would fail here
    assert dp.controller(two).tabs is two._tables[dp._budget_key()]


def test_dp_refuses_a_budget_below_what_the_cycle_needs():
    p = ems.Problem(vehicle="insight", cycle="ECE", engine_restart={"starts_per_km": 0.5})  # 0.5 starts on 1 km
    res = ems.DynamicProgramming(**DP).solve(p)
    assert not res.success and "allows 0.507 starts" in res.message


def test_dp_without_an_engine_state_cannot_keep_the_restriction(insight_ece):
    with pytest.raises(ems.SettingsError, match="engine_state = False: the engine restart restriction"):
        ems.DynamicProgramming(engine_state=False, **DP).solve(insight_ece[1])


def _give_way_only(res, min_off=0.0, starts_per_km=math.inf):
    """Every start the hold should have held back (after less than ``min_off`` s off, or one
    beyond the budget ``ALLOWANCE + starts_per_km * d`` at the distance travelled) is one it
    had to let through: the SOC below the reserve, or no engine-off control of the table
    feasible on the battery there. Returns how many there were."""
    p = res.problem
    on = np.asarray(res.trajectory.operation.engine_on, bool)
    soc = res.timeseries["soc [-]"].to_numpy()
    table = p.table(101)
    fuel, bus, inf, engine_on = table.kernel_inputs
    d_km = np.concatenate([[0.0], np.cumsum(p.demand.steps.speed_mps * table.dt_s)])[:-1] / 1000.0
    off, starts, n = math.inf, 0, 0
    for k in range(on.size):
        if on[k]:
            if (k == 0 or not on[k - 1]) and p.starts_from_rest[k]:
                if off < min_off or starts + 1 > ALLOWANCE + starts_per_km * d_km[k]:
                    cols = ~engine_on[k] & (inf[k] == 0)
                    st = p.vehicle.battery.step(soc[k], bus[k][cols], table.dt_s[k])
                    assert soc[k] < p.restart_reserve_soc or not np.any(st.feasible), k
                    n += 1
                starts += 1
            off = 0.0
        else:
            off += float(table.dt_s[k])
    return n


@pytest.mark.parametrize("name", ["ecms", "aecms"])
def test_ecms_holds_a_start_back_unless_electric_drive_cannot_give_the_demand(name):
    base = ems.strategy(name).solve(ems.Problem(vehicle="prius", cycle="NEDC"))
    res = ems.strategy(name).solve(ems.Problem(vehicle="prius", cycle="NEDC", engine_restart={"min_off_s": 15}))
    assert base.shortest_off_before_start_s < 15
    given_way = _give_way_only(res, 15)
    assert res.engine_starts <= base.engine_starts + given_way


@pytest.mark.parametrize("name", ["thermostat", "rules"])
def test_the_rules_hold_a_start_back(name):
    res = ems.strategy(name).solve(ems.Problem(vehicle="prius", cycle="NEDC", engine_restart={"min_off_s": 15}))
    ts = res.timeseries
    hold = ts["mode_rule"].to_numpy() == "restart_hold"
    assert res.info["steps_restart_hold [-]"] == np.count_nonzero(hold) > 0
    assert not np.any(ts["engine_on [-]"].to_numpy()[hold] > 0)  # a held step runs no engine


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ecms", "thermostat"])
def test_causal_controllers_keep_the_hold_in_closed_loop(name):
    p = ems.Problem(vehicle="prius", cycle="ECE", engine_restart={"starts_per_km": 1.0})
    f1 = ems.validate(ems.strategy(name), p)
    def starts(f):
        on = f.timeseries["engine_on [-]"].to_numpy() > 0
        return int(np.count_nonzero(on[1:] & ~on[:-1]) + on[0])
    # the backward run keeps the budget but for the starts its hold had to let through (here the
    # hills of the ECE the battery cannot climb alone at this SOC; the hold cannot know them in
    # advance, so the restricted ECMS may spend its allowance earlier and start more often than
    # without the restriction: 3 starts against 2, measured) ...
    given_way = _give_way_only(f1.backward, starts_per_km=1.0)
    assert f1.backward.engine_starts <= ALLOWANCE + 1.0 * p.cycle.distance_km + given_way
    # ... and the closed loop keeps the hold as its backward run does
    assert starts(f1) <= max(f1.backward.engine_starts, ALLOWANCE + 1.0 * p.cycle.distance_km)
    assert f1.speed_error_max_kmh < 2.0  # the car still follows the cycle


def test_a_plan_without_a_solution_is_not_searched_for_a_start_price():
    """A problem without a restart restriction whose DP finds no path (the Prius with 20 of its
    40 modules and MG2 scaled by 0.7, its test mass with them, cannot take the UDDS's hill at
    t = 193 s from any SOC) ends after one solve with DP's own reason: no price per start
    makes an infeasible plan feasible, and there is no restriction to name."""
    import models

    base = models.load_vehicle("prius")
    ov = {"battery.n_series": 20, "motor.torque_scale": 0.7}
    small = models.load_vehicle("prius", overrides=ov)
    mass = base.chassis.mass_kg + small.component_mass_kg - base.component_mass_kg
    veh = models.load_vehicle("prius", overrides={**ov, "chassis.mass_kg": mass})
    for restart in (None, {"starts_per_km": 5.0}):
        res = ems.DynamicProgramming().solve(ems.Problem(vehicle=veh, cycle="UDDS", engine_restart=restart))
        assert res.status == "no_solution"
        assert "t = 193 s" in res.message and "restart restriction" not in res.message
    assert res.info["start_price_solves [-]"] == 1
