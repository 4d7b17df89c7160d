"""The manual parallel hybrid (Honda Insight): the shift rule, the engine-load control, gear
as a decision, and the cycle check over every gear (issue 13, item 1)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import cycles
import ems
import models
from models.topologies.conventional import no_short_upshifts, wltp_min_drive_speed

RPM = np.pi / 30.0
MAPS = Path(models.__file__).resolve().parent / "data" / "maps"


def insight():
    return models.load_vehicle("insight")


def full_load_table():
    rows = list(csv.reader((MAPS / "FC_INSIGHT_limits.csv").read_text().splitlines()))[1:]
    return np.array([float(r[0]) for r in rows]), np.array([float(r[1]) for r in rows])


def step_at(veh, cycle, t):
    d = veh.powertrain.demand(cycles.load(cycle))
    return d[int(np.flatnonzero(d.steps.time_s == t)[0])]


def one(op, name):
    return float(np.ravel(getattr(op, name))[0])


def test_shift_speed_is_the_wltp_min_drive_speed():
    """GTR 15 Annex 2: n_min_drive = n_idle + 0.125 (s - n_idle); the data's full-load power
    w T_max(w) is largest at the table's last point (6000 rpm: 49.9 kW against 46.2 kW at
    5000 rpm), idle 900 rpm: 1537.5 rpm."""
    w, t = full_load_table()
    s = w[np.argmax(w * t)]
    assert s == pytest.approx(6000 * RPM, rel=1e-5)
    veh = insight()
    assert wltp_min_drive_speed(veh.engine) == pytest.approx((900 + 0.125 * (6000 - 900)) * RPM, rel=1e-4)
    assert veh.powertrain.shift_speed_rad_s == pytest.approx(1537.5 * RPM, rel=1e-4)
    mins = veh.powertrain.min_drive_speeds
    assert mins[0] == 0.0 and np.all(mins[1:] == pytest.approx(900 * RPM))


def test_boost_torque_is_what_the_battery_can_feed():
    """At 1500 rpm the motor's map gives 47.8 N m; the battery at its lowest SOC feeds less:
    the boost torque draws exactly the battery's power less the 200 W auxiliaries."""
    veh = insight()
    pt, w = veh.powertrain, 1500 * RPM
    t_b = float(pt.boost_torque(w))
    t_map = float(veh.motor.max_torque(w))
    p_batt = float(veh.battery.max_discharge_power(veh.battery.soc_min))
    assert t_b < t_map
    assert float(veh.motor.electric_power(w, t_b)) + 200.0 == pytest.approx(p_batt, rel=1e-6)
    # where the battery is not the limit (top speed, small map torque) it is the map torque
    w_hi = 6000 * RPM
    if float(veh.motor.electric_power(w_hi, float(veh.motor.max_torque(w_hi)))) + 200.0 < p_batt:
        assert float(pt.boost_torque(w_hi)) == pytest.approx(float(veh.motor.max_torque(w_hi)), rel=1e-12)


def test_shift_rule_takes_a_gear_that_can_follow_the_step():
    """UDDS t = 195 s (21.3 kW at 56 km/h): the rule used to take a gear in which the engine at
    full load and the motor at what the battery feeds fall short. Its gear now delivers the
    step: the engine at full load in it is a feasible point (the motor takes the rest)."""
    veh = insight()
    s = step_at(veh, "UDDS", 195.0)
    g = int(s.gear)
    op = veh.powertrain.evaluate(s, {"engine_load": 1.0, "gear": float(g)}, soc=0.6)
    assert one(op, "infeasible") == 0, models.reasons(one(op, "infeasible"))
    # the shaft torque asked is at most full load plus boost in that gear (by hand)
    w_s = float(s.wheel_speed_rad_s) * 3.208 * veh.powertrain.gear_ratios[g - 1]
    t_s = float(s.wheel_torque_Nm) / (3.208 * 0.98) / (veh.powertrain.gear_ratios[g - 1] * 0.97)
    avail = float(veh.engine.max_torque(w_s)) + float(veh.powertrain.boost_torque(w_s))
    assert t_s <= avail


def test_engine_load_is_a_fraction_of_full_load_at_the_engine_speed():
    veh = insight()
    pt = veh.powertrain
    s = step_at(veh, "UDDS", 195.0)
    for g in (2.0, 3.0):
        w_s = float(s.wheel_speed_rad_s) * 3.208 * pt.gear_ratios[int(g) - 1]
        t_max = float(veh.engine.max_torque(w_s))
        full = pt.evaluate(s, {"engine_load": 1.0, "gear": g})
        half = pt.evaluate(s, {"engine_load": 0.5, "gear": g})
        assert one(full, "engine_torque_Nm") == pytest.approx(t_max, rel=1e-12)
        assert one(half, "engine_torque_Nm") == pytest.approx(0.5 * t_max, rel=1e-12)
        # the same point as its absolute power
        same = pt.evaluate(s, {"engine_power_W": 0.5 * t_max * w_s, "gear": g})
        assert one(same, "fuel_rate_g_s") == pytest.approx(one(half, "fuel_rate_g_s"), rel=1e-12)
        assert one(same, "bus_power_W") == pytest.approx(one(half, "bus_power_W"), rel=1e-9)
        # what the forward model's engine is told
        cmd = pt.power_controls({"engine_load": 0.5, "gear": g}, float(s.wheel_speed_rad_s), float(s.wheel_torque_Nm),
                                int(s.gear))
        assert set(cmd) == {"engine_power_W", "gear"}
        assert cmd["engine_power_W"] == pytest.approx(0.5 * t_max * w_s, rel=1e-12)
    over = pt.evaluate(s, {"engine_load": 1.2, "gear": 3.0})
    assert "control_range" in models.reasons(one(over, "infeasible"))
    with pytest.raises(KeyError, match="not both"):
        pt.evaluate(s, {"engine_load": 0.5, "engine_power_W": 1e3})


def test_decision_grid_has_full_load_in_every_gear():
    pt = insight().powertrain
    grid = pt.decision_grid(11)
    assert set(grid) == {"engine_load", "gear"}
    assert grid["gear"].size == 11 * 5
    for g in range(1, 6):
        loads = grid["engine_load"][grid["gear"] == g]
        assert loads[0] == 0.0 and loads[-1] == 1.0
    # where the cycle prescribes the gears (the NEDC), the load alone, in them
    assert set(pt.decision_grid(11, choose_gear=False)) == {"engine_load"}
    nedc = ems.Problem(vehicle="insight", cycle="ECE", soc_init=0.6).table(11)
    assert set(nedc.controls) == {"engine_load", "friction_brake_share"}
    # the CVT parallel HEV decides on its engine power (its ratio on equivalent fuel where asked)
    cvt = models.load_vehicle("parallel_hev").powertrain
    assert set(cvt.decision_grid(11)) == {"engine_power_W"}
    assert set(cvt.decision_grid(11, equivalences=(2.5,))) == {"engine_power_W", "speed_equivalence"}


def test_a_chosen_gear_keeps_the_engine_above_its_min_drive_speed():
    """5th gear at 30 km/h turns the engine at 659 rpm, below its 900 rpm idle speed (the
    clutch would slip): infeasible as a decision; as the step's gear it is not flagged."""
    veh = insight()
    pt = veh.powertrain
    cyc = cycles.Cycle(name="steady30", time_s=np.arange(4.0), speed_mps=np.full(4, 30 / 3.6), gear=None)
    s = pt.demand(cyc)[1]
    w_s = float(s.wheel_speed_rad_s) * 3.208 * 0.710
    assert w_s < 900 * RPM
    chosen = pt.evaluate(s, {"engine_load": 0.5, "gear": 5.0})
    assert "engine_speed" in models.reasons(one(chosen, "infeasible"))
    from dataclasses import replace
    given = pt.evaluate(replace(s, gear=np.asarray(5)), {"engine_load": 0.5})
    assert one(given, "infeasible") == 0


def test_us06_is_beyond_the_insight_in_every_gear():
    """US06 t = 141 s asks 36.7 kW at the wheels. Over every gear, the engine at full load and
    the motor at its map torque with the battery at its most powerful SOC (by hand below)
    give at most about 33.3 kW, of which the geared engine, motor and final drive take their
    ``J dw/dt`` share (the check scales the vehicle's torque and acceleration together): the
    check says so, naming every gear."""
    veh = insight()
    pt = veh.powertrain
    s = step_at(veh, "US06", 141.0)
    b = veh.battery
    p_batt = max(float(b.max_discharge_power(x)) for x in np.linspace(b.soc_min, b.soc_max, 11))
    best = 0.0
    w, t, dw = float(s.wheel_speed_rad_s), float(s.wheel_torque_Nm), float(s.wheel_acceleration_rad_s2)
    for g, r in enumerate(pt.gear_ratios, start=1):
        w_s = float(s.wheel_speed_rad_s) * 3.208 * r
        j = pt.point(w, t, g, {"engine_power_W": 1e3}).geared_inertia_kgm2
        if w_s > veh.engine.max_speed_rad_s:
            continue
        t_m = float(veh.motor.max_torque(w_s))
        lo, hi = 0.0, t_m
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if float(veh.motor.electric_power(w_s, mid)) + 200.0 <= p_batt else (lo, mid)
        t_s = float(veh.engine.max_torque(w_s)) + lo
        best = max(best, t_s * r * 0.97 * 3.208 * 0.98 * w * t / (t + j * dw))
    p = ems.Problem(vehicle="insight", cycle="US06", soc_init=0.6)
    with pytest.raises(models.CycleInfeasibleError, match=r"t = 141 s.*36\.7 kW.*in any gear") as err:
        p.check()
    assert err.value.power_available_W == pytest.approx(best, rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("cycle", ["UDDS", "FTP75", "WLTC3b"])
def test_insight_follows_the_cycles_it_was_certified_on(cycle):
    """Reported 'cannot follow' before (shift rule counting the motor's map torque, an
    absolute power grid without the full-load point). DP decides on gear and engine load, so
    it is at least as good as DP in the shift rule's gears (a coarser set of choices), within
    0.5 % (grids)."""
    p = ems.Problem(vehicle="insight", cycle=cycle, soc_init=0.6)
    dp = ems.DynamicProgramming().solve(p)
    ecms, thermo = ems.strategy("ecms").solve(p), ems.strategy("thermostat").solve(p)
    assert dp.status == ecms.status == "ok", (dp.message, ecms.message)
    assert thermo.status in ("ok", "soc_target_missed"), thermo.message
    assert dp.fuel_g <= ecms.fuel_g * 1.002
    rule = ems.DynamicProgramming(decide_gear=False).solve(p)
    assert rule.status == "ok", rule.message
    assert dp.fuel_g <= rule.fuel_g * 1.005


@pytest.mark.parametrize(("seq", "want"), [
    ([2, 3, 2], [2, 2, 2]),                                  # GTR 15 Annex 2 par. 4(f), example (A)
    ([2, 3, 3, 3, 3, 3, 2], [2, 2, 2, 2, 2, 2, 2]),          # (E): 5 s in the higher gear
    ([2, 3, 3, 3, 3, 3, 3, 2], [2, 3, 3, 3, 3, 3, 3, 2]),    # 6 s: kept
    ([2, 3, 4], [2, 3, 4]),                                  # an upshift sequence: kept
    ([3, 2, 3], [3, 2, 3]),                                  # a short downshift: kept (not 4(f))
    ([0, 1, 0], [0, 1, 0]),                                  # standstill on both sides: kept
    ([3, 4, 4, 3, 4, 3], [3, 3, 3, 3, 3, 3]),                # checked twice
])
def test_short_upshifts_between_the_same_lower_gear_are_removed(seq, want):
    assert no_short_upshifts(np.array(seq), np.ones(len(seq))).tolist() == want


@pytest.mark.slow
@pytest.mark.parametrize("cycle", ["UDDS", "HWFET", "WLTC3b"])
def test_reference_car_follows_the_rule_gears_in_the_forward_model(cycle):
    """With the WLTP's 1450 rpm upshift and no 3-4-3 hunting (4(f)), the forward model's driver
    stays inside the regulatory band (+-2 km/h, +-1 s; it left it for 1.1-4.2 s before 4(f))."""
    p = ems.Problem(vehicle="reference_car", cycle=cycle, soc_init=0.6)
    fwd = ems.validate(ems.strategy("thermostat"), p)
    assert fwd.time_outside_band_s == 0.0, fwd.reasons
    assert fwd.passed, fwd.reasons


def test_dragged_engine_is_fuelled_below_its_cutoff_speed():
    """No engine clutch: an unfuelled Insight engine is dragged by the wheels at closed throttle.
    At and above its fuel cut-off speed (1000 rpm) it burns nothing; between idle (900 rpm)
    and 1000 rpm the injection stays on, so it burns its closed-throttle point's fuel (issue 13,
    item 7: the cut-off speed was ignored and the engine dragged for free down to idle)."""
    veh = insight()
    pt, e = veh.powertrain, veh.engine
    d = pt.demand(cycles.load("UDDS"))
    seen = {"band": 0, "above": 0}
    for k in np.flatnonzero(d.steps.wheel_torque_Nm < 0)[::7]:
        s = d[int(k)]
        for g in range(1, 6):
            w = float(s.wheel_speed_rad_s) * 3.208 * pt.gear_ratios[g - 1]
            if not 900 * RPM < w < 1300 * RPM:
                continue
            op = pt.evaluate(s, {"engine_load": 0.0, "gear": float(g)})
            assert one(op, "engine_speed_rad_s") == pytest.approx(w, rel=1e-12)
            fuel = one(op, "fuel_rate_g_s")
            if w < 1000 * RPM:
                want = float(e.fuel_rate(w, e.closed_throttle_torque(w)))
                assert 0 < want < float(e.fuel_rate(w, 0.0))  # some fuel, less than at zero brake torque
                assert fuel == pytest.approx(want, rel=1e-12)
                seen["band"] += 1
            else:
                assert fuel == 0.0
                seen["above"] += 1
    assert seen["band"] >= 3 and seen["above"] >= 3, seen
