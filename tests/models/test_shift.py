"""A manual gear change in a backward-model interval (models.shift): the clutch open for part of
the interval, the engine's lag afterwards, and the books of both parts (issue 13, item 8)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import cycles
import ems
import models
from models import shift
from models.backward import evaluate_trajectory
from models.topologies.base import balance_residual


def insight_step(v0, v1):
    """The Insight's demand over one 1 s interval from ``v0`` to ``v1`` [m/s]."""
    veh = models.load_vehicle("insight")
    cyc = cycles.Cycle("one", [0.0, 1.0, 2.0], [v0, v1, v1])
    return veh, veh.powertrain.demand(cyc)[np.array([0])]


def controls(load, gear, share=0.0):
    return {"engine_load": np.array([load]), "gear": np.array([float(gear)]),
            "friction_brake_share": np.array([share])}


def one(op, name):
    return float(np.ravel(getattr(op, name))[0])


def test_open_share_and_the_engines_lag_by_hand():
    """0.4 s of a 1 s interval with the clutch open; over the 0.6 s engaged the engine's power
    rises as ``1 - exp(-t / 0.2 s)``, whose mean is ``1 - (0.2 / 0.6)(1 - e^-3)`` = 0.68327."""
    assert float(shift.open_fraction(1.0)) == pytest.approx(0.4)
    assert float(shift.open_fraction(0.3)) == pytest.approx(1.0)  # (a shift outlasts a short interval)
    assert float(shift.lag_factor(0.6)) == pytest.approx(1 - (0.2 / 0.6) * (1 - math.exp(-3)), rel=1e-12)
    assert float(shift.lag_factor(0.6)) == pytest.approx(0.683262, abs=1e-6)
    assert float(shift.lag_factor(0.0)) == 0.0


def test_a_braking_shift_loses_the_open_times_regeneration():
    """Braking from 10 to 8 m/s in 3rd gear: with the clutch open for 0.4 s the friction brakes
    take all of that time's braking, so they take at least 0.4 of the interval's braking
    power; the regeneration falls by the open part's; the books close."""
    veh, st = insight_step(10.0, 8.0)
    pt = veh.powertrain
    plain = pt.evaluate(st, controls(0.0, 3))
    shifted = shift.evaluate(pt, st, controls(0.0, 3))
    p_wheel = float(st.wheel_torque_Nm[0] * st.wheel_speed_rad_s[0])
    assert p_wheel < -5e3
    assert one(shifted, "wheel_power_W") == pytest.approx(p_wheel, rel=1e-12)
    engaged, e_ctrl, coast, o_ctrl, f = shift.parts(st, controls(0.0, 3))
    opened = pt.evaluate(coast, o_ctrl)
    # open: the brakes take the vehicle's braking and the geared parts' (J dw/dt) beside
    assert one(opened, "friction_brake_power_W") >= -p_wheel
    assert one(opened, "motor_torque_Nm") >= 0.0  # (no regeneration: it turns the dragged engine)
    assert one(shifted, "friction_brake_power_W") == pytest.approx(
        0.6 * one(plain, "friction_brake_power_W") + 0.4 * one(opened, "friction_brake_power_W"), rel=1e-12)
    assert one(shifted, "friction_brake_power_W") >= 0.4 * -p_wheel
    assert one(shifted, "bus_power_W") > one(plain, "bus_power_W") + 0.3 * 1e3  # less charging
    assert one(shifted, "fuel_rate_g_s") == 0.0
    assert abs(float(balance_residual(shifted)[0])) < 1e-9 * abs(p_wheel)


def test_a_driving_shift_delivers_the_work_in_the_engaged_time():
    """Accelerating from 8 to 9 m/s in 2nd gear at 40 % load: the wheel work of the interval
    is delivered in its 0.6 s engaged (the wheel torque 1/0.6 times), the engine at 0.683 of
    its load there (its lag), nothing fuelled in the 0.4 s open; the open time's engine is
    dragged at the gear's speed by the IMA motor on its shaft (bus power = its drag / the
    motor's efficiency, > 0)."""
    veh, st = insight_step(8.0, 9.0)
    pt = veh.powertrain
    c = controls(0.4, 2)
    shifted = shift.evaluate(pt, st, c)
    engaged, e_ctrl, coast, o_ctrl, f = shift.parts(st, c)
    assert float(engaged.wheel_torque_Nm[0]) == pytest.approx(float(st.wheel_torque_Nm[0]) / 0.6, rel=1e-12)
    assert float(e_ctrl["engine_load"][0]) == pytest.approx(0.4 * float(shift.lag_factor(0.6)), rel=1e-12)
    assert float(o_ctrl["engine_load"][0]) == 0.0 and float(coast.wheel_torque_Nm[0]) == 0.0
    op_e, op_o = pt.evaluate(engaged, e_ctrl), pt.evaluate(coast, o_ctrl)
    assert one(op_o, "fuel_rate_g_s") == 0.0
    drag = -one(op_o, "engine_torque_Nm") * one(op_o, "engine_speed_rad_s")
    assert drag > 1e3 and one(op_o, "bus_power_W") > drag  # the motor turns the unfuelled engine
    assert one(shifted, "fuel_rate_g_s") == pytest.approx(0.6 * one(op_e, "fuel_rate_g_s"), rel=1e-12)
    p_wheel = float(st.wheel_torque_Nm[0] * st.wheel_speed_rad_s[0])
    assert one(shifted, "wheel_power_W") == pytest.approx(p_wheel, rel=1e-12)
    assert abs(float(balance_residual(shifted)[0])) < 1e-9 * p_wheel


def test_mixed_rows_are_the_mixed_operation():
    """The causal policies' compiled rows of a shift (shift.decision_rows) equal the
    vectorised evaluation (shift.evaluate) control by control."""
    veh, st = insight_step(8.0, 9.0)
    pt = veh.powertrain
    grid = {k: np.ascontiguousarray(v, dtype=float) for k, v in
            models.topologies.base.with_brake_shares(pt.decision_grid(11)).items()}
    rows = shift.decision_rows(pt, float(st.wheel_speed_rad_s[0]), float(st.wheel_torque_Nm[0]), grid,
                               float(st.wheel_acceleration_rad_s2[0]), float(st.dt_s[0]))
    op = shift.evaluate(pt, st, {k: v for k, v in grid.items()})
    from models.physics.point import O_BUS, O_FLAGS, O_FUEL
    ok = np.asarray(op.infeasible) == 0
    assert np.array_equal(rows[:, O_FLAGS] == 0, ok)
    assert np.allclose(rows[ok, O_FUEL], np.asarray(op.fuel_rate_g_s)[ok], rtol=1e-12, atol=1e-12)
    assert np.allclose(rows[ok, O_BUS], np.asarray(op.bus_power_W)[ok], rtol=1e-12, atol=1e-9)


def test_the_backward_model_books_a_chosen_gears_changes_only():
    """A chosen gear that changes once in motion books that one interval as a shift (fuel and
    bus power as shift.evaluate gives them); the same trajectory in the shift rule's gears
    (no gear control) books none; at rest a gear change is no shift."""
    veh = models.load_vehicle("insight")
    cyc = cycles.Cycle("c", np.arange(8.0), [0.0, 0.0, 3.0, 6.0, 8.0, 9.0, 9.0, 9.0])
    d = veh.powertrain.demand(cyc)
    gear = np.array([3.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    ctrl = {"engine_load": np.full(7, 0.3), "gear": gear}
    tr = evaluate_trajectory(veh, d, ctrl, 0.6)
    assert tr.shifts == 1
    k = 4  # 1st -> 2nd at t = 4 s, in motion (the change at rest, t = 0 -> 1, is none)
    op = shift.evaluate(veh.powertrain, d[np.array([k])], {n: v[[k]] for n, v in ctrl.items()})
    assert float(tr.operation.fuel_rate_g_s[k]) == pytest.approx(one(op, "fuel_rate_g_s"), rel=1e-12)
    assert float(tr.operation.bus_power_W[k]) == pytest.approx(one(op, "bus_power_W"), rel=1e-12)
    plain = veh.powertrain.evaluate(d.steps, ctrl)
    others = np.arange(7) != k
    assert np.array_equal(np.asarray(tr.operation.fuel_rate_g_s)[others], np.asarray(plain.fuel_rate_g_s)[others])
    rule = evaluate_trajectory(veh, d, {"engine_load": ctrl["engine_load"]}, 0.6)  # the shift rule's gears:
    assert rule.shifts == int(np.count_nonzero(d.rule_shifts))  # their own shifts
    assert abs(tr.energy()["relative_residual"]) < 1e-12


def test_ecms_drives_the_shift_rules_gears_unless_asked_to_choose():
    """ECMS on the Insight takes the shift rule's gears by default (no gear control: the shift
    rule's shifts booked, models.shift.put_off); with decide_gear it chooses the gear, each
    change booked as a shift."""
    p = ems.Problem(vehicle="insight", cycle="NEDC", soc_init=0.6)
    assert "gear" not in p.table(21, gears=False).controls
    p = ems.Problem(vehicle="insight", cycle="HWFET", soc_init=0.6)
    r = ems.ECMS(control_points=21).solve(p)
    assert r.trajectory.shifts == int(np.count_nonzero(p.demand.rule_shifts)) > 0
    chosen = ems.ECMS(control_points=21, decide_gear=True, equivalence_factor=2.5).solve(p)
    assert chosen.trajectory.shifts > 0
    with pytest.raises(ems.SettingsError, match="decide_gear"):
        ems.ECMS(decide_gear="yes")


def test_a_shifts_cold_fuel_is_its_engaged_parts():
    """The cold engine's fuel over a shift interval (ems.cold_start, the engaged share 0.6)
    is 0.6 times the cold fuel of the engaged part's own operating point, not the cold fuel
    at the interval's mean warm rate."""
    veh, st = insight_step(8.0, 9.0)
    th, e = veh.thermal, veh.engine
    c = controls(0.5, 2)
    mixed = shift.evaluate(veh.powertrain, st, c)
    engaged, e_ctrl, _, _, f = shift.parts(st, c)
    part = veh.powertrain.evaluate(engaged, e_ctrl)
    args = (one(mixed, "engine_speed_rad_s"), one(mixed, "engine_torque_Nm"))
    assert args == (one(part, "engine_speed_rad_s"), one(part, "engine_torque_Nm"))
    want = 0.6 * th.cold_fuel_rate(e, *args, one(part, "fuel_rate_g_s"), 30.0)
    got = th.cold_fuel_rate(e, *args, one(mixed, "fuel_rate_g_s"), 30.0, 1.0 - float(f[0]))
    assert got == pytest.approx(want, rel=1e-12)
    assert got > one(mixed, "fuel_rate_g_s") * 1.05  # (the cold engine burns more)


def test_a_forced_shift_at_full_load_keeps_the_traction():
    """At 30 km/h in 5th gear the Insight's engine would turn below idle: a shift out of 5th
    cannot be put off (2nd gear turns it well above idle). Into 2nd at full load while
    accelerating at 1.3 m/s^2 the engaged part cannot make up the open time's wheel work (1/0.6
    of it, the engine at 0.68 of its load): as an optional shift it is infeasible; as a forced
    one it is booked as the interval without the open clutch, feasible."""
    veh, st = insight_step(8.0, 9.3)
    pt = veh.powertrain
    w = float(st.wheel_speed_rad_s[0])
    w_e5 = w * pt.final_drive.ratio * float(pt.gear_ratios[4])
    assert w_e5 < veh.engine.idle_speed_rad_s
    assert bool(shift.forced(pt, w, 5)) and not bool(shift.forced(pt, w, 2)) and not bool(shift.forced(pt, w, 0))
    c = controls(1.0, 2)
    plain = pt.evaluate(st, c)
    assert int(plain.infeasible[0]) == 0
    strict, share = shift.evaluate(pt, st, c, with_share=True)
    assert int(strict.infeasible[0]) != 0 and float(share[0]) == pytest.approx(0.4)
    kept, share = shift.evaluate(pt, st, c, forced=np.array([True]), with_share=True)
    assert int(kept.infeasible[0]) == 0 and float(share[0]) == 0.0
    assert one(kept, "fuel_rate_g_s") == one(plain, "fuel_rate_g_s")
