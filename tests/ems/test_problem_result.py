"""Problem validation, Result KPIs and time series, SOC correction."""
import pickle

import numpy as np
import pytest

import cycles
import ems
import models
from ems import soc_correction


def test_problem_defaults_and_window():
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.55)
    assert p.target_soc == 0.55 and p.final_window == (0.549, 0.551)
    q = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.55, soc_window=(0.5, 0.6))
    assert q.final_window == (0.5, 0.6)
    r = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.55, soc_final=0.45, soc_tolerance=0.0)
    assert r.final_window == (0.45, 0.45)
    assert pickle.loads(pickle.dumps(p)).final_window == p.final_window
    assert "prius on ECE" in repr(p)


@pytest.mark.parametrize("kw, match", [
    (dict(soc_init=0.9), r"soc_init = 0.9 lies outside the SOC window \[0.4, 0.8\]"),
    (dict(soc_init=0.6, soc_final=0.95), r"final SOC window \[0.949, 0.951\] lies outside"),
    (dict(soc_init=0.6, soc_window=(0.7, 0.5)), r"soc_window = \(0.7, 0.5\) must be \(low, high\)"),
    (dict(soc_init=0.6, soc_final=0.45, soc_window=(0.5, 0.7)), r"soc_final = 0.45 lies outside soc_window"),
    (dict(soc_init=0.6, soc_tolerance=-1.0), r"soc_tolerance = -1.0"),
])
def test_problem_errors_name_the_value_and_limit(kw, match):
    with pytest.raises(ems.ProblemError, match=match):
        ems.Problem(vehicle="prius", cycle="ECE", **kw)


def test_unknown_strategy_lists_the_known_ones():
    with pytest.raises(ems.SettingsError, match=r"unknown strategy 'dpp' \(did you mean 'dp'\?\); the strategies "
                                                r"are \['dp'"):
        ems.strategy("dpp")
    assert type(ems.strategy("ECMS")) is type(ems.strategy("ecms"))  # case-insensitive


@pytest.fixture(scope="module")
def dp_prius():
    p = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
    return ems.DynamicProgramming(soc_points=201, control_points=51).solve(p)


@pytest.mark.slow
def test_kpis_against_hand_calculation(dp_prius):
    r = dp_prius
    op, dt = r.trajectory.operation, r.trajectory.dt_s
    fuel = float(np.sum(op.fuel_rate_g_s * dt)) + r.engine_starts * r.problem.vehicle.engine.start_fuel_g
    assert r.fuel_g == pytest.approx(fuel, rel=1e-12)
    assert r.fuel_l_per_100km == pytest.approx(fuel / 749.0 / 11.0132 * 100, rel=1e-4)
    assert r.co2_g_per_km == pytest.approx(fuel * 3.17 / r.problem.cycle.distance_km, rel=1e-12)
    on = np.asarray(op.engine_on, bool)
    assert r.engine_starts == int(np.sum(on[1:] & ~on[:-1]) + on[0])
    assert r.engine_on_time_s == pytest.approx(float(np.sum(dt[on])))
    s = r.summary()
    for key in ("fuel [g]", "fuel [L/100km]", "CO2 [g/km]", "soc_final [-]", "fuel_soc_corrected [g]",
                "engine_starts [-]", "regenerated_energy [kJ]", "computation_time [s]", "grid_cells"):
        assert key in s
    assert abs(s["energy_balance_residual [-]"]) < 1e-9
    shares = r.energy_shares()
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-9)  # the books close


@pytest.mark.slow
def test_battery_throughput_by_coulomb_counting(dp_prius):
    r = dp_prius
    b = r.problem.vehicle.battery
    dsoc = np.diff(r.soc)
    # dSOC = -I dt / (3600 Q) discharging, -eta_c I dt / (3600 Q) charging: the charge moved
    # is Q sum|dSOC| on discharge and Q sum|dSOC| / eta_c on charge
    expected = b.capacity_Ah * (np.sum(dsoc[dsoc < 0] * -1.0) + np.sum(dsoc[dsoc > 0]) / b.coulombic_efficiency)
    assert r.battery_throughput_Ah == pytest.approx(expected, rel=1e-6)
    assert r.summary()["battery_throughput [Ah]"] == r.battery_throughput_Ah
    assert r.battery_throughput_Ah > b.capacity_Ah * abs(r.soc_change)  # a charge-sustaining run still cycles


@pytest.mark.slow
def test_timeseries_has_units_and_modes(dp_prius):
    df = dp_prius.timeseries
    assert len(df) == dp_prius.problem.n_steps
    for col in ("time [s]", "speed [km/h]", "engine_speed [rad/s]", "engine_torque [N m]", "motor_torque [N m]",
                "generator_torque [N m]", "battery_current [A]", "battery_discharge_power [W]", "soc [-]",
                "fuel_rate [g/s]", "gear [-]", "mode", "fuel_cumulative [g]"):
        assert col in df.columns
    assert set(df["mode"]) <= set(ems.result.MODES)
    assert (df["mode"] == "electric").any() and (df["mode"] == "regen").any()
    assert df["fuel_cumulative [g]"].iloc[-1] == pytest.approx(dp_prius.trajectory.fuel_g)


@pytest.mark.slow
def test_energy_method_soc_correction(dp_prius):
    """Hand formula: m + dE / (eta LHV)."""
    p = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6, soc_final=0.5)
    r = ems.DynamicProgramming(soc_points=201, control_points=51).solve(p)
    de = r.battery_energy_J
    assert de > 0  # depleted
    assert r.soc_corrected_fuel(0.25) == pytest.approx(r.fuel_g + de / (0.25 * 42600.0), rel=1e-12)
    eta = soc_correction.mean_engine_efficiency(r)
    assert 0.25 < eta < 0.40
    assert r.soc_corrected_fuel() == pytest.approx(r.fuel_g + de / (0.9 * eta * 42600.0), rel=1e-12)
    # the corrected depleting run is close to the charge-sustaining optimum
    assert r.soc_corrected_fuel() == pytest.approx(dp_prius.fuel_g, rel=0.05)
    with pytest.raises(ValueError, match="efficiency = 1.5"):
        r.soc_corrected_fuel(1.5)


@pytest.mark.slow
def test_regression_soc_correction(dp_prius):
    """DP runs to several final SOCs lie on a line; its intercept is the CS fuel."""
    runs = [ems.DynamicProgramming(soc_points=201, control_points=51).solve(
        ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6, soc_final=f)) for f in (0.52, 0.56, 0.64, 0.68)]
    fit = soc_correction.regression(runs)
    assert fit["r2"] > 0.99
    assert fit["intercept_g"] == pytest.approx(dp_prius.fuel_g, rel=0.01)
    assert 0.2 < fit["marginal_efficiency"] < 0.45
    with pytest.raises(ValueError, match="at least two runs"):
        soc_correction.regression(runs[:1])


def test_conventional_car_has_no_battery_terms():
    p = ems.Problem(vehicle="reference_car", cycle="ECE")
    r = ems.DynamicProgramming().solve(p)
    assert r.success and r.battery_energy_J == 0.0
    assert r.soc_corrected_fuel() == r.fuel_g
    direct = models.evaluate_trajectory(models.load_vehicle("reference_car"), cycles.load("ECE"), {}, 0.6)
    assert r.fuel_g == pytest.approx(direct.fuel_g)


@pytest.mark.slow
def test_stored_energy_is_what_the_soc_measures(dp_prius):
    """sum eta V_m I dt = 3600 Q sum V_m,k (SOC_k - SOC_k+1), V_m,k the open-circuit voltage's
    mean over step k (linear in the OCV table's segment at SOC_k), to rounding; and to the
    trapezoid of the OCV itself within what steps across the table's breakpoints change."""
    r = dp_prius
    b = r.problem.vehicle.battery
    soc = r.soc
    s_tab, v_tab = b.soc_tables()[:2]
    j = np.clip(np.searchsorted(s_tab, soc[:-1], side="right") - 1, 0, s_tab.size - 2)
    slope = (v_tab[j + 1] - v_tab[j]) / (s_tab[j + 1] - s_tab[j])
    v_mean = b.ocv(soc[:-1]) + 0.5 * slope * (soc[1:] - soc[:-1])
    q = 3600.0 * b.capacity_Ah
    assert r.battery_energy_J == pytest.approx(q * float(np.sum(v_mean * (soc[:-1] - soc[1:]))), rel=1e-9, abs=1e-6)
    trapezoid = q * float(np.sum(0.5 * (b.ocv(soc[:-1]) + b.ocv(soc[1:])) * (soc[:-1] - soc[1:])))
    assert r.battery_energy_J == pytest.approx(trapezoid, rel=1e-4)
    e = r.energy()
    assert e["battery_coulombic_loss_J"] > 0  # charging with eta_c = 0.905 loses energy
    assert e["battery_chemical_power_J"] == pytest.approx(e["battery_stored_power_J"] - e["battery_coulombic_loss_J"])


@pytest.mark.slow
def test_forward_result_soc_correction_by_hand():
    """The forward run's SOC-corrected fuel is fuel + dE / (eta LHV) with the backward run's
    efficiency; at zero battery energy it is the fuel itself."""
    import ems
    from ems.soc_correction import ELECTRICAL_PATH_EFFICIENCY, mean_engine_efficiency

    fwd = ems.validate(ems.DynamicProgramming(), ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6))
    de = fwd.run.books["battery_stored_power_J"]
    eta = mean_engine_efficiency(fwd.backward) * ELECTRICAL_PATH_EFFICIENCY
    lhv = fwd.backward.problem.vehicle.engine.lhv_J_per_g
    assert fwd.battery_energy_J == de
    assert fwd.soc_corrected_fuel() == pytest.approx(fwd.fuel_g + de / (eta * lhv), rel=1e-12)
    b = fwd.backward.soc_corrected_fuel(eta)
    assert fwd.soc_corrected_fuel_error == pytest.approx((fwd.fuel_g + de / (eta * lhv) - b) / b, rel=1e-12)
    assert "soc_corrected_fuel_error [-]" in fwd.summary()


def test_a_final_soc_variant_shares_the_tables_and_checks_its_target():
    base = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    t = base.table(11)
    other = base.with_final_soc(0.55)
    assert other.soc_final == 0.55 and other.soc_init == 0.6 and other.final_window == pytest.approx((0.549, 0.551))
    assert other.table(11) is t and other.demand is base.demand
    dp = ems.DynamicProgramming(soc_points=101, control_points=11).solve(other)
    assert dp.soc_final == pytest.approx(0.55, abs=1e-3)
    with pytest.raises(ems.ProblemError, match="soc_final = 0.95 lies outside|final SOC window"):
        base.with_final_soc(0.95)
