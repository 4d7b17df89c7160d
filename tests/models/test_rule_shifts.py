"""The shift rule's gears shifted through the clutch (models.shift.put_off,
models.topologies.Demand.rule_shifts): the rule holds a gear the next one cannot shift into, and
every path books the shifts it makes as the backward model's shift (issue 13, item 8)."""
from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

import cycles
import ems
import models
from models import shift
from models.backward import evaluate_trajectory
from models.physics.point import N_OUT, O_BUS, O_FLAGS, O_FUEL, O_ON
from models.topologies.base import StepDemand

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def udds():
    p = ems.Problem(vehicle="insight", cycle="UDDS", soc_init=0.6)
    return p, p.vehicle.powertrain, p.demand


def column(d, k):
    return StepDemand(**{f.name: np.asarray(getattr(d.steps, f.name))[k][:, None] for f in fields(StepDemand)})


def test_a_shift_the_next_gear_cannot_make_is_put_off(udds):
    """Where the demand's gear differs from the speed rule's (shift_gears), the rule's gear
    could not be shifted into: on a grid of 101 engine loads (finer than the rule's probe of 11)
    no load is feasible as a shift into it, with the battery's power at the bottom of its window;
    and the gear kept drives the interval at some load. Each change of the demand's gears in
    motion is a booked shift, none at rest."""
    p, pt, d = udds
    raw = pt.gears(cycles.load("UDDS"), d.steps)  # the speed rule alone
    g = np.asarray(d.steps.gear)
    held = np.flatnonzero(raw != g)
    assert held.size > 10
    loads = np.linspace(0.0, 1.0, 101)[None, :]
    p_max = float(pt.battery.max_discharge_power(pt.battery.soc_min))
    s = column(d, held)
    into = shift.evaluate(pt, s, {"engine_load": loads, "gear": raw[held][:, None].astype(float)})
    ok = (np.asarray(into.infeasible) == 0) & (np.asarray(into.bus_power_W) <= p_max)
    assert not np.any(ok)
    kept = pt.evaluate(s, {"engine_load": loads, "gear": g[held][:, None].astype(float)})
    ok = (np.asarray(kept.infeasible) == 0) & (np.asarray(kept.bus_power_W) <= p_max)
    assert np.all(np.any(ok, axis=1))
    changes = shift.shifts(g)
    assert np.array_equal(d.rule_shifts != shift.NO_SHIFT, changes)
    assert np.count_nonzero(changes) > 50


def test_the_table_and_the_trajectory_book_the_rules_shifts_alike(udds):
    """The control table in the shift rule's gears holds, at each of the rule's shifts, the
    shift's rows (shift.evaluate into the step's gear); a trajectory of the table's controls
    books the same fuel and bus power there, and the open share 0.4."""
    p, pt, d = udds
    table = p.table(11, gears=False)
    k = np.flatnonzero(d.rule_shifts)[:12]
    j = np.arange(table.n_controls)
    grid = {n: np.asarray(v)[None, :] for n, v in table.controls.items()}
    op = shift.evaluate(pt, column(d, k), {**grid, "gear": np.asarray(d.steps.gear)[k][:, None]})
    dt = np.asarray(d.steps.dt_s)[k][:, None]
    ok = table.infeasible[k] == 0
    assert np.array_equal(ok, np.broadcast_to(np.asarray(op.infeasible) == 0, ok.shape))
    assert np.allclose(table.fuel_g[k][ok], (np.broadcast_to(op.fuel_rate_g_s, ok.shape) * dt)[ok], rtol=1e-12)
    assert np.allclose(table.open_share[k], 0.4)
    c = j[np.argmax(ok, axis=1)]  # a feasible column at each of those steps
    ctrl = {n: np.zeros(d.n_steps) for n in table.controls}
    for n, v in table.controls.items():
        ctrl[n][k] = np.asarray(v)[c]
    tr = evaluate_trajectory(p.vehicle, d, ctrl, 0.6)
    assert np.allclose(np.asarray(tr.operation.fuel_rate_g_s)[k] * dt[:, 0], table.fuel_g[k, c], rtol=1e-12)
    assert np.allclose(np.asarray(tr.operation.bus_power_W)[k], table.bus_power_W[k, c], rtol=1e-12, atol=1e-9)
    assert np.allclose(tr.open_share[k], 0.4)
    assert tr.shifts == int(np.count_nonzero(d.rule_shifts))


def test_the_compiled_shift_point_is_the_shift(udds):
    """The rule-based strategies' compiled step evaluates a candidate at a rule's shift with
    shift.shift_point: fuel, bus power, flags and engine state equal shift.evaluate's."""
    p, pt, d = udds
    k = np.flatnonzero(d.rule_shifts == shift.SHIFT)[:20]
    cols = shift.step_columns(d.steps, d.rule_shifts, True)
    powers = np.linspace(0.0, 20e3, 9)
    rec, buf, out = pt.record, np.empty((2, N_OUT)), np.empty(N_OUT)
    st = d.steps
    s = column(d, k)
    ref = shift.evaluate(pt, s, {"engine_power_W": powers[None, :], "gear": np.asarray(st.gear)[k][:, None]})
    for i, kk in enumerate(k):
        for m, a in enumerate(powers):
            shift.shift_point(rec, 0, float(st.wheel_speed_rad_s[kk]), float(st.wheel_torque_Nm[kk]),
                              float(st.wheel_acceleration_rad_s2[kk]), a, 0.0, int(st.gear[kk]), cols[kk], buf, out)
            bad = int(np.broadcast_to(ref.infeasible, (k.size, powers.size))[i, m])
            assert int(out[O_FLAGS]) == bad
            if bad == 0:
                assert out[O_FUEL] == pytest.approx(float(np.broadcast_to(ref.fuel_rate_g_s, (k.size, 9))[i, m]),
                                                    rel=1e-12, abs=1e-15)
                assert out[O_BUS] == pytest.approx(float(np.broadcast_to(ref.bus_power_W, (k.size, 9))[i, m]),
                                                   rel=1e-12, abs=1e-9)
                assert out[O_ON] == float(np.broadcast_to(ref.engine_on, (k.size, 9))[i, m])


def test_the_thermostat_sees_the_shifts_it_books():
    """The thermostat's compiled run steps the battery on the shift's points: its SOC is the
    booked trajectory's to rounding, and every step is feasible (it used to pick an electric
    drive whose shift the motor cannot make)."""
    p = ems.Problem(vehicle="insight", cycle="HWFET", soc_init=0.6)
    r = ems.strategy("thermostat").solve(p)
    assert r.success and r.trajectory.shifts == int(np.count_nonzero(p.demand.rule_shifts)) > 10
    assert np.all(np.asarray(r.trajectory.operation.infeasible) == 0)


def test_a_cycle_with_a_gear_schedule_books_no_rule_shift():
    """The NEDC prescribes the gears (R83): no shift rule, nothing put off."""
    veh = models.load_vehicle("insight")
    d = veh.powertrain.demand(cycles.load("NEDC"))
    assert d.rule_shifts is None
