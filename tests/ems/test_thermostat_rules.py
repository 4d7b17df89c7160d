"""Thermostat and rule-based strategies: hysteresis, SOC window, feasibility, forced engine
on, the thesis working point, rule modes, settings, determinism, causal controller."""
from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

import ems
import models
from ems.rules import RuleBased, engine_alone_power
from ems.thermostat import Thermostat, best_efficiency_power
from models import shift
from models.components.engine import RPM

HYBRIDS = ["series_hev", "parallel_hev", "prius", "insight"]
VEHICLES = ["reference_car"] + HYBRIDS
STRATEGIES = {"thermostat": Thermostat, "rules": RuleBased}

_problems: dict = {}
_results: dict = {}


def problem(vehicle, cycle="NEDC", soc_init=0.6):
    key = (vehicle, cycle, soc_init)
    if key not in _problems:
        _problems[key] = ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=soc_init)
    return _problems[key]


def solved(strategy, vehicle, cycle="NEDC", soc_init=0.6):
    key = (strategy, vehicle, cycle, soc_init)
    if key not in _results:
        _results[key] = STRATEGIES[strategy]().solve(problem(vehicle, cycle, soc_init))
    return _results[key]


# -- registry and the conventional car -------------------------------------------------------
def test_registered_by_name():
    assert isinstance(ems.strategy("thermostat"), Thermostat)
    assert isinstance(ems.strategy("rules", electric_speed_kmh=20.0), RuleBased)
    assert {"thermostat", "rules"} <= set(ems.strategy_names())


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_conventional_car_has_nothing_to_decide(strategy):
    p = problem("reference_car", "ECE")
    st = STRATEGIES[strategy]()
    res = st.solve(p)
    assert res.success and res.status == "ok"
    assert set(res.columns["mode_rule"]) == {"engine"}
    assert st.controller(p)(0.0, {"soc": 0.6, "engine_on": True}, p.demand[0]) == {}
    assert ems.run_policy(p, st.controller(p)) == {}


# -- every vehicle on the NEDC ---------------------------------------------------------------
@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.slow
def test_nedc_feasible_and_soc_in_window(strategy, vehicle):
    res = solved(strategy, vehicle)
    assert res.success, res.message
    assert res.status in ("ok", "soc_target_missed")
    b = res.problem.vehicle.battery
    if b is not None:
        assert np.all(res.soc >= b.soc_min - 1e-12) and np.all(res.soc <= b.soc_max + 1e-12)
        assert "infeasible" not in set(res.columns["mode_rule"])
    assert np.isfinite(res.fuel_l_per_100km) and res.fuel_l_per_100km > 0
    assert len(res.columns["mode_rule"]) == res.problem.n_steps


# -- thermostat ------------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle, lo, hi", [("series_hev", 0.35, 0.65), ("insight", 0.35, 0.65),
                                             ("parallel_hev", 0.5, 0.7), ("prius", 0.5, 0.7)])
@pytest.mark.slow
def test_default_thresholds_inside_window(vehicle, lo, hi):
    res = solved("thermostat", vehicle)
    assert res.info["soc_on [-]"] == lo and res.info["soc_off [-]"] == hi


@pytest.mark.slow
def test_hysteresis_switches_only_beyond_thresholds():
    res = solved("thermostat", "series_hev", "NEDC", 0.36)  # starts just above soc_on = 0.35
    assert res.success
    h = np.asarray(res.columns["thermostat_state [-]"], bool)
    soc = res.soc[:-1]  # SOC at the start of each step
    lo, hi = res.info["soc_on [-]"], res.info["soc_off [-]"]
    prev = np.concatenate([[False], h[:-1]])
    on, off = h & ~prev, ~h & prev
    assert on.sum() >= 2 and off.sum() >= 1  # cycles: on, off (above 0.65), on again
    assert np.all(soc[on] < lo) and np.all(soc[off] > hi)
    assert not h[0] and np.all(~h[soc > hi]) and np.all(h[soc < lo])
    # between the thresholds the state holds
    mid = (soc >= lo) & (soc <= hi)
    assert np.all(h[mid] == prev[mid])
    # where the rule was not overridden, the engine does what the state says
    mode = res.columns["mode_rule"]
    plain = np.isin(mode, ["on", "off"])
    engine_on = np.asarray(res.trajectory.operation.engine_on, bool)
    assert np.array_equal(engine_on[plain], h[plain])


@pytest.mark.slow
def test_engine_runs_at_working_point_when_on():
    res = solved("thermostat", "series_hev", "NEDC", 0.36)
    on = res.columns["mode_rule"] == "on"
    gen = -np.asarray(res.trajectory.operation.generator_electric_power_W)[on]
    assert np.allclose(gen, res.info["working_point_genset_power [W]"], rtol=1e-6)
    p_best, w_best, t_best, eta = best_efficiency_power(res.problem.vehicle.engine)
    assert res.info["working_point_engine_power [W]"] == pytest.approx(p_best)
    assert 0.38 < eta < 0.40


@pytest.mark.parametrize("vehicle", ["parallel_hev", "prius", "insight"])
@pytest.mark.slow
def test_engine_off_on_braking_except_series(vehicle):
    res = solved("thermostat", vehicle)
    braking = np.asarray(res.trajectory.operation.wheel_power_W) < 0
    assert not np.any(np.asarray(res.trajectory.operation.engine_on)[braking])
    assert "brake_off" in set(res.columns["mode_rule"])


def test_thesis_working_point_above_full_load_raises():
    p = problem("series_hev", "ECE")
    st = Thermostat(working_point=(1250, 105))
    with pytest.raises(ems.SettingsError, match=r"working_point.*full-load torque.*1250 rpm, 82\.0 N m"):
        st.solve(p)
    with pytest.raises(ems.SettingsError, match="82.0 N m"):
        st.controller(p)


def test_thesis_working_point_clipped_on_request():
    p = problem("series_hev", "ECE", 0.352)
    res = Thermostat(working_point=(1250, 105), clip_working_point=True).solve(p)
    assert res.success
    assert res.info["working_point_clipped"] is True
    assert "clipped to the full-load torque 82.0 N m" in res.message
    t_max = float(p.vehicle.engine.max_torque(1250 * RPM))
    on = res.columns["mode_rule"] == "on"
    assert on.sum() > 10
    op = res.trajectory.operation
    assert np.allclose(np.asarray(op.engine_speed_rad_s)[on], 1250 * RPM)
    assert np.allclose(np.asarray(op.engine_torque_Nm)[on], t_max)


def test_explicit_working_point_below_full_load():
    p = problem("series_hev", "ECE", 0.352)
    res = Thermostat(working_point=(2000, 80)).solve(p)
    assert res.success and res.info["working_point_clipped"] is False
    on = res.columns["mode_rule"] == "on"
    assert on.sum() > 10
    assert np.allclose(np.asarray(res.trajectory.operation.engine_torque_Nm)[on], 80.0)


def test_working_power_setting():
    res = Thermostat(working_power_W=15000.0).solve(problem("prius", "NEDC"))
    assert res.success
    on = res.columns["mode_rule"] == "on"
    op = res.trajectory.operation
    p_e = np.asarray(op.engine_speed_rad_s) * np.asarray(op.engine_torque_Nm)
    assert np.allclose(p_e[on], 15000.0)


# -- engine on forced where the battery alone cannot ----------------------------------------
@pytest.mark.parametrize("vehicle", ["series_hev", "prius"])
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.slow
def test_engine_forced_on_when_battery_cannot(strategy, vehicle):
    veh = models.load_vehicle(vehicle, overrides={"battery.max_discharge_current_A": 20.0})
    p = ems.Problem(vehicle=veh, cycle="ECE", soc_init=0.6)
    res = STRATEGIES[strategy]().solve(p)
    assert res.success, res.message
    mode = res.columns["mode_rule"]
    forced = mode == "forced"
    assert forced.sum() > 3
    op = res.trajectory.operation
    assert np.all(np.asarray(op.engine_on)[forced])
    # the electric path alone would break the battery's current limit there
    pt, b = veh.powertrain, veh.battery
    name = pt.control_names[0]
    for k in np.flatnonzero(forced & (res.columns["mode_requested"] == ("off" if strategy == "thermostat"
                                                                           else "electric")))[:5]:
        alone = pt.evaluate(p.demand[k], {name: 0.0}, soc=res.soc[k])
        assert alone.infeasible != 0
        # and the engine power used is the least grid power that makes the step feasible
        grid = pt.control_grid(21)[name]
        used = {"genset_power_W": -float(op.generator_electric_power_W[k])}.get(
            name, float(op.engine_speed_rad_s[k] * op.engine_torque_Nm[k]))
        j = int(np.argmin(np.abs(grid - used)))
        assert used == pytest.approx(grid[j], rel=1e-3, abs=1.0)
        below = pt.evaluate(p.demand[k], {name: grid[j - 1]})
        starts = bool(op.engine_on[k]) and not (k > 0 and bool(op.engine_on[k - 1]))  # (with a start's energy)
        below = pt.step_battery(replace(below, bus_power_W=below.bus_power_W + (p.start_power_W[k] if starts else 0.0)),
                                res.soc[k], p.demand[k].dt_s)
        assert below.infeasible != 0
    assert float(np.max(op.battery_current_A)) <= b.max_discharge_current_A * (1 + 1e-9)


# -- rule modes ------------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", ["parallel_hev", "prius"])
def test_rule_modes_where_thresholds_say(vehicle):
    res = solved("rules", vehicle)
    info = res.info
    req = res.columns["mode_requested"]
    charge = np.asarray(res.columns["charge_state [-]"], bool)
    p_alone = res.columns["engine_alone_power [W]"]
    steps = res.problem.demand.steps
    v_kmh = np.asarray(steps.speed_mps) * 3.6
    pw = np.asarray(steps.wheel_power_W)
    traction = (pw > 0) & (v_kmh > 0)
    assert info["electric_speed [km/h]"] == 30.0
    assert info["assist_power [W]"] == pytest.approx(0.455 * res.problem.vehicle.engine.max_power_W)
    # electric below 30 km/h when SOC allows (charge state off)
    slow = traction & (v_kmh < 30.0) & ~charge
    assert slow.sum() > 50 and np.all(req[slow] == "electric")
    el = req == "electric"
    assert np.all((v_kmh[el] < 30.0) | (p_alone[el] < info["electric_power [W]"]))
    # assist only above the assist threshold, engine alone inside the band
    assist = req == "assist"
    assert assist.sum() > 5 and np.all(p_alone[assist] > info["assist_power [W]"])
    eng = req == "engine"
    assert eng.sum() > 50
    assert np.all((p_alone[eng] >= info["electric_power [W]"]) & (p_alone[eng] <= info["assist_power [W]"]))
    assert np.all(v_kmh[eng] >= 30.0)
    # engine alone: the battery is (nearly) idle
    op = res.trajectory.operation
    bus = np.asarray(op.bus_power_W) - np.asarray(op.engine_start_loss_W)  # (less a start's cranking energy)
    ok_eng = res.columns["mode_rule"] == "engine"
    assert np.max(np.abs(bus[ok_eng])) < 500.0
    # regeneration on braking, charging only in the charge state
    assert np.all(req[pw < 0] == "regen")
    assert np.all(charge[req == "charge"]) and (req == "charge").sum() > 5


@pytest.mark.slow
def test_speed_threshold_changes_electric_share():
    p = problem("prius", "ECE", 0.65)
    shares = []
    for v in (15.0, 30.0, 45.0):
        res = RuleBased(electric_speed_kmh=v).solve(p)
        assert res.success
        shares.append(int(np.count_nonzero(res.columns["mode_requested"] == "electric")))
    assert shares[0] < shares[1] < shares[2]


def test_assist_threshold_is_a_setting():
    p = problem("prius")
    a = RuleBased(assist_power_fraction=0.3).solve(p)
    b = solved("rules", "prius")
    assert a.info["assist_power [W]"] < b.info["assist_power [W]"]
    assert np.count_nonzero(a.columns["mode_requested"] == "assist") > np.count_nonzero(
        b.columns["mode_requested"] == "assist")


def test_series_power_follower_band():
    res = solved("rules", "series_hev")
    info = res.info
    mode = res.columns["mode_rule"]
    gen = -np.asarray(res.trajectory.operation.generator_electric_power_W)
    follow = np.isin(mode, ["follow", "follow_min", "follow_max"])
    assert follow.sum() > 100
    # (the genset delivers its control to within its fixed-point residual, ~0.02 W)
    assert np.all(gen[follow] >= info["follow_min_power [W]"] - 0.1)
    assert np.all(gen[follow] <= info["follow_max_power [W]"] + 0.1)
    assert np.allclose(gen[mode == "follow_min"], info["follow_min_power [W]"], rtol=1e-5)
    assert np.all(gen[np.isin(mode, ["electric", "regen", "standstill"])] == 0)
    # SOC steered to the target (the problem's, 0.6) within a few percent
    assert abs(res.soc_final - 0.6) < 0.06


@pytest.mark.slow
def test_series_follower_power_between_full_load_line_points_stays_feasible():
    """On the HWFET the follower asks, at one interval, a genset power between two operating-line
    points on the engine's full load, where the interpolated speed needs 0.02 N m more than
    the full-load torque (full-load power is convex in speed); both grid neighbours are
    feasible. The follower checks the point itself: the plan stays within every limit, the
    step takes the nearest feasible power instead (mode "limited"). (Found with the maps
    before their fix past full load, which moved the operating line off full load below
    about 27 kW: the HWFET now asks no such point, and no step needs limiting.)"""
    res = RuleBased().solve(problem("series_hev", "HWFET"))
    assert res.success and res.trajectory.feasible
    limited = res.columns["mode_rule"] == "limited"
    assert np.count_nonzero(limited) <= 1
    op = res.trajectory.operation
    w, t = np.asarray(op.engine_speed_rad_s)[limited], np.asarray(op.engine_torque_Nm)[limited]
    assert np.all(t <= models.load_vehicle("series_hev").engine.max_torque(w) + 1e-12)


def test_engine_alone_power_interpolates_first_crossing():
    p = np.array([0.0, 10.0, 20.0, 30.0])
    bus = np.array([[8.0, 3.0, -2.0, -7.0], [-1.0, -5.0, -9.0, -12.0], [9.0, 8.0, 7.0, 6.0], [9.0, 4.0, 6.0, -4.0]])
    inf = np.zeros_like(bus, dtype=int)
    inf[3, 1] = 1  # infeasible point skipped
    x = engine_alone_power(p, bus, inf)
    assert x[0] == pytest.approx(16.0) and x[1] == 0.0 and np.isinf(x[2]) and x[3] == pytest.approx(26.0)


# -- settings --------------------------------------------------------------------------------
@pytest.mark.parametrize("cls, kwargs, name", [
    (Thermostat, {"soc_on": 0.7, "soc_off": 0.5}, "soc_on"),
    (Thermostat, {"soc_on": -0.1}, "soc_on"),
    (Thermostat, {"soc_off": 1.5}, "soc_off"),
    (Thermostat, {"working_point": "best"}, "working_point"),
    (Thermostat, {"working_point": (1250,)}, "working_point"),
    (Thermostat, {"working_point": (1250, -5)}, "working_point"),
    (Thermostat, {"working_power_W": -1.0}, "working_power_W"),
    (Thermostat, {"working_point": (1250, 80), "working_power_W": 1e4}, "working_power_W"),
    (Thermostat, {"clip_working_point": "yes"}, "clip_working_point"),
    (Thermostat, {"control_points": 2}, "control_points"),
    (Thermostat, {"control_points": 21.5}, "control_points"),
    (Thermostat, {"soc_low": 0.3}, "soc_low"),
    (RuleBased, {"electric_speed_kmh": -1.0}, "electric_speed_kmh"),
    (RuleBased, {"assist_power_fraction": 1.5}, "assist_power_fraction"),
    (RuleBased, {"electric_power_fraction": 0.5, "assist_power_fraction": 0.4}, "electric_power_fraction"),
    (RuleBased, {"soc_charge_on": 0.6, "soc_charge_off": 0.55}, "soc_charge_on"),
    (RuleBased, {"follow_off_fraction": 0.5}, "follow_off_fraction"),
    (RuleBased, {"follow_min_fraction": 0.8, "follow_max_fraction": 0.5}, "follow_min_fraction"),
    (RuleBased, {"soc_gain_W": -1.0}, "soc_gain_W"),
    (RuleBased, {"electric_speed_kmh": None}, "electric_speed_kmh"),
])
def test_bad_settings_raise(cls, kwargs, name):
    with pytest.raises(ems.SettingsError, match=name):
        cls(**kwargs)


@pytest.mark.parametrize("cls, kwargs, vehicle, pattern", [
    (Thermostat, {"soc_on": 0.3}, "prius", r"soc_on = 0\.3 lies outside the SOC window \[0\.4, 0\.8\]"),
    (Thermostat, {"soc_on": 0.75}, "prius", r"soc_on = 0\.75 must be below soc_off = 0\.7"),
    (Thermostat, {"working_power_W": 1e6}, "prius", r"working_power_W = 1000000\.0 must lie in \(0, 42\d\d\d\.\d\] W"),
    (Thermostat, {"working_power_W": 1e6}, "series_hev", r"working_power_W.*genset optimal operating line"),
    (Thermostat, {"working_point": (6000, 50)}, "prius", r"6000 rpm lies outside the speed range 1200-4000 rpm"),
    (RuleBased, {"soc_charge_off": 0.9}, "prius", r"soc_charge_off = 0\.9 lies outside the SOC window"),
    (RuleBased, {"soc_target": 0.1}, "series_hev", r"soc_target = 0\.1 lies outside the SOC window \[0\.2, 0\.8\]"),
])
def test_settings_checked_against_vehicle(cls, kwargs, vehicle, pattern):
    st = cls(**kwargs)  # fine without a vehicle
    with pytest.raises(ems.SettingsError, match=pattern):
        st.solve(problem(vehicle, "ECE"))


def test_settings_not_mutated():
    wp = [2000, 80]
    kwargs = {"working_point": wp, "soc_on": 0.4}
    st = Thermostat(**kwargs)
    before_defaults = dict(Thermostat.defaults), dict(RuleBased.defaults)
    s = st.settings
    s["soc_on"] = 0.1
    assert st.settings["soc_on"] == 0.4 and st.settings["working_point"] == (2000.0, 80.0)
    st.solve(problem("series_hev", "ECE", 0.45))
    assert wp == [2000, 80] and kwargs == {"working_point": wp, "soc_on": 0.4}
    assert (dict(Thermostat.defaults), dict(RuleBased.defaults)) == before_defaults
    r = RuleBased(electric_speed_kmh=25.0)
    res = r.solve(problem("prius", "ECE", 0.65))
    assert res.settings == r.settings and r.settings["electric_speed_kmh"] == 25.0
    assert "Thermostat(" in repr(st) and "working_point=(2000.0, 80.0)" in repr(st)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_deterministic(strategy):
    p = problem("parallel_hev", "ECE", 0.55)
    a, b = STRATEGIES[strategy]().solve(p), STRATEGIES[strategy]().solve(p)
    assert a.fuel_g == b.fuel_g and np.array_equal(a.soc, b.soc)
    assert np.array_equal(a.columns["mode_rule"], b.columns["mode_rule"])


# -- the causal controller -------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", HYBRIDS)
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.slow
def test_controller_reproduces_solve(strategy, vehicle):
    p = problem(vehicle, "ECE", 0.52)
    st = STRATEGIES[strategy]()
    plan = st._solve(p)
    u = ems.run_policy(p, st.controller(p))
    assert set(u) == set(plan.controls)
    for k in u:
        if strategy == "rules" and vehicle == "series_hev":
            # the follower's genset power is continuous in the SOC; _solve steps the SOC with the
            # bus power interpolated on the grid (exact to the genset fixed point, < 1e-2 W)
            assert np.allclose(u[k], plan.controls[k], rtol=1e-9, atol=1e-3)
        else:
            assert np.array_equal(u[k], plan.controls[k])


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_controller_on_intervals_of_another_run(strategy):
    """Intervals not in the problem (as the forward model gives) are evaluated on the spot and
    get the same decisions as the precomputed ones."""
    p = problem("prius", "ECE", 0.52)
    st = STRATEGIES[strategy]()
    plan = st._solve(p)
    policy = st.controller(p)
    pt = p.vehicle.powertrain
    soc = p.soc_init
    n = 80
    got = np.empty(n)
    for k in range(n):
        step = p.demand[k]
        shifted = dataclasses.replace(step, time_s=np.asarray(step.time_s) + 0.25)
        u = policy(float(shifted.time_s), {"soc": soc, "engine_on": False}, shifted)
        got[k] = u["engine_power_W"]
        soc = float(pt.evaluate(step, u, soc=soc).soc_next)
    assert np.allclose(got, plan.controls["engine_power_W"][:n], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("vehicle", ["prius", "insight", "series_hev"])
def test_infeasible_request_takes_the_nearest_feasible_candidate(vehicle):
    """Where the thermostat's request fails (modes ``forced`` / ``limited``), the compiled step
    takes the feasible candidate (the grid and the working point, evaluated here by
    ``Powertrain.evaluate`` and the battery step at the run's SOC, an engine start's energy
    on the bus; in an interval that starts with a shift of the shift rule's gear, by
    ``models.shift.evaluate`` into it) whose power is nearest to the request, the lower one on
    equal distance."""
    p = problem(vehicle, "UDDS", 0.6)
    st = Thermostat()
    res = st.solve(p)
    controls = st._solve(p).controls
    pol = st._policy(p)
    pt, b = p.vehicle.powertrain, p.vehicle.battery
    name = pt.power_control
    cand = np.append(pol.grid, pol.p_wp)
    modes, req = res.columns["mode_rule"], res.columns["mode_requested"]
    on = np.asarray(res.trajectory.operation.engine_on, bool)
    start = p.start_power_W
    checked = 0
    for k in np.flatnonzero(np.isin(modes, ["forced", "limited"])):
        step = p.demand[k]
        rule = 0 if p.demand.rule_shifts is None else int(p.demand.rule_shifts[k])
        op = (shift.evaluate(pt, step, {name: cand, "gear": np.full(cand.size, float(step.gear))},
                             rule == shift.FORCED) if rule else pt.evaluate(step, {name: cand}))
        bus = np.asarray(op.bus_power_W) + (0.0 if k and on[k - 1] else start[k]) * np.asarray(op.engine_on)
        _, flags = b.step_row(float(res.soc[k]), bus, float(step.dt_s))
        ok = (np.asarray(op.infeasible) == 0) & (flags == 0)
        target = pol.p_wp if req[k] == "on" else 0.0
        idx = np.flatnonzero(ok)
        j = idx[np.lexsort((cand[idx], np.abs(cand[idx] - target)))[0]]
        assert controls[name][k] == cand[j], (k, modes[k], req[k])
        checked += 1
    assert checked > 20


def test_prepared_point_is_the_point():
    """The power split's operating point with its candidate tables prepared once per power
    (what the rule step evaluates its fixed candidates with) is the point itself, to the bit."""
    from models.physics import evaluate

    pt = models.load_vehicle("prius").powertrain
    rec = pt.record
    n = evaluate.table_width(rec)
    rng = np.random.default_rng(3)
    for _ in range(200):
        w, t, a = rng.uniform(0, 120), rng.uniform(-800, 1500), rng.choice([0.0, rng.uniform(0, 45e3)])
        dw = rng.uniform(-10, 10)
        mode, s = (4, rng.uniform(0, 5)) if rng.random() < 0.5 else (0, 0.0)
        tabs = np.zeros(n), np.zeros(n, np.int64), np.zeros(n, np.bool_)
        evaluate.prepare_point(rec, a, *tabs)
        out = np.empty(len(models.physics.point.POINT_FIELDS))
        evaluate.prepared_point(rec, mode, w, t, dw, a, s, -1, *tabs, out)
        ctrl = {"engine_power_W": a} if mode == 0 else {"engine_power_W": a, "speed_equivalence": s}
        ref = np.array(pt.point(w, t, -1, ctrl, dw), dtype=float)
        assert np.array_equal(out, ref, equal_nan=True)


@pytest.mark.parametrize("name", ["thermostat", "rules"])
def test_more_traction_than_any_candidate_gives_takes_the_most_engine_power(name):
    """A driver catching up in the forward model asks more wheel torque than any candidate can
    give (Insight, 2nd gear, 9.5 m/s, 1104 N m at the wheels: about 206 N m at the shaft
    against 80 N m full load plus 28 N m of motor). The policy then runs the engine at the
    grid's most power (the forward model cuts it to full load and limits the wheel torque),
    not the engine off it asked for (the car fell 27 km/h behind on the UDDS that way)."""
    from models.topologies.base import StepDemand

    p = problem("insight", "UDDS")
    pt = p.vehicle.powertrain
    one = lambda x: np.asarray(float(x))  # noqa: E731
    v = 9.5
    d = StepDemand(time_s=one(180.0), dt_s=one(1.0), speed_mps=one(v), acceleration_mps2=one(2.0),
                   wheel_speed_rad_s=one(v / 0.275), wheel_torque_Nm=one(1104.0), gear=np.asarray(2),
                   wheel_acceleration_rad_s2=one(2.0 / 0.275))
    grid = pt.control_grid(21)["engine_power_W"]
    op = pt.evaluate(d, {"engine_power_W": grid})
    assert np.all(op.infeasible != 0)  # nothing delivers the step
    policy = ems.strategy(name).controller(p)
    u = policy(180.0, {"soc": 0.46, "engine_on": False, "speed_mps": v, "time_s": 180.0}, d)
    assert u["engine_power_W"] == pytest.approx(float(np.max(grid)))


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_cycle_checked_after_a_run_with_an_infeasible_step(strategy, monkeypatch):
    """A rule strategy checks the cycle only after a run with an infeasible step: the series
    HEV cannot follow the WLTC 3b at t = 1540 s (as DP and ECMS report before they start);
    a run whose every step is feasible has shown the cycle can be followed, unchecked."""
    p = ems.Problem(vehicle="series_hev", cycle="WLTC3b", soc_init=0.6)
    res = STRATEGIES[strategy]().solve(p)
    assert res.status == "cycle_infeasible" and "at t = 1540 s" in res.message and not res.success
    calls = []
    monkeypatch.setattr(ems.Problem, "check", lambda self: calls.append(self))
    ok = STRATEGIES[strategy]().solve(problem("prius", "ECE"))
    assert ok.success and calls == []
