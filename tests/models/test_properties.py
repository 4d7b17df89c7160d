"""Property-based tests of the backward model (hypothesis): for random overrides of every
shipped vehicle and random controls in each topology's control range, on random steps of
the ECE cycle and random SOC values in the window,

* the energy books close (:func:`models.topologies.base.balance_residual`) at every
  evaluated point whose fields are finite, feasible or not;
* where a point is reported feasible (``infeasible == 0``) the limits hold: engine torque
  within its full-load curve, machine torques within their curves, battery current within
  its limits, the next SOC inside the window, every loss >= 0.

The components' own public methods are the reference (``engine.max_torque(w)``,
``motor.max_torque(w)`` / ``min_torque(w)``, ``battery.max_discharge_current_A`` ...), not
the topology's internal checks.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cycles
import models
from models.topologies.base import balance_residual

VEHICLES = models.vehicle_names()
N_CONTROLS = 6  # controls per example (first axis)
N_SOC = 3  # SOC values per example (second axis): one evaluate call gives N_CONTROLS x N_SOC points

# Tolerances.
# Books: every term of the balance is a product or difference of float64 numbers computed
# in a handful of operations, so the residual of a closing balance is a few ulp of the largest
# flow: over 500 random points per vehicle the largest |residual| was 4e-16 of the sum of the
# magnitudes of the energy flows (fuel, wheel, battery, aux). 1e-9 of that sum plus 1 mW
# leaves six orders of magnitude for rounding, while a missing or double-counted term (the
# smallest physical one, e.g. a clutch or coulombic loss of 1 W at a 10 kW flow, is 1e-4 of
# it) still fails.
BOOKS_REL = 1e-9
BOOKS_ABS_W = 1e-3
TORQUE_TOL_ENGINE = 1e-9  # [N m] as in Engine.limit_violations
TORQUE_TOL_MACHINE = 1e-6  # [N m] as in ElectricMachine.limit_violations
CURRENT_REL = 1e-9  # relative, as in Battery.step
SOC_TOL = 1e-9  # [-]; Battery.step flags beyond 1e-12
LOSS_TOL_W = 1e-9  # [W]: losses are differences of powers of up to ~1e5 W, rounded at ~1e-11 W

LOSSES = ("engine_loss_W", "motor_loss_W", "generator_loss_W", "transmission_loss_W", "clutch_loss_W",
          "battery_loss_W", "battery_coulombic_loss_W")

PROPERTY_SETTINGS = settings(max_examples=20, deadline=None, database=None,
                             suppress_health_check=[HealthCheck.too_slow])


@functools.cache
def _base(name):
    """The shipped vehicle's data (for the nominal values the overrides scale)."""
    return models.load_vehicle(name).data


@functools.cache
def _ece():
    return cycles.load("ECE")


@st.composite
def vehicle_overrides(draw, name):
    """Physically meaningful overrides of vehicle ``name``: mass, auxiliary load, engine size
    and, for the hybrids, motor torque and battery current limits."""
    data = _base(name)
    ov = {"chassis.mass_kg": data["chassis"]["mass_kg"] * draw(st.floats(0.8, 1.4))}
    if data["topology"] == "conventional":
        ov["auxiliary.mechanical_W"] = draw(st.floats(0.0, 2000.0))
    else:
        ov["auxiliary.electrical_W"] = draw(st.floats(0.0, 3000.0))
    eng = data["engine"]
    if "target_power_kW" in eng:  # power_scale and target_power_kW exclude each other
        ov["engine.target_power_kW"] = eng["target_power_kW"] * draw(st.floats(0.75, 1.3))
    else:
        ov["engine.power_scale"] = eng.get("power_scale", 1.0) * draw(st.floats(0.75, 1.3))
    if "motor" in data:
        ov["motor.torque_scale"] = data["motor"].get("torque_scale", 1.0) * draw(st.floats(0.8, 1.25))
    if "battery" in data:
        ov["battery.max_discharge_current_A"] = draw(st.floats(30.0, 150.0))
        ov["battery.max_charge_current_A"] = draw(st.floats(30.0, 150.0))
    return ov


def _column(values, dtype=float):
    return np.asarray(values, dtype=dtype).reshape(-1, 1)


@st.composite
def controls_for(draw, veh):
    """Controls within the control range of ``veh``'s topology, shape ``(N_CONTROLS, 1)``:
    the main control (engine or genset power) from 0 (engine off) to the top of the default
    grid, and sometimes an optional control (gear, CVT ratio, engine speed or point)."""
    pt = veh.powertrain
    frac = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0))
    grid = pt.control_grid(5)
    controls = {}
    for key, values in grid.items():  # engine_power_W or genset_power_W (none: conventional)
        top = float(np.max(values))
        controls[key] = _column([top * draw(frac) for _ in range(N_CONTROLS)])
    e = veh.engine
    option = draw(st.booleans())
    if not option:
        return controls
    d = veh.drivetrain
    if "gear" in pt.control_names:
        n = len(d["gearbox"].ratios)
        controls["gear"] = _column([draw(st.integers(1, n)) for _ in range(N_CONTROLS)], dtype=np.int64)
    elif "cvt_ratio" in pt.control_names:
        cvt = d["cvt"]
        controls["cvt_ratio"] = _column([draw(st.floats(cvt.ratio_min, cvt.ratio_max)) for _ in range(N_CONTROLS)])
    elif "engine_torque_Nm" in pt.control_names:  # series: an explicit engine point instead of the genset power
        w = np.array([draw(st.floats(e.min_speed_rad_s, e.max_speed_rad_s)) for _ in range(N_CONTROLS)])
        t = np.array([draw(frac) for _ in range(N_CONTROLS)]) * e.max_torque(w)
        controls = {"engine_speed_rad_s": _column(w), "engine_torque_Nm": _column(t)}
    elif "engine_speed_rad_s" in pt.control_names:  # power split: the engine speed
        controls["engine_speed_rad_s"] = _column(
            [draw(st.floats(e.min_speed_rad_s, e.max_speed_rad_s)) for _ in range(N_CONTROLS)])
    return controls


def _fields(op, shape):
    """The array fields of an operation broadcast to ``shape`` (a conventional car's battery
    step broadcasts only the battery fields against the SOC axis)."""
    return {f.name: np.broadcast_to(np.asarray(getattr(op, f.name)), shape)
            for f in dataclasses.fields(op) if getattr(op, f.name) is not None}


def _check_books(op, v):
    res = np.asarray(balance_residual(op), dtype=float)
    flows = [v["fuel_power_W"], v["wheel_power_W"], v["aux_power_W"], v["battery_stored_power_W"]]
    scale = sum(np.abs(f.astype(float)) for f in flows) + BOOKS_ABS_W
    feasible = v["infeasible"] == 0
    assert np.all(np.isfinite(res[feasible])), "a feasible point has non-finite books"
    bad = np.isfinite(res) & np.isfinite(scale) & (np.abs(res) > BOOKS_REL * scale)
    assert not bad.any(), f"books do not close: residual {res[bad][:3]} W at flow scale {scale[bad][:3]} W"


def _check_limits(veh, v):
    ok = v["infeasible"] == 0
    if not ok.any():
        return
    e = veh.engine
    w_e, t_e = v["engine_speed_rad_s"][ok], v["engine_torque_Nm"][ok]
    assert np.all(t_e <= e.max_torque(w_e) + TORQUE_TOL_ENGINE), "engine torque above full load"
    for machine, speed, torque in ((veh.motor, "motor_speed_rad_s", "motor_torque_Nm"),
                                   (veh.generator, "generator_speed_rad_s", "generator_torque_Nm")):
        if machine is None:
            continue
        w, t = v[speed][ok], v[torque][ok]
        assert np.all(t <= machine.max_torque(w) + TORQUE_TOL_MACHINE), f"{machine.name}: torque above its curve"
        assert np.all(t >= machine.min_torque(w) - TORQUE_TOL_MACHINE), f"{machine.name}: torque below its curve"
    b = veh.battery
    if b is not None:
        i = v["battery_current_A"][ok]
        assert np.all(i <= b.max_discharge_current_A * (1 + CURRENT_REL)), "discharge current above its limit"
        assert np.all(i >= -b.max_charge_current_A * (1 + CURRENT_REL)), "charge current above its limit"
        soc_next = v["soc_next"][ok]
        assert np.all((soc_next >= b.soc_min - SOC_TOL) & (soc_next <= b.soc_max + SOC_TOL)), "next SOC out of window"
    for name in LOSSES:
        if name in v:
            assert np.all(v[name][ok] >= -LOSS_TOL_W), f"{name} < 0: {v[name][ok].min()} W"


@pytest.mark.parametrize("name", VEHICLES)
@PROPERTY_SETTINGS
@given(data=st.data())
def test_books_close_and_feasible_points_respect_the_limits(name, data):
    veh = models.load_vehicle(name, overrides=data.draw(vehicle_overrides(name), label="overrides"))
    pt = veh.powertrain
    demand = pt.demand(_ece())
    k = data.draw(st.integers(0, len(demand) - 1), label="step")
    controls = data.draw(controls_for(veh), label="controls")
    if veh.battery is not None:
        lo, hi = veh.battery.soc_min, veh.battery.soc_max
    else:
        lo, hi = 0.5, 0.5
    soc = np.array([data.draw(st.floats(lo, hi), label="soc") for _ in range(N_SOC)])
    op = pt.evaluate(demand[k], controls, soc=soc)
    v = _fields(op, np.broadcast_shapes(*(np.shape(getattr(op, f.name)) for f in dataclasses.fields(op)
                                          if getattr(op, f.name) is not None)))
    _check_books(op, v)
    _check_limits(veh, v)


def test_parallel_clutch_slipping_while_braking_with_the_engine_on():
    # found by the property test above: ECE t = 23 s (15 -> 10 km/h), engine fuelled at 2 kW,
    # the shaft below the engine's launch speed, so the clutch slips. A slipping clutch passes
    # torque from the faster engine side only: no braking torque through it, no negative loss;
    # the motor takes the engine's torque and the friction brakes the wheels' braking.
    veh = models.load_vehicle("parallel_hev")
    step = veh.powertrain.demand(_ece())[23]
    op = veh.powertrain.evaluate(step, {"engine_power_W": [2000.0]}, soc=0.6)
    assert float(np.asarray(step.wheel_torque_Nm)) < 0 and op.engine_on[0]
    assert op.clutch_loss_W[0] == pytest.approx(0.0, abs=1e-9)
    ratio = veh.powertrain.motor_ratio  # the motor takes the engine's whole torque (charging)
    assert op.motor_torque_Nm[0] < 0
    assert op.motor_torque_Nm[0] == pytest.approx(-op.engine_torque_Nm[0] / ratio, rel=1e-12)
    # all the wheels' braking power by the friction brakes
    # (and the geared parts' braking: the final drive's alone with the clutch slipping)
    assert op.friction_brake_power_W[0] == pytest.approx(
        -float(np.asarray(step.wheel_power_W)) - op.driveline_kinetic_W[0], rel=1e-12)
