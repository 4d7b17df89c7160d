"""The generic DP core against exhaustive search."""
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
