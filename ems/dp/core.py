"""Generic dynamic programming over a one-dimensional state grid (in the spirit of DPM).

Problem: minimise ``sum_k g_k(x_k, u_k)`` subject to ``x_{k+1} = f_k(x_k, u_k)``, ``x_0`` given,
``x_N`` in a final window ``[lo, hi]``, controls from a grid (the Cartesian product of one
grid per control), and whatever the model declares infeasible.

The model is one vectorised function ``model(x, u, k) -> (x_next, stage_cost, infeasible)``:
``x`` an array of states, ``u`` a dict of control arrays broadcasting against it, ``k`` the
step (so time-varying disturbances are the model's to look up).

Backward recursion on the grid ``X``: ``J_N(x) = 0`` inside the final window and ``+inf``
outside; ``J_k(x) = min_u [g_k(x, u) + J_{k+1}(f_k(x, u))]`` with ``J_{k+1}`` interpolated
linearly between grid points. Infeasibility is carried as a true ``+inf`` (never a large
finite number), so it cannot leak into feasible neighbours through the interpolation as a
finite penalty would; a next state between a feasible and an infeasible grid point is
treated as infeasible (conservative, converging with the grid). The forward pass then
simulates the optimal policy from the exact (not gridded) ``x_0``, re-evaluating the
model at the exact state each step with a one-step look-ahead on ``J_{k+1}``.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DPSolution:
    """Result of :func:`solve`.

    Attributes
    ----------
    cost : float
        Total cost of the forward trajectory (inf when no feasible trajectory exists).
    x : numpy.ndarray
        State trajectory, length ``n_steps + 1`` (exact, not gridded).
    u : dict of numpy.ndarray
        Control trajectories, length ``n_steps`` each.
    cost_to_go : numpy.ndarray
        ``J_k`` on the state grid, shape ``(n_steps + 1, len(x_grid))``.
    x_grid : numpy.ndarray
    cells : int
        Number of (state, control) pairs evaluated in the backward pass.
    """

    cost: float
    x: np.ndarray
    u: dict
    cost_to_go: np.ndarray
    x_grid: np.ndarray
    cells: int

    @property
    def success(self) -> bool:
        return bool(np.isfinite(self.cost))


def interp_inf(xq, grid, values) -> np.ndarray:
    """Linear interpolation of ``values`` on ``grid`` that keeps ``+inf`` as infinite and
    gives ``+inf`` outside the grid (no extrapolation)."""
    xq = np.asarray(xq, dtype=float)
    n = grid.size
    i = np.clip(np.searchsorted(grid, xq, side="right") - 1, 0, n - 2)
    w = (xq - grid[i]) / (grid[i + 1] - grid[i])
    a, b = values[i], values[i + 1]
    with np.errstate(invalid="ignore"):
        out = np.where(w <= 0, a, np.where(w >= 1, b, (1 - w) * a + w * b))
    outside = (xq < grid[0] - 1e-12 * (1 + abs(grid[0]))) | (xq > grid[-1] + 1e-12 * (1 + abs(grid[-1])))
    return np.where(outside | np.isnan(xq), np.inf, out)


def control_mesh(u_grids: dict) -> dict:
    """Cartesian product of per-control grids, as flat arrays of equal length."""
    names = list(u_grids)
    mesh = np.meshgrid(*[np.asarray(u_grids[n], dtype=float) for n in names], indexing="ij")
    return {n: m.ravel() for n, m in zip(names, mesh)}


def solve(model, x_grid, u_grids: dict, n_steps: int, x0: float, x_final=(-np.inf, np.inf)) -> DPSolution:
    """Solve a one-state optimal control problem by dynamic programming.

    Parameters
    ----------
    model : callable
        ``model(x, u, k) -> (x_next, stage_cost, infeasible)`` on broadcast arrays.
    x_grid : array_like
        Increasing state grid.
    u_grids : dict of str to array_like
        One grid per control; the solver searches their Cartesian product.
    n_steps : int
        Number of stages ``N``.
    x0 : float
        Initial state (exact).
    x_final : (float, float)
        Window for the final state.

    Returns
    -------
    DPSolution

    Examples
    --------
    Reach x = 1 from x = 0 in 4 steps of u in {0, 0.25, 0.5}, paying u^2 per step:

    >>> import numpy as np
    >>> from ems.dp import solve
    >>> sol = solve(lambda x, u, k: (x + u["u"], u["u"] ** 2, np.zeros(np.broadcast(x, u["u"]).shape, bool)),
    ...             np.linspace(0, 2, 9), {"u": [0.0, 0.25, 0.5]}, 4, 0.0, x_final=(1.0, 1.0))
    >>> float(sol.cost)
    0.25
    """
    grid = np.asarray(x_grid, dtype=float)
    if grid.ndim != 1 or grid.size < 2 or np.any(np.diff(grid) <= 0):
        raise ValueError(f"x_grid must be an increasing 1-D grid of at least 2 points, got shape {grid.shape}")
    if not grid[0] <= x0 <= grid[-1]:
        raise ValueError(f"x0 = {x0} lies outside the state grid [{grid[0]}, {grid[-1]}]")
    lo, hi = x_final
    if lo > hi or hi < grid[0] or lo > grid[-1]:
        raise ValueError(f"final window [{lo}, {hi}] does not meet the state grid [{grid[0]}, {grid[-1]}]")
    U = control_mesh(u_grids)
    J = np.full((n_steps + 1, grid.size), np.inf)
    tol = 1e-12 * (1 + np.abs(grid))
    J[n_steps] = np.where((grid >= lo - tol) & (grid <= hi + tol), 0.0, np.inf)
    Xc = grid[:, None]
    Uc = {n: v[None, :] for n, v in U.items()}
    for k in range(n_steps - 1, -1, -1):
        x_next, cost, bad = model(Xc, Uc, k)
        total = np.where(bad, np.inf, cost + interp_inf(x_next, grid, J[k + 1]))
        J[k] = np.min(total, axis=1)
    x = np.empty(n_steps + 1)
    x[0] = x0
    u_traj = {n: np.full(n_steps, np.nan) for n in U}
    total_cost = 0.0
    for k in range(n_steps):
        x_next, cost, bad = model(np.asarray(x[k]), U, k)
        x_next, cost, bad = np.broadcast_arrays(x_next, cost, bad)
        total = np.where(bad, np.inf, cost + interp_inf(x_next, grid, J[k + 1]))
        j = int(np.argmin(total))
        if not np.isfinite(total[j]):
            x[k + 1:] = np.nan
            total_cost = np.inf
            break
        for n in U:
            u_traj[n][k] = U[n][j]
        total_cost += float(cost[j])
        x[k + 1] = float(x_next[j])
    if np.isfinite(total_cost) and not (lo - 1e-9 <= x[-1] <= hi + 1e-9):
        total_cost = np.inf
    n_u = next(iter(U.values())).size if U else 1
    return DPSolution(cost=total_cost, x=x, u=u_traj, cost_to_go=J, x_grid=grid, cells=n_steps * grid.size * n_u)


def brute_force(model, u_grids: dict, n_steps: int, x0: float, x_final=(-np.inf, np.inf)):
    """Exhaustive search over all control sequences (for tests on tiny problems).

    Returns ``(cost, x_trajectory, control_sequence)`` of the best feasible sequence.
    """
    U = control_mesh(u_grids)
    n_u = next(iter(U.values())).size
    best = (np.inf, None, None)
    for seq in itertools.product(range(n_u), repeat=n_steps):
        x, c, xs = float(x0), 0.0, [float(x0)]
        for k, j in enumerate(seq):
            xn, g, bad = model(np.asarray(x), {n: U[n][j] for n in U}, k)
            if bool(bad):
                c = np.inf
                break
            c += float(g)
            x = float(xn)
            xs.append(x)
        if np.isfinite(c) and x_final[0] - 1e-9 <= x <= x_final[1] + 1e-9 and c < best[0]:
            best = (c, np.array(xs), [U[n][j] for j in seq for n in U])
    return best
