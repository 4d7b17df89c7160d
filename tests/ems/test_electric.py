"""The driver's electric-mode button (ems.electric): where it is pressed, checked input, and
what every strategy does with it."""
import numpy as np
import pytest

import cycles
import ems
from ems.electric import ELECTRIC_REQUEST, forbidden, requested_steps, table_limits

RAMP = cycles.Cycle("ramp", np.arange(11.0), np.array([0, 2, 4, 6, 8, 10, 10, 10, 5, 0, 0], dtype=float))


def test_where_the_button_is_pressed_by_time_distance_and_speed():
    assert requested_steps({"time_s": [[2, 5]]}, RAMP).tolist() == [False, False, True, True, True] + [False] * 5
    assert requested_steps({"time_s": [[0, 1], [9, 20]]}, RAMP).tolist() == [True] + [False] * 8 + [True]
    # distance at each interval's start: 0, 1, 4, 9, 16, 25, 35, 45, 52.5, 55 m
    assert requested_steps({"distance_km": [[0.004, 0.03]]}, RAMP).tolist() == [False, False, True, True, True, True]\
        + [False] * 4
    # mean speed of each interval [m/s]: 1 3 5 7 9 10 10 7.5 2.5 0 -> below 25.2 km/h = 7 m/s
    assert requested_steps({"below_kmh": 25.2}, RAMP).tolist() == [True, True, True, False, False, False, False,
                                                                   False, True, True]


@pytest.mark.parametrize("request_, message", [
    ({"when": [[0, 1]]}, "give one of"),
    ({"time_s": [[5, 2]]}, "start < end"),
    ({"time_s": "soon"}, "windows"),
    ({"time_s": [[20, 30]]}, "inside the cycle"),
    ({"below_kmh": -3}, "speed > 0"),
    ({"time_s": [[0, 5]], "soc_reserve": 0.95}, "soc_reserve = 0.95 must lie in the SOC window"),
])
def test_a_bad_request_is_refused_when_the_problem_is_made(request_, message):
    with pytest.raises(ems.ProblemError, match=message):
        ems.Problem(vehicle="prius", cycle=RAMP, electric_request=request_)


def test_the_engine_is_forbidden_only_where_electric_drive_can_give_the_demand():
    on = np.array([[False, True, True], [False, True, True], [False, True, True]])
    inf = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0]])
    bus = np.array([[10e3, 5e3, 0.0], [10e3, 5e3, 0.0], [30e3, 5e3, 0.0]])
    ban = forbidden(on, inf, bus, 20e3, -20e3)
    # row 0: electric drive works: the engine is forbidden; row 1: the powertrain cannot drive
    # electrically; row 2: the battery cannot give 30 kW: the engine may run
    assert ban.tolist() == [[False, True, True], [False, False, False], [False, False, False]]


@pytest.fixture(scope="module")
def pair():
    base = ems.Problem(vehicle="prius", cycle="ECE")
    ev = ems.Problem(vehicle="prius", cycle="ECE", electric_request={"time_s": [[40, 120]]})
    return base, ev


@pytest.mark.slow
def test_dp_keeps_the_engine_off_where_it_can_and_pays_for_it(pair):
    base, ev = pair
    s = dict(soc_points=201, control_points=41)
    r0, r1 = ems.strategy("dp", **s).solve(base), ems.strategy("dp", **s).solve(ev)
    assert r1.success
    table = ev.table(41)
    limits = table_limits(ev.vehicle.battery)
    on = r1.timeseries["engine_on [-]"].to_numpy() > 0
    for k in np.flatnonzero(ev.electric_steps & on):
        # the engine ran in the window only where no engine-off control was within the limits
        row_ok = (~table.engine_on[k]) & ((table.infeasible[k] & ~ELECTRIC_REQUEST) == 0)
        assert not np.any(row_ok & (table.bus_power_W[k] <= limits[0]) & (table.bus_power_W[k] >= limits[1])), k
    assert np.any(r0.timeseries["engine_on [-]"].to_numpy()[ev.electric_steps] > 0)  # it would have run there
    # a constraint cannot save fuel: the optimum over fewer controls (to the grid's interpolation)
    assert r1.fuel_g >= r0.fuel_g * (1 - 2e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["thermostat", "rules"])
def test_rule_strategies_drive_electrically_while_the_battery_allows(pair, name):
    base, ev = pair
    r = ems.strategy(name).solve(ev)
    ts = r.timeseries
    pressed = ev.electric_steps & (ts["soc [-]"].to_numpy() >= ev.electric_reserve_soc)
    modes = ts["mode_rule"].to_numpy()[pressed]
    on = ts["engine_on [-]"].to_numpy()[pressed] > 0
    assert np.all(np.isin(modes, ["electric_request", "forced"]))
    assert not np.any(on & (modes == "electric_request"))  # honoured: the engine off
    assert r.info["steps_electric_request [-]"] > 0
    outside = ~ev.electric_steps
    r0 = ems.strategy(name).solve(base)
    assert ts["mode_rule"].to_numpy()[outside][:40].tolist() == r0.timeseries["mode_rule"].to_numpy()[outside][:40]\
        .tolist()  # the same rule before the window


@pytest.mark.slow
def test_causal_controllers_keep_the_button_in_closed_loop(pair):
    base, ev = pair
    for name in ("ecms", "thermostat"):
        f0, f1 = ems.validate(ems.strategy(name), base), ems.validate(ems.strategy(name), ev)
        t = f1.timeseries["time [s]"].to_numpy()
        window = (t >= 40) & (t < 120)
        on0 = np.sum(f0.timeseries["engine_on [-]"].to_numpy()[window] > 0)
        on1 = np.sum(f1.timeseries["engine_on [-]"].to_numpy()[window] > 0)
        assert on1 <= on0, name
        assert f1.speed_error_max_kmh < 2.0, name  # the car still follows the cycle


@pytest.mark.slow
def test_dp_kernel_and_numpy_core_agree_with_the_button(pair):
    _, ev = pair
    kw = dict(soc_points=81, control_points=21, engine_state=False, boundary="none")
    a = ems.DynamicProgramming(backend="numba", **kw).backward(ev)
    b = ems.DynamicProgramming(backend="numpy", **kw).backward(ev)
    fa, fb = np.isfinite(a.cost_to_go), np.isfinite(b.cost_to_go)
    assert np.array_equal(fa, fb)
    assert np.allclose(a.cost_to_go[fa], b.cost_to_go[fb], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_dp_gives_way_below_the_reserve_on_a_long_window():
    # the whole city part of the WLTC 3b is more than the Prius's battery can drive: DP runs
    # the engine there only once the SOC has reached the button's reserve
    ev = ems.Problem(vehicle="prius", cycle="WLTC3b", electric_request={"time_s": [[0, 1022]]})
    r = ems.strategy("dp", soc_points=201, control_points=41).solve(ev)
    assert r.success, r.message
    ts = r.timeseries
    on = (ts["engine_on [-]"].to_numpy() > 0) & ev.electric_steps
    table = ev.table(41)
    limits = table_limits(ev.vehicle.battery)
    for k in np.flatnonzero(on):
        row_ok = (~table.engine_on[k]) & ((table.infeasible[k] & ~ELECTRIC_REQUEST) == 0)
        electric_possible = np.any(row_ok & (table.bus_power_W[k] <= limits[0]) & (table.bus_power_W[k] >= limits[1]))
        assert not electric_possible or ts["soc [-]"].iloc[k] < ev.electric_reserve_soc + 1e-9, k
