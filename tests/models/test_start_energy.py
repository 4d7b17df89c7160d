"""The engine's start energy (issue 13 item 8): one figure, booked by every path.

A start from rest cranks the engine to idle speed over ``crank_time_s`` against its
closed-throttle drag, ``E = |T_ct(w_idle)| w_idle t / 2 + J w_idle^2 / 2``. The backward
model books it in the interval the engine starts; DP, ECMS and the rules see it in their
decisions, so what they predict is what the result's books say; the forward model draws the
same energy over its cranking time.
"""
from dataclasses import replace

import numpy as np
import pytest

import cycles
import ems
import models
from models.forward import ForwardModel, ForwardSettings
from models.settings import SettingsError

RPM = np.pi / 30


def test_start_energy_by_hand():
    """FC_PRIUS_JPN: 40 N m of closed-throttle drag at 1200 rpm idle (its limits table),
    0.18 kg m^2, 0.3 s ramp: 40 x 125.66 x 0.3 / 2 = 754.0 J of drag work and
    0.18 x 125.66^2 / 2 = 1421.2 J of rotational energy."""
    e = models.load_vehicle("prius").engine
    assert e.idle_speed_rad_s == pytest.approx(1200 * RPM) and e.inertia_kgm2 == 0.18
    assert float(e.closed_throttle_torque(e.idle_speed_rad_s)) == pytest.approx(-40.0)
    w = 1200 * RPM
    assert e.start_energy_J() == pytest.approx(40 * w * 0.3 / 2 + 0.18 * w * w / 2, rel=1e-12)
    assert e.start_energy_J() == pytest.approx(2175.2, abs=0.1)
    assert e.start_energy_J(0.0) == pytest.approx(0.18 * w * w / 2)  # no ramp: the rotational energy alone


def test_crank_time_is_engine_data_with_a_checked_value():
    veh = models.load_vehicle("series_hev", overrides={"engine.crank_time_s": 0.6})
    assert veh.engine.crank_time_s == 0.6
    with pytest.raises(models.VehicleDataError, match="crank_time_s = -0.1"):
        models.load_vehicle("series_hev", overrides={"engine.crank_time_s": -0.1})


def test_which_starts_crank():
    """Series and parallel (engine clutch): every start cranks. The conventional car: none
    (it runs all the time). The Insight (no engine clutch: its engine turns with the wheels)
    only from standstill, 7.97 N m of drag at 900 rpm over 0.3 s and 0.08 kg m^2:
    7.97 x 94.25 x 0.3 / 2 + 0.08 x 94.25^2 / 2 = 112.7 + 355.3 = 468.0 J. The Prius: not
    where MG1 already holds the unfuelled engine at idle speed or faster (30 m/s), but at
    10 m/s."""
    cyc = cycles.Cycle(name="two speeds", time_s=np.arange(5.0), speed_mps=np.array([10, 10, 10, 30, 30.0]))
    for name in ("series_hev", "parallel_hev"):
        veh = models.load_vehicle(name)
        p = veh.powertrain.start_power_W(veh.powertrain.demand(cyc).steps)
        assert np.allclose(p, veh.engine.start_energy_J() / 1.0)
    for name in ("insight", "reference_car"):
        veh = models.load_vehicle(name)
        assert not np.any(veh.powertrain.start_power_W(veh.powertrain.demand(cyc).steps))
    insight = models.load_vehicle("insight")
    assert insight.engine.start_energy_J() == pytest.approx(468.0, abs=0.1)
    launch = cycles.Cycle(name="launch", time_s=np.arange(4.0), speed_mps=np.array([0, 0, 3, 6.0]))
    p = insight.powertrain.start_power_W(insight.powertrain.demand(launch).steps)
    assert np.allclose(p, [468.0 / 1.0, 468.0, 0.0], atol=0.1)
    veh = models.load_vehicle("prius")
    steps = veh.powertrain.demand(cyc).steps
    p = veh.powertrain.start_power_W(steps)
    off = veh.powertrain.evaluate(steps, {"engine_power_W": np.zeros(4)})
    spun = np.asarray(off.engine_speed_rad_s) >= veh.engine.idle_speed_rad_s
    assert not spun[0] and spun[-1]
    assert np.allclose(p, np.where(spun, 0.0, veh.engine.start_energy_J()))


def test_which_engines_are_at_rest_before_a_start():
    """Where turning an off engine on is a start from rest (start energy and start fuel):
    series and parallel HEV (the engine clutch opens, the off engine stops) everywhere; the
    Insight (no engine clutch: the engine turns with the wheels) only where the wheels at the
    interval's start (the cycle's sample there) turn the engine slower than its cranking
    speed, 200 rpm, in 1st gear: below 0.519 m/s (200 rpm / (3.461 x 3.208) at the 0.275 m
    wheel, the Insight's file); the Prius where MG1 holds the unfuelled engine below idle
    speed."""
    v = np.array([0, 0.3, 4, 10, 30, 30, 10, 0.6, 0.3, 0.0])
    cyc = cycles.Cycle(name="stop and go", time_s=np.arange(v.size, dtype=float), speed_mps=v)
    for name in ("series_hev", "parallel_hev"):
        pt = models.load_vehicle(name).powertrain
        assert np.all(pt.starts_from_rest(pt.demand(cyc).steps))
    pt = models.load_vehicle("insight").powertrain
    v_crank = 200 * np.pi / 30 / (3.461 * 3.208) * 0.275
    assert v_crank == pytest.approx(0.5187, abs=1e-4)
    assert pt.turning_wheel_speed_rad_s * 0.275 == pytest.approx(v_crank, rel=1e-12)
    assert list(pt.starts_from_rest(pt.demand(cyc).steps)) == list(v[:-1] < v_crank)
    veh = models.load_vehicle("prius")
    steps = veh.powertrain.demand(cyc).steps
    off = veh.powertrain.evaluate(steps, {"engine_power_W": np.zeros(v.size - 1)})
    below_idle = np.asarray(off.engine_speed_rad_s) < veh.engine.idle_speed_rad_s
    assert below_idle.any() and not below_idle.all()
    assert list(veh.powertrain.starts_from_rest(steps)) == list(below_idle)
    one = veh.powertrain.demand(cyc)[4]  # one step (a causal policy's): the same answer
    assert bool(np.ravel(veh.powertrain.starts_from_rest(one))[0]) == bool(below_idle[4])


@pytest.mark.parametrize("strategy", ["dp", "ecms", "thermostat"])
def test_start_fuel_is_booked_for_starts_from_rest_only(strategy):
    """The Insight on the NEDC: its engine is switched on again while the car moves (after a
    fuel cut with the engine dragged by the wheels) and from standstill. Only the latter are
    starts: the result's starts are the switch-ons where the cycle's speed sample at the
    interval's start is 0, each with the engine's 0.2 g of start fuel in the fuel."""
    p = ems.Problem(vehicle="insight", cycle="NEDC", soc_init=0.6)
    settings = {"soc_points": 101, "control_points": 21} if strategy == "dp" else {}
    r = ems.strategy(strategy, **settings).solve(p)
    on = np.asarray(r.trajectory.operation.engine_on, bool)
    switch_on = on & ~np.concatenate([[False], on[:-1]])
    standing = np.asarray(p.cycle.speed_mps[:-1]) == 0
    assert np.count_nonzero(switch_on & ~standing) > 0  # refuelled while moving: no start
    assert r.engine_starts == np.count_nonzero(switch_on & standing) > 0
    assert r.start_fuel_g == pytest.approx(0.2 * r.engine_starts, rel=1e-12)
    assert r.fuel_g == pytest.approx(r.trajectory.fuel_g + 0.2 * r.engine_starts, rel=1e-12)


def test_forward_refuels_a_turning_engine_without_a_start():
    """At a steady 15 m/s the engine is switched on at 6 s. The Insight's turns with the
    wheels (fuel cut): refuelled, no start, no start fuel. The parallel HEV's has stopped
    behind its open clutch: one start, cranked, with its 0.3 g of start fuel."""
    cyc = cycles.Cycle(name="steady", time_s=np.array([0.0, 12.0]), speed_mps=np.array([15.0, 15.0]))
    policy = lambda t, state, demand: {"engine_power_W": 8e3 if t >= 6.0 - 1e-9 else 0.0}  # noqa: E731
    for name, starts in (("insight", 0), ("parallel_hev", 1)):
        veh = models.load_vehicle(name)
        run = ForwardModel(veh, cyc, ForwardSettings(decision_interval_s=0.1)).simulate(policy, 0.6)
        assert "on" in set(run.data["engine_state"]) and run.infeasible_steps == 0
        assert run.engine_starts == starts
        assert run.books["start_fuel_J"] == pytest.approx(starts * veh.engine.start_fuel_g * veh.engine.lhv_J_per_g)


def test_forward_cranks_the_insight_from_standstill():
    """Standing, the Insight's engine is at rest: switched on at 1 s, its IMA motor cranks it
    (0.3 s) with the 468 J of its start energy from the battery, booked as start loss (the
    engine is not decoupled), and the start fuel is charged; the books close."""
    veh = models.load_vehicle("insight")
    cyc = cycles.Cycle(name="standing", time_s=np.array([0.0, 4.0, 10.0]), speed_mps=np.array([0.0, 0.0, 8.0]))
    policy = lambda t, state, demand: {"engine_power_W": 3e3 if t >= 1.0 - 1e-9 else 0.0}  # noqa: E731
    run = ForwardModel(veh, cyc, ForwardSettings(decision_interval_s=0.1)).simulate(policy, 0.6)
    assert "cranking" in set(run.data["engine_state"]) and run.engine_starts == 1
    assert run.books["engine_start_loss_J"] == pytest.approx(veh.engine.start_energy_J(), rel=1e-9)
    assert run.books["start_fuel_J"] == pytest.approx(0.2 * veh.engine.lhv_J_per_g)
    assert abs(run.books["relative_residual"]) < 1e-12


def test_the_backward_books_each_start_from_the_battery():
    """A plan with two starts on the series HEV: the run's bus power is the powertrain's
    plus E / dt in exactly the two intervals where the engine goes from off to on, the SOC
    lower by that energy's charge, and the books close with it as an engine start loss."""
    veh = models.load_vehicle("series_hev")
    cyc = cycles.load("ECE")
    dem = veh.powertrain.demand(cyc)
    genset = np.zeros(dem.n_steps)
    genset[20:40] = 15e3
    genset[60:70] = 15e3
    tr = models.evaluate_trajectory(veh, dem, {"genset_power_W": genset}, 0.6)
    op = tr.operation
    e = veh.engine.start_energy_J()
    starts = np.flatnonzero(op.engine_start_loss_W)
    assert list(starts) == [20, 60]
    assert np.allclose(op.engine_start_loss_W[starts] * tr.dt_s[starts], e)
    plain = veh.powertrain.evaluate(dem.steps, {"genset_power_W": genset})
    assert np.allclose(op.bus_power_W - plain.bus_power_W, op.engine_start_loss_W)
    books = tr.energy()
    assert books["engine_start_loss_J"] == pytest.approx(2 * e)
    assert abs(books["relative_residual"]) < 1e-12
    # against the same intervals stepped without the start energy: lower by that energy's
    # charge, to first order dSOC = eta E / (V_oc - 2 R I) / (3600 Q) at the interval's current
    # I (eta = eta_c where the battery charges; the linearised Rint power balance)
    b = veh.battery
    soc_plain, drop_expected = 0.6, 0.0
    for k in range(dem.n_steps):
        st = b.step(soc_plain, float(plain.bus_power_W[k]), float(tr.dt_s[k]))
        if k in starts:
            i = float(st.current_A)
            eta = b.coulombic_efficiency if i < 0 else 1.0
            v, r = float(b.ocv(soc_plain)), float(b.resistance(soc_plain, i > 0))
            drop_expected += eta * e / (v - 2 * r * i) / (3600 * b.capacity_Ah)
        soc_plain = float(st.soc_next)
    bus = plain.bus_power_W[starts]
    assert bus[0] + e < 0 < bus[1]  # one start while the genset charges, one while the battery drives
    # (first order: the 2.2 kW on top of 0.5 kW in the second interval adds R dI^2, about 2 % of E)
    assert soc_plain - tr.soc[-1] == pytest.approx(drop_expected, rel=0.03)


def test_dp_sees_what_a_start_costs():
    """A start that costs more energy (a 3 s crank instead of 0.3 s: 4.4 kJ instead of
    2.2 kJ) makes DP start the engine less often, and what DP predicted (its final SOC in
    the window) holds in the result's books; with the start energy left out of DP
    (``engine_state=False`` and no start fuel) the books still charge it and the final SOC
    falls below what DP aimed at."""
    dp = ems.DynamicProgramming(soc_points=201, control_points=41)
    runs = {}
    for t in (0.3, 3.0):
        veh = models.load_vehicle("series_hev", overrides={"engine.crank_time_s": t})
        res = dp.solve(ems.Problem(vehicle=veh, cycle="ECE", soc_init=0.6))
        assert res.success and res.status == "ok", res.message
        runs[t] = res
    assert runs[3.0].engine_starts <= runs[0.3].engine_starts
    assert runs[3.0].energy()["engine_start_loss_J"] == pytest.approx(
        runs[3.0].engine_starts * runs[3.0].problem.vehicle.engine.start_energy_J())
    veh = models.load_vehicle("series_hev", overrides={"engine.crank_time_s": 3.0, "engine.start_fuel_g": 0.0})
    blind = ems.DynamicProgramming(soc_points=201, control_points=41, engine_state=False).solve(
        ems.Problem(vehicle=veh, cycle="ECE", soc_init=0.6))
    assert blind.engine_starts >= 1 and blind.soc_final < runs[3.0].soc_final


@pytest.mark.parametrize("name", ["series_hev", "parallel_hev", "prius"])
def test_causal_runs_book_what_they_decided(name):
    """ECMS and the rules carry the SOC themselves while they decide; with the start
    energy in their decisions their own SOC is the result's to 1e-9 at the end."""
    p = ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)
    for strategy in (ems.ECMS(equivalence_factor=2.6, control_points=41), ems.Thermostat(control_points=41),
                     ems.RuleBased(control_points=41)):
        res = strategy.solve(p)
        assert res.success, (strategy.name, res.message)
        assert res.engine_starts >= 1
        controls = ems.run_policy(p, res.controller())
        again = models.evaluate_trajectory(p.vehicle, p.demand, controls, p.soc_init)
        assert again.soc[-1] == pytest.approx(res.soc_final, abs=1e-9), strategy.name


def test_forward_cranking_draws_the_same_energy():
    """The forward model's cranking power over its cranking time is the engine's start
    energy (the engine data's crank time unless the setting overrides it)."""
    veh = models.load_vehicle("parallel_hev")
    cyc = cycles.load("ECE")
    for setting, t in ((None, veh.engine.crank_time_s), (0.5, 0.5)):
        fm = ForwardModel(veh, cyc, ForwardSettings(engine_start_time_s=setting))
        assert fm.start_time_s == t
        assert fm.crank_power_W * t == pytest.approx(veh.engine.start_energy_J(t), rel=1e-12)
    with pytest.raises(SettingsError, match="engine_start_time_s"):
        replace(ForwardSettings(), engine_start_time_s=-1.0)
