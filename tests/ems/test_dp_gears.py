"""The gear as a state of dynamic programming for a manual gearbox (ems.dp.gears): a change costs
its shift (models.shift) from the gear engaged before (issue 13, items 1 and 8)."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

import cycles
import ems
from ems.errors import SettingsError
from models import shift


def short_problem():
    """The Insight over 3 s in motion (accelerating, then braking), a wide final window."""
    cyc = cycles.Cycle("short", np.arange(5.0), [8.0, 9.5, 10.5, 9.0, 9.0])
    return ems.Problem(vehicle="insight", cycle=cyc, soc_init=0.6, soc_window=(0.59, 0.61))


def brute_force(problem, table, with_shifts=True):
    """The least fuel over every control sequence (no engine state: no start costs), the
    battery stepped exactly, each control on its shift rows where its gear differs from the
    one before (at the first interval none is engaged before), on its own row where that shift
    is forced and only the own row is feasible (models.shift.quick): ``(fuel [g], sequence)``."""
    b = problem.vehicle.battery
    pt = problem.vehicle.powertrain
    w = np.asarray(problem.demand.steps.wheel_speed_rad_s, dtype=float)
    n, n_u = table.fuel_g.shape
    gear = np.rint(table.controls["gear"]).astype(int)
    seqs = np.array(list(itertools.product(range(n_u), repeat=n)))
    soc = np.full(len(seqs), problem.soc_init)
    fuel = np.zeros(len(seqs))
    ok = np.ones(len(seqs), bool)
    for k in range(n):
        j = seqs[:, k]
        sh = (gear[j] != gear[seqs[:, k - 1]]) if (k > 0 and with_shifts) else np.zeros(len(seqs), bool)
        if k > 0 and with_shifts:
            forced = shift.forced(pt, w[k], gear[seqs[:, k - 1]])
            sh &= ~(forced & (table.shift["infeasible"][k, j] != 0) & (table.infeasible[k, j] == 0))
        src = table.shift if with_shifts else None
        bus = np.where(sh, src["bus_power_W"][k, j], table.bus_power_W[k, j]) if src else table.bus_power_W[k, j]
        f = np.where(sh, src["fuel_g"][k, j], table.fuel_g[k, j]) if src else table.fuel_g[k, j]
        inf = np.where(sh, src["infeasible"][k, j], table.infeasible[k, j]) if src else table.infeasible[k, j]
        st = b.step(soc, bus, table.dt_s[k])
        ok &= (inf == 0) & st.feasible
        soc = np.where(ok, st.soc_next, soc)
        fuel += f
    lo, hi = problem.final_window
    ok &= (soc >= lo) & (soc <= hi)
    i = int(np.argmin(np.where(ok, fuel, np.inf)))
    return float(fuel[i]), seqs[i]


def test_dp_with_the_gear_state_is_the_brute_force_optimum():
    """Over 3 intervals and 30 controls (3 loads x 5 gears x 2 brake shares: 27,000
    sequences), DP's plan costs what the least-fuel sequence costs (to its SOC grid's
    interpolation), and that optimum depends on the shifts: without their cost it is lower."""
    p = short_problem()
    dp = ems.DynamicProgramming(soc_points=2001, control_points=3, engine_state=False)
    r = dp.solve(p)
    assert r.success
    table = p.table(3)
    assert table.shift is not None and table.n_controls == 30
    bf, seq = brute_force(p, table)
    assert r.info["dp_cost [g]"] == pytest.approx(bf, abs=2e-4)
    assert r.info["dp_cost [g]"] >= bf - 1e-9
    assert r.fuel_g == pytest.approx(r.info["dp_cost [g]"], rel=1e-12)  # the books have the shifts too
    free, _ = brute_force(p, table, with_shifts=False)
    assert free < bf - 1e-3


def test_dps_cost_is_what_the_backward_model_books():
    """On the UDDS's first 300 s the Insight's DP plan shifts in motion, and the backward
    model's books (each chosen gear change a shift) give DP's own cost to the round-off."""
    c = cycles.load("UDDS")
    cyc = cycles.Cycle("udds300", c.time_s[:301], c.speed_mps[:301])
    p = ems.Problem(vehicle="insight", cycle=cyc, soc_init=0.6)
    r = ems.DynamicProgramming(soc_points=201, control_points=21).solve(p)
    assert r.success
    assert r.trajectory.shifts > 5
    assert r.fuel_g == pytest.approx(r.info["dp_cost [g]"], rel=1e-12)  # (start fuel in both)
    assert r.info["engine_modes"] == 2 and r.info["gear_states"] == 5 + 1  # gears 0 (at rest) .. 5


def test_numpy_backend_has_no_gear_state():
    p = short_problem()
    with pytest.raises(SettingsError, match="gear state"):
        ems.DynamicProgramming(soc_points=201, control_points=3, backend="numpy").solve(p)


def test_the_outermost_boundary_line_of_the_candidates():
    """The lines of a gear state are the outermost of its candidates' (the lowest lower line,
    the highest upper line; NaN: unreachable, +-inf: inactive), each with the least cost of
    the candidates that have it; where every candidate's is NaN the line is NaN and its cost
    stays. Against a plain statement of that rule on random candidates."""
    from ems.dp.gears import _outermost

    rng = np.random.default_rng(3)
    for _ in range(500):
        n_p, n_e = int(rng.integers(1, 5)), int(rng.integers(1, 3))
        parts = [[rng.choice([0.4, 0.5, np.nan, -np.inf, np.inf], n_e) for _ in range(2)]
                 + [rng.choice([1.0, 2.0, np.nan], n_e) for _ in range(2)] for _ in range(n_p)]
        L = [np.full((2, n_e + 1), 7.0) for _ in range(4)]
        _outermost(L, 1, slice(1, 1 + n_e), parts)
        for e in range(n_e):
            for side, pick in ((0, min), (1, max)):
                xs = [p[side][e] for p in parts if not np.isnan(p[side][e])]
                if not xs:
                    assert np.isnan(L[side][1, 1 + e]) and L[side + 2][1, 1 + e] == 7.0
                    continue
                best = pick(xs)
                costs = [p[side + 2][e] for p in parts if p[side][e] == best and not np.isnan(p[side + 2][e])]
                assert L[side][1, 1 + e] == best
                assert (np.isnan(L[side + 2][1, 1 + e]) if not costs else L[side + 2][1, 1 + e] == min(costs))
