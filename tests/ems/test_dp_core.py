"""The generic DP core against exhaustive search."""
import itertools

import numpy as np
import pytest

from ems.dp import solve
from ems.dp.core import brute_force, interp_inf

W = np.array([0.3, -0.2, 0.5, 0.1])  # a time-varying disturbance


def grid_model(x, u, k):
    """State moves on the grid exactly (steps of 0.1), so DP must equal brute force exactly."""
    uu = u["u"]
    x_next = x + 0.1 * uu
    cost = (uu * 0.1 - W[k]) ** 2 + 0.05 * np.abs(uu)
    bad = np.broadcast_to(x_next > 0.85, np.broadcast(x, uu).shape)
    return x_next, cost, bad


def smooth_model(x, u, k):
    """Next state off the grid (nonlinear): DP approaches brute force as the grid is refined."""
    uu = u["u"]
    x_next = x + 0.07 * uu - 0.01 * x ** 2
    cost = np.exp(uu * 0.3) + (x - 0.5) ** 2 + W[k] * uu
    return x_next, cost, np.zeros(np.broadcast(x, uu).shape, bool)


def test_dp_equals_brute_force_on_grid_transitions():
    grid = np.round(np.arange(0.0, 1.0001, 0.1), 10)
    ug = {"u": [-2.0, -1.0, 0.0, 1.0, 2.0]}
    sol = solve(grid_model, grid, ug, 4, 0.5, x_final=(0.5, 0.5))
    best, xs, _ = brute_force(grid_model, ug, 4, 0.5, x_final=(0.5, 0.5))
    assert sol.success
    assert sol.cost == pytest.approx(best, abs=1e-12)
    assert sol.x[-1] == pytest.approx(0.5, abs=1e-12)
    assert sol.cells == 4 * grid.size * 5


def test_dp_two_controls_equals_brute_force():
    def model(x, u, k):
        x_next = x + 0.1 * u["a"] - 0.1 * u["b"]
        cost = (u["a"] - 0.4) ** 2 + 0.3 * u["b"] + W[k] * u["a"]
        return x_next, cost, np.zeros(np.broadcast(x, u["a"], u["b"]).shape, bool)

    grid = np.round(np.arange(-1.0, 1.0001, 0.1), 10)
    ug = {"a": [0.0, 1.0, 2.0], "b": [0.0, 1.0]}
    sol = solve(model, grid, ug, 3, 0.0, x_final=(0.1, 0.2))
    best, _, _ = brute_force(model, ug, 3, 0.0, x_final=(0.1, 0.2))
    assert sol.cost == pytest.approx(best, abs=1e-12)


def test_dp_converges_to_brute_force_off_grid():
    ug = {"u": np.linspace(-1, 1, 5)}
    best, _, _ = brute_force(smooth_model, ug, 4, 0.5, x_final=(0.4, 0.6))
    errs = []
    for n in (21, 201, 2001):
        sol = solve(smooth_model, np.linspace(0, 1, n), ug, 4, 0.5, x_final=(0.4, 0.6))
        assert sol.cost >= best - 1e-9  # the forward pass evaluates a real sequence: never below the optimum
        errs.append(sol.cost - best)
    assert errs[-1] < 1e-6


def test_infeasible_final_window_reports_failure():
    grid = np.round(np.arange(0.0, 1.0001, 0.1), 10)
    sol = solve(grid_model, grid, {"u": [-1.0, 0.0, 1.0]}, 2, 0.0, x_final=(0.9, 1.0))
    assert not sol.success and np.isinf(sol.cost)


def test_interp_keeps_infinity_infinite():
    g = np.array([0.0, 1.0, 2.0])
    v = np.array([1.0, np.inf, 3.0])
    out = interp_inf([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, -0.1], g, v)
    assert out[0] == 1.0 and out[4] == 3.0
    assert np.all(np.isinf(out[[1, 2, 3, 5, 6]]))


def test_bad_grid_and_x0():
    with pytest.raises(ValueError, match="x0 = 2"):
        solve(grid_model, np.linspace(0, 1, 11), {"u": [0.0]}, 2, 2.0)
    with pytest.raises(ValueError, match="increasing"):
        solve(grid_model, np.array([0.0, 0.0, 1.0]), {"u": [0.0]}, 2, 0.0)


def drift_model(x, u, k):
    """Off-grid transitions with a drift; the final window (0.6, 0.61) is narrower than a
    grid cell at coarse grids, which is where the treatments of the constraint differ."""
    uu = u["u"]
    x_next = x + 0.1 * uu - 0.013 - 0.02 * x * x
    cost = np.maximum(uu, 0) ** 1.5 + 0.1 * np.abs(uu)
    return x_next, cost, np.zeros(np.broadcast(x, uu).shape, bool)


DRIFT_U = {"u": np.linspace(-1, 2, 31)}


def test_boundary_line_beats_inf_and_penalty_on_coarse_grids():
    best, _, _ = brute_force(drift_model, DRIFT_U, 4, 0.5, x_final=(0.6, 0.61))
    for n in (11, 21):
        g = np.linspace(0, 1, n)
        line = solve(drift_model, g, DRIFT_U, 4, 0.5, x_final=(0.6, 0.61), boundary="line")
        none = solve(drift_model, g, DRIFT_U, 4, 0.5, x_final=(0.6, 0.61), boundary="none")
        pen = solve(drift_model, g, DRIFT_U, 4, 0.5, x_final=(0.6, 0.61), boundary="penalty")
        assert line.success and 0.6 - 1e-9 <= line.x[-1] <= 0.61 + 1e-9
        assert best - 1e-12 <= line.cost <= 1.05 * best  # within 5 % on a 0.1 / 0.05 grid
        assert not none.success  # one-cell conservatism: the window is lost entirely
        assert pen.cost - best > 3 * (line.cost - best)  # the leaked penalty distorts the policy
    g = np.linspace(0, 1, 51)
    assert solve(drift_model, g, DRIFT_U, 4, 0.5, x_final=(0.6, 0.61)).cost == pytest.approx(best, abs=1e-12)
    assert solve(drift_model, g, DRIFT_U, 4, 0.5, x_final=(0.6, 0.61), boundary="penalty").cost > best + 0.1


def test_boundary_lines_are_exact():
    """Following the extreme control from the boundary state lands exactly on the next one."""
    sol = solve(drift_model, np.linspace(0, 1, 21), DRIFT_U, 4, 0.5, x_final=(0.6, 0.61))
    b = sol.boundary
    for k in range(4):
        if np.isfinite(b.lo[k]):
            xn, _, _ = drift_model(np.asarray(b.lo[k]), {"u": DRIFT_U["u"]}, k)
            assert np.max(xn) == pytest.approx(b.lo[k + 1], abs=1e-12)
        if np.isfinite(b.hi[k]):
            xn, _, _ = drift_model(np.asarray(b.hi[k]), {"u": DRIFT_U["u"]}, k)
            assert np.min(xn) == pytest.approx(b.hi[k + 1], abs=1e-12)


def test_unreachable_window_is_named():
    sol = solve(drift_model, np.linspace(0, 1, 21), DRIFT_U, 2, 0.1, x_final=(0.9, 1.0))
    assert not sol.success
    assert "cannot be reached from x0 = 0.1" in sol.message


def test_two_states_equal_brute_force():
    def cart(x, u, k):
        p, v = x
        bad = np.zeros(np.broadcast(p, u["F"]).shape, bool)
        return (p + 0.5 * v, v + 0.5 * u["F"]), u["F"] ** 2 + 0.1 * W[k] * p, bad

    F = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    sol = solve(cart, (np.linspace(-0.5, 1.5, 17), np.linspace(-1.5, 1.5, 13)), {"F": F}, 4, (0.0, 0.0),
                x_final=((1.0, 1.0), (0.0, 0.0)))
    best = np.inf
    for seq in itertools.product(F, repeat=4):  # all 625 sequences
        p = v = c = 0.0
        for k, f in enumerate(seq):
            c += f * f + 0.1 * W[k] * p
            p, v = p + 0.5 * v, v + 0.5 * f
        if abs(p - 1.0) < 1e-9 and abs(v) < 1e-9:
            best = min(best, c)
    assert sol.cost == pytest.approx(best, abs=1e-12)
    assert sol.cells == 4 * 17 * 13 * 5
