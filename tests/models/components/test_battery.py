"""Batteries: Rint current solution, SOC balance, limits, ModulePack vs TableBattery."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from compdata import build_module, drift_resistance

from models.components.battery import ModulePack, TableBattery
from models.errors import VehicleDataError

N = 40
Q = 6.0
ETA_C = 0.905


def test_pack_tables(pack40, pack40_table):
    assert pack40.ocv(0.6) == pytest.approx(N * 7.7294, rel=1e-14)
    assert pack40_table.ocv(0.6) == pytest.approx(N * 7.7294, rel=1e-14)
    assert pack40.ocv(0.55) == pytest.approx(N * 0.5 * (7.6909 + 7.7294), rel=1e-14)
    assert pack40.resistance(0.6, True) == pytest.approx(N * 0.0269, rel=1e-14)
    assert pack40.resistance(0.6, False) == pytest.approx(N * 0.0198, rel=1e-14)
    assert pack40.capacity_Ah == Q and pack40_table.capacity_Ah == Q
    assert pack40.coulombic_efficiency == ETA_C and pack40_table.coulombic_efficiency == ETA_C
    assert pack40.nominal_voltage_V == pytest.approx(N * 7.6909)          # 307.6 V at 50 % SOC
    assert pack40.energy_capacity_Wh == pytest.approx(Q * N * 7.6909)     # 1.85 kWh
    assert pack40.mass_kg == pytest.approx(N * 0.998)
    assert pack40.name == "40s1p ESS_NIMH6"


def test_parallel_strings_scale_resistance_and_capacity(nimh_module):
    p = ModulePack(nimh_module, n_series=20, n_parallel=2)
    assert p.ocv(0.3) == pytest.approx(20 * 7.5873)
    assert p.resistance(0.3, True) == pytest.approx(0.028 * 20 / 2)
    assert p.capacity_Ah == pytest.approx(12.0)


@pytest.mark.parametrize("fraction", [-1.5, -0.2, -1e-6, 1e-6, 0.2, 0.9, 0.999])
@pytest.mark.parametrize("soc", [0.25, 0.6, 0.85])
def test_rint_current_satisfies_power(pack40, soc, fraction):
    # powers as fractions of the matched-load power V_oc^2 / 4 R_dis (about 20 kW)
    power = fraction * pack40.ocv(soc) ** 2 / (4 * pack40.resistance(soc, True))
    i, bad = pack40.current(soc, power)
    assert not bad
    v = pack40.ocv(soc)
    r = pack40.resistance(soc, power > 0)
    assert (v - r * i) * i == pytest.approx(power, rel=1e-9)
    assert np.sign(i) == np.sign(power)
    assert abs(i) < v / (2 * r)                                      # the physical (smaller) root
    # over a step of 1 s the OCV moves with the charge drawn: the current meets its mean,
    # V_oc - eta R_d I with R_d = (dV_oc/dSOC) dt / (2 3600 Q) (eta = eta_c charging, else 1)
    r_d = drift_resistance(pack40, soc, 1.0) * (1.0 if power > 0 else ETA_C)
    st = pack40.step(soc, power, 1.0)
    i_s = st.current_A
    assert (v - (r + r_d) * i_s) * i_s == pytest.approx(power, rel=1e-9)
    assert st.voltage_V * st.current_A == pytest.approx(power, rel=1e-9)
    assert st.loss_W == pytest.approx(r * i_s * i_s, rel=1e-12)
    assert st.chemical_power_W == pytest.approx(power + r * i_s * i_s, rel=1e-9)   # mean V_oc I = P + R I^2
    if abs(fraction) <= 0.9:  # a small change for a battery (R_d about 1 mohm against 1 ohm), away from V_oc^2/4R
        assert abs(i_s - i) <= 1e-2 * abs(i)


def test_power_beyond_maximum_flagged(pack40):
    soc = 0.6
    v, r = N * 7.7294, N * 0.0269
    p_max = v * v / (4 * r)                                          # 22.2 kW
    i, bad = pack40.current(soc, np.array([0.999 * p_max, 1.001 * p_max]))
    np.testing.assert_array_equal(bad, [False, True])
    assert i[0] == pytest.approx(v / (2 * r), rel=0.05) and np.isnan(i[1])
    st = pack40.step(soc, 1.001 * p_max, 1.0)
    assert st.power_infeasible and st.soc_infeasible


def test_module_pack_and_table_are_interchangeable(pack40, pack40_table):
    k = np.arange(200)
    power = 15e3 * np.sin(2 * np.pi * k / 50.0) + 2e3                 # W, discharge and charge
    soc_a = soc_b = 0.6
    for p in power:
        a = pack40.step(soc_a, p, 1.0)
        b = pack40_table.step(soc_b, p, 1.0)
        for f in ("current_A", "voltage_V", "ocv_V", "soc_next", "loss_W", "chemical_power_W"):
            np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=1e-12, atol=1e-12)
        for f in ("power_infeasible", "current_infeasible", "soc_infeasible"):
            assert bool(getattr(a, f)) == bool(getattr(b, f))
        soc_a, soc_b = float(a.soc_next), float(b.soc_next)
    assert soc_a == pytest.approx(soc_b, abs=1e-12)
    assert soc_a < 0.6                                                # net discharge (2 kW offset)
    # vectorised current over the whole profile agrees too
    ia, _ = pack40.current(0.55, power)
    ib, _ = pack40_table.current(0.55, power)
    np.testing.assert_allclose(ia, ib, rtol=1e-12)


def test_coulombic_efficiency_on_charge_only(pack40):
    soc, dt = 0.6, 36.0
    v = pack40.ocv(soc)
    r_d = drift_resistance(pack40, soc, dt)                          # the OCV's change over the 36 s
    p_dis = (v - (N * 0.0269 + r_d) * 10.0) * 10.0                   # power that draws +10 A
    p_chg = (v - (N * 0.0198 + ETA_C * r_d) * -10.0) * -10.0         # power that pushes -10 A
    d = pack40.step(soc, p_dis, dt)
    c = pack40.step(soc, p_chg, dt)
    assert d.current_A == pytest.approx(10.0, rel=1e-12)
    assert c.current_A == pytest.approx(-10.0, rel=1e-12)
    assert d.soc_next - soc == pytest.approx(-10 * 36 / (3600 * 6.0), rel=1e-9)          # -1/60
    assert c.soc_next - soc == pytest.approx(+0.905 * 10 * 36 / (3600 * 6.0), rel=1e-9)  # +0.905/60


def test_current_limits_flagged(pack40):
    soc = 0.6
    v = pack40.ocv(soc)
    amps = np.array([79.0, 81.0, -79.0, -81.0])
    r_d = drift_resistance(pack40, soc, 1.0)
    r = np.where(amps > 0, N * 0.0269 + r_d, N * 0.0198 + ETA_C * r_d)
    st = pack40.step(soc, (v - r * amps) * amps, 1.0)
    np.testing.assert_allclose(st.current_A, amps, rtol=1e-12)
    np.testing.assert_array_equal(st.current_infeasible, [False, True, False, True])


def test_soc_window_flagged(pack40):
    # 0.2 .. 0.9 window; 10 A for 36 s moves SOC by 1/60 (discharge) or 0.905/60 (charge)
    v_lo, v_hi = pack40.ocv(0.21), pack40.ocv(0.89)
    p10 = (v_lo - pack40.resistance(0.21, True) * 10) * 10
    m10 = (v_hi - pack40.resistance(0.89, False) * -10) * -10
    assert pack40.step(0.21, p10, 36.0).soc_infeasible                  # ends at 0.1933
    assert not pack40.step(0.23, p10, 36.0).soc_infeasible              # ends at 0.2133
    assert pack40.step(0.89, m10, 36.0).soc_infeasible                  # ends at 0.9051
    assert not pack40.step(0.88, m10, 36.0).soc_infeasible              # ends at 0.8951


def test_max_discharge_power(pack40, nimh_module):
    soc = 0.6
    v, r = N * 7.7294, N * 0.0269
    # current-limited: 80 A < V / 2R = 143.6 A
    assert pack40.max_discharge_power(soc) == pytest.approx((v - r * 80) * 80, rel=1e-12)
    big = dataclasses.replace(pack40, max_discharge_current_A=1000.0)
    assert big.max_discharge_power(soc) == pytest.approx(v * v / (4 * r), rel=1e-12)   # matched load
    i, bad = big.current(soc, big.max_discharge_power(soc))
    assert not bad and i == pytest.approx(v / (2 * r), rel=1e-6)
    assert pack40.max_charge_power(soc) == pytest.approx(-(v + N * 0.0198 * 80) * 80, rel=1e-12)


def _table(**kw):
    m = build_module()
    args = dict(name="t", soc=m.soc, ocv_V=m.ocv_V * N, r_discharge_ohm=m.r_discharge_ohm * N,
                r_charge_ohm=m.r_charge_ohm * N, capacity_Ah=6.0, coulombic_efficiency=0.905)
    args.update(kw)
    return TableBattery(**args)


@pytest.mark.parametrize("kw, match", [
    (dict(capacity_Ah=-6.0), r"capacity_Ah = -6\.0"),
    (dict(soc_min=0.8, soc_max=0.2), r"soc_min < soc_max"),
    (dict(soc_min=0.5, soc_max=0.5), r"soc_min < soc_max"),
    (dict(coulombic_efficiency=1.1), r"coulombic_efficiency = 1\.1"),
    (dict(max_charge_current_A=0.0), r"max_charge_current_A = 0\.0"),
])
def test_invalid_table_battery(kw, match):
    with pytest.raises(VehicleDataError, match=match):
        _table(**kw)


def test_invalid_table_shapes():
    with pytest.raises(VehicleDataError, match="r_charge_ohm"):
        _table(r_charge_ohm=np.ones(3))
    with pytest.raises(VehicleDataError, match="increase strictly"):
        _table(soc=np.linspace(1, 0, 11))


@pytest.mark.parametrize("build, match", [
    (lambda: ModulePack(build_module(capacity_Ah=-6.0), n_series=40), r"capacity_Ah = -6\.0"),
    (lambda: ModulePack(build_module(coulombic_efficiency=1.1), n_series=40), r"coulombic_efficiency = 1\.1"),
    (lambda: ModulePack(build_module(), n_series=40, soc_min=0.9, soc_max=0.3), r"soc_min < soc_max"),
    (lambda: ModulePack(build_module(), n_series=0), r"n_series = 0"),
    (lambda: ModulePack(build_module(), n_series=40, n_parallel=1.5), r"n_parallel = 1\.5"),
])
def test_invalid_module_pack(build, match):
    with pytest.raises(VehicleDataError, match=match):
        build()


def test_step_point_equals_step():
    """The one-point step of trajectories and the forward model gives exactly what the array step gives."""
    import models
    from models.physics.limits import BATTERY_CURRENT, BATTERY_POWER, SOC_WINDOW

    b = models.load_vehicle("prius").battery
    rng = np.random.default_rng(3)
    pairs = (("current", "current_A"), ("voltage", "voltage_V"), ("soc_next", "soc_next"), ("loss", "loss_W"),
             ("chemical_power", "chemical_power_W"), ("stored_power", "stored_power_W"),
             ("coulombic_loss", "coulombic_loss_W"))
    for soc, p in zip(rng.uniform(0.35, 0.85, 300), rng.uniform(-40e3, 80e3, 300)):
        arr = b.step(soc, p, 1.0)
        one = b.step_point(soc, p, 1.0)
        for f, g in pairs:
            a, v = np.asarray(getattr(arr, g)).item(), getattr(one, f)
            assert (a == v) or (np.isnan(a) and np.isnan(v)), (f, soc, p, a, v)
        assert bool(one.flags & BATTERY_POWER) == bool(arr.power_infeasible)
        assert bool(one.flags & BATTERY_CURRENT) == bool(arr.current_infeasible)
        assert bool(one.flags & SOC_WINDOW) == bool(arr.soc_infeasible)


# -- terminal voltage window (ESS_NIMH6: 6-9 V per module) -------------------------------

def test_prius_pack_voltage_window_by_hand():
    """Prius, 40 modules at SOC 0.6: v_oc = 7.7294 V, r_dis = 0.0269 ohm, r_chg = 0.0198 ohm per
    module. At 80 A a module would sit at 7.7294 - 0.0269 x 80 = 5.58 V discharging and
    7.7294 + 0.0198 x 80 = 9.31 V charging, outside 6-9 V: the window limits the current to
    (7.7294 - 6) / 0.0269 = 64.3 A and (9 - 7.7294) / 0.0198 = 64.2 A, the power to
    240 V x 64.3 A = 15.43 kW (not the 17.85 kW of 80 A)."""
    import models
    from models.physics.limits import BATTERY_CURRENT, BATTERY_VOLTAGE

    b = models.load_vehicle("prius").battery
    assert (b.min_voltage_V, b.max_voltage_V) == (240.0, 360.0)
    # without the window (as before): the 80 A limit alone
    p = dataclasses.replace(b, module=dataclasses.replace(b.module, min_voltage_V=0.0, max_voltage_V=np.inf))
    assert float(p.max_discharge_power(0.6)) == pytest.approx((7.7294 * 40 - 0.0269 * 40 * 80) * 80, rel=1e-9)
    i_dis, i_chg = (7.7294 - 6.0) / 0.0269, (9.0 - 7.7294) / 0.0198
    assert float(b.max_discharge_power(0.6)) == pytest.approx(240.0 * i_dis, rel=1e-9)   # 15.43 kW
    assert float(b.max_charge_power(0.6)) == pytest.approx(-360.0 * i_chg, rel=1e-9)     # -23.1 kW
    ok, over = b.step_point(0.6, 15.0e3, 1.0), b.step_point(0.6, 16.0e3, 1.0)
    assert ok.flags == 0 and ok.voltage >= 240.0
    assert over.flags == BATTERY_VOLTAGE and over.current < 80.0   # the voltage, not the current
    over_c = b.step_point(0.6, -24.0e3, 1.0)
    assert over_c.flags == BATTERY_VOLTAGE and over_c.voltage > 360.0
    arr = b.step(np.array([0.6, 0.6]), np.array([15.0e3, 16.0e3]), 1.0)
    assert list(arr.voltage_infeasible) == [False, True] and not arr.current_infeasible.any()
    assert list(arr.feasible) == [True, False]
    assert models.reasons(BATTERY_VOLTAGE) == ["battery_voltage"] and BATTERY_CURRENT != BATTERY_VOLTAGE


def test_voltage_window_survives_the_table_form(nimh_module):
    m = dataclasses.replace(nimh_module, min_voltage_V=6.0, max_voltage_V=9.0)
    pack = ModulePack(m, n_series=20, n_parallel=2, max_discharge_current_A=200.0, max_charge_current_A=200.0,
                      soc_min=0.2, soc_max=0.9)
    t = pack.as_table()
    assert (t.min_voltage_V, t.max_voltage_V) == (120.0, 180.0)
    soc = np.linspace(0.25, 0.85, 7)
    np.testing.assert_allclose(t.max_discharge_power(soc), pack.max_discharge_power(soc), rtol=1e-12)
    # two strings halve the resistance: the window allows (v_oc - 6) / (r / 2) per string pair
    v, r = nimh_module.ocv_V, nimh_module.r_discharge_ohm
    i = np.minimum(200.0, (np.interp(soc, m.soc, v) - 6.0) / (np.interp(soc, m.soc, r) / 2))
    np.testing.assert_allclose(pack.max_discharge_power(soc), 120.0 * i, rtol=1e-12)


@pytest.mark.parametrize("window, match", [((7.8, 9.0), "leaves the voltage window"),
                                           ((6.0, 7.7), "leaves the voltage window"),
                                           ((9.0, 6.0), "min_voltage_V < max_voltage_V")])
def test_voltage_window_that_excludes_the_open_circuit_voltage_is_refused(nimh_module, window, match):
    m = dataclasses.replace(nimh_module, min_voltage_V=window[0], max_voltage_V=window[1])
    with pytest.raises(VehicleDataError, match=match):
        ModulePack(m, n_series=1, soc_min=0.2, soc_max=0.9)
