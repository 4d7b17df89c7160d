"""Backward models of the four topologies, checked against hand calculations.

Every expected number below is computed here from the vehicle-file values (masses, ratios,
efficiencies written out), the raw CSV maps, or an independent loop (brute force over a
speed grid, bisection); the model's own intermediate results are not reused as references.
"""
from __future__ import annotations

import csv
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import cycles
import models

RPM = np.pi / 30.0
MAPS = Path(models.__file__).resolve().parent / "data" / "maps"
FUEL_DENSITY_G_PER_L = 749.0


@cache
def vehicle(name):
    return models.load_vehicle(name)


@cache
def demand(name, cycle="NEDC"):
    return vehicle(name).powertrain.demand(cycles.load(cycle))


def at(name, t, cycle="NEDC"):
    """Interval index starting at time t of a shipped cycle."""
    return int(np.flatnonzero(demand(name, cycle).steps.time_s == t)[0])


def stage_in(t_out, ratio, eta):
    """Input torque of a gear stage (power to the wheels: / (r eta); back: * eta / r)."""
    return t_out / (ratio * eta) if t_out >= 0 else t_out * eta / ratio


def synthetic(name, speeds_mps, dt=1.0):
    v = np.asarray(speeds_mps, dtype=float)
    return cycles.Cycle(name=name, time_s=np.arange(v.size) * dt, speed_mps=v, gear=None)


def raw_wide(name):
    rows = list(csv.reader((MAPS / name).read_text().splitlines()))
    cols = np.array([float(c) for c in rows[0][1:]])
    x = np.array([float(r[0]) for r in rows[1:]])
    z = np.array([[float(c) for c in r[1:]] for r in rows[1:]])
    return x, cols, z


def bilinear(x, y, z, xq, yq):
    """Plain bilinear interpolation inside a grid (independent of models.maps)."""
    i = int(np.clip(np.searchsorted(x, xq) - 1, 0, x.size - 2))
    j = int(np.clip(np.searchsorted(y, yq) - 1, 0, y.size - 2))
    tx = (xq - x[i]) / (x[i + 1] - x[i])
    ty = (yq - y[j]) / (y[j + 1] - y[j])
    return ((1 - tx) * (1 - ty) * z[i, j] + (1 - tx) * ty * z[i, j + 1]
            + tx * (1 - ty) * z[i + 1, j] + tx * ty * z[i + 1, j + 1])


def one(op, f):
    return float(np.asarray(getattr(op, f)))


# =====================================================================================
# Conventional: reference_car (110 kW SI engine, 5-speed manual, R83 gears on the NEDC)
# =====================================================================================

@cache
def ref_nedc():
    return models.evaluate_trajectory(vehicle("reference_car"), demand("reference_car"))


def test_reference_car_nedc_fuel_consumption_is_plausible():
    c = cycles.load("NEDC")
    tr = ref_nedc()
    assert tr.feasible
    l_per_100km = tr.fuel_g / FUEL_DENSITY_G_PER_L / c.distance_km * 100.0
    assert 7.0 <= l_per_100km <= 8.0
    # fuel mass is the integral of the fuel rate
    assert tr.fuel_g == pytest.approx(float(np.sum(tr.operation.fuel_rate_g_s * tr.dt_s)), rel=1e-12)


@pytest.mark.parametrize("t,gear", [(20, 1), (70, 2), (150, 3), (1000, 5), (1100, 5)])
def test_reference_car_follows_r83_gears(t, gear):
    op = ref_nedc().operation
    k = at("reference_car", t)
    assert int(op.gear[k]) == gear
    w_wheel = demand("reference_car").steps.wheel_speed_rad_s[k]
    ratio = (3.38, 1.76, 1.12, 0.89, 0.70)[gear - 1]
    assert op.engine_speed_rad_s[k] == pytest.approx(w_wheel * 4.05 * ratio, rel=1e-12)


def test_reference_car_gear_is_the_schedule_wherever_engaged():
    c = cycles.load("NEDC")
    op = ref_nedc().operation
    st = demand("reference_car").steps
    sched = np.asarray(c.gear[:-1])
    engaged = (sched > 0) & (st.speed_mps > 0)
    np.testing.assert_array_equal(np.asarray(op.gear)[engaged], sched[engaged])


def test_reference_car_idles_at_standstill():
    veh = vehicle("reference_car")
    op = ref_nedc().operation
    k = at("reference_car", 0)
    w_idle = 800 * RPM
    t_aux = 500.0 / w_idle
    assert op.engine_speed_rad_s[k] == pytest.approx(w_idle, rel=1e-12)
    assert op.engine_torque_Nm[k] == pytest.approx(t_aux, rel=1e-12)
    assert op.fuel_rate_g_s[k] == pytest.approx(float(veh.engine.fuel_rate(w_idle, t_aux)), rel=1e-12)
    assert 0.1 < op.fuel_rate_g_s[k] < 0.4  # ~0.2 g/s: a plausible idle of a 2 L engine
    assert op.gear[k] == 0 and op.friction_brake_power_W[k] == 0.0


def test_reference_car_cruise_torque_by_hand():
    veh = vehicle("reference_car")
    v = 25.0
    tr = models.evaluate_trajectory(veh, synthetic("cruise", np.full(11, v)))
    op = tr.operation
    # road force: aero + rolling (flat road, no acceleration)
    f = 0.5 * 1.2 * 0.29 * 2.15 * v ** 2 + 1520.0 * 9.81 * 0.010
    r_w = 0.31
    # shift rule: highest gear with the engine at >= 1800 rpm is 5th (2183 rpm)
    w_e = v / r_w * 4.05 * 0.70
    assert w_e / RPM > 1800 and v / r_w * 4.05 * 0.89 / RPM > 1800
    t_e = f * r_w / (4.05 * 0.98 * 0.70 * 0.97) + 500.0 / w_e
    np.testing.assert_array_equal(op.gear, 5)
    np.testing.assert_allclose(op.engine_speed_rad_s, w_e, rtol=1e-12)
    np.testing.assert_allclose(op.engine_torque_Nm, t_e, rtol=1e-12)
    np.testing.assert_allclose(op.fuel_rate_g_s, float(veh.engine.fuel_rate(w_e, t_e)), rtol=1e-12)
    # power books: engine brake power = wheel power + gear losses + aux
    assert op.engine_torque_Nm[0] * w_e == pytest.approx(f * v + op.transmission_loss_W[0] + 500.0, rel=1e-12)


def test_reference_car_fuel_cut_off_in_deceleration():
    veh = vehicle("reference_car")
    e = veh.engine
    st = demand("reference_car").steps
    op = ref_nedc().operation
    ratios = np.array([np.nan, 3.38, 1.76, 1.12, 0.89, 0.70])
    g = np.asarray(op.gear)
    w_e = st.wheel_speed_rad_s * 4.05 * ratios[np.clip(g, 0, 5)]
    # the vehicle's torque and the geared engine's and final drive's J dw/dt
    t_wh = st.wheel_torque_Nm + np.asarray(op.geared_inertia_kgm2) * st.wheel_acceleration_rad_s2
    t_gb = np.array([stage_in(stage_in(t, 4.05, 0.98), r, 0.97) if gg > 0 else 0.0
                     for t, r, gg in zip(t_wh, ratios[np.clip(g, 0, 5)], g)])
    t_req = t_gb + 500.0 / np.where(g > 0, w_e, 1.0)
    dragged = (g > 0) & (t_wh < 0) & (t_req < e.closed_throttle_torque(w_e))
    cut = dragged & (w_e > 1100 * RPM)
    assert cut.sum() >= 20  # every NEDC deceleration in gear
    for k in np.flatnonzero(cut):
        assert op.fuel_rate_g_s[k] == 0.0
        t_ct = float(e.closed_throttle_torque(w_e[k]))
        assert op.engine_torque_Nm[k] == pytest.approx(t_ct, rel=1e-12)
        r = ratios[g[k]]
        # what the dragged engine (less aux) brakes at the wheel; the friction brakes take the rest
        t_wheel_engine = (t_ct - 500.0 / w_e[k]) * r / 0.97 * 4.05 / 0.98
        brake = (t_wheel_engine - t_wh[k]) * st.wheel_speed_rad_s[k]
        assert op.friction_brake_power_W[k] == pytest.approx(brake, rel=1e-9, abs=1e-6)
    # the strong decelerations need the friction brakes
    strong = cut & (st.wheel_torque_Nm < -350)
    assert strong.any() and np.all(op.friction_brake_power_W[strong] > 100.0)
    # below the cut-off speed a dragged engine is still fuelled
    slow = dragged & (w_e < 1100 * RPM) & (w_e >= 800 * RPM)
    assert slow.any() and np.all(op.fuel_rate_g_s[slow] > 0)


# =====================================================================================
# Parallel with CVT: parallel_hev (Prius engine and MG2 on one shaft, CVT 0.5..2.5)
# =====================================================================================

def test_parallel_engine_off_motor_drives():
    veh = vehicle("parallel_hev")
    pt = veh.powertrain
    k = at("parallel_hev", 1000)  # 70 km/h cruise
    s = demand("parallel_hev")[k]
    op = pt.evaluate(s, {"engine_power_W": 0.0})
    assert one(op, "infeasible") == 0
    assert one(op, "fuel_rate_g_s") == 0.0 and not bool(op.engine_on)
    assert one(op, "engine_speed_rad_s") == 0.0 and one(op, "engine_torque_Nm") == 0.0
    r = one(op, "ratio")
    assert np.min(np.abs(np.linspace(0.5, 2.5, 9) - r)) < 1e-12
    t_m = stage_in(stage_in(float(s.wheel_torque_Nm), 5.83, 0.97), r, 0.95)
    assert one(op, "motor_torque_Nm") == pytest.approx(t_m, rel=1e-12)
    assert one(op, "motor_speed_rad_s") == pytest.approx(float(s.wheel_speed_rad_s) * 5.83 * r, rel=1e-12)
    p_el = float(veh.motor.electric_power(one(op, "motor_speed_rad_s"), t_m))
    assert one(op, "bus_power_W") == pytest.approx(p_el + 700.0, rel=1e-12)
    # it is the least-power ratio among the nine candidates
    for rc in np.linspace(0.5, 2.5, 9):
        o = pt.evaluate(s, {"engine_power_W": 0.0, "cvt_ratio": rc})
        if one(o, "infeasible") == 0:
            assert one(o, "bus_power_W") >= one(op, "bus_power_W") - 1e-9


def _ool_brute(engine, p):
    w = np.linspace(engine.min_speed_rad_s, engine.max_speed_rad_s, 3001)
    t = p / w
    ok = t <= engine.max_torque(w)
    f = np.where(ok, engine.fuel_rate(w, t), np.inf)
    return float(np.min(f))


@pytest.mark.parametrize("p", [20e3, 30e3])
def test_parallel_engine_on_optimal_operating_line(p):
    veh = vehicle("parallel_hev")
    pt, e = veh.powertrain, veh.engine
    k = at("parallel_hev", 1000)
    s = demand("parallel_hev")[k]
    op = pt.evaluate(s, {"engine_power_W": p})
    assert one(op, "infeasible") == 0
    w_e, t_e = one(op, "engine_speed_rad_s"), one(op, "engine_torque_Nm")
    assert t_e * w_e == pytest.approx(p, rel=1e-12)
    w_out = float(s.wheel_speed_rad_s) * 5.83
    assert 0.5 * w_out < float(pt.ool_speed(p)) < 2.5 * w_out  # the CVT range allows the line
    assert w_e == pytest.approx(float(pt.ool_speed(p)), rel=1e-12)
    assert one(op, "ratio") == pytest.approx(w_e / w_out, rel=1e-12)
    # the line speed is (nearly) the least-fuel speed for that power (independent search)
    assert one(op, "fuel_rate_g_s") == pytest.approx(float(e.fuel_rate(w_e, t_e)), rel=1e-12)
    assert one(op, "fuel_rate_g_s") <= _ool_brute(e, p) * 1.005
    # motor makes up the shaft torque; bus = motor electric power + 700 W aux
    t_s = stage_in(stage_in(float(s.wheel_torque_Nm), 5.83, 0.97), w_e / w_out, 0.95)
    assert one(op, "motor_torque_Nm") == pytest.approx(t_s - t_e, rel=1e-9, abs=1e-9)
    assert one(op, "bus_power_W") == pytest.approx(one(op, "motor_electric_power_W") + 700.0, rel=1e-12)
    p_el = float(veh.motor.electric_power(w_e, t_s - t_e))
    assert one(op, "motor_electric_power_W") == pytest.approx(p_el, rel=1e-9, abs=1e-6)


def test_parallel_low_power_ratio_clamped_at_cvt_limit():
    veh = vehicle("parallel_hev")
    s = demand("parallel_hev")[at("parallel_hev", 1000)]
    op = veh.powertrain.evaluate(s, {"engine_power_W": 5e3})
    w_out = float(s.wheel_speed_rad_s) * 5.83
    assert float(veh.powertrain.ool_speed(5e3)) < 0.5 * w_out  # line below the CVT's reach
    assert one(op, "ratio") == 0.5
    assert one(op, "engine_speed_rad_s") == pytest.approx(0.5 * w_out, rel=1e-12)
    assert one(op, "engine_torque_Nm") * one(op, "engine_speed_rad_s") == pytest.approx(5e3, rel=1e-12)


def test_parallel_braking_regen_down_to_motor_limit_then_friction():
    veh = vehicle("parallel_hev")
    pt, m = veh.powertrain, veh.motor
    # 30 m/s, then 5 m/s^2 down to standstill: far more than a 30 kW machine can absorb
    d = pt.demand(synthetic("hard_stop", [30, 30, 30, 25, 20, 15, 10, 5, 0]))
    clamped = 0
    for k in range(2, 8):
        s = d[k]
        op = pt.evaluate(s, {"engine_power_W": 0.0})
        assert one(op, "infeasible") == 0 and one(op, "fuel_rate_g_s") == 0.0
        r, w_m, t_m = one(op, "ratio"), one(op, "motor_speed_rad_s"), one(op, "motor_torque_Nm")
        t_w, w_w = float(s.wheel_torque_Nm), float(s.wheel_speed_rad_s)
        assert t_w < 0
        t_w += one(op, "geared_inertia_kgm2") * float(s.wheel_acceleration_rad_s2)  # the geared parts' J dw/dt
        assert w_m == pytest.approx(w_w * 5.83 * r, rel=1e-12)
        # the machine's generating limit, or the battery's charge acceptance (regen_power_limit)
        lim = float(max(m.min_torque(w_m), -pt.max_regen_power_W / w_m))
        assert t_m >= lim - 1e-9
        t_wheel_motor = t_m * r / 0.95 * 5.83 / 0.97  # regen torque seen at the wheel
        brake = (t_wheel_motor - t_w) * w_w
        assert one(op, "friction_brake_power_W") == pytest.approx(brake, rel=1e-9, abs=1e-6)
        if t_m == pytest.approx(lim, rel=1e-12):
            clamped += 1
            assert one(op, "friction_brake_power_W") > 1e3
        else:
            assert one(op, "friction_brake_power_W") == pytest.approx(0.0, abs=1e-6)
        # wheel power in = motor mechanical + friction brakes + transmission losses
        assert -t_w * w_w == pytest.approx(-t_m * w_m + one(op, "friction_brake_power_W")
                                           + one(op, "transmission_loss_W"), rel=1e-12)
        assert one(op, "transmission_loss_W") == pytest.approx(
            -t_w * w_w - one(op, "friction_brake_power_W") + t_m * w_m, rel=1e-9)
        assert one(op, "transmission_loss_W") >= 0
    assert clamped >= 4


# =====================================================================================
# Parallel, manual, no engine clutch: insight
# =====================================================================================

@pytest.mark.parametrize("t,gear", [(20, 1), (70, 2), (150, 3), (1000, 5)])
def test_insight_follows_r83_gears(t, gear):
    assert int(demand("insight").steps.gear[at("insight", t)]) == gear


def test_insight_unfuelled_at_speed_is_dragged_in_gear():
    veh = vehicle("insight")
    s = demand("insight")[at("insight", 1000)]  # 70 km/h, 5th gear, light traction
    op = veh.powertrain.evaluate(s, {"engine_power_W": 0.0})
    assert one(op, "infeasible") == 0
    w_e = float(s.wheel_speed_rad_s) * 3.208 * 0.710
    assert w_e > 900 * RPM
    t_ct = float(veh.engine.closed_throttle_torque(w_e))
    assert t_ct < 0
    assert one(op, "engine_speed_rad_s") == pytest.approx(w_e, rel=1e-12)
    assert one(op, "engine_torque_Nm") == pytest.approx(t_ct, rel=1e-12)
    assert one(op, "fuel_rate_g_s") == 0.0
    # the IMA motor drives the car and drags the engine
    t_s = stage_in(stage_in(float(s.wheel_torque_Nm), 3.208, 0.98), 0.710, 0.97)
    assert one(op, "motor_torque_Nm") == pytest.approx(t_s - t_ct, rel=1e-12)
    assert one(op, "bus_power_W") == pytest.approx(float(veh.motor.electric_power(w_e, t_s - t_ct)) + 200.0, rel=1e-12)


def test_insight_unfuelled_launch_is_infeasible():
    veh = vehicle("insight")
    s = demand("insight")[at("insight", 11)]  # launch in 1st, 1.9 km/h
    assert float(s.wheel_torque_Nm) > 0
    op = veh.powertrain.evaluate(s, {"engine_power_W": 0.0})
    assert one(op, "infeasible") != 0
    assert "engine_speed" in models.reasons(one(op, "infeasible"))


def test_insight_fuelled_launch_slips_the_clutch():
    veh = vehicle("insight")
    s = demand("insight")[at("insight", 11)]
    op = veh.powertrain.evaluate(s, {"engine_power_W": 5e3})
    assert one(op, "infeasible") == 0
    w_idle = 900 * RPM
    w_gb = float(s.wheel_speed_rad_s) * 3.208 * 3.461
    assert w_gb < w_idle
    assert one(op, "engine_speed_rad_s") == pytest.approx(w_idle, rel=1e-12)
    # the slipping clutch: only the final drive turns with the wheels (its J dw/dt on top)
    assert one(op, "geared_inertia_kgm2") == pytest.approx(veh.axle.final_drive_inertia_kgm2, rel=1e-12)
    t_wh = float(s.wheel_torque_Nm) + one(op, "geared_inertia_kgm2") * float(s.wheel_acceleration_rad_s2)
    t_s = stage_in(stage_in(t_wh, 3.208, 0.98), 3.461, 0.97)
    assert one(op, "engine_torque_Nm") + one(op, "motor_torque_Nm") == pytest.approx(t_s, rel=1e-12)
    assert one(op, "clutch_loss_W") == pytest.approx(t_s * (w_idle - w_gb), rel=1e-12)


# =====================================================================================
# Series: series_hev (genset = Prius engine + 2x MG1, traction motor 1.667x MG2)
# =====================================================================================

def _genset_brute(veh, p):
    """Least fuel for genset output p: fine speed grid, torque by bisection at each speed
    (the bisection runs on all grid speeds at once)."""
    e, g = veh.engine, veh.generator
    w = np.linspace(max(e.min_speed_rad_s, g.min_speed_rad_s), min(e.max_speed_rad_s, g.max_speed_rad_s), 2001)
    t_hi = np.minimum(e.max_torque(w), -g.min_torque(w))

    def out(t):
        return -g.electric_power(w, -t)

    reach = out(t_hi) >= p
    lo, hi = np.zeros_like(w), t_hi.copy()
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        short = out(mid) < p
        lo, hi = np.where(short, mid, lo), np.where(short, hi, mid)
    assert np.all(np.abs(out(hi)[reach] - p) < 1e-6 * p)
    return float(np.min(np.where(reach, e.fuel_rate(w, hi), np.inf)))


@pytest.mark.parametrize("p", [2e3, 5e3, 10e3, 20e3, 25e3])
def test_series_genset_operating_line_is_least_fuel(p):
    veh = vehicle("series_hev")
    pt = veh.powertrain
    s = demand("series_hev")[at("series_hev", 1000)]
    op = pt.evaluate(s, {"genset_power_W": p})
    assert one(op, "infeasible") == 0
    w, t = one(op, "engine_speed_rad_s"), one(op, "engine_torque_Nm")
    # the genset delivers p to the bus at that point
    assert -float(veh.generator.electric_power(w, -t)) == pytest.approx(p, rel=1e-5)
    assert -one(op, "generator_electric_power_W") == pytest.approx(p, rel=1e-5)
    brute = _genset_brute(veh, p)
    assert brute >= one(op, "fuel_rate_g_s") * (1 - 0.005)
    assert one(op, "fuel_rate_g_s") <= brute * 1.01


def test_series_explicit_engine_point_thesis_105Nm_1250rpm():
    veh = vehicle("series_hev")
    g = veh.generator
    s = demand("series_hev")[at("series_hev", 1000)]
    w = 1250 * RPM
    op = veh.powertrain.evaluate(s, {"engine_speed_rad_s": w, "engine_torque_Nm": 105.0})
    assert one(op, "engine_speed_rad_s") == w and one(op, "engine_torque_Nm") == 105.0
    # fuel map row 130.9 rad/s (1250 rpm): measured up to 76.48 N m (0.6541 g/s; full load is
    # 82.0 N m), past it at the last measured efficiency (slope 0.6541 / 76.4784 g/s/N m), held
    # beyond the last column (101.97 N m)
    x, y, z = raw_wide("FC_PRIUS_JPN_fuel.csv")
    row = int(np.argmin(np.abs(x - w)))
    assert abs(x[row] - w) < 1e-3 and 105.0 > y[-1] and z[row, 8] == 0.6541 and y[8] == 76.4784
    # (1250 rpm = 130.8997 rad/s, 3e-4 rad/s below the row: rel 1e-5)
    assert one(op, "fuel_rate_g_s") == pytest.approx(0.6541 * y[-1] / 76.4784, rel=1e-5)
    p_gen = -float(g.electric_power(w, -105.0))
    assert -one(op, "generator_electric_power_W") == pytest.approx(p_gen, rel=1e-12)
    # MG1 (2x torque) is poor at low speed and high torque: ~70 % at this point
    assert 0.6 * 105.0 * w < p_gen < 0.8 * 105.0 * w
    assert one(op, "bus_power_W") == pytest.approx(one(op, "motor_electric_power_W") - p_gen + 700.0, rel=1e-12)
    # the Prius engine gives at most ~82 N m at 1250 rpm: the thesis point is over full load
    assert float(veh.engine.max_torque(w)) < 105.0
    assert "engine_torque" in models.reasons(one(op, "infeasible"))


def test_series_explicit_engine_point_within_map_is_bilinear():
    veh = vehicle("series_hev")
    s = demand("series_hev")[at("series_hev", 1000)]
    w, t = 2000 * RPM, 80.0
    op = veh.powertrain.evaluate(s, {"engine_speed_rad_s": w, "engine_torque_Nm": t})
    assert one(op, "infeasible") == 0
    x, y, z = raw_wide("FC_PRIUS_JPN_fuel.csv")
    assert one(op, "fuel_rate_g_s") == pytest.approx(bilinear(x, y, z, w, t), rel=1e-9)


def test_series_engine_off_bus_is_motor_plus_aux():
    veh = vehicle("series_hev")
    s = demand("series_hev")[at("series_hev", 1000)]
    op = veh.powertrain.evaluate(s, {"genset_power_W": 0.0})
    assert one(op, "infeasible") == 0
    assert one(op, "fuel_rate_g_s") == 0.0 and one(op, "engine_speed_rad_s") == 0.0
    w_m = float(s.wheel_speed_rad_s) * 3.93
    t_m = float(s.wheel_torque_Nm) / (3.93 * 0.97)
    assert one(op, "motor_speed_rad_s") == pytest.approx(w_m, rel=1e-12)
    assert one(op, "motor_torque_Nm") == pytest.approx(t_m, rel=1e-12)
    p_m = float(veh.motor.electric_power(w_m, t_m))
    assert one(op, "bus_power_W") == pytest.approx(p_m + 700.0, rel=1e-12)


# =====================================================================================
# Power split: prius (planetary 30/78, final drive 3.93)
# =====================================================================================

NS, NR = 30, 78
G_MIN_SPEED = -575.959  # MG1 turns both ways, +-5500 rpm (GC_PRIUS_JPN limits, rad/s)


def prius_rule(d):
    pw = d.steps.wheel_power_W
    return np.where(pw > 5e3, np.clip(pw * 1.1, 0.0, 40e3), 0.0)


@cache
def prius_nedc():
    d = demand("prius")
    return models.evaluate_trajectory(vehicle("prius"), d, {"engine_power_W": prius_rule(d)})


def test_power_split_kinematics_and_torque_balance_every_step():
    veh = vehicle("prius")
    d = demand("prius")
    op = prius_nedc().operation
    w_r = 3.93 * d.steps.wheel_speed_rad_s
    w_e, w_g = np.asarray(op.engine_speed_rad_s), np.asarray(op.generator_speed_rad_s)
    t_e, t_g, t_m = np.asarray(op.engine_torque_Nm), np.asarray(op.generator_torque_Nm), np.asarray(op.motor_torque_Nm)
    # Willis, at every step
    np.testing.assert_allclose((NS + NR) * w_e, NS * w_g + NR * w_r, rtol=0, atol=1e-9 * (NS + NR) * 600)
    np.testing.assert_allclose(op.motor_speed_rad_s, w_r, rtol=1e-12)
    # MG1 holds the sun
    np.testing.assert_allclose(t_g, -t_e * NS / (NS + NR), rtol=1e-12, atol=1e-12)
    # ring: engine share + MG2 = what the final drive asks, unless MG2 was regen-clamped (at its
    # torque curve, or at the regenerative power the battery accepts anywhere in its window)
    # the final drive carries the vehicle's torque and the geared parts' J dw/dt (MG2, the final drive)
    t_wh = d.steps.wheel_torque_Nm + np.asarray(op.geared_inertia_kgm2) * d.steps.wheel_acceleration_rad_s2
    t_req = np.array([stage_in(t, 3.93, 0.97) for t in t_wh])
    net_g = np.minimum(np.asarray(op.generator_electric_power_W) + veh.powertrain.aux_elec_W, 0.0)
    p_lim = np.maximum(veh.powertrain.max_regen_power_W + net_g, 0.0)   # less what MG1 generates
    at_limit = (np.abs(t_m - veh.motor.min_torque(w_r)) < 1e-9) | (np.abs(t_m * w_r + p_lim) < 1e-6 * p_lim)
    clamped = (t_req - t_e * NR / (NS + NR) < t_m - 1e-9) & at_limit
    free = ~clamped
    assert free.sum() > 0.95 * free.size
    np.testing.assert_allclose((t_e * NR / (NS + NR) + t_m)[free], t_req[free], rtol=1e-12, atol=1e-9)
    # where the engine is fuelled its power is the control
    on = np.asarray(op.engine_on)
    np.testing.assert_allclose((t_e * w_e)[on], prius_rule(d)[on], rtol=1e-12)
    assert on.sum() > 100


def test_power_split_braking_keeps_the_bus_within_what_the_battery_accepts():
    """HWFET, engine unfuelled at every step: wherever the car brakes, MG2 regenerates only as
    much as the battery accepts (anywhere in its window) beyond what MG1, holding the spun
    engine at high speed, already generates (regression: at t = 745 s MG1's generation on top
    of MG2's regeneration put -23.6 kW on the bus, beyond the battery's -23.1 kW at SOC 0.6)."""
    veh = vehicle("prius")
    pt, d = veh.powertrain, demand("prius", "HWFET")
    op = pt.evaluate(d.steps, {"engine_power_W": np.zeros(d.n_steps)})
    braking = np.asarray(d.steps.wheel_power_W) < 0
    bus = np.asarray(op.bus_power_W)[braking]
    assert np.all(bus >= -pt.max_regen_power_W * (1 + 1e-9))
    socs = np.linspace(veh.battery.soc_min, veh.battery.soc_max, 21)
    assert pt.max_regen_power_W == pytest.approx(float(np.min(-veh.battery.max_charge_power(socs))), rel=1e-12)
    spun = braking & (np.asarray(op.engine_speed_rad_s) > 0) & (np.asarray(op.generator_electric_power_W) < 0)
    assert np.any(spun)  # MG1 does generate while braking at high speed


def test_series_braking_keeps_the_bus_within_what_the_battery_accepts():
    """UDDS with the genset at 15 kW at every step: wherever the car brakes the motor
    regenerates only what the battery accepts beyond the genset's output (regression: with
    the voltage window, a thermostat's genset running into a braking left no room, and the
    forward model cut the braking torque to nothing instead of using the friction brakes)."""
    veh = vehicle("series_hev")
    pt, d = veh.powertrain, demand("series_hev", "UDDS")
    op = pt.evaluate(d.steps, {"genset_power_W": np.full(d.n_steps, 15e3)})
    braking = (np.asarray(d.steps.wheel_power_W) < 0) & (np.asarray(op.infeasible) == 0)
    assert np.count_nonzero(braking) > 100
    bus = np.asarray(op.bus_power_W)[braking]
    assert np.all(bus >= -pt.max_regen_power_W * (1 + 1e-9))
    assert np.any(np.asarray(op.friction_brake_power_W)[braking] > 1.0)   # the friction brakes take the rest


def _prius_step(v_mps, a_mps2=0.0):
    veh = vehicle("prius")
    d = veh.powertrain.demand(synthetic("step", [v_mps - a_mps2 / 2, v_mps + a_mps2 / 2]))
    return d[0]


def test_power_split_engine_off_low_speed_carrier_at_rest():
    veh = vehicle("prius")
    s = _prius_step(50 / 3.6)
    op = veh.powertrain.evaluate(s, {"engine_power_W": 0.0})
    assert one(op, "infeasible") == 0
    w_r = 3.93 * float(s.wheel_speed_rad_s)
    assert one(op, "engine_speed_rad_s") == 0.0 and one(op, "fuel_rate_g_s") == 0.0
    assert one(op, "generator_speed_rad_s") == pytest.approx(-(NR / NS) * w_r, rel=1e-12)
    assert one(op, "generator_torque_Nm") == 0.0
    t_req = stage_in(float(s.wheel_torque_Nm), 3.93, 0.97)
    assert one(op, "motor_torque_Nm") == pytest.approx(t_req, rel=1e-12)


def test_power_split_mg1_speed_limit_sets_the_engine_off_speed():
    # -(78/30) w_r reaches -5500 rpm at v = 5500 rpm * 30/78 / 3.93 * r_wheel
    v_limit = -G_MIN_SPEED * NS / NR / 3.93 * 0.287
    assert v_limit * 3.6 == pytest.approx(58.2, abs=0.1)
    veh = vehicle("prius")
    s = _prius_step(70 / 3.6)
    w_r = 3.93 * float(s.wheel_speed_rad_s)
    op = veh.powertrain.evaluate(s, {"engine_power_W": 0.0})
    # MG1 cannot spin at -(78/30) w_r
    assert -(NR / NS) * w_r < veh.generator.min_speed_rad_s
    # unfuelled, the engine is spun just fast enough to keep MG1 at its limit, dragging
    w_spin = (NR * w_r + NS * G_MIN_SPEED) / (NS + NR)
    assert one(op, "fuel_rate_g_s") == 0.0 and not bool(op.engine_on)
    assert one(op, "engine_speed_rad_s") == pytest.approx(w_spin, rel=1e-9)
    assert one(op, "generator_speed_rad_s") == pytest.approx(G_MIN_SPEED, rel=1e-9)
    t_ct = float(veh.engine.closed_throttle_torque(w_spin))
    assert one(op, "engine_torque_Nm") == pytest.approx(t_ct, rel=1e-12)
    assert "generator_speed" not in models.reasons(one(op, "infeasible"))


def test_power_split_explicit_engine_speed():
    veh = vehicle("prius")
    s = demand("prius")[at("prius", 1000)]
    w_e, p = 250.0, 15e3
    op = veh.powertrain.evaluate(s, {"engine_power_W": p, "engine_speed_rad_s": w_e})
    assert one(op, "infeasible") == 0
    assert one(op, "engine_speed_rad_s") == w_e
    assert one(op, "engine_torque_Nm") == pytest.approx(p / w_e, rel=1e-12)
    w_r = 3.93 * float(s.wheel_speed_rad_s)
    assert one(op, "generator_speed_rad_s") == pytest.approx(((NS + NR) * w_e - NR * w_r) / NS, rel=1e-12)
    x, y, z = raw_wide("FC_PRIUS_JPN_fuel.csv")
    assert one(op, "fuel_rate_g_s") == pytest.approx(bilinear(x, y, z, w_e, p / w_e), rel=1e-9)


def test_power_split_default_speed_is_least_fuel_of_the_candidates():
    veh = vehicle("prius")
    pt = veh.powertrain
    s = demand("prius")[at("prius", 1000)]
    op = pt.evaluate(s, {"engine_power_W": 15e3})
    assert one(op, "infeasible") == 0
    fuels = []
    for w in np.linspace(1200 * RPM, 4000 * RPM, 25):
        o = pt.evaluate(s, {"engine_power_W": 15e3, "engine_speed_rad_s": w})
        if one(o, "infeasible") == 0:
            fuels.append(one(o, "fuel_rate_g_s"))
    assert len(fuels) >= 5
    assert one(op, "fuel_rate_g_s") == pytest.approx(min(fuels), rel=1e-12)


# =====================================================================================
# Vectorised evaluation: grid of controls x grid of SOC values
# =====================================================================================

@pytest.mark.parametrize("name,control,t,grid", [
    ("prius", "engine_power_W", 1100, np.linspace(0.0, 40e3, 9)),
    ("parallel_hev", "engine_power_W", 1100, np.linspace(0.0, 40e3, 9)),
    ("series_hev", "genset_power_W", 1100, np.linspace(0.0, 25e3, 6)),
    ("insight", "engine_power_W", 1000, np.linspace(0.0, 30e3, 7)),
])
def test_vectorised_evaluation_equals_scalar_loop(name, control, t, grid):
    veh = vehicle(name)
    pt, b = veh.powertrain, veh.battery
    s = demand(name)[at(name, t)]
    socs = np.array([b.soc_min + 0.001, 0.5, 0.6, b.soc_max - 0.001])
    op = pt.evaluate(s, {control: grid[:, None]}, soc=socs[None, :])
    assert op.fuel_rate_g_s.shape == (grid.size, socs.size)
    assert op.soc_next.shape == (grid.size, socs.size)
    for i, u in enumerate(grid):
        for j, soc in enumerate(socs):
            o = pt.evaluate(s, {control: u}, soc=soc)
            for f in ("fuel_rate_g_s", "bus_power_W", "soc_next", "battery_current_A"):
                a, v = float(np.asarray(getattr(o, f))), float(getattr(op, f)[i, j])
                assert (np.isnan(a) and np.isnan(v)) or abs(a - v) <= 1e-12 * max(1.0, abs(a)), (f, i, j, a, v)
            assert int(o.infeasible) == int(op.infeasible[i, j])


def test_feasibility_reasons_soc_window_and_battery_current():
    veh = vehicle("prius")
    pt = veh.powertrain
    s = demand("prius")[at("prius", 1100)]  # 104.5 km/h, 22.6 kW at the wheels
    grid = np.linspace(0.0, 40e3, 9)
    socs = np.array([0.401, 0.6, 0.799])
    op = pt.evaluate(s, {"engine_power_W": grid[:, None]}, soc=socs[None, :])
    seen = set()
    for i in range(grid.size):
        for j in range(socs.size):
            r = models.reasons(op.infeasible[i, j])
            i_a = float(op.battery_current_A[i, j])
            soc_next = float(op.soc_next[i, j])
            # independent: SOC integration soc - eta I dt / (3600 Q), window [0.4, 0.8], eta the
            # module data's in-window coulombic efficiency on charge
            if np.isfinite(i_a):
                eta = 0.99 if i_a < 0 else 1.0
                assert soc_next == pytest.approx(socs[j] - eta * i_a * 1.0 / (3600 * 6.0), rel=1e-12)
            out = not np.isfinite(soc_next) or soc_next < 0.4 or soc_next > 0.8
            assert ("soc_window" in r) == out
            assert ("battery_current" in r) == (np.isfinite(i_a) and abs(i_a) > 80.0)
            seen.update(r)
    assert {"soc_window", "battery_current"} <= seen


# =====================================================================================
# Cycles a vehicle cannot follow
# =====================================================================================

def _sprint():
    # 0 -> 150 km/h in 10 s, then hold
    return synthetic("sprint", np.concatenate([np.linspace(0, 150 / 3.6, 11), np.full(10, 150 / 3.6)]))


def _any_feasible(veh, step, factor):
    """Some engine power on a fine grid follows the step scaled by factor (battery at its best)."""
    pt = veh.powertrain
    st = step.scaled(factor)
    op = pt.evaluate(st, {"engine_power_W": np.linspace(0, veh.engine.max_power_W, 161)})
    pmax = float(np.max(veh.battery.max_discharge_power(np.linspace(veh.battery.soc_min, veh.battery.soc_max, 41))))
    return bool(np.any((op.infeasible == 0) & (op.bus_power_W <= pmax)))


@pytest.mark.slow
def test_prius_cannot_follow_a_sprint():
    veh = vehicle("prius")
    pt = veh.powertrain
    d = pt.demand(_sprint())
    with pytest.raises(models.CycleInfeasibleError) as ei:
        pt.check_cycle(d)
    e = ei.value
    assert e.time_s == 0.0
    k = 0
    assert e.power_asked_W == pytest.approx(float(d.steps.wheel_power_W[k]), rel=1e-12)
    assert e.power_asked_W > e.power_available_W > 0
    # first interval: 0 -> 15 km/h in 1 s, mean speed 7.5 km/h; F = m_eq a + rolling + aero
    f = ((1368 + 3.3807 / 0.287 ** 2) * (150 / 3.6 / 10) + 1368 * 9.81 * 0.009
         + 0.5 * 1.2 * 0.30 * 2.02 * (75 / 36) ** 2)
    assert e.power_asked_W == pytest.approx(f * 75 / 36, rel=1e-9)
    msg = str(e)
    assert "t = 0 s" in msg and f"{e.power_asked_W / 1e3:.1f} kW" in msg
    assert f"{e.power_available_W / 1e3:.1f} kW" in msg
    # independent check of the power available: a little below it some control works, above it none
    ratio = e.power_available_W / e.power_asked_W
    assert _any_feasible(veh, d[k], ratio * 0.995)
    assert not _any_feasible(veh, d[k], ratio * 1.02)


def test_reference_car_cannot_follow_a_sprint():
    veh = vehicle("reference_car")
    d = veh.powertrain.demand(_sprint())
    with pytest.raises(models.CycleInfeasibleError) as ei:
        veh.powertrain.check_cycle(d)
    e = ei.value
    assert e.power_asked_W > e.power_available_W
    # 110 kW engine: at 150 km/h, 4 m/s^2 would need > 250 kW; it fails at the latest there
    assert e.time_s <= 9.0
    assert "kW" in str(e) and f"t = {e.time_s:g} s" in str(e)


@pytest.mark.slow
def test_heavy_prius_cannot_follow_us06():
    veh = models.load_vehicle("prius", overrides={"chassis.mass_kg": 3000.0})
    d = veh.powertrain.demand(cycles.load("US06"))
    with pytest.raises(models.CycleInfeasibleError) as ei:
        veh.powertrain.check_cycle(d)
    e = ei.value
    assert e.power_asked_W > e.power_available_W
    k = int(np.flatnonzero(d.steps.time_s == e.time_s)[0])
    assert e.power_asked_W == pytest.approx(float(d.steps.wheel_power_W[k]), rel=1e-12)
    assert f"t = {e.time_s:g} s" in str(e)


@pytest.mark.parametrize("name", ["reference_car", "series_hev", "parallel_hev", "prius", "insight"])
@pytest.mark.slow
def test_every_vehicle_can_follow_the_nedc(name):
    veh = vehicle(name)
    veh.powertrain.check_cycle(demand(name))  # no exception


def test_regen_is_limited_to_what_the_battery_accepts():
    """A hard stop from highway speed: the bus never asks the battery for more charging
    power than it accepts at its charge-current limit (friction brakes take the rest). Not
    asserted for the power split: at high speed its unfuelled engine is held by MG1, whose
    generated power comes on top of MG2's regeneration."""
    for name in ("series_hev", "parallel_hev"):
        veh = vehicle(name)
        pt, b = veh.powertrain, veh.battery
        d = pt.demand(synthetic("hard_stop", [30, 30, 30, 25, 20, 15, 10, 5, 0]))
        socs = np.linspace(b.soc_min, b.soc_max, 21)
        accept = float(np.min(-b.max_charge_power(socs)))
        assert pt.max_regen_power_W == pytest.approx(accept)
        grid = pt.control_grid(3)
        off = {k: np.asarray(v)[:1] for k, v in grid.items()}  # engine off
        for k in range(2, 8):
            op = pt.evaluate(d[k], off, soc=0.6)
            assert float(np.min(op.bus_power_W)) >= -accept * (1 + 1e-9)
            assert np.all(op.infeasible == 0), models.reasons(int(np.max(op.infeasible)))


@pytest.mark.parametrize("name", ["parallel_hev", "insight", "reference_car"])
def test_engine_speed_methods_only_for_a_decoupled_engine(name):
    pt = models.load_vehicle(name).powertrain
    assert not pt.engine_decoupled
    with pytest.raises(TypeError, match="engine speed is set by the wheels"):
        pt.engine_target(20e3)
    with pytest.raises(TypeError, match="engine speed is set by the wheels"):
        pt.engine_point_controls(20e3, 300.0, 20e3)


@pytest.mark.parametrize("name", ["series_hev", "prius"])
def test_decoupled_engine_heads_for_its_operating_line(name):
    """The target is on the line (series: the genset line, electrical command; Prius: the
    engine's least-fuel line, brake-power command), and the controls run the engine there."""
    veh = models.load_vehicle(name)
    pt = veh.powertrain
    w, p_mech = pt.engine_target(15e3)
    if name == "prius":
        assert p_mech == 15e3
        p, wl, _, _ = veh.engine.optimal_operating_line(300, 300)
        ok = np.isfinite(wl)
        assert w == pytest.approx(np.interp(15e3, p[ok], wl[ok]), rel=1e-12)
    else:  # the mechanical power gives the electrical 15 kW through the generator's loss
        assert float(pt.genset_output(w, p_mech / w)) == pytest.approx(15e3, rel=1e-3)
    ctrl = pt.engine_point_controls(15e3, w, p_mech)
    d = pt.demand(cycles.load("ECE"))
    op = pt.evaluate(d[60], ctrl)
    assert float(op.engine_speed_rad_s) == pytest.approx(w, rel=1e-12)
    assert float(op.engine_torque_Nm) * w == pytest.approx(p_mech, rel=1e-9)


def test_a_cvt_input_torque_rating_is_a_limit():
    """The parallel HEV with its CVT's 95 N m rating applied (ADVISOR TX_CVT50_SUBARU; not
    applied by default, see its provenance): a point that puts more than 95 N m on the CVT's
    input is flagged, one below is not, and the WLTC 3b fails where 95 N m at the lowest
    ratio cannot carry the power asked (t = 1566 s, 112.8 km/h at 0.50 m/s^2: 37.0 kW asked,
    36.7 kW delivered; at t = 1540 s, 76.7 km/h at 0.97 m/s^2, while the engine and motor behind
    the CVT were counted as geared to the wheels)."""
    import cycles as cyc

    v = models.load_vehicle("parallel_hev", overrides={"drivetrain.cvt_max_input_torque_Nm": 95.0})
    pt = v.powertrain
    w = 10.0 / 0.287  # 10 m/s
    # all electric, ratio 2.5 x 5.83: the CVT input carries the motor's torque
    for t_wheel, bad in ((1.1 * 95 * 2.5 * 5.83, True), (0.5 * 95 * 2.5 * 5.83, False)):
        op = pt.point(w, t_wheel, -1, {"engine_power_W": 0.0, "cvt_ratio": 2.5})
        input_torque = abs(op.motor_torque_Nm)
        assert (input_torque > 95.0) == bad
        assert bool(int(op.infeasible) & int(models.Infeasible.TRANSMISSION_TORQUE)) == bad
    assert "transmission_torque" in models.reasons(int(models.Infeasible.TRANSMISSION_TORQUE))
    with pytest.raises(models.errors.CycleInfeasibleError, match="t = 1566 s"):
        pt.demand(cyc.load("WLTC3b"), check=True)
    assert models.load_vehicle("parallel_hev").drivetrain["cvt"].max_input_torque_Nm == float("inf")
