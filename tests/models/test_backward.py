"""Whole-trajectory evaluation: energy books, battery integration, battery-model swap.

The energy balance is checked twice: with the model's own books
(``Trajectory.energy()``) and independently, with the wheel energy taken from the road
load of the chassis on the cycle (``models.road_load``) rather than from the powertrain.
"""
from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest
from components.compdata import drift_resistance

import cycles
import ems
import models

LOSS_TERMS = ("engine_loss_W", "motor_loss_W", "generator_loss_W", "transmission_loss_W", "clutch_loss_W",
              "battery_loss_W", "engine_start_loss_W")
LHV_J_PER_G = 42600.0


def rule(veh, d):
    """A simple rule-based control that keeps every shipped vehicle feasible on ECE/NEDC."""
    pw = d.steps.wheel_power_W
    if veh.topology == "conventional":
        return {}
    if veh.topology == "series":
        top = 0.95 * veh.powertrain.max_genset_power_W
        return {"genset_power_W": np.where(pw > 3e3, np.clip(pw / 0.8 + 700.0, 0.0, top), 0.0)}
    if veh.name == "insight":  # no engine clutch: fuelled whenever it drives
        return {"engine_power_W": np.where(pw > 0, np.clip(pw * 1.05 + 1000.0, 0.0, 40e3), 0.0)}
    return {"engine_power_W": np.where(pw > 5e3, np.clip(pw * 1.1, 0.0, 40e3), 0.0)}


@cache
def run(name, cycle):
    veh = models.load_vehicle(name)
    c = cycles.load(cycle)
    d = veh.powertrain.demand(c)
    return veh, c, models.evaluate_trajectory(veh, d, rule(veh, d), soc_init=0.6)


CASES = [("reference_car", "ECE"), ("series_hev", "ECE"), ("parallel_hev", "ECE"), ("prius", "ECE"),
         ("insight", "ECE"), ("reference_car", "NEDC"), ("series_hev", "NEDC")]


@pytest.mark.parametrize("name,cycle", CASES)
def test_rule_trajectory_is_feasible(name, cycle):
    veh, c, tr = run(name, cycle)
    assert tr.feasible, tr.violations()[:5]
    assert tr.violations() == []
    if veh.battery is not None:
        assert np.all((tr.soc >= veh.battery.soc_min) & (tr.soc <= veh.battery.soc_max))
        assert np.max(np.abs(tr.operation.battery_current_A)) <= 80.0


@pytest.mark.parametrize("name,cycle", CASES)
def test_energy_books_close(name, cycle):
    veh, c, tr = run(name, cycle)
    e = tr.energy()
    assert abs(e["relative_residual"]) < 0.005  # what the issue asks
    assert abs(e["relative_residual"]) < 1e-9  # what an exact backward model gives


@pytest.mark.parametrize("name,cycle", CASES)
def test_energy_balance_against_road_load(name, cycle):
    veh, c, tr = run(name, cycle)
    e = tr.energy()
    rl = models.road_load(veh.chassis, c).energy_breakdown()
    # the road-load identity itself: traction - braking = aero + rolling + grade + kinetic
    assert rl["traction_J"] - rl["braking_J"] == pytest.approx(
        rl["aero_J"] + rl["rolling_J"] + rl["grade_J"] + rl["inertia_J"], rel=1e-9)
    # cycles start and end at rest: no net kinetic energy
    assert abs(rl["inertia_J"]) < 1e-6 * rl["traction_J"]
    fuel_J = tr.fuel_g * LHV_J_PER_G
    assert e["fuel_power_J"] == pytest.approx(fuel_J, rel=1e-12)
    op = tr.operation
    chem_J = float(np.sum(np.asarray(op.battery_chemical_power_W) * tr.dt_s))
    losses = sum(float(np.sum(np.asarray(getattr(op, t)) * tr.dt_s)) for t in LOSS_TERMS)
    aux = float(np.sum(np.asarray(op.aux_power_W) * tr.dt_s))
    brake = float(np.sum(np.asarray(op.friction_brake_power_W) * tr.dt_s))
    supplied = fuel_J + chem_J
    # the parts geared to the wheels: their J dw/dt w (not a state difference where J changes)
    used = rl["traction_J"] - rl["braking_J"] + e["driveline_kinetic_J"] + losses + aux + brake
    assert supplied == pytest.approx(used, rel=0.005)
    assert supplied == pytest.approx(used, rel=1e-9)
    # the powertrain's wheel energy is the road load's
    assert e["wheel_power_J"] == pytest.approx(rl["traction_J"] - rl["braking_J"], rel=1e-9)
    # aux energy: constant load x cycle duration
    aux_W = veh.aux_mechanical_W + veh.aux_electrical_W
    assert aux == pytest.approx(aux_W * (c.time_s[-1] - c.time_s[0]), rel=1e-12)


@pytest.mark.parametrize("name,cycle", CASES)
def test_every_loss_is_non_negative_at_every_step(name, cycle):
    veh, c, tr = run(name, cycle)
    op = tr.operation
    for t in LOSS_TERMS + ("friction_brake_power_W",):
        v = np.asarray(getattr(op, t))
        assert np.all(v >= -1e-9), (t, float(v.min()), float(tr.time_s[int(np.argmin(v))]))
    # the engine loses most of the fuel energy when fuelled: efficiency below 40 %
    on = op.fuel_rate_g_s > 0
    assert np.all(op.engine_loss_W[on] > 0.6 * op.fuel_power_W[on])


@pytest.mark.parametrize("name,cycle", [c for c in CASES if c[0] != "reference_car"])
def test_battery_integration_by_hand(name, cycle):
    veh, c, tr = run(name, cycle)
    b, op = veh.battery, tr.operation
    i = np.asarray(op.battery_current_A)
    eta = np.where(i < 0, b.coulombic_efficiency, 1.0)
    soc = np.empty(i.size + 1)
    soc[0] = 0.6
    for k in range(i.size):
        soc[k + 1] = soc[k] - eta[k] * i[k] * tr.dt_s[k] / (3600.0 * b.capacity_Ah)
    np.testing.assert_allclose(tr.soc, soc, rtol=0, atol=1e-12)
    # terminal power = (V_m - R I) I with the OCV's mean over the step V_m = V_oc - R_d eta I,
    # loss R I^2, chemical power V_m I
    v_m = b.ocv(tr.soc[:-1]) - drift_resistance(b, tr.soc[:-1], tr.dt_s) * eta * i
    r = b.resistance(tr.soc[:-1], i > 0)
    np.testing.assert_allclose((v_m - r * i) * i, op.bus_power_W, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(op.battery_loss_W, r * i * i, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(op.battery_chemical_power_W, v_m * i, rtol=1e-12, atol=1e-9)


def test_conventional_car_has_no_battery_books():
    veh, c, tr = run("reference_car", "NEDC")
    np.testing.assert_array_equal(tr.soc, 0.6)
    assert tr.energy()["battery_chemical_power_J"] == 0.0
    np.testing.assert_array_equal(tr.operation.battery_loss_W, 0.0)


def test_trajectory_accepts_cycle_or_demand_and_frames():
    veh = models.load_vehicle("series_hev")
    c = cycles.load("ECE")
    d = veh.powertrain.demand(c)
    u = rule(veh, d)
    a = models.evaluate_trajectory(veh, c, u, soc_init=0.55)
    b = models.evaluate_trajectory(veh, d, u, soc_init=0.55)
    assert a.soc[0] == 0.55
    np.testing.assert_array_equal(a.soc, b.soc)
    assert a.fuel_g == b.fuel_g
    f = a.to_frame()
    assert len(f) == d.n_steps == c.time_s.size - 1
    assert {"time [s]", "fuel_rate [g/s]", "soc [-]", "battery_current [A]", "wheel_power [W]"} <= set(f.columns)
    np.testing.assert_array_equal(f["soc [-]"].to_numpy(), a.soc[:-1])
    # a scalar control broadcasts over the cycle
    z = models.evaluate_trajectory(veh, d, {"genset_power_W": 0.0})
    assert z.fuel_g == 0.0 and z.soc[-1] < 0.6


def test_violations_name_time_and_reason():
    veh = models.load_vehicle("prius")
    d = veh.powertrain.demand(cycles.load("NEDC"))
    # engine never on: the battery empties (SOC window), MG2 alone is too weak on the EUDC
    tr = models.evaluate_trajectory(veh, d, {"engine_power_W": 0.0})
    assert not tr.feasible
    lines = tr.violations()
    assert len(lines) == int(np.sum(tr.operation.infeasible != 0))
    first = int(np.flatnonzero(tr.operation.infeasible)[0])
    assert lines[0].startswith(f"t = {tr.time_s[first]:g} s: ")
    assert "soc_window" in " ".join(lines)
    assert tr.fuel_g == 0.0


def test_unknown_control_is_rejected():
    veh = models.load_vehicle("prius")
    d = veh.powertrain.demand(cycles.load("ECE"))
    with pytest.raises(KeyError, match="genset_power_W"):
        veh.powertrain.evaluate(d[50], {"genset_power_W": 1e3})


# -- battery model swap --------------------------------------------------------------

def test_prius_module_pack_and_table_battery_give_identical_results():
    veh = models.load_vehicle("prius")
    table = veh.battery.as_table()
    assert isinstance(veh.battery, models.ModulePack) and isinstance(table, models.TableBattery)
    swapped = dataclasses.replace(veh, battery=table)
    assert swapped.powertrain.battery is table
    assert veh.powertrain.battery is veh.battery
    socs = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(table.ocv(socs), veh.battery.ocv(socs), rtol=1e-14)
    for dis in (True, False):
        np.testing.assert_allclose(table.resistance(socs, dis), veh.battery.resistance(socs, dis), rtol=1e-14)
    c = cycles.load("NEDC")
    d = veh.powertrain.demand(c)
    u = rule(veh, d)
    a = models.evaluate_trajectory(veh, d, u)
    b = models.evaluate_trajectory(swapped, swapped.powertrain.demand(c), u)
    assert b.fuel_g == pytest.approx(a.fuel_g, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(b.soc, a.soc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.operation.battery_current_A, a.operation.battery_current_A, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(b.operation.infeasible, a.operation.infeasible)
    # the SOC really moves on this trajectory (the comparison is not vacuous)
    assert np.ptp(a.soc) > 0.05


def test_friction_brakes_never_give_energy():
    """Friction-brake power is (delivered - asked wheel torque) x wheel speed: round-off of the
    torque sum just below 0 is 0 (it showed as -2e-13 kJ of friction braking in the
    fuel-SOC report), a real traction shortfall stays negative for the feasibility flags; no
    shipped vehicle's run books negative friction braking."""
    from models.physics.driveline import brake_power

    assert brake_power(10.0, 10.0 + 1e-13, 100.0) == 0.0
    assert brake_power(9.0, 10.0, 100.0) == pytest.approx(-100.0)
    assert brake_power(-5.0, -20.0, 100.0) == pytest.approx(1500.0)
    for name in models.vehicle_names():
        p = ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)
        res = ems.Thermostat().solve(p)
        assert float(np.min(res.trajectory.operation.friction_brake_power_W)) >= 0.0, name
