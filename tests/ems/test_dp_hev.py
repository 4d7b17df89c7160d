"""HEV dynamic programming: compiled kernel against the numpy core, brute force, grid
convergence, engine state, infeasible targets and the causal policy."""
import numpy as np
import pytest

import cycles
import ems
from ems.dp import core
from ems.dp.hev import _boundary_model_numpy

pytestmark = pytest.mark.slow  # DP solves at fine grids


def short_cycle(n=6):
    """A few seconds of acceleration and cruise (1 s steps)."""
    t = np.arange(n + 1.0)
    v = np.minimum(t * 1.5, 6.0)
    return cycles.Cycle(name=f"short{n}", time_s=t, speed_mps=v)


@pytest.fixture(scope="module")
def prius_ece():
    return ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)


@pytest.mark.parametrize("boundary", ["line", "none"])
def test_compiled_kernel_equals_numpy_core(prius_ece, boundary):
    kw = dict(soc_points=81, control_points=21, engine_state=False, boundary=boundary)
    a = ems.DynamicProgramming(backend="numba", **kw).backward(prius_ece)
    b = ems.DynamicProgramming(backend="numpy", **kw).backward(prius_ece)
    fa, fb = np.isfinite(a.cost_to_go), np.isfinite(b.cost_to_go)
    assert np.array_equal(fa, fb)
    assert np.allclose(a.cost_to_go[fa], b.cost_to_go[fb], rtol=1e-9, atol=1e-9)
    if boundary == "line":
        for f in ("lo", "hi"):
            x, y = getattr(a.boundary, f), getattr(b.boundary, f)
            assert np.allclose(x, y, rtol=0, atol=1e-12, equal_nan=True)


def test_compiled_engine_state_equals_two_state_core(prius_ece):
    kw = dict(soc_points=61, control_points=15, engine_state=True, min_on_time_s=3.0, boundary="none")
    a = ems.DynamicProgramming(backend="numba", **kw).backward(prius_ece)
    b = ems.DynamicProgramming(backend="numpy", **kw).backward(prius_ece)
    assert a.n_modes == b.n_modes == 4  # off + on for 1, 2, >= 3 steps
    fa, fb = np.isfinite(a.cost_to_go), np.isfinite(b.cost_to_go)
    assert np.array_equal(fa, fb)
    assert np.allclose(a.cost_to_go[fa], b.cost_to_go[fb], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("engine_state", [False, True])
def test_threaded_and_serial_stages_agree_to_the_bit(prius_ece, monkeypatch, engine_state):
    """Small stages run on the calling thread alone, large ones on every thread
    (:data:`ems.dp.kernels.PARALLEL_STAGE_CELLS`): the same cost-to-go either way."""
    from ems.dp import kernels

    kw = dict(soc_points=81, control_points=21, engine_state=engine_state)
    runs = []
    for cells in (0, 10**12):  # every stage threaded, then none
        monkeypatch.setattr(kernels, "PARALLEL_STAGE_CELLS", cells)
        runs.append(ems.DynamicProgramming(backend="numba", **kw).backward(prius_ece).cost_to_go)
    assert np.array_equal(runs[0], runs[1])


def test_dp_equals_brute_force_on_a_few_steps():
    """Every control sequence of a 6-step problem (8 controls: 262144 sequences) through
    the exact battery model; DP at a fine SOC grid finds the same optimum (the optimum ends
    1.2e-5 above the final window's lower edge, which the grid must resolve: at 64001 points,
    6.3e-6 apart, DP finds a sequence 2.9 % dearer, at 100001 points the optimum; 64001 sufficed
    before the CVT's input shaft left the parts geared to the wheels)."""
    p = ems.Problem(vehicle="parallel_hev", cycle=short_cycle(6), soc_init=0.6, soc_window=(0.5995, 0.6))
    coarse = ems.DynamicProgramming(soc_points=1001, control_points=8, engine_state=False).solve(p)
    res = ems.DynamicProgramming(soc_points=100_001, control_points=8, engine_state=False).solve(p)
    table = p.table(8)
    model = _boundary_model_numpy(p, table)
    best, _, _ = core.brute_force(lambda x, u, k: _pick(model, x, u, k), {"j": np.arange(8)}, 6, 0.6,
                                  x_final=p.final_window)
    assert res.success
    assert coarse.info["dp_cost [g]"] >= best - 1e-9  # a real control sequence: never below the optimum
    assert res.info["dp_cost [g]"] == pytest.approx(best, abs=1e-6)
    # the exact backward evaluation books the same running fuel (plus start fuel, not optimised here)
    assert res.fuel_g - res.start_fuel_g == pytest.approx(best, abs=1e-6)


def _pick(model, x, u, k):
    """Model over the table columns ``u["j"]`` (brute force enumerates column indices)."""
    xn, cost, bad = model(np.asarray(x, float)[..., None], None, k)
    j = np.asarray(u["j"]).astype(int)

    def take(a):
        return np.take_along_axis(np.broadcast_to(a, xn.shape), j[..., None], axis=-1)[..., 0]

    return take(xn), take(cost), take(bad)


def test_grid_convergence():
    """Fuel settles as the SOC grid is refined (NEDC's urban part, prius): the last
    refinement moves it by less than 1 %, and no refinement raises it by more than 0.5 %
    (DP converges from above, in steps where a finer grid finds a pattern with one start
    fewer: 201 -> 401 points, -0.08 g of 30.4 g)."""
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    sizes = (51, 101, 201, 401, 801)
    fuel = [ems.DynamicProgramming(soc_points=n, control_points=41).solve(p).fuel_g for n in sizes]
    assert abs(fuel[-1] - fuel[-2]) < 0.01 * fuel[-1]
    assert all(b <= a * 1.005 for a, b in zip(fuel, fuel[1:])), dict(zip(sizes, fuel))


def test_start_penalty_is_booked_and_reduces_starts(prius_ece):
    free = ems.DynamicProgramming(soc_points=201, control_points=41, engine_state=False).solve(prius_ece)
    pen = ems.DynamicProgramming(soc_points=201, control_points=41, start_penalty_g=1.0).solve(prius_ece)
    assert pen.engine_starts < free.engine_starts
    run_fuel = pen.fuel_g - pen.start_fuel_g
    assert pen.info["dp_cost [g]"] == pytest.approx(run_fuel + 1.0 * pen.engine_starts, rel=1e-9)
    # with the vehicle's own start fuel, the DP objective is exactly the booked fuel
    own = ems.DynamicProgramming(soc_points=201, control_points=41).solve(prius_ece)
    assert own.info["dp_cost [g]"] == pytest.approx(own.fuel_g, rel=1e-9)


def test_minimum_on_time_holds():
    """Series HEV: its genset can run at low power at standstill, so it can honour a minimum
    on-time anywhere (the power split's engine cannot run unloaded at standstill: with a
    minimum on-time, an engine started just before a stop has no feasible control). At 401
    SOC points: at 201 (0.003 apart, wider than the +-0.001 final window) the six-mode DP finds
    no path into the window since the battery's voltage window is enforced, the two-mode one
    does (a limit of the boundary lines with mode states, left open)."""
    p = ems.Problem(vehicle="series_hev", cycle="ECE", soc_init=0.6)
    free = ems.DynamicProgramming(soc_points=401, control_points=41, engine_state=False).solve(p)
    res = ems.DynamicProgramming(soc_points=401, control_points=41, min_on_time_s=5.0).solve(p)
    assert res.success
    on = np.asarray(res.trajectory.operation.engine_on, bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    runs = edges[1::2] - edges[::2]
    assert runs.size > 0
    assert np.all(runs[:-1] >= 5) and (runs[-1] >= 5 or edges[-1] == on.size)
    free_on = np.asarray(free.trajectory.operation.engine_on, int)
    e = np.flatnonzero(np.diff(np.concatenate([[0], free_on, [0]])))
    assert np.any((e[1::2] - e[::2]) < 5)  # without the constraint, shorter runs occur


def test_unreachable_soc_target_says_why():
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.42, soc_final=0.79)
    res = ems.DynamicProgramming(soc_points=101, control_points=21).solve(p)
    assert not res.success and res.status == "no_solution"
    assert "final SOC window" in res.message and "initial SOC" in res.message
    assert np.isnan(res.fuel_g)


def test_soc_window_target_is_met():
    p = ems.Problem(vehicle="series_hev", cycle="ECE", soc_init=0.6, soc_window=(0.5, 0.55))
    res = ems.DynamicProgramming(soc_points=201, control_points=41).solve(p)
    assert res.success and 0.5 - 1e-9 <= res.soc_final <= 0.55 + 1e-9


def test_policy_from_cost_to_go_reproduces_the_forward_pass(prius_ece):
    dp = ems.DynamicProgramming(soc_points=201, control_points=41)
    res = dp.solve(prius_ece)
    controls = ems.run_policy(prius_ece, dp.controller(prius_ece))
    assert controls["engine_power_W"].shape == (prius_ece.n_steps,)
    again = dp._result(prius_ece, ems.Plan(controls), 0.0)
    assert again.fuel_g == pytest.approx(res.fuel_g, rel=1e-6)
    assert again.soc_final == pytest.approx(res.soc_final, abs=1e-6)


@pytest.mark.parametrize("min_on", [0.0, 3.0])
def test_compiled_lookahead_equals_the_boundary_line_interpolation(prius_ece, min_on):
    """The causal policy's look-ahead (compiled, on the cost-to-go extended by the boundary
    lines) gives the cost of the boundary-line interpolation (:func:`ems.dp.core.interp_boundary`)
    for every control, engine mode and step: the same values to 1e-9 g, infinite at the same
    controls; with the engine state, and with held on-modes (a minimum on-time)."""
    tabs = ems.DynamicProgramming(soc_points=101, control_points=21, min_on_time_s=min_on).backward(prius_ece)
    assert tabs.extended is not None and tabs.n_modes > 1
    table, rng, finite = tabs.table, np.random.default_rng(1), 0
    for k in range(0, prius_ece.n_steps, 7):
        for mode in range(tabs.n_modes):
            soc = rng.uniform(0.55, 0.65, table.n_controls)
            feasible = (table.infeasible[k] == 0) & (rng.random(table.n_controls) > 0.1)
            a = tabs.lookahead(k, mode, soc, table.fuel_g[k], feasible, table.engine_on[k])
            b = tabs._lookahead_numpy(k, mode, soc, table.fuel_g[k], feasible, table.engine_on[k])
            assert np.array_equal(np.isfinite(a), np.isfinite(b)), (k, mode)
            assert np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=0, atol=1e-9)
            finite += int(np.isfinite(a).sum())
    assert finite > 1000


def test_settings_are_validated():
    with pytest.raises(ems.SettingsError, match="soc_points"):
        ems.DynamicProgramming(soc_points=3)
    with pytest.raises(ems.SettingsError, match="unknown setting"):
        ems.DynamicProgramming(soc_grid=3)
    with pytest.raises(ems.SettingsError, match="backend"):
        ems.DynamicProgramming(backend="cuda")


def test_coarse_grids_stay_feasible_near_the_soc_window():
    """Standstill drains the battery by far less than a grid cell per step; without the
    boundary line on the SOC window's edge, the conservative rule loses one cell per step
    and a 51-point grid finds nothing on the ECE. With it the coarse grid comes close to the
    fine one, from above, by less than a cell's worth of fuel: a cell of 0.008 SOC holds 53 kJ
    (4.3 g of fuel at 29 % efficiency; measured 2.2 g above the fine grid's 30.4 g)."""
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    coarse = ems.DynamicProgramming(soc_points=51, control_points=41).solve(p)
    fine = ems.DynamicProgramming(soc_points=801, control_points=41).solve(p)
    none = ems.DynamicProgramming(soc_points=51, control_points=41, boundary="none").solve(p)
    assert coarse.success and fine.success and not none.success
    b = p.vehicle.battery
    cell_J = 0.4 / 50 * 3600 * b.capacity_Ah * float(b.ocv(0.6))
    assert cell_J == pytest.approx(53e3, rel=0.05)
    assert 0.0 <= coarse.fuel_g - fine.fuel_g < cell_J / 0.29 / p.vehicle.engine.lhv_J_per_g


def test_boundary_lines_per_engine_mode_are_where_the_moves_say():
    """Each engine mode's lower (upper) line is the lowest (highest) SOC from which some
    control allowed from that mode still reaches the lower (upper) line of the mode it leads
    to (a start from the off mode with the engine's start energy on the bus): checked with the
    exact battery step just inside and just outside each line, at every sample where it is
    active (Prius, ECE)."""
    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    tabs = ems.DynamicProgramming(soc_points=201, control_points=41).backward(p)
    assert tabs.n_modes == 2
    t, b, bat = tabs.table, tabs.boundary, p.vehicle.battery
    start = p.start_power_W
    checked = 0
    for k in range(p.n_steps):
        on = np.asarray(t.engine_on[k], bool)
        nxt = np.where(on, 1, 0)  # (no minimum on-time: both modes may switch off)
        for m in range(2):
            bus = t.bus_power_W[k] + (start[k] * on if m == 0 else 0.0)
            for sense, line in ((+1, b.lo), (-1, b.hi)):
                x = line[k, m]
                if not (np.isfinite(x) and np.isfinite(line[k + 1]).all()):
                    continue
                target = line[k + 1][nxt]
                ok = t.infeasible[k] == 0
                assert _reaches(bat, x + sense * 1e-7, bus, t.dt_s[k], ok, sense, target), (k, m, sense)
                assert not _reaches(bat, x - sense * 1e-6, bus, t.dt_s[k], ok, sense, target), (k, m, sense)
                checked += 1
    assert checked > 40


def _reaches(battery, x, bus, dt, ok, sense, target):
    """Whether some control with ``ok`` reaches ``target`` (per control) from SOC ``x``:
    at or above it (``sense`` +1), at or below it (-1), by the exact battery step."""
    st = battery.step(x, bus, dt)
    return bool(np.any(ok & st.feasible & (sense * (st.soc_next - target) >= -1e-10)))
