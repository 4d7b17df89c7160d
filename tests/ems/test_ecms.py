"""ECMS and adaptive ECMS: charge sustaining, the decision against brute force, the causal
controllers against the backward solution, the PI design, settings."""
from dataclasses import replace

import numpy as np
import pytest

import ems
import models
from ems.ecms import (
    ECMS,
    AdaptiveECMS,
    EcmsModel,
    EcmsPolicy,
    decide,
    design_pi,
    nominal_equivalence_factor,
    regen_soc,
    run_table,
)

HYBRIDS = ["parallel_hev", "prius", "series_hev", "insight"]
N_U = 41  # a coarse control grid keeps the file fast


@pytest.fixture(scope="module")
def nedc():
    return {v: ems.Problem(vehicle=v, cycle="NEDC", soc_init=0.6, soc_tolerance=0.005) for v in HYBRIDS}


@pytest.fixture(scope="module")
def ece():
    return {v: ems.Problem(vehicle=v, cycle="ECE", soc_init=0.6, soc_tolerance=0.005) for v in HYBRIDS}


# -- tuned ECMS ------------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", HYBRIDS)
@pytest.mark.slow
def test_tuned_ecms_is_charge_sustaining_on_nedc(nedc, vehicle):
    res = ECMS(control_points=N_U).solve(nedc[vehicle])
    assert res.success and res.status == "ok", res.message
    assert abs(res.soc_final - 0.6) < 0.005
    info = res.info
    assert info["tuning_converged"] and info["tuning_iterations"] >= 1 and info["infeasible_steps"] == 0
    assert 1.0 < info["equivalence_factor"] < 5.0
    ts = res.timeseries
    assert np.all(ts["equivalence_factor [-]"] == info["equivalence_factor"])
    # the equivalent fuel is the fuel plus s p P_b dt / LHV of the chosen control
    pb = ts["battery_discharge_power [W]"].to_numpy()
    on = ts["engine_on [-]"].to_numpy().astype(bool)
    start = on & ~np.concatenate([[False], on[:-1]])  # a start also pays its share of the start fuel
    sel = (np.abs(pb) > 100) & ~start
    assert np.all(np.sign(ts["equivalent_fuel_rate [g/s]"] - ts["fuel_rate [g/s]"])[sel] == np.sign(pb)[sel])


@pytest.mark.slow
def test_default_problem_window_is_met(nedc):
    """With the default final window (+-0.001) the tuning aims inside it."""
    p = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
    res = ECMS(control_points=N_U).solve(p)
    assert res.status == "ok" and abs(res.soc_final - 0.6) <= 0.001 + 1e-9


@pytest.mark.slow
def test_soc_end_rises_with_s(ece):
    p = ece["prius"]
    ends = [ECMS(equivalence_factor=s, control_points=N_U).solve(p).soc_final for s in (1.5, 2.2, 3.0, 4.0, 6.0)]
    assert np.all(np.diff(ends) >= 0), ends
    assert ends[-1] - ends[0] > 0.01
    # the lane run (several s side by side, as the tuning does) gives the same final SOCs
    tab = p.table(N_U)
    run = run_table(p, tab, EcmsPolicy(p, EcmsModel.of(p, start_fuel=ECMS.defaults["start_fuel"]), tab.controls,
                                       np.array([1.5, 2.2, 3.0, 4.0, 6.0])))
    assert np.array_equal(run.soc_final, ends)


def test_untunable_bracket_returns_closest_with_message(ece):
    res = ECMS(control_points=N_U, equivalence_factor_min=4.0, equivalence_factor_max=4.5,
               initial_equivalence_factor=4.2).solve(ece["prius"])
    assert res.info["tuning_converged"] is False
    assert "could not bracket" in res.message and "4.5" in res.message
    assert res.soc_final > 0.605 and res.status == "soc_target_missed"
    assert res.info["equivalence_factor"] == pytest.approx(4.0)  # the closest run


# -- the decision against brute force --------------------------------------------------------
def brute_force(pt, step, grid, soc, s, m, battery_power, was_on, start_W=0.0, from_rest=True):
    """Every control on the exact model (a start's energy on the bus where it starts the engine,
    its start fuel where the engine is at rest)."""
    op = pt.evaluate(step, grid)
    op = pt.step_battery(replace(op, bus_power_W=op.bus_power_W + np.where(op.engine_on & (not was_on), start_W, 0.0)),
                         soc, step.dt_s)
    pb = op.battery_stored_power_W if battery_power == "stored" else op.battery_chemical_power_W
    dt = float(step.dt_s)
    x = (soc - m.soc_target) / m.soc_half_window
    cost = op.fuel_rate_g_s * dt + s * max(0.0, 1 - m.soc_penalty * x ** 3) * pb * dt / m.lhv_J_per_g
    cost = cost + np.where(op.engine_on & (not was_on) & from_rest, m.start_fuel_g, 0.0)
    cost = np.where(op.infeasible == 0, cost, np.inf)
    return int(np.argmin(cost)), op


@pytest.mark.parametrize("vehicle", ["parallel_hev", "prius", "series_hev", "insight"])
@pytest.mark.parametrize("battery_power, start_fuel", [("stored", False), ("chemical", True)])
def test_decide_equals_brute_force(ece, vehicle, battery_power, start_fuel):
    p = ece[vehicle]
    pt = p.vehicle.powertrain
    tab = p.table(N_U)
    grid = tab.controls
    m = EcmsModel.of(p, 1.0, battery_power, start_fuel)
    assert m.start_fuel_g == (p.vehicle.engine.start_fuel_g if start_fuel else 0.0)
    wheel = p.demand.steps.wheel_power_W
    steps = [0, int(np.argmax(wheel)), int(np.argmin(wheel)), 60, 100, 150]  # rest, traction peak, braking, ...
    for k in steps:
        step = p.demand[k]
        for soc, s, was_on in ((0.45, 2.6, False), (0.6, 1.5, False), (0.6, 2.6, True), (0.7, 4.0, False),
                               (0.7, 2.6, False)):
            rest = bool(p.starts_from_rest[k])
            j, op = brute_force(pt, step, grid, soc, s, m, battery_power, was_on, p.start_power_W[k], rest)
            d = decide(m, tab.fuel_g[k], tab.bus_power_W[k], tab.infeasible[k], soc, float(step.dt_s), s,
                       tab.engine_on[k], was_on, p.start_power_W[k], rest)
            assert d.feasible and d.index == j, (k, soc, s)
            assert d.soc_next == float(op.soc_next[j])  # the battery arithmetic of Battery.step, exactly
            # the causal path: the powertrain evaluated at the measured demand, the same decision
            pol = EcmsPolicy(p, m, grid, s)
            u = pol(float(step.time_s), {"soc": soc, "engine_on": was_on}, step)
            assert {n: u[n] for n in grid} == {n: float(grid[n][j]) for n in grid}


def test_decide_takes_lanes_like_single_calls(ece):
    p = ece["prius"]
    tab = p.table(N_U)
    m = EcmsModel.of(p)
    socs, ss = np.array([0.42, 0.55, 0.6, 0.78]), np.array([3.0, 1.2, 2.5, 2.0])
    for k in (30, 90, 160):
        lanes = decide(m, tab.fuel_g[k], tab.bus_power_W[k], tab.infeasible[k], socs, 1.0, ss)
        for i in range(socs.size):
            one = decide(m, tab.fuel_g[k], tab.bus_power_W[k], tab.infeasible[k], float(socs[i]), 1.0, float(ss[i]))
            assert (lanes.index[i], lanes.soc_next[i], lanes.equivalent_fuel_g[i]) == \
                   (one.index, one.soc_next, one.equivalent_fuel_g)


def test_least_infeasible_choice(ece):
    p = ece["prius"]
    m = EcmsModel.of(p)
    b = p.vehicle.battery
    # every control beyond the discharge current limit: the smallest excess wins
    bus = np.array([60e3, 45e3, 50e3])
    d = decide(m, np.zeros(3), bus, np.zeros(3, np.int64), 0.6, 1.0, 2.5)
    assert not d.feasible and d.index == 1
    # a powertrain-infeasible control is never preferred to a battery-infeasible one
    d = decide(m, np.zeros(3), bus, np.array([0, 4, 0]), 0.6, 1.0, 2.5)
    assert d.index == 2
    # at the lower SOC edge a discharging control is infeasible, a charging one is taken
    soc = b.soc_min + 1e-6
    d = decide(m, np.array([0.0, 0.3]), np.array([5e3, -3e3]), np.zeros(2, np.int64), soc, 1.0, 2.5)
    assert d.feasible and d.index == 1


# -- causal controllers against the backward solution ------------------------------------------
@pytest.mark.parametrize("vehicle, start_fuel", [("prius", False), ("parallel_hev", True), ("series_hev", False),
                                                 ("insight", True)])
def test_ecms_controller_reproduces_solve(ece, vehicle, start_fuel):
    p = ece[vehicle]
    strat = ECMS(equivalence_factor=2.6, control_points=21, start_fuel=start_fuel)
    plan = strat._solve(p)
    u = ems.run_policy(p, strat.controller(p))
    assert set(u) == set(plan.controls)
    for n in plan.controls:
        assert np.array_equal(u[n], plan.controls[n]), n


@pytest.mark.slow
def test_aecms_controller_reproduces_solve_and_resets(ece):
    p = ece["prius"]
    strat = AdaptiveECMS(control_points=21)
    plan = strat._solve(p)
    pol = strat.controller(p)
    u = ems.run_policy(p, pol)
    assert np.array_equal(u["engine_power_W"], plan.controls["engine_power_W"])
    assert pol.integral != 0.0
    pol.reset()
    assert pol.integral == 0.0 and pol.last is None
    assert np.array_equal(ems.run_policy(p, pol)["engine_power_W"], plan.controls["engine_power_W"])


@pytest.mark.slow
def test_tuned_controller_uses_the_tuned_factor(ece):
    p = ece["prius"]
    strat = ECMS(control_points=21)
    res = strat.solve(p)
    pol = strat.controller(p)
    assert pol.last_s == res.info["equivalence_factor"] and pol.kp > 0 and pol.ki == 0.0
    u = ems.run_policy(p, pol)
    # on the backward model the SOC follows the plan exactly, the correction stays zero
    assert np.array_equal(u["engine_power_W"], strat._solve(p).controls["engine_power_W"])
    # without tracking: the constant factor
    const = ECMS(control_points=21, tracking_time_constant_s=None).controller(p)
    assert const.kp == const.ki == 0.0 and const.last_s == res.info["equivalence_factor"]


def test_tracking_gain_gives_the_stated_time_constant(ece):
    """K_p = 1 / (b tau): a SOC deficit e below the plan raises s by e / (b tau), which
    raises the SOC rate by e / tau (the plant gain b = d(dSOC/dt)/ds)."""
    from ems.ecms import plant_gain

    p = ece["prius"]
    strat = ECMS(control_points=21, tracking_time_constant_s=150.0)
    pol = strat.controller(p)
    s0, _, table, model = strat._tuned(p)
    _, b = plant_gain(p, table, model, s0)
    assert pol.kp * b * 150.0 == pytest.approx(1.0, rel=1e-12)
    t_mid = float(p.demand.steps.time_s[100])
    planned = pol.reference(0.0, t_mid)
    pol.reset()
    assert pol.equivalence_factor(t_mid, planned - 0.01) == pytest.approx(s0 + 0.01 / (b * 150.0), rel=1e-12)


# -- adaptive ECMS ---------------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", HYBRIDS)
@pytest.mark.slow
def test_aecms_ends_near_the_target_on_nedc_without_tuning(nedc, vehicle):
    res = AdaptiveECMS(control_points=N_U).solve(nedc[vehicle])
    assert res.success, res.message
    # the NEDC's last braking from 120 km/h comes after the adaptation can answer it: the
    # parallel HEV ends 0.022 above (0.017 at the full-charge coulombic efficiency 0.905)
    assert abs(res.soc_final - 0.6) < 0.025
    s = res.timeseries["equivalence_factor [-]"].to_numpy()
    assert s[0] == res.info["initial_equivalence_factor"] == pytest.approx(nominal_equivalence_factor(
        nedc[vehicle].vehicle))
    assert np.ptp(s) > 0.05  # it adapts
    ref = res.timeseries["soc_reference [-]"].to_numpy()
    v = res.timeseries["speed [m/s]"].to_numpy()
    assert np.all(ref[v == 0] == 0.6) and np.all(ref[v > 20] < 0.6)


@pytest.mark.slow
def test_design_pi_gives_a_stable_well_damped_loop(nedc):
    d = design_pi(nedc["prius"], control_points=N_U)
    assert d.stable and d.kp > 0 and d.ki > 0 and d.plant_gain > 0 and d.power_gain_W > 0
    assert d.phase_margin_deg > 45
    assert d.gain_margin > 10
    # the closed loop is as designed: w_n^2 = b K_i, 2 zeta w_n = b K_p, tau = 1 / (zeta w_n)
    wn = np.sqrt(d.plant_gain * d.ki)
    assert d.plant_gain * d.kp / (2 * wn) == pytest.approx(0.7)
    assert 1 / (0.7 * wn) == pytest.approx(100.0)
    assert 0.5 / d.time_constant_s < d.bandwidth_rad_s < 5 / d.time_constant_s
    assert 50 < d.step["RiseTime"] < 300 and d.step["Overshoot"] < 25
    slow = design_pi(nedc["prius"], time_constant_s=300.0, control_points=N_U)
    assert slow.kp < d.kp and slow.ki < d.ki and slow.crossover_rad_s < d.crossover_rad_s


@pytest.mark.slow
def test_regen_reference_is_physical(nedc):
    for v in ("prius", "insight"):
        speed, gain = regen_soc(models.load_vehicle(v), 0.6)
        assert speed[0] == 0 and gain[0] == 0 and np.all(np.diff(speed) > 0)
        at = np.interp([50 / 3.6, 120 / 3.6], speed, gain)
        assert 0 <= at[0] < at[1] < 0.1  # net of the auxiliaries (the Insight gains nothing below 50 km/h)


# -- the conventional car, settings, determinism -------------------------------------------------
def test_conventional_car_gets_its_single_column():
    p = ems.Problem(vehicle="reference_car", cycle="ECE")
    for strat in (ECMS(), AdaptiveECMS()):
        res = strat.solve(p)
        ref = models.evaluate_trajectory(p.vehicle, p.demand)
        assert res.success and res.fuel_g == pytest.approx(ref.fuel_g + res.start_fuel_g, rel=1e-12)
        assert res.trajectory.fuel_g == pytest.approx(float(np.sum(p.table(2).fuel_g[:, 0])), rel=1e-12)
        assert strat.controller(p)(0.0, {"soc": 0.6}, p.demand[0]) == {}


@pytest.mark.parametrize("cls, bad, name", [
    (ECMS, {"control_points": 1}, "control_points"),
    (ECMS, {"control_points": 20.5}, "control_points"),
    (ECMS, {"equivalence_factor": -1.0}, "equivalence_factor"),
    (ECMS, {"equivalence_factor": float("nan")}, "equivalence_factor"),
    (ECMS, {"tune_tolerance": 0.0}, "tune_tolerance"),
    (ECMS, {"soc_penalty": -0.5}, "soc_penalty"),
    (ECMS, {"battery_power": "terminal"}, "battery_power"),
    (ECMS, {"start_fuel": "no"}, "start_fuel"),
    (ECMS, {"equivalence_factor_min": 5.0, "equivalence_factor_max": 2.0}, "equivalence_factor_min"),
    (ECMS, {"tune_max_runs": 0}, "tune_max_runs"),
    (ECMS, {"bogus": 1}, "bogus"),
    (AdaptiveECMS, {"damping": 0.0}, "damping"),
    (AdaptiveECMS, {"time_constant_s": -100.0}, "time_constant_s"),
    (AdaptiveECMS, {"proportional_gain": -1.0}, "proportional_gain"),
    (AdaptiveECMS, {"soc_reference": 1.5}, "soc_reference"),
    (AdaptiveECMS, {"kinetic_energy_reference": "yes"}, "kinetic_energy_reference"),
    (AdaptiveECMS, {"initial_equivalence_factor": 0.0}, "initial_equivalence_factor"),
])
def test_bad_settings_raise_naming_the_setting(cls, bad, name):
    with pytest.raises(ems.SettingsError, match=name):
        cls(**bad)


def test_registry_names():
    import ems.ecms  # noqa: F401  (registers)
    assert isinstance(ems.strategy("ecms", control_points=11), ECMS)
    assert isinstance(ems.strategy("aecms"), AdaptiveECMS)


@pytest.mark.slow
def test_deterministic_and_settings_untouched(ece):
    p = ece["parallel_hev"]
    kw = {"control_points": N_U, "soc_penalty": 1.0}
    strat = ECMS(**kw)
    before = strat.settings
    a, b = strat.solve(p), strat.solve(p)
    assert kw == {"control_points": N_U, "soc_penalty": 1.0} and strat.settings == before
    assert before["equivalence_factor"] is None  # the tuned value is not written back
    assert a.fuel_g == b.fuel_g and a.info["equivalence_factor"] == b.info["equivalence_factor"]
    assert np.array_equal(a.soc, b.soc)
    strat.settings["control_points"] = 3  # a copy
    assert strat.settings["control_points"] == N_U
    x, y = AdaptiveECMS(control_points=N_U).solve(p), AdaptiveECMS(control_points=N_U).solve(p)
    assert x.fuel_g == y.fuel_g and np.array_equal(x.soc, y.soc)


@pytest.mark.parametrize("vehicle", ["prius"])
@pytest.mark.slow
def test_tracking_holds_the_planned_soc_in_closed_loop(vehicle):
    """On the forward model (lags and speed transients the backward model does not see) the
    constant factor lets the SOC drift off the backward run over the UDDS's 1370 s (measured
    -0.030 for the Prius; the series HEV -0.078, the parallel HEV +0.011, the Insight -0.159);
    tracking the planned SOC trajectory with its default 25 s time constant pulls it back
    (-0.0015; -0.0049, -0.0005, -0.0091; with 200 s, the default before, -0.0095; -0.0109,
    +0.0039, -0.0484: ``python benchmarks/defaults.py ecms-tracking``, with the geared
    inertia and the Insight shifting to ECMS's gear through its clutch). On the 195 s ECE the
    Prius drifted -0.0048, tracked -0.0013 (before it)."""
    p = ems.Problem(vehicle=vehicle, cycle="UDDS", soc_init=0.6)
    drift = ems.validate(ECMS(tracking_time_constant_s=None), p).soc_error
    tracked = ems.validate(ECMS(), p).soc_error
    assert abs(drift) > 0.01 and abs(tracked) < abs(drift) / 3
