"""The inner choices dynamic programming and ECMS may decide on (issue 13, item 6): the power
split's engine speed and the CVT's ratio chosen on equivalent fuel (``speed_equivalence``),
and the friction brakes' share of the braking (``friction_brake_share``). Oracles written
here: every candidate evaluated explicitly and the least equivalent fuel taken; the brake
share against the powertrain evaluated at the reduced wheel torque and the energy balance.
"""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest
from test_evaluate_speed_equivalence import column, nedc  # (powertrain, NEDC demand); steps as (n, 1)

import ems
import models
from models.topologies import balance_residual
from models.topologies.base import StepDemand

LHV = 42600.0  # J/g, the shipped engines' heating value (checked below)


def equivalent_cost(op, s):
    """``fuel + (1e-12 + s / LHV) P_bus`` where feasible, else inf (the search's cost)."""
    return np.where(op.infeasible == 0, op.fuel_rate_g_s + (1e-12 + s / LHV) * op.bus_power_W, np.inf)


def test_the_shipped_engines_heating_value():
    for name in ("prius", "parallel_hev"):
        assert models.load_vehicle(name).engine.lhv_J_per_g == LHV


def test_power_split_at_equivalence_zero_is_the_least_fuel_speed():
    pt, d = nedc("prius")
    steps = column(d[np.arange(0, d.n_steps, 7)])
    p = np.asarray(pt.control_grid(11)["engine_power_W"])[None, :]
    a = pt.evaluate(steps, {"engine_power_W": p})
    b = pt.evaluate(steps, {"engine_power_W": p, "speed_equivalence": np.zeros_like(p)})
    for f in ("fuel_rate_g_s", "bus_power_W", "engine_speed_rad_s", "infeasible"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.mark.parametrize("s", [2.5, 6.0])
def test_power_split_speed_equivalence_minimises_equivalent_fuel_over_all_candidates(s):
    """At every (NEDC step, fuelled power) pair: the chosen speed's equivalent fuel equals the
    least over every candidate speed evaluated explicitly; where it departs from the
    least-fuel speed it burns more fuel and draws less from the bus (the trade it makes)."""
    pt, d = nedc("prius")
    steps = d[np.arange(0, d.n_steps, 5)]
    p = np.asarray(pt.control_grid(11)["engine_power_W"])[1:]
    st = column(steps)
    chosen = pt.evaluate(st, {"engine_power_W": p[None, :], "speed_equivalence": np.full((1, p.size), s)})
    least_fuel = pt.evaluate(st, {"engine_power_W": p[None, :]})
    st3 = StepDemand(**{f.name: np.asarray(getattr(st, f.name))[..., None] for f in fields(StepDemand)})
    every = pt.evaluate(st3, {"engine_power_W": p[None, :, None], "engine_speed_rad_s": pt.speed_candidates})
    best = np.min(equivalent_cost(every, s), axis=-1)
    got = equivalent_cost(chosen, s)
    ok = np.isfinite(best)
    assert ok.mean() > 0.3
    np.testing.assert_array_equal(np.isfinite(got), ok)
    np.testing.assert_allclose(got[ok], best[ok], rtol=1e-12, atol=0.0)
    moved = ok & (chosen.engine_speed_rad_s != least_fuel.engine_speed_rad_s)
    assert moved.sum() > 20  # the choice matters at many points
    assert np.all(chosen.fuel_rate_g_s[moved] >= least_fuel.fuel_rate_g_s[moved])
    assert np.all(chosen.bus_power_W[moved] < least_fuel.bus_power_W[moved])


def test_cvt_speed_equivalence_minimises_over_the_line_ratio_and_the_spread_ratios():
    pt, d = nedc("parallel_hev")
    s = 3.0
    steps = d[np.arange(0, d.n_steps, 5)]
    p = np.asarray(pt.control_grid(11)["engine_power_W"])[1:]
    st = column(steps)
    chosen = pt.evaluate(st, {"engine_power_W": p[None, :], "speed_equivalence": np.full((1, p.size), s)})
    line = pt.evaluate(st, {"engine_power_W": p[None, :]})
    tx = pt.transmission
    costs = [equivalent_cost(line, s)]
    for r in np.linspace(tx.ratio_min, tx.ratio_max, 9):
        costs.append(equivalent_cost(pt.evaluate(st, {"engine_power_W": p[None, :], "cvt_ratio": r}), s))
    best = np.min(costs, axis=0)
    got = equivalent_cost(chosen, s)
    ok = np.isfinite(best)
    assert ok.mean() > 0.3
    np.testing.assert_allclose(got[ok], best[ok], rtol=1e-12, atol=0.0)
    # where nothing is feasible it falls back to the line's ratio, like the default
    np.testing.assert_array_equal(chosen.ratio[~ok], line.ratio[~ok])


def test_speed_controls_exclude_each_other():
    pt, d = nedc("prius")
    with pytest.raises(KeyError, match="engine_speed_rad_s or speed_equivalence"):
        pt.evaluate(d[300], {"engine_power_W": 1e4, "engine_speed_rad_s": 200.0, "speed_equivalence": 2.5})
    with pytest.raises(ValueError, match="speed_equivalence must be >= 0"):
        pt.evaluate(d[300], {"engine_power_W": 1e4, "speed_equivalence": -1.0})
    cvt, dc = nedc("parallel_hev")
    with pytest.raises(KeyError, match="cvt_ratio or speed_equivalence"):
        cvt.evaluate(dc[300], {"engine_power_W": 1e4, "cvt_ratio": 1.0, "speed_equivalence": 2.5})


# -- the friction brakes' share ---------------------------------------------------------

@pytest.mark.parametrize("name", ["prius", "parallel_hev", "series_hev", "insight"])
def test_brake_share_gives_the_friction_brakes_their_part_of_the_braking(name):
    """On every braking NEDC step, engine unfuelled: with share beta the powertrain works as
    at the wheel torque ``(1 - beta) T`` and acceleration ``(1 - beta) dw/dt`` and the friction
    brakes take ``-beta T w`` more, and their share of the geared parts' kinetic power;
    the wheel power stays ``T w`` and the energy balance closes; driving steps are unchanged
    to the bit."""
    pt, d = nedc(name)
    k = np.arange(d.n_steps)
    braking = k[np.asarray(d.steps.wheel_torque_Nm) < 0]
    driving = k[np.asarray(d.steps.wheel_torque_Nm) > 0][::5]
    control = "engine_load" if "engine_load" in pt.decision_grid(3) else pt.power_control
    off_b, off_d = np.zeros(braking.size), np.zeros(driving.size)  # engine unfuelled, one per step
    for beta in (0.5, 1.0):
        st = d[braking]
        op = pt.evaluate(st, {control: off_b, "friction_brake_share": beta}, soc=0.6)
        reduced = pt.evaluate(replace(st, wheel_torque_Nm=(1 - beta) * st.wheel_torque_Nm,
                                      wheel_acceleration_rad_s2=(1 - beta) * st.wheel_acceleration_rad_s2),
                              {control: off_b}, soc=0.6)
        t, w = st.wheel_torque_Nm, st.wheel_speed_rad_s
        np.testing.assert_array_equal(op.bus_power_W, reduced.bus_power_W)
        np.testing.assert_array_equal(op.fuel_rate_g_s, reduced.fuel_rate_g_s)
        np.testing.assert_allclose(op.wheel_power_W, t * w, rtol=1e-12)
        full = op.geared_inertia_kgm2 * w * st.wheel_acceleration_rad_s2  # the geared parts' whole kinetic power
        np.testing.assert_allclose(op.driveline_kinetic_W, full, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(op.friction_brake_power_W, reduced.friction_brake_power_W - beta * t * w
                                   + reduced.driveline_kinetic_W - op.driveline_kinetic_W, rtol=1e-12, atol=1e-9)
        assert np.all(op.friction_brake_power_W >= -1e-9)
        ok = op.infeasible == 0
        assert ok.mean() > 0.5
        assert np.max(np.abs(balance_residual(op)[ok])) < 1e-6 * (1 + np.max(np.abs(t * w)))
        same = pt.evaluate(d[driving], {control: off_d, "friction_brake_share": beta})
        plain = pt.evaluate(d[driving], {control: off_d})
        np.testing.assert_array_equal(same.bus_power_W, plain.bus_power_W)
        np.testing.assert_array_equal(same.friction_brake_power_W, plain.friction_brake_power_W)
    # all friction: the battery gets nothing from the wheels (the auxiliaries still draw)
    all_friction = pt.evaluate(d[braking], {control: off_b, "friction_brake_share": 1.0})
    assert np.all(all_friction.bus_power_W[all_friction.infeasible == 0] >= 0)


def test_brake_share_at_one_point_equals_the_vectorised_path():
    pt, d = nedc("prius")
    k = int(np.flatnonzero(np.asarray(d.steps.wheel_torque_Nm) < -100)[0])
    st = d[k]
    ctrl = {"engine_power_W": 0.0, "friction_brake_share": 0.5}
    a = pt.point(float(st.wheel_speed_rad_s), float(st.wheel_torque_Nm), int(st.gear), ctrl,
               float(st.wheel_acceleration_rad_s2))
    b = pt.evaluate(st, ctrl)
    for f in ("bus_power_W", "wheel_power_W", "friction_brake_power_W", "motor_torque_Nm"):
        assert getattr(a, f) == pytest.approx(float(getattr(b, f)), rel=1e-12, abs=1e-9), f


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan")])
def test_a_brake_share_outside_zero_one_is_refused(bad):
    pt, d = nedc("prius")
    with pytest.raises(ValueError, match=r"friction_brake_share = .* is outside \[0, 1\]"):
        pt.evaluate(d[300], {"engine_power_W": 0.0, "friction_brake_share": bad})


def test_a_car_without_battery_has_no_brake_share():
    pt, d = nedc("reference_car")
    with pytest.raises(KeyError, match="no control"):
        pt.evaluate(d[300], {"friction_brake_share": 0.5})


# -- the table DP and ECMS decide on -------------------------------------------------------

def test_the_table_repeats_brake_share_columns_only_where_the_wheels_brake():
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    t = p.table(11)
    share = np.asarray(t.controls["friction_brake_share"])
    eq = np.asarray(t.controls["speed_equivalence"])
    n_b = 11 + 10  # 11 powers, the 10 fuelled at s = 2.5
    assert t.n_controls == 2 * n_b and set(share) == {0.0, 1.0} and set(eq) == {0.0, 2.5}
    brakes = np.asarray(p.demand.steps.wheel_torque_Nm) < 0
    shared = share > 0
    # where the wheels do not brake a share changes nothing: every share column repeats its
    # parent, the same engine power and speed choice at share 0
    par = t.parents[shared]
    assert np.all(share[par] == 0) and np.all(eq[par] == eq[shared])
    assert not t.distinct[np.ix_(~brakes, shared)].any()
    np.testing.assert_array_equal(t.bus_power_W[np.ix_(~brakes, shared)],
                                  t.bus_power_W[np.ix_(~brakes, t.parents[shared])])
    # where they brake the share columns are the powertrain's at the reduced torque (evaluated)
    assert t.distinct[np.ix_(brakes, shared)].mean() > 0.5
    k = int(np.flatnonzero(brakes)[3])
    j = int(np.flatnonzero((share == 1.0) & (np.asarray(t.controls["engine_power_W"]) == 0))[0])
    op = p.vehicle.powertrain.evaluate(p.demand[k], t.control(j))
    assert t.bus_power_W[k, j] == float(op.bus_power_W) and t.fuel_g[k, j] == 0.0
    # an equivalence column that picks the least-fuel speed repeats its parent too
    assert not t.distinct[:, eq > 0].all() and t.distinct[:, eq > 0].any()
