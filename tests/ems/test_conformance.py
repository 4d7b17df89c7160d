"""Conformance suite: every registered strategy on every vehicle (ECE, short).

SOC stays in its window, the energy books close, results are deterministic and picklable,
settings are not mutated, the conventional car gives identical fuel under every strategy,
and no strategy beats dynamic programming at the same final SOC beyond the grid tolerance.
"""
import copy
import pickle

import numpy as np
import pytest

import ems
import models
from models.components.supercapacitor import Supercapacitor

pytestmark = pytest.mark.slow  # every strategy on every vehicle, DP at fine grids, full cycles

VEHICLES = models.vehicle_names()
STRATEGIES = ems.strategy_names()
CYCLE = "ECE"


@pytest.fixture(scope="module")
def problems():
    return {v: ems.Problem(vehicle=v, cycle=CYCLE, soc_init=0.6) for v in VEHICLES}


@pytest.fixture(scope="module")
def results(problems):
    return {(s, v): ems.strategy(s).solve(problems[v]) for s in STRATEGIES for v in VEHICLES}


@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("name", STRATEGIES)
def test_feasible_in_window_and_books_close(results, name, vehicle):
    r = results[(name, vehicle)]
    assert r.success, r.message
    assert r.strategy == name and r.computation_time_s > 0
    b = r.problem.vehicle.battery
    if b is not None:
        assert np.all(r.soc >= b.soc_min - 1e-9) and np.all(r.soc <= b.soc_max + 1e-9)
    assert abs(r.energy()["relative_residual"]) < 1e-9
    s = r.summary()
    assert s["strategy"] == name and np.isfinite(s["fuel [L/100km]"])
    assert len(r.timeseries) == r.problem.n_steps


@pytest.mark.parametrize("name", STRATEGIES)
def test_deterministic_picklable_and_settings_untouched(problems, results, name):
    settings = ems.strategy(name).settings
    given = copy.deepcopy(settings)
    strat = ems.strategy(name, **given)
    problem = problems["prius"]
    again = strat.solve(problem)
    first = results[(name, "prius")]
    assert again.fuel_g == first.fuel_g and again.soc_final == first.soc_final
    assert again.timeseries.equals(first.timeseries)
    assert given == settings and strat.settings == settings  # nothing mutated
    out = strat.settings
    out["__probe__"] = 1  # a copy: changing it does not reach the strategy
    assert "__probe__" not in strat.settings
    back = pickle.loads(pickle.dumps(again))
    assert back.fuel_g == again.fuel_g and back.summary()["soc_final [-]"] == again.soc_final
    assert pickle.loads(pickle.dumps(strat)).settings == settings


def test_conventional_car_same_fuel_under_every_strategy(results):
    fuels = {s: results[(s, "reference_car")].fuel_g for s in STRATEGIES}
    ref = fuels["dp"]
    assert all(f == pytest.approx(ref, rel=1e-12) for f in fuels.values()), fuels


@pytest.mark.parametrize("vehicle", [v for v in VEHICLES if v != "reference_car"])
def test_dp_is_the_lower_bound(problems, results, vehicle):
    """DP solved to each strategy's own final SOC (the default window, +-0.001 around it) uses
    no more fuel at equal battery energy (both SOC-corrected with DP's efficiency), within
    1 % and a fifth of an engine start: DP at 3201 SOC points x 201 controls; the other
    strategies may use off-grid controls, and the ECE's hybrids burn only 0.5-1.6 g.
    (A window of +-0.0002 is too narrow for a cycle that ends with 50 s of engine-off drift:
    in electric drive the SOC path is fixed, so only a band as wide as the window ends in it
    at no fuel, and the cost-to-go's linear interpolation erodes that band step by step;
    measured on the series HEV against the thermostat, 1.44 g: DP 1.46 g at 3201 x 201, but
    1.94 g with an extra start at 12801 x 201.)"""
    for name in STRATEGIES:
        if name == "dp":
            continue
        r = results[(name, vehicle)]
        p = ems.Problem(vehicle=vehicle, cycle=CYCLE, soc_init=0.6, soc_final=r.soc_final)
        dp = ems.DynamicProgramming(soc_points=3201, control_points=201).solve(p)
        assert dp.success, dp.message
        eff = ems.soc_correction.mean_engine_efficiency(dp) * ems.soc_correction.ELECTRICAL_PATH_EFFICIENCY
        start = p.vehicle.engine.start_fuel_g
        ours, theirs = dp.soc_corrected_fuel(eff), r.soc_corrected_fuel(eff)
        assert ours <= theirs * 1.01 + 0.2 * start, (name, ours, theirs, dp.fuel_g, r.fuel_g)


#: the battery hybrids: ECMS with one equivalence factor cannot keep a supercapacitor's 238 Wh
#: inside its window where the cycle asks more than the genset gives (series_hev_supercap on
#: the NEDC: infeasible at t = 1100 s, where DP has charged ahead; README, "supercapacitor")
BATTERY_HYBRIDS = [v for v in VEHICLES if v != "reference_car"
                   and not isinstance(models.load_vehicle(v).battery, Supercapacitor)]


@pytest.mark.parametrize("cycle", ["NEDC", "WLTC3b"])
@pytest.mark.parametrize("vehicle", BATTERY_HYBRIDS)
def test_tuned_ecms_within_4_percent_of_dp(vehicle, cycle):
    """Full cycles, both charge-sustaining to SOC 0.6 +- 0.001 (default problem). The
    Insight's DP on 1601 SOC points: its 0.94 kWh pack moves the SOC by less than one of the
    default grid's 401 cells in most seconds, and the interpolated cost-to-go then costs DP
    0.3 % on the NEDC (223.0 g at 401 points, 222.7 at 801, 222.3 at 1601). A constant factor
    leaves 0-3.7 % to DP (measured: the NHW20 on the NEDC the most, 3.66 %, the parallel HEV
    3.09 %; at the full-charge coulombic efficiency 0.905 the parallel HEV's was 2.0 %). Where
    the Insight has no gear schedule ECMS drives the shift rule's gears and DP chooses them
    (5.5 % apart on the WLTC 3b): ECMS is held to DP in the shift rule's gears there (its engine
    power alone, ``decide_gear=False``; ECMS decides the brake share besides)."""
    p = ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6)
    dp = ems.DynamicProgramming(soc_points=1601 if vehicle == "insight" else 401).solve(p)
    ecms = ems.ECMS().solve(p)
    if vehicle in ("series_hev", "series_hev_hybrid_storage") and cycle == "WLTC3b":  # (its converter off)
        # at t = 1540 s (35.2 kW at the wheels) the motor asks more of the bus than the genset's
        # 25.8 kW and the battery's 14.7 kW (at its best SOC, within its voltage window) give
        assert dp.status == ecms.status == "cycle_infeasible" and "at t = 1540 s" in dp.message
        return
    assert dp.status == ecms.status == "ok", (dp.message, ecms.message)
    assert dp.fuel_g <= ecms.fuel_g * 1.002  # DP is the optimum (0.2 %: grids and the SOC window)
    if vehicle == "insight" and cycle != "NEDC":
        dp = ems.DynamicProgramming(soc_points=1601, decide_gear=False).solve(p)
        assert dp.status == "ok", dp.message
    assert ecms.fuel_g <= 1.04 * dp.fuel_g
