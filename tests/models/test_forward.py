"""Forward dynamic model (models.forward) and its validation runs (ems.validate).

Checks against closed forms (coast-down), the backward model (steady cruise, DP on ECE),
the planetary gear's kinematics and statics, the energy books, the step size, and the
settings' errors. Short cycles only (ECE, synthetic), the whole file in well under 30 s.
"""
from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

import cycles
import ems
import models
from models.components.transmission import stage_input_torque
from models.forward import ForwardModel, ForwardSettings
from models.topologies.base import StepDemand

VEHICLES = models.vehicle_names()
FUEL_TOL, SOC_TOL = 0.03, 0.01
#: the battery-and-supercapacitor series HEV: the forward model runs its DC/DC converter's
#: split off, so it cycles the battery more (measured on the ECE under DP: +3.2 % with the
#: geared inertia in both models, +2.6 % with it in the backward model only)
FUEL_TOL_BY_VEHICLE = {"series_hev_hybrid_storage": 0.035}


@cache
def vehicle(name):
    return models.load_vehicle(name)


def idle_policy(veh):
    """A strategy that never fuels the engine (the conventional car has no control)."""
    if veh.topology == "conventional":
        return lambda t, state, demand: {}
    key = "genset_power_W" if veh.topology == "series" else "engine_power_W"
    return lambda t, state, demand: {key: 0.0}


class SharedDP(ems.DynamicProgramming):
    """``ems.DynamicProgramming()`` (default settings) with its backward recursion computed
    once per problem: ``validate`` runs it twice (the solve and the controller's cost-to-go),
    and the step-size runs reuse it. The recursion is deterministic, so the results are the
    same numbers; every ``controller()`` is still a fresh policy (the DP policy has state)."""

    def __init__(self, **settings):
        super().__init__(**settings)
        self._tables = {}

    def backward(self, problem, start_price_g=0.0):
        key = (id(problem), start_price_g)
        if key not in self._tables:
            # keep the problem alive: ids stay unique
            self._tables[key] = (problem, super().backward(problem, start_price_g))
        return self._tables[key][1]


DP = SharedDP()


@cache
def problem(name):
    return ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)


@cache
def dp_on_ece(name, dt_s=0.1):
    """``ems.validate(DP, Problem(name, "ECE", soc_init=0.6), dt_s=dt_s)``."""
    return ems.validate(DP, problem(name), dt_s=dt_s)


# -- coast-down --------------------------------------------------------------------------

V_COAST = 25.0


def coast(name, dt_s, duration_s):
    """Coast-down from 25 m/s: no driver (Kp = Ki = 0, no feed-forward: pedal 0, no wheel
    torque) and no engine power; the reference stays at 25 m/s (the driver is 'moving')."""
    veh = vehicle(name)
    cyc = cycles.Cycle(name="coast-down", time_s=np.array([0.0, duration_s]), speed_mps=np.array([V_COAST, V_COAST]))
    # the closed form's mass is the vehicle's: without the geared inertia, which changes with
    # the gear and the clutch (its own tests: tests/models/test_geared_inertia.py, test_axle.py)
    fm = ForwardModel(veh, cyc, ForwardSettings(dt_s=dt_s, kp=0.0, ki=0.0, feedforward=False, rotating_inertia=False))
    return fm.simulate(idle_policy(veh), soc_init=0.6)


def coast_constants(name):
    """``m_eq dv/dt = -(a v^2 + b)``: a = rho c_d A / 2, b = m g c_r (no speed term, no wind)."""
    ch = vehicle(name).chassis
    assert ch.rolling_speed_coefficient_spm == 0 and ch.head_wind_mps == 0
    return (0.5 * ch.air_density_kgpm3 * ch.drag_coefficient * ch.frontal_area_m2,
            ch.mass_kg * ch.gravity_mps2 * ch.rolling_coefficient, ch.equivalent_mass_kg)


def coast_exact(name, t):
    """v(t) = sqrt(b/a) tan(atan(v0 sqrt(a/b)) - sqrt(a b) t / m_eq), while v > 0."""
    a, b, m = coast_constants(name)
    return np.sqrt(b / a) * np.tan(np.arctan(V_COAST * np.sqrt(a / b)) - np.sqrt(a * b) * t / m)


def midpoint_error_bound(name, dt_s, duration_s):
    """Global error bound of the model's integrator on the coast-down.

    The vehicle step is the explicit midpoint rule: ``v_eval = v + h/2 f(v)`` (the step's
    mean speed from the asked force), ``v_new = v + h f(v_eval)``, with ``f(v) = -(a v^2 + b)
    / m_eq``. Its local error is ``h^3 (f'' f^2 / 24 + f'^2 f / 6)`` (Taylor expansion of the
    exact and the numerical step); ``f' < 0`` damps the propagated error, so after
    ``T / h`` steps the global error is at most ``T h^2 max |f'' f^2 / 24 + f'^2 f / 6|``.
    (Explicit Euler on the force would have ``T h max |f' f| / 2``, 3-4 orders more here.)
    """
    a, b, m = coast_constants(name)
    v = np.linspace(0.0, V_COAST, 1001)
    f, f1, f2 = -(a * v ** 2 + b) / m, -2 * a * v / m, -2 * a / m
    return duration_s * dt_s ** 2 * float(np.max(np.abs(f2 * f ** 2 / 24 + f1 ** 2 * f / 6)))


@cache
def coast_error(name, dt_s, duration_s=60.0):
    run = coast(name, dt_s, duration_s)
    assert np.all(run.data["pedal [-]"] == 0.0) and np.all(run.data["wheel_torque [N m]"] == 0.0)
    assert np.all(run.data["friction_brake_power [W]"] == 0.0)
    return float(np.max(np.abs(run.speed_mps - coast_exact(name, run.time_s))))


@pytest.mark.parametrize("name", VEHICLES)
def test_coast_down_follows_the_closed_form(name):
    """Within the integrator's error bound at 0.2 s (60 s coast, 25 -> 13-15.4 m/s)."""
    err = coast_error(name, 0.2)
    assert err <= midpoint_error_bound(name, 0.2, 60.0)
    assert err < 2e-5  # m/s, under a millionth of the start speed (the Escape's c_d A of 1.0 m^2 sets the largest)


def test_coast_down_error_is_second_order_in_the_step():
    """Halving the step divides the error by 4 (the midpoint rule is second order; the
    module docstring's 'forward Euler on the force' would halve it)."""
    e = [coast_error("reference_car", h) for h in (0.2, 0.1, 0.05)]
    for h, err in zip((0.2, 0.1, 0.05), e):
        assert err <= midpoint_error_bound("reference_car", h, 60.0)
    assert 3.6 < e[0] / e[1] < 4.4 and 3.6 < e[1] / e[2] < 4.4


def _stop(dt_s):
    run = coast("reference_car", dt_s, 200.0)
    a, b, m = coast_constants("reference_car")
    t_stop = m / np.sqrt(a * b) * np.arctan(V_COAST * np.sqrt(a / b))
    return run, t_stop


@pytest.mark.parametrize("dt_s", [0.2, 0.1, 0.05])
def test_coast_down_stops_at_the_closed_form_time(dt_s):
    """The coasting car stops within one step of the closed-form stop time and stays at rest
    (t_stop = m_eq / sqrt(a b) atan(v0 sqrt(a / b)) = 186.53 s for the reference car)."""
    run, t_stop = _stop(dt_s)
    v, t = run.speed_mps, run.time_s
    rest = np.flatnonzero(v == 0.0)
    assert rest.size > 0, f"no stop: min speed {v.min():.3g} m/s, end speed {v[-1]:.3g} m/s"
    k = rest[0]
    assert np.all(v[k:] == 0.0)
    assert t[k] - dt_s - 1e-3 <= t_stop <= t[k] + 1e-3


# -- steady cruise -----------------------------------------------------------------------

def test_cruise_fuel_rate_equals_the_backward_model():
    """Reference car at a constant 20 m/s (after a 1 m/s^2 ramp): the forward fuel rate
    over the last 40 s equals the backward model's at that speed within 1 %."""
    veh = vehicle("reference_car")
    pt, ch = veh.powertrain, veh.chassis
    v_c = 20.0
    cyc = cycles.Cycle(name="cruise", time_s=np.array([0.0, 20.0, 100.0]), speed_mps=np.array([0.0, v_c, v_c]))
    run = ForwardModel(veh, cyc).simulate(idle_policy(veh))
    at = run.time_s >= 60.0
    assert np.max(np.abs(run.speed_mps[at] - v_c)) < 1e-3
    forward = float(np.mean(run.data["fuel_rate [g/s]"][at]))
    _, aero, roll, grade = ch.forces(v_c, 0.0)
    one = lambda x: np.full(1, float(x))
    step = StepDemand(time_s=one(0.0), dt_s=one(1.0), speed_mps=one(v_c), acceleration_mps2=one(0.0),
                      wheel_speed_rad_s=one(v_c / ch.wheel_radius_m),
                      wheel_torque_Nm=one((aero + roll + grade) * ch.wheel_radius_m), gear=np.full(1, -1),
                      wheel_acceleration_rad_s2=one(0.0))
    step = dataclasses.replace(step, gear=pt.shift_rule(step))
    op = pt.evaluate(step, {})
    assert int(op.infeasible[0]) == 0
    backward = float(op.fuel_rate_g_s[0])
    assert np.all(run.data["gear [-]"][at] == step.gear[0])
    assert forward == pytest.approx(backward, rel=0.01)


# -- energy books ------------------------------------------------------------------------

@pytest.mark.parametrize("name", VEHICLES)
def test_energy_books_close_on_ece_under_dp(name):
    books = dp_on_ece(name).run.books
    assert abs(books["relative_residual"]) < 1e-9
    assert abs(books["wheel_residual"]) < 1e-3


# -- planetary gear ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def prius_run():
    return dp_on_ece("prius").run


def test_planetary_speeds_follow_willis_at_every_step(prius_run):
    """(1 + rho) w_carrier = rho w_ring + w_sun, rho = Nr / Ns = 78 / 30: engine on the
    carrier, MG1 on the sun, MG2 on the ring (the recorded motor speed is the ring's)."""
    pt = vehicle("prius").powertrain
    pg = pt.planetary
    assert (pg.sun_teeth, pg.ring_teeth) == (30, 78)
    rho = pg.ring_teeth / pg.sun_teeth
    d = prius_run.data
    w_c, w_s, w_r = d["engine_speed [rad/s]"], d["generator_speed [rad/s]"], d["motor_speed [rad/s]"]
    scale = max(np.max(np.abs(w_s)), 1.0)
    assert np.max(np.abs((1 + rho) * w_c - rho * w_r - w_s)) < 1e-12 * scale
    assert np.any(w_c > 0) and np.any((w_c == 0) & (w_r > 0))  # fuelled and carrier-at-rest steps both occur


def test_ring_speed_is_the_wheel_speed_through_the_final_drive(prius_run):
    """w_ring = r_fd v_eval / r_w, v_eval the step's mean speed the model evaluates the
    powertrain at: v + h/2 (T_req / r_w - F_road(v)) / m_eq (>= 0), rebuilt from the
    recorded speed and torque request (the power split has neither a torque lag nor gears)."""
    veh = vehicle("prius")
    ch, fd = veh.chassis, veh.powertrain.final_drive
    d, h = prius_run.data, prius_run.settings.dt_s
    v, t_req = d["speed [m/s]"], d["wheel_torque_request [N m]"]
    _, aero, roll, grade = ch.forces(v, 0.0)
    j_last = np.r_[0.0, d["geared_inertia [kg m^2]"][:-1]]  # the geared inertia of the step before
    m = ch.equivalent_mass_kg + j_last / ch.wheel_radius_m ** 2
    a_est = (t_req / ch.wheel_radius_m - np.where(v > 0, aero + roll + grade, 0.0)) / m
    v_eval = np.where((t_req > 0) | (v > 0), np.maximum(v + 0.5 * h * a_est, 0.0), 0.0)
    assert np.max(np.abs(d["motor_speed [rad/s]"] - fd.ratio * v_eval / ch.wheel_radius_m)) < 1e-9


def test_planetary_torques_balance_at_every_step(prius_run):
    """T_sun = -T_g = T_c Ns / (Ns + Nr) at every step; the ring carries T_c Nr / (Ns + Nr)
    + T_MG2, which the final drive turns into the wheel torque plus the friction brakes'
    share (where the wheels turn; at rest the brakes hold the ring without power); the ideal
    gear is lossless: T_c w_c = T_s w_s + T_r,c w_r."""
    veh = vehicle("prius")
    pg, fd = veh.powertrain.planetary, veh.powertrain.final_drive
    ns, nr = pg.sun_teeth, pg.ring_teeth
    d = prius_run.data
    t_c, t_g, t_m = d["engine_torque [N m]"], d["generator_torque [N m]"], d["motor_torque [N m]"]
    w_c, w_s, w_r = d["engine_speed [rad/s]"], d["generator_speed [rad/s]"], d["motor_speed [rad/s]"]
    assert np.max(np.abs(t_g + t_c * ns / (ns + nr))) < 1e-12 * max(np.max(np.abs(t_c)), 1.0)
    p_c = t_c * w_c
    assert np.max(np.abs(p_c - (-t_g) * w_s - t_c * nr / (ns + nr) * w_r)) < 1e-9 * max(np.max(np.abs(p_c)), 1.0)
    turning = w_r > 1e-9
    w_wheel = w_r / fd.ratio
    t_brake = np.where(turning, d["friction_brake_power [W]"] / np.where(turning, w_wheel, 1.0), 0.0)
    t_wheel_total = d["wheel_torque [N m]"] + t_brake
    t_ring = t_c * nr / (ns + nr) + t_m
    assert np.max(np.abs((fd.output_torque(t_ring) - t_wheel_total)[turning])) < 1e-9
    # and backwards: the ring torque the wheel torque asks (the powertrain's own stage rule)
    asked = stage_input_torque(t_wheel_total, fd.ratio, fd.efficiency)
    assert np.max(np.abs((t_ring - asked)[turning])) < 1e-9


# -- step size ---------------------------------------------------------------------------

DTS = (0.2, 0.1, 0.05)


def convergence():
    res = [dp_on_ece("prius", h) for h in DTS]
    return np.array([r.fuel_g for r in res]), np.array([r.soc_final for r in res]), res


def test_closed_loop_results_are_insensitive_to_the_step_size():
    """With the strategy in the loop the on/off decisions are discrete, so results do not
    converge monotonically with the step (the integrator's order is shown by the coast-down);
    what must hold is that the step does not matter beyond small bounds: final SOC within
    1e-3 (a tenth of the validation's SOC tolerance; measured 5.4e-4 since DP also decides
    the brake share, whose switch at crawling speed moves with the step) and every run
    within the band."""
    _, soc, res = convergence()
    assert np.ptp(soc) < 1e-3, f"final SOC at dt {DTS}: {soc}"
    assert all(r.time_outside_band_s == 0 for r in res)


def test_fuel_is_insensitive_to_the_step_size():
    """What does hold: the three steps agree to 1.5 % (a bound, not convergence: the engine's
    on/off decisions are discrete; measured 0.9 %, Prius under DP on the ECE, 29.5-29.7 g)."""
    fuel, _, _ = convergence()
    assert np.ptp(fuel) < 0.015 * np.mean(fuel), f"fuel at dt {DTS}: {fuel}"


# -- backward / forward agreement ----------------------------------------------------------

@pytest.mark.parametrize("name", [n for n in VEHICLES if n != "series_hev"])
def test_backward_forward_agreement_under_dp_on_ece(name):
    res = dp_on_ece(name)
    b = res.backward
    assert b.success
    fuel_err = (res.fuel_g - b.fuel_g) / max(b.fuel_g, 1.0)
    report = (f"{name}: fuel forward {res.fuel_g:.3f} g, backward {b.fuel_g:.3f} g ({100 * fuel_err:+.2f} %), "
              f"final SOC {res.soc_final:.5f} vs {b.soc_final:.5f}, {res.time_outside_band_s:.1f} s outside the band, "
              f"max speed error {res.speed_error_max_kmh:.2f} km/h, {res.run.infeasible_steps} infeasible steps")
    assert abs(fuel_err) <= FUEL_TOL_BY_VEHICLE.get(name, FUEL_TOL), report
    assert abs(res.soc_final - b.soc_final) <= SOC_TOL, report
    assert res.run.tolerance_band_violation_s() == 0.0, report
    assert res.run.infeasible_steps == 0, report
    if name not in FUEL_TOL_BY_VEHICLE:  # (the verdict's own fuel tolerance is 3 %)
        assert res.passed, report + f"; reasons: {res.reasons}"


def test_series_hev_agreement_and_what_cranking_costs():
    """The series HEV cranks its genset from rest (0.3 s, the engine's start energy from the
    battery, as the backward model books it): each start from rest books the drag work of the
    ramp, ``|T_ct(w_idle)| w_idle t / 2``, as start loss (the rotational energy
    ``J w_idle^2 / 2`` goes into the engine's kinetic energy); without cranking nothing. The
    forward fuel stays within 4 % of the backward one on the ECE (measured +3.5 %: the genset's
    spin-up beyond idle to its operating speed and its braked stops, which the backward model
    does not have, and 7.7 kJ of rotational energy left in the genset still running at the
    cycle's end, about 0.5 g), its final SOC within 0.01."""
    veh = vehicle("series_hev")
    e = veh.engine
    without = ems.validate(DP, problem("series_hev"), engine_start_time_s=0.0)
    assert without.run.books["engine_start_loss_J"] == 0.0
    with_crank = dp_on_ece("series_hev")
    run = with_crank.run
    ramp = abs(float(e.closed_throttle_torque(e.idle_speed_rad_s))) * e.idle_speed_rad_s * e.crank_time_s / 2
    assert ramp == pytest.approx(e.start_energy_J() - e.inertia_kgm2 * e.idle_speed_rad_s ** 2 / 2)
    assert run.books["engine_start_loss_J"] == pytest.approx(run.engine_starts * ramp, rel=1e-9)
    fuel_err = (with_crank.fuel_g - with_crank.backward.fuel_g) / with_crank.backward.fuel_g
    assert abs(fuel_err) < 0.04 and abs(with_crank.soc_error) <= SOC_TOL, with_crank.reasons


@pytest.mark.parametrize("name", [n for n in VEHICLES if vehicle(n).topology in ("series", "power_split")])
def test_books_hold_the_engines_actual_rotational_energy(name):
    """A decoupled engine's rotational energy is a state of the books: spun up by the cranking
    and the generator, returned by the generator's braked stops. At the end of the run the
    books hold exactly ``J w^2 / 2`` of the engine's last speed (0 at rest). What the stops
    dissipate: the series genset's own friction; nothing in the Prius on the ECE (its stops
    end at rest; MG1 holds the engine against its drag, an engine loss)."""
    run = dp_on_ece(name).run
    state, w = run.data["engine_state"][-1], run.data["engine_speed [rad/s]"][-1]
    expected = 0.5 * vehicle(name).engine.inertia_kgm2 * w ** 2 if state in ("on", "stopping") else 0.0
    assert run.books["engine_kinetic_J"] == pytest.approx(expected, rel=1e-9, abs=1e-6)
    assert np.count_nonzero(run.data["engine_state"] == "stopping") >= 3
    if vehicle(name).topology == "series":
        assert run.books["engine_stop_loss_J"] > 0.0
    else:
        assert abs(run.books["engine_stop_loss_J"]) < 1e-6


def test_rule_based_controllers_are_judged_at_equal_battery_energy():
    """The thermostat steers to no final SOC: its hysteresis decides where the battery ends,
    so the verdict compares the fuel at equal battery energy. Insight on ECE: the forward run
    ends 0.005 higher (8 starts on 9.7 g), its raw fuel is +0.5 % off, at equal battery energy
    -2.8 %: the correction moves the figure by 3 %, and it passes. The same controller with a
    sluggish engine (3 s lag instead of 0.2 s) gives less charge per engine-on time: -12.7 %
    as run, +5.9 % off at equal energy: it fails, and says so. The strategies that steer to
    the final SOC are judged on fuel and SOC as run
    (``test_series_hev_agreement_and_what_cranking_costs``)."""
    assert ems.Thermostat.targets_final_soc is False and ems.RuleBased.targets_final_soc is False
    assert ems.DynamicProgramming.targets_final_soc and ems.ECMS.targets_final_soc
    p = problem("insight")
    ok = ems.validate(ems.Thermostat(), p)
    assert not ok.targets_final_soc and ok.summary()["fuel_judged"] == "at equal battery energy"
    assert ok.soc_final - ok.backward.soc_final > 0.003                  # ends higher: pays less fuel
    assert ok.soc_corrected_fuel_error < ok.fuel_error - 0.02 and abs(ok.soc_corrected_fuel_error) < FUEL_TOL
    assert ok.passed, ok.reasons
    slow = ems.validate(ems.Thermostat(), p, engine_time_constant_s=3.0)
    assert slow.fuel_error < -FUEL_TOL and slow.soc_corrected_fuel_error > FUEL_TOL
    assert not slow.passed and [r.split(" at ")[0] for r in slow.reasons] == ["fuel"], slow.reasons
    assert "equal battery energy" in slow.reasons[0]


# -- the series genset's braked stop -------------------------------------------------------

def genset_run(off_s=(6.0, 12.0), power_W=15e3, **settings):
    """Series HEV cruising at 15 m/s for 12 s; the genset gives ``power_W`` except in
    ``off_s = (t0, t1)`` (decisions every step). At 15 kW the battery can take the default
    0.3 s stop's returned energy (at 20 kW the first stopping step needs more than the
    voltage window's -64 A at SOC 0.6)."""
    veh = vehicle("series_hev")
    cyc = cycles.Cycle(name="cruise", time_s=np.array([0.0, 12.0]), speed_mps=np.array([15.0, 15.0]))
    t0, t1 = off_s
    policy = lambda t, state, demand: {"genset_power_W": 0.0 if t0 - 1e-9 <= t < t1 - 1e-9 else power_W}
    fm = ForwardModel(veh, cyc, ForwardSettings(decision_interval_s=0.1, **settings))
    return fm.simulate(policy, soc_init=0.6)


def charge_current_limit(battery, soc):
    """The most negative current [A] the battery takes at ``soc``: the current limit or the
    terminal voltage window, ``-min(I_chg, (U_max - V_oc) / R_chg)``, by hand."""
    v, r = battery.ocv(soc), battery.resistance(soc, np.zeros(np.shape(soc), bool))
    return -np.minimum(battery.max_charge_current_A, (battery.max_voltage_V - v) / r)


def stop_drag_J(engine, w, h):
    """Friction energy of a braked stop through the speeds ``w`` (at the fuel cut, then at the
    end of each step): ``|T_ct(w_mean)| w_mean h`` per step, at most the step's release."""
    w0, w1 = w[:-1], w[1:]
    wm = 0.5 * (w0 + w1)
    release = 0.5 * engine.inertia_kgm2 * (w0 ** 2 - w1 ** 2)
    return float(np.sum(np.minimum(np.abs(engine.closed_throttle_torque(wm)) * wm * h, release)))


def test_series_genset_is_braked_to_rest_returning_its_rotational_energy():
    """Fuel cut at 6 s: the generator brakes the engine to rest in ``engine_stop_time_s`` =
    0.3 s at a constant deceleration (three steps, unfuelled), the battery receives
    ``J w0^2 / 2`` less the engine's friction over the stop. Against the same run stopped at
    once (``engine_stop_time_s = 0``: the spin dissipated): the bus powers differ by exactly
    that energy, the vehicle and everything before the cut are identical."""
    braked, at_once = genset_run(), genset_run(engine_stop_time_s=0.0)
    e, h = vehicle("series_hev").engine, braked.settings.dt_s
    d, t = braked.data, braked.time_s
    k_cut = int(np.searchsorted(t, 6.0 - 1e-9))
    assert list(d["engine_state"][k_cut - 1:k_cut + 4]) == ["on", "stopping", "stopping", "stopping", "off"]
    w0 = d["engine_speed [rad/s]"][k_cut - 1]
    assert w0 > 150.0
    w = d["engine_speed [rad/s]"][k_cut:k_cut + 3]
    assert np.allclose(w, w0 * np.array([2 / 3, 1 / 3, 0.0]), rtol=1e-12, atol=1e-9)
    assert np.all(d["fuel_rate [g/s]"][k_cut:] == 0.0)
    assert np.array_equal(braked.speed_mps, at_once.speed_mps)
    pre = slice(0, k_cut)
    assert np.array_equal(d["battery_discharge_power [W]"][pre], at_once.data["battery_discharge_power [W]"][pre])
    kinetic0 = 0.5 * e.inertia_kgm2 * w0 ** 2
    drag = stop_drag_J(e, np.concatenate([[w0], w]), h)
    assert 0.1 * kinetic0 < drag < 0.5 * kinetic0  # closed-throttle drag 20-40 N m
    returned = -np.sum(d["battery_discharge_power [W]"] - at_once.data["battery_discharge_power [W]"]) * h
    assert returned == pytest.approx(kinetic0 - drag, rel=1e-9)
    assert braked.books["engine_stop_loss_J"] == pytest.approx(drag, rel=1e-9)
    assert at_once.books["engine_stop_loss_J"] == pytest.approx(kinetic0, rel=1e-9)
    for run in (braked, at_once):
        assert abs(run.books["engine_kinetic_J"]) < 1e-6
        assert abs(run.books["relative_residual"]) < 1e-12


def test_prius_engine_is_braked_to_rest_by_mg1():
    """The Prius cruising at 15 m/s, fuel cut at 6 s: MG1 brakes the unfuelled engine to rest
    in 0.3 s (three steps at constant deceleration; the planetary speeds hold at every step,
    MG1 holding the engine against its closed-throttle drag). Against the same run stopped at
    once (the spin dissipated, ``engine_stop_loss_J = J w0^2 / 2``), the battery gets back
    ``J w0^2 / 2`` less what holding the unfuelled engine at each step's speed costs on the
    bus, the latter evaluated independently on the backward model (``Powertrain.evaluate``)."""
    veh = vehicle("prius")
    cyc = cycles.Cycle(name="cruise", time_s=np.array([0.0, 12.0]), speed_mps=np.array([15.0, 15.0]))
    policy = lambda t, state, demand: {"engine_power_W": 0.0 if t >= 6.0 - 1e-9 else 20e3}
    braked, at_once = (ForwardModel(veh, cyc, ForwardSettings(decision_interval_s=0.1, **kw)).simulate(policy, 0.6)
                       for kw in ({}, {"engine_stop_time_s": 0.0}))
    d, t, h = braked.data, braked.time_s, braked.settings.dt_s
    k = int(np.searchsorted(t, 6.0 - 1e-9))
    assert list(d["engine_state"][k - 1:k + 4]) == ["on", "stopping", "stopping", "stopping", "off"]
    w0, w = d["engine_speed [rad/s]"][k - 1], d["engine_speed [rad/s]"][k:k + 3]
    assert w0 > 150.0 and np.allclose(w, w0 * np.array([2 / 3, 1 / 3, 0.0]), rtol=1e-12, atol=1e-9)
    assert np.all(d["fuel_rate [g/s]"][k:] == 0.0) and np.array_equal(braked.speed_mps, at_once.speed_mps)
    pg, fd = veh.powertrain.planetary, veh.powertrain.final_drive
    w_r = d["motor_speed [rad/s]"][k:k + 3]
    assert np.allclose(d["generator_speed [rad/s]"][k:k + 3], pg.sun_speed(w, w_r), rtol=1e-12, atol=1e-9)
    assert np.allclose(d["engine_torque [N m]"][k:k + 2], veh.engine.closed_throttle_torque(w[:2]), rtol=1e-12)
    hold = 0.0  # bus power of holding the unfuelled engine at w, over the default unfuelled point
    for i, w_i in zip(range(k, k + 2), w[:2]):
        step = StepDemand(time_s=np.asarray(t[i]), dt_s=np.asarray(h), speed_mps=np.asarray(0.0),
                          acceleration_mps2=np.asarray(0.0), wheel_speed_rad_s=np.asarray(w_r[i - k] / fd.ratio),
                          wheel_torque_Nm=np.asarray(d["wheel_torque [N m]"][i]), gear=np.asarray(-1),
                          wheel_acceleration_rad_s2=np.asarray(0.0))
        held = veh.powertrain.evaluate(step, {"engine_power_W": 0.0, "engine_speed_rad_s": w_i})
        off = veh.powertrain.evaluate(step, {"engine_power_W": 0.0})
        hold += float(held.bus_power_W - off.bus_power_W) * h
    assert hold > 0.0
    kinetic0 = 0.5 * veh.engine.inertia_kgm2 * w0 ** 2
    returned = -np.sum(d["battery_discharge_power [W]"] - at_once.data["battery_discharge_power [W]"]) * h
    assert returned == pytest.approx(kinetic0 - hold, rel=1e-9)
    assert at_once.books["engine_stop_loss_J"] == pytest.approx(kinetic0, rel=1e-9)
    assert abs(braked.books["engine_stop_loss_J"]) < 1e-6 and abs(braked.books["engine_kinetic_J"]) < 1e-6
    assert abs(braked.books["relative_residual"]) < 1e-12


def test_a_braked_stop_ends_while_the_battery_is_at_its_discharge_limit():
    """The Prius accelerating (20 -> 32 m/s in 12 s, more than the battery alone can drive) with
    its fuel cut at 6.0 s and asked back at 6.1 s (0.05 s steps): the driver's torque is cut
    to what the battery gives, and the stop still ends within its 0.3 s (regression: where
    no braking rate made the step feasible, the engine was held at its speed, and the stop
    never ended while the battery stayed at its limit: the Prius's thermostat fell 4 km/h
    behind the WLTC 3b at 0.05 s)."""
    veh = vehicle("prius")
    cyc = cycles.Cycle(name="ramp", time_s=np.array([0.0, 12.0]), speed_mps=np.array([20.0, 32.0]))
    policy = lambda t, state, demand: {"engine_power_W": 0.0 if 6.0 - 1e-9 <= t < 6.1 - 1e-9 else 25e3}
    run = ForwardModel(veh, cyc, ForwardSettings(dt_s=0.05, decision_interval_s=0.1)).simulate(policy, 0.6)
    t, st = run.time_s, run.data["engine_state"]
    k = int(np.searchsorted(t, 6.0 - 1e-9))
    stopping = int(np.argmax(st[k:] != "stopping"))
    assert 1 <= stopping <= 6 and st[k + stopping] == "cranking"
    assert np.all(np.diff(run.data["engine_speed [rad/s]"][k - 1:k + stopping]) < 0)
    assert run.data["engine_state"][int(np.searchsorted(t, 6.6))] == "on"
    assert run.infeasible_steps == 0
    assert np.max(run.data["battery_current [A]"]) <= veh.battery.max_discharge_current_A * (1 + 1e-9)


def test_braked_stop_the_battery_cannot_take_at_once_takes_longer():
    """A stop asked within one step (0.1 s) would push ``J w0^2 / 2 / h`` (about 64 kW) into
    the battery, far above its 80 A: the generator brakes as fast as the battery takes it
    (the first step at the current limit), the stop takes more steps, no limit is violated,
    the books close."""
    run = genset_run(engine_stop_time_s=0.1)
    veh = vehicle("series_hev")
    stopping = run.data["engine_state"] == "stopping"
    assert np.count_nonzero(stopping) > 1
    first = int(np.flatnonzero(stopping)[0])
    i_lim = charge_current_limit(veh.battery, run.data["soc [-]"][first])
    # the bisection's 10 halvings leave 1/1024 of the ~64 kW release, ~0.3 A at the pack's ~300 V
    assert run.data["battery_current [A]"][first] == pytest.approx(i_lim, rel=5e-3)
    assert run.infeasible_steps == 0
    assert np.all(run.data["battery_current [A]"] >= charge_current_limit(veh.battery, run.data["soc [-]"]) - 1e-6)
    assert np.all(np.diff(run.data["engine_speed [rad/s]"][stopping]) < 0)
    assert abs(run.books["engine_kinetic_J"]) < 1e-6 and abs(run.books["relative_residual"]) < 1e-12


def test_a_spun_power_split_engine_is_fuelled_without_cranking():
    """The Prius at 30 m/s: with its fuel cut MG1 holds the engine at the speed its own speed
    limit needs (above idle speed); asked to run at 6 s, the engine is fuelled at once: no
    cranking step, no start loss, and no start (it turns already: refuelled without the start
    fuel, as the backward model has it) (regression: it was cranked from the battery, on top
    of the drive, beyond the battery's voltage window, WLTC 3b t = 1632 s)."""
    veh = vehicle("prius")
    cyc = cycles.Cycle(name="fast", time_s=np.array([0.0, 12.0]), speed_mps=np.array([30.0, 30.0]))
    policy = lambda t, state, demand: {"engine_power_W": 20e3 if t >= 6.0 - 1e-9 else 0.0}
    run = ForwardModel(veh, cyc, ForwardSettings(decision_interval_s=0.1)).simulate(policy, 0.6)
    st, w, t = run.data["engine_state"], run.data["engine_speed [rad/s]"], run.time_s
    k = int(np.searchsorted(t, 6.0 - 1e-9))
    assert st[k - 1] == "off" and w[k - 1] > veh.engine.idle_speed_rad_s
    assert st[k] == "on" and "cranking" not in set(st[k - 5:k + 5])
    assert "cranking" not in set(st) and run.books["engine_start_loss_J"] == 0.0
    assert run.engine_starts == 0 and run.books["start_fuel_J"] == 0.0 and run.infeasible_steps == 0
    demand = veh.powertrain.demand(cyc)
    assert not np.any(veh.powertrain.starts_from_rest(demand.steps))


def test_genset_slows_down_as_fast_as_the_battery_takes_its_rotational_energy():
    """Genset power cut from 25.7 kW to 8 kW at 6 s: its speed falls from about 400 rad/s
    towards the 8 kW point with the 0.3 s speed lag, the generator returning the rotational
    energy. Already charging, the battery cannot take that at the lag's pace: the speed falls
    as fast as its charge limit allows (three steps at the limit: the voltage window's -64 A,
    not the 80 A), later freely; no step violates a limit (without the limiting, two steps
    overcharge the battery)."""
    veh = vehicle("series_hev")
    cyc = cycles.Cycle(name="cruise", time_s=np.array([0.0, 12.0]), speed_mps=np.array([15.0, 15.0]))
    policy = lambda t, state, demand: {"genset_power_W": 25.7e3 if t < 6.0 - 1e-9 else 8e3}
    run = ForwardModel(veh, cyc, ForwardSettings(decision_interval_s=0.1)).simulate(policy, 0.6)
    d, t = run.data, run.time_s
    k = int(np.searchsorted(t, 6.0 - 1e-9))
    i_lim = charge_current_limit(veh.battery, d["soc [-]"])
    assert run.infeasible_steps == 0 and np.all(d["battery_current [A]"] >= i_lim - 1e-6)
    # at the limit to the bisection's resolution (1/1024 of the step's release, ~0.3 A)
    assert np.allclose(d["battery_current [A]"][k:k + 3], i_lim[k:k + 3], rtol=5e-3)
    w = d["engine_speed [rad/s]"][k - 1:k + 30]
    assert w[0] > 390.0 and np.all(np.diff(w) < 0)
    lag = 1.0 - np.exp(-0.1 / 0.3)  # the free lag's fraction per step of the way to the target
    w_star = w[-1]  # (close to the target after 3 s)
    assert w[0] - w[1] < 0.9 * lag * (w[0] - w_star)
    assert abs(run.books["relative_residual"]) < 1e-12


def test_a_start_asked_while_the_genset_stops_waits_for_rest():
    """Fuel cut at 6.0 s, the engine asked again from 6.1 s: it first comes to rest (0.3 s),
    then cranks (0.3 s, ignition in its last step) and runs."""
    run = genset_run(off_s=(6.0, 6.1))
    t, st = run.time_s, run.data["engine_state"]
    k = int(np.searchsorted(t, 6.0 - 1e-9))
    assert list(st[k:k + 7]) == ["stopping"] * 3 + ["cranking"] * 2 + ["on"] * 2
    assert run.data["engine_speed [rad/s]"][k + 2] == 0.0
    assert run.engine_starts == 2


# -- settings ----------------------------------------------------------------------------

@pytest.mark.parametrize("field, value", [("dt_s", -1.0), ("dt_s", 0.0), ("dt_s", float("nan")),
                                          ("decision_interval_s", 0.0), ("decision_horizon_s", -1.0),
                                          ("kp", -0.3), ("ki", float("inf")), ("engine_time_constant_s", -0.1),
                                          ("engine_start_time_s", -1.0), ("engine_stop_time_s", -0.1),
                                          ("shift_time_s", float("nan")),
                                          ("brake_deceleration_mps2", 0.0)])
def test_bad_settings_raise_value_error_naming_the_setting(field, value):
    with pytest.raises(ValueError, match=field):
        ForwardSettings(**{field: value})


def test_decision_interval_shorter_than_the_step_is_refused():
    with pytest.raises(ValueError, match="decision_interval_s"):
        ForwardSettings(dt_s=0.5, decision_interval_s=0.2)


def test_validate_refuses_bad_settings_by_name():
    with pytest.raises(ValueError, match="dt_s"):
        ems.validate(ems.Thermostat(), problem("prius"), dt_s=-1.0)
    with pytest.raises(ValueError, match="unknown setting 'dtt_s' \\(did you mean 'dt_s'\\?\\)"):
        ems.validate(ems.Thermostat(), problem("prius"), dtt_s=0.1)


# -- an upshift under a held engine power (the Insight on the HWFET) ------------------------

def hwfet_slice(t0=280.0, t1=330.0):
    """HWFET from 280 to 330 s: the Insight's 2 -> 3 upshift at 300 s in a 1 m/s^2
    acceleration at 15 m/s (engine speed 304 -> 191 rad/s, full load there 81 N m)."""
    c = cycles.load("HWFET")
    k = (c.time_s >= t0) & (c.time_s <= t1)
    return cycles.Cycle(name="HWFET 280-330 s", time_s=c.time_s[k] - t0, speed_mps=c.speed_mps[k])


def assert_physical(run, veh, speed_tol_kmh=2.0):
    """The SOC within the battery window (and [0, 1]), the speed within ``speed_tol_kmh``, no
    step over a limit, the engine never above its full-load torque, the books closed."""
    b = veh.battery
    assert run.infeasible_steps == 0, run.violations
    assert b.soc_min - 1e-12 <= run.soc.min() and run.soc.max() <= b.soc_max + 1e-12
    assert 0.0 <= run.soc.min() and run.soc.max() <= 1.0
    assert np.max(np.abs(run.speed_error_kmh())) < speed_tol_kmh
    assert run.tolerance_band_violation_s() == 0.0
    w, te = run.data["engine_speed [rad/s]"], run.data["engine_torque [N m]"]
    on = run.data["engine_on [-]"] > 0
    assert np.all(te[on] <= veh.engine.max_torque(w[on]) + 1e-9)
    i = run.data["battery_current [A]"]
    assert np.all(i <= b.max_discharge_current_A * (1 + 1e-9)) and np.all(i >= -b.max_charge_current_A * (1 + 1e-9))
    assert abs(run.books["relative_residual"]) < 1e-9


def simulate(veh, cyc, make_policy):
    return ForwardModel(veh, cyc).simulate(make_policy(), 0.6)


def test_insight_upshift_on_the_hwfet_under_dp_stays_physical():
    """Regression: the engine power DP holds through the 2 -> 3 upshift (24 kW) is more than the
    engine gives at its new speed (15.5 kW); the torque limiter kept it, found no feasible
    wheel torque and booked the zero-torque fallback, where the motor absorbed an engine power
    that cannot exist: 0 wheel torque, the car never caught up (95 km/h behind on the whole
    HWFET), the battery charged at -135 A to SOC 2.08. Now the engine gives its full load and
    the motor assists up to what the battery gives (its voltage window's current, below the
    80 A): within 2 km/h, the SOC in the window."""
    veh, cyc = vehicle("insight"), hwfet_slice()
    p = ems.Problem(vehicle=veh, cycle=cyc, soc_init=0.6)
    dp = ems.DynamicProgramming(decide_gear=False)  # the engine power in the shift rule's gears
    run = simulate(veh, cyc, lambda: dp.controller(p))
    assert_physical(run, veh)
    # (the shift rule now puts off a shift the gear being engaged cannot make, models.shift.put_off:
    # 3rd is engaged where it can pull; the full load with the motor assisting at the battery's
    # voltage-window current is held in test_a_held_engine_power_above_full_load_gives_the_full_load)
    assert run.gear_changes == int(np.count_nonzero(p.demand.rule_shifts))


@pytest.mark.parametrize("power_W", [30e3, 50e3])
def test_a_held_engine_power_above_full_load_gives_the_full_load(power_W):
    """A strategy holding more engine power than the engine has at its speed: the engine gives
    its full-load torque (never more), the rest of the powertrain and the driver what they can."""
    veh, cyc = vehicle("insight"), hwfet_slice()
    run = simulate(veh, cyc, lambda: (lambda t, state, demand: {"engine_power_W": power_W}))
    assert_physical(run, veh)


def test_the_wheel_force_table_is_kept_per_powertrain_and_top_speed():
    """The forward model's largest-wheel-force table (a bisection over the backward model's
    limits) is computed once per powertrain, top speed, mass and wheel radius, and a second
    model of the same vehicle reads the same table; another cycle's top speed gets its own."""
    v = models.load_vehicle("prius")
    a, b = ForwardModel(v, cycles.load("ECE")), ForwardModel(v, cycles.load("ECE"))
    c = ForwardModel(v, cycles.load("EUDC"))
    assert a._fmax is b._fmax and a._fmax_v is b._fmax_v
    assert c._fmax_v[-1] > a._fmax_v[-1] and c._fmax is not a._fmax
    fresh = ForwardModel(models.load_vehicle("prius"), cycles.load("ECE"))
    assert fresh._fmax is not a._fmax and np.array_equal(fresh._fmax, a._fmax)
