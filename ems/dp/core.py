"""Generic dynamic programming over one or two gridded states (in the spirit of DPM,
Sundström and Guzzella 2009).

Problem: minimise ``sum_k g_k(x_k, u_k)`` subject to ``x_{k+1} = f_k(x_k, u_k)``, ``x_0`` given,
``x_N`` in a final window, controls from a grid (the Cartesian product of one grid per
control), and whatever the model declares infeasible.

The model is one vectorised function ``model(x, u, k) -> (x_next, stage_cost, infeasible)``:
``x`` an array of states (one state) or a tuple of two arrays (two states), ``u`` a dict of
control arrays broadcasting against it, ``k`` the step (time-varying disturbances
``w_k`` are the model's to look up by ``k``).

Backward recursion on the grid ``X``: ``J_N(x) = 0`` inside the final window and ``+inf``
outside; ``J_k(x) = min_u [g_k(x, u) + J_{k+1}(f_k(x, u))]`` with ``J_{k+1}`` interpolated
(linearly, bilinearly for two states). The forward pass then simulates the optimal policy
from the exact (not gridded) ``x_0``: at each step it evaluates the model at the exact state
over all controls and takes the best one-step look-ahead on ``J_{k+1}``.

Infeasibility and the final-state constraint (three treatments, ``boundary=``):

* ``"line"`` (default for one state): the boundary-line method of Sundström, Ambühl and
  Guzzella (2010, "On implementation of dynamic programming for optimal control problems
  with final state constraints", Oil & Gas Sci. Tech. 65(1)). Going backward from the final
  window, the lowest state ``x_lo(k)`` from which the window can still be reached (with the
  control that raises the state most) and the highest ``x_hi(k)`` are found exactly by a
  root search on the model, with their exact costs-to-go ``J_lo(k)``, ``J_hi(k)`` along
  them. Interpolating ``J_{k+1}`` in the grid cell that contains a boundary then uses the
  boundary point instead of the infeasible grid neighbour, and next states beyond a
  boundary are infeasible. No infinity or penalty enters a feasible cell, and the feasible
  region is resolved exactly instead of to one grid cell. Where a line leaves the grid,
  the grid's edge (a state constraint, such as the SOC window) takes its place; the line
  comes back where the edge stops being reachable (e.g. a slow drift towards the edge:
  without this, the conservative rule below loses one grid cell per step of drift).
* ``"none"``: infeasibility is a true ``+inf``; a next state between a feasible and an
  infeasible grid point is infeasible (conservative: the feasible set shrinks by up to
  one grid cell at each step near the constraint; converges with the grid).
* ``"penalty"``: the classic treatment, a large finite cost ``penalty`` for infeasibility;
  interpolation then leaks fractions of it into feasible neighbours (kept to show the
  artefact in the tests; not for use).

Two states: bilinear interpolation with the ``"none"`` treatment (a boundary line is a
curve per second-state value there; a discrete second state with the same final window,
as the HEV engine on/off state, is handled by the HEV client in :mod:`ems.dp.hev`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.jit import noalloc


@dataclass(frozen=True)
class Boundary:
    """Boundary lines of the final-state constraint (one state), per sample ``k = 0..N``.

    ``lo[k]``, ``hi[k]``: lowest and highest state from which the final window is
    reachable (``-inf`` / ``+inf`` where the line has left the grid: inactive);
    ``cost_lo[k]``, ``cost_hi[k]``: exact cost-to-go along them.
    """

    lo: np.ndarray
    hi: np.ndarray
    cost_lo: np.ndarray
    cost_hi: np.ndarray


@dataclass(frozen=True)
class DPSolution:
    """Result of :func:`solve`.

    Attributes
    ----------
    cost : float
        Total cost of the forward trajectory (inf when no feasible trajectory exists).
    x : numpy.ndarray
        State trajectory, shape ``(n_steps + 1,)`` (one state) or ``(n_steps + 1, 2)``
        (exact, not gridded).
    u : dict of numpy.ndarray
        Control trajectories, length ``n_steps`` each.
    cost_to_go : numpy.ndarray
        ``J_k`` on the state grid, shape ``(n_steps + 1, n_1[, n_2])``.
    x_grid : numpy.ndarray or tuple
    cells : int
        Number of (state, control) pairs evaluated in the backward pass.
    boundary : Boundary or None
    message : str
    """

    cost: float
    x: np.ndarray
    u: dict
    cost_to_go: np.ndarray
    x_grid: object
    cells: int
    boundary: Boundary | None = None
    message: str = ""

    @property
    def success(self) -> bool:
        return bool(np.isfinite(self.cost))


# -- interpolation ---------------------------------------------------------------------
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


def extend_with_boundary(grid, values, lo, cost_lo, hi, cost_hi) -> np.ndarray:
    """Grid values whose plain linear interpolation equals the boundary-line interpolation.

    In the cell that contains the lower boundary ``lo`` the grid neighbour below ``lo`` gets
    the value that continues the straight line through ``(lo, cost_lo)`` and the first grid
    point above; likewise at ``hi``; when both boundaries share one cell, both neighbours
    continue the line through the two boundary points. Interpolating the result (and
    calling states outside ``[lo, hi]`` infeasible) is the boundary-line interpolation.
    Inactive boundaries (``-inf`` / ``+inf``) change nothing.
    """
    out = np.empty(np.shape(values))
    extend_into(np.asarray(grid, dtype=float), np.asarray(values, dtype=float), float(lo), float(cost_lo), float(hi),
                float(cost_hi), out)
    return out


@noalloc
def extend_into(grid, values, lo, cost_lo, hi, cost_hi, out):
    """:func:`extend_with_boundary` into ``out`` (compiled: dynamic programming's stages)."""
    n = grid.size
    for i in range(n):
        out[i] = values[i]
    lo_on, hi_on = math.isfinite(lo), math.isfinite(hi)
    il = np.searchsorted(grid, lo, side="left") if lo_on else 0  # first grid point >= lo
    ih = np.searchsorted(grid, hi, side="right") - 1 if hi_on else n - 1  # last <= hi
    if lo_on and hi_on and il > ih:  # both boundaries inside one cell
        c = ih
        if 0 <= c < n - 1:
            slope = 0.0 if hi - lo < 1e-15 else (cost_hi - cost_lo) / (hi - lo)
            out[c] = cost_lo + slope * (grid[c] - lo)
            out[c + 1] = cost_lo + slope * (grid[c + 1] - lo)
        return
    if lo_on and 0 < il < n and grid[il] > lo:
        b = values[il]
        out[il - 1] = (np.inf if not math.isfinite(b) else
                       b + (cost_lo - b) * (grid[il] - grid[il - 1]) / (grid[il] - lo))
    if hi_on and 0 <= ih < n - 1 and grid[ih] < hi:
        a = values[ih]
        out[ih + 1] = (np.inf if not math.isfinite(a) else
                       a + (cost_hi - a) * (grid[ih + 1] - grid[ih]) / (hi - grid[ih]))


def interp_boundary(xq, grid, values, lo, cost_lo, hi, cost_hi) -> np.ndarray:
    """Interpolate the cost-to-go with the boundary lines (see :func:`extend_with_boundary`)."""
    xq = np.asarray(xq, dtype=float)
    ext = extend_with_boundary(grid, values, lo, cost_lo, hi, cost_hi)
    tol = 1e-12 * (1.0 + np.abs(xq))
    out = interp_inf(xq, grid, ext)
    return np.where((xq < lo - tol) | (xq > hi + tol), np.inf, out)


def interp2_inf(x1, x2, g1, g2, values) -> np.ndarray:
    """Bilinear interpolation on ``g1 x g2`` that keeps ``+inf`` infinite (a query touching
    an infinite corner with positive weight is infinite) and is ``+inf`` off the grid."""
    x1, x2 = np.broadcast_arrays(np.asarray(x1, float), np.asarray(x2, float))
    i = np.clip(np.searchsorted(g1, x1, side="right") - 1, 0, g1.size - 2)
    j = np.clip(np.searchsorted(g2, x2, side="right") - 1, 0, g2.size - 2)
    a = np.clip((x1 - g1[i]) / (g1[i + 1] - g1[i]), 0.0, 1.0)
    b = np.clip((x2 - g2[j]) / (g2[j + 1] - g2[j]), 0.0, 1.0)
    out = np.zeros(x1.shape)
    for di, wi in ((0, 1 - a), (1, a)):
        for dj, wj in ((0, 1 - b), (1, b)):
            w = wi * wj
            v = values[i + di, j + dj]
            out = out + np.where(w > 0, w * np.where(np.isfinite(v), v, 0.0), 0.0)
            out = np.where((w > 0) & ~np.isfinite(v), np.inf, out)
    tol1, tol2 = 1e-12 * (1 + np.abs(g1[[0, -1]])), 1e-12 * (1 + np.abs(g2[[0, -1]]))
    off = ((x1 < g1[0] - tol1[0]) | (x1 > g1[-1] + tol1[1]) | (x2 < g2[0] - tol2[0]) | (x2 > g2[-1] + tol2[1])
           | np.isnan(x1) | np.isnan(x2))
    return np.where(off, np.inf, out)


def control_mesh(u_grids: dict) -> dict:
    """Cartesian product of per-control grids, as flat arrays of equal length."""
    names = list(u_grids)
    mesh = np.meshgrid(*[np.asarray(u_grids[n], dtype=float) for n in names], indexing="ij")
    return {n: m.ravel() for n, m in zip(names, mesh)}


# -- boundary lines --------------------------------------------------------------------
def _extreme_move(model, x, U, k, sense):
    """``max_u f(x, u)`` (sense +1) or ``min_u`` (sense -1) over feasible controls at the
    scalar state ``x``: returns (next state, stage cost, control index) or (nan, nan, -1).
    A model with an ``extreme(x, k, sense)`` method answers this itself (a fast path)."""
    if hasattr(model, "extreme"):
        return model.extreme(float(x), k, sense)
    x_next, cost, bad = np.broadcast_arrays(*model(np.asarray(float(x)), U, k))
    ok = ~bad & np.isfinite(x_next) & np.isfinite(cost)
    if not np.any(ok):
        return np.nan, np.nan, -1
    score = np.where(ok, sense * x_next, -np.inf)
    j = int(np.argmax(score))
    return float(x_next[j]), float(cost[j]), j


def _boundary_state(model, U, k, target, sense, grid, iters=30):
    """State ``x`` at step ``k`` whose extreme move reaches ``target`` exactly.

    Solves ``r(x) = f_extreme(x) - target = 0``: first by secant steps started with slope 1
    from ``x = target`` (state equations of the form ``x + small change`` converge in two
    or three model calls), else by a secant search bracketed by the grid's edges. Returns
    ``(x, stage cost, control index)``; ``x = -inf * sense`` when even the grid's far edge
    reaches the target (the line is inactive) and ``nan`` when no grid state does.
    """
    lo_g, hi_g = grid[0], grid[-1]
    tol = 1e-13 * (1.0 + abs(target)) + 1e-13 * (hi_g - lo_g)

    def r(x):
        xn, c, j = _extreme_move(model, x, U, k, sense)
        return xn - target, c, j

    # fast path: secant from x = target with slope 1
    x0 = float(np.clip(target, lo_g, hi_g))
    r0, c0, j0 = r(x0)
    if np.isfinite(r0):
        if abs(r0) <= tol:
            return x0, c0, j0
        x1 = x0 - r0
        for _ in range(6):
            if not lo_g <= x1 <= hi_g:
                break
            r1, c1, j1 = r(x1)
            if not np.isfinite(r1):
                break
            if abs(r1) <= tol:
                return x1, c1, j1
            if r1 == r0:
                break
            x0, r0, x1 = x1, r1, x1 - r1 * (x1 - x0) / (r1 - r0)
    # robust path: bracket with the grid's edges (sense * r increases towards edge_near)
    edge_far, edge_near = (lo_g, hi_g) if sense > 0 else (hi_g, lo_g)

    def h(x):
        rv, c, j = r(x)
        return (sense * rv if np.isfinite(rv) else -np.inf), c, j

    h_far, _, _ = h(edge_far)
    if h_far >= 0:
        return -np.inf * sense, np.nan, -1
    h_near, c_near, j_near = h(edge_near)
    if h_near < 0:
        return np.nan, np.nan, -1
    a, ha, b, hb, cb, jb = edge_far, h_far, edge_near, h_near, c_near, j_near  # h(a) < 0 <= h(b)
    for _ in range(iters):
        x = b - hb * (b - a) / (hb - ha) if np.isfinite(ha) and hb != ha else 0.5 * (a + b)
        if not (min(a, b) < x < max(a, b)):
            x = 0.5 * (a + b)
        hx, c, jx = h(x)
        if hx >= 0:
            b, hb, cb, jb = x, hx, c, jx
            if hx <= tol:
                break
        else:
            a, ha = x, hx
    return b, cb, jb


@noalloc
def boundary_target(line_next, cost_next, grid_edge, value_edge):
    """Where the boundary line at step ``k`` must lead: the line at ``k + 1`` (``line_next``)
    with its cost, or, once the line has left the grid (``line_next`` infinite), the grid's
    edge ``grid_edge`` (a state constraint: the SOC window) with its grid cost-to-go
    ``value_edge`` while that is finite. Returns ``(found, target, cost)``; not found: the
    line stays inactive / unreachable (``line_next`` is kept as is)."""
    if line_next != line_next:
        return False, line_next, cost_next
    if math.isinf(line_next):
        return math.isfinite(value_edge), grid_edge, value_edge
    return True, line_next, cost_next


def boundary_targets(line_next, cost_next, grid, J_next, edge):
    """:func:`boundary_target` at the edge ``edge`` (0 or -1) of ``grid`` with the values
    ``J_next`` there: ``(target, cost)`` or ``None``."""
    found, x, c = boundary_target(float(line_next), float(cost_next), float(grid[edge]), float(J_next[edge]))
    return (x, c) if found else None


# -- the solver ------------------------------------------------------------------------
def _check_grid(g, what):
    g = np.asarray(g, dtype=float)
    if g.ndim != 1 or g.size < 2 or np.any(np.diff(g) <= 0):
        raise ValueError(f"{what} must be an increasing 1-D grid of at least 2 points, got shape {g.shape}")
    return g


def solve(model, x_grid, u_grids: dict, n_steps: int, x0, x_final=(-np.inf, np.inf), boundary: str | None = None,
          penalty: float = 1e6) -> DPSolution:
    """Solve an optimal control problem with one or two states by dynamic programming.

    Parameters
    ----------
    model : callable
        ``model(x, u, k) -> (x_next, stage_cost, infeasible)`` on broadcast arrays; with two
        states ``x`` and ``x_next`` are tuples of two arrays.
    x_grid : array_like or (array_like, array_like)
        Increasing state grid (one per state).
    u_grids : dict of str to array_like
        One grid per control; the solver searches their Cartesian product.
    n_steps : int
        Number of stages ``N``.
    x0 : float or (float, float)
        Initial state (exact).
    x_final : (float, float) or ((float, float), (float, float))
        Window for the final state (one per state).
    boundary : {"line", "none", "penalty"}, optional
        Treatment of infeasibility and the final constraint (module docstring); default
        ``"line"`` for one state, ``"none"`` for two (the only one offered there).
    penalty : float
        The finite infeasibility cost of ``boundary="penalty"``.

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

    A two-state problem (position and speed of a mass, force F, from rest at 0 to rest at 1;
    on this force grid the best is F = 1, 1, -1, -1):

    >>> def cart(x, u, k):
    ...     p, v = x
    ...     return (p + 0.5 * v, v + 0.5 * u["F"]), u["F"] ** 2, np.zeros(np.broadcast(p, u["F"]).shape, bool)
    >>> sol = solve(cart, (np.linspace(0, 1.5, 13), np.linspace(-1, 1, 9)), {"F": [-1.0, -0.5, 0.0, 0.5, 1.0]},
    ...             4, (0.0, 0.0), x_final=((1.0, 1.0), (0.0, 0.0)))
    >>> round(float(sol.cost), 3), sol.x[-1].tolist()
    (4.0, [1.0, 0.0])
    """
    two = isinstance(x_grid, (tuple, list)) and len(x_grid) == 2 and np.ndim(x_grid[0]) == 1
    if two:
        return _solve2(model, x_grid, u_grids, n_steps, x0, x_final, boundary or "none")
    grid = _check_grid(x_grid, "x_grid")
    boundary = boundary or "line"
    if boundary not in ("line", "none", "penalty"):
        raise ValueError(f"boundary = {boundary!r} must be 'line', 'none' or 'penalty'")
    x0 = float(x0)
    if not grid[0] <= x0 <= grid[-1]:
        raise ValueError(f"x0 = {x0} lies outside the state grid [{grid[0]}, {grid[-1]}]")
    lo, hi = (float(v) for v in x_final)
    if lo > hi or hi < grid[0] or lo > grid[-1]:
        raise ValueError(f"final window [{lo}, {hi}] does not meet the state grid [{grid[0]}, {grid[-1]}]")
    U = control_mesh(u_grids)
    n_u = next(iter(U.values())).size if U else 1
    bad_cost = np.inf if boundary != "penalty" else float(penalty)
    tol = 1e-12 * (1 + np.abs(grid))
    J = np.full((n_steps + 1, grid.size), np.inf)
    J[n_steps] = np.where((grid >= lo - tol) & (grid <= hi + tol), 0.0, bad_cost)
    bnd = None
    if boundary == "line":
        bnd = Boundary(*(np.full(n_steps + 1, v) for v in (-np.inf, np.inf, np.nan, np.nan)))
        bnd.lo[n_steps], bnd.hi[n_steps] = (max(lo, grid[0]) if lo > grid[0] else -np.inf,
                                            min(hi, grid[-1]) if hi < grid[-1] else np.inf)
        bnd.cost_lo[n_steps] = bnd.cost_hi[n_steps] = 0.0

    def next_cost(x_next, k1):
        if boundary == "line":
            return interp_boundary(x_next, grid, J[k1], bnd.lo[k1], bnd.cost_lo[k1], bnd.hi[k1], bnd.cost_hi[k1])
        if boundary == "penalty":
            return np.interp(x_next, grid, J[k1], left=bad_cost, right=bad_cost)
        return interp_inf(x_next, grid, J[k1])

    Xc = grid[:, None]
    Uc = {n: v[None, :] for n, v in U.items()}
    message = ""
    for k in range(n_steps - 1, -1, -1):
        x_next, cost, bad = model(Xc, Uc, k)
        total = np.where(bad, bad_cost, cost + next_cost(x_next, k + 1))
        J[k] = np.min(total, axis=1)
        if boundary == "line":
            _boundary_step(model, U, k, grid, bnd, J[k + 1])
    if (boundary == "line" and not (np.isnan(bnd.lo[0]) or np.isnan(bnd.hi[0]))
            and not (bnd.lo[0] - 1e-12 <= x0 <= bnd.hi[0] + 1e-12)):
        message = (f"the final window [{lo:g}, {hi:g}] cannot be reached from x0 = {x0:g}: "
                   f"the reachable initial states are [{bnd.lo[0]:.6g}, {bnd.hi[0]:.6g}]")
    # forward pass on the exact state
    x = np.empty(n_steps + 1)
    x[0] = x0
    u_traj = {n: np.full(n_steps, np.nan) for n in U}
    total_cost = 0.0
    for k in range(n_steps):
        x_next, cost, bad = np.broadcast_arrays(*model(np.asarray(x[k]), U, k))
        total = np.where(bad, np.inf, cost + next_cost(x_next, k + 1))
        if boundary == "penalty":
            total = np.where(bad, bad_cost, cost + next_cost(x_next, k + 1))
        j = int(np.argmin(total))
        if not np.isfinite(total[j]) or bad[j]:
            x[k + 1:] = np.nan
            total_cost = np.inf
            message = message or f"no feasible control at step {k} from x = {x[k]:.6g}"
            break
        for n in U:
            u_traj[n][k] = U[n][j]
        total_cost += float(cost[j])
        x[k + 1] = float(x_next[j])
    if np.isfinite(total_cost) and not (lo - 1e-9 <= x[-1] <= hi + 1e-9):
        message = message or f"the final state {x[-1]:.6g} misses the window [{lo:g}, {hi:g}]"
        total_cost = np.inf
    return DPSolution(cost=total_cost, x=x, u=u_traj, cost_to_go=J, x_grid=grid, cells=n_steps * grid.size * n_u,
                      boundary=bnd, message=message)


def _boundary_step(model, U, k, grid, bnd: Boundary, J_next) -> None:
    """Boundary lines at sample ``k`` from those at ``k + 1`` (in place); ``J_next`` is the
    grid cost-to-go at ``k + 1`` (the value at a grid edge the lines fall back on)."""
    for sense, line, cost, edge in ((+1, bnd.lo, bnd.cost_lo, 0), (-1, bnd.hi, bnd.cost_hi, -1)):
        tgt = boundary_targets(line[k + 1], cost[k + 1], grid, J_next, edge)
        if tgt is None:
            line[k] = line[k + 1]
            continue
        xb, c, _ = _boundary_state(model, U, k, tgt[0], sense, grid)
        line[k] = xb
        cost[k] = c + float(tgt[1]) if np.isfinite(xb) else np.nan


def _solve2(model, x_grid, u_grids, n_steps, x0, x_final, boundary):
    if boundary != "none":
        raise ValueError(f"boundary = {boundary!r}: with two states only 'none' is offered (see the module docstring)")
    g1, g2 = _check_grid(x_grid[0], "x_grid[0]"), _check_grid(x_grid[1], "x_grid[1]")
    x0 = tuple(float(v) for v in x0)
    for g, v, i in ((g1, x0[0], 1), (g2, x0[1], 2)):
        if not g[0] <= v <= g[-1]:
            raise ValueError(f"x0[{i - 1}] = {v} lies outside its state grid [{g[0]}, {g[-1]}]")
    (lo1, hi1), (lo2, hi2) = x_final
    U = control_mesh(u_grids)
    n_u = next(iter(U.values())).size if U else 1
    X1, X2 = np.meshgrid(g1, g2, indexing="ij")
    J = np.full((n_steps + 1, g1.size, g2.size), np.inf)
    t1, t2 = 1e-12 * (1 + np.abs(X1)), 1e-12 * (1 + np.abs(X2))
    J[n_steps] = np.where((X1 >= lo1 - t1) & (X1 <= hi1 + t1) & (X2 >= lo2 - t2) & (X2 <= hi2 + t2), 0.0, np.inf)
    Xc = (X1[..., None], X2[..., None])
    Uc = {n: v[None, None, :] for n, v in U.items()}
    for k in range(n_steps - 1, -1, -1):
        (n1, n2), cost, bad = model(Xc, Uc, k)
        total = np.where(bad, np.inf, cost + interp2_inf(n1, n2, g1, g2, J[k + 1]))
        J[k] = np.min(total, axis=-1)
    x = np.empty((n_steps + 1, 2))
    x[0] = x0
    u_traj = {n: np.full(n_steps, np.nan) for n in U}
    total_cost, message = 0.0, ""
    for k in range(n_steps):
        (n1, n2), cost, bad = model((np.asarray(x[k, 0]), np.asarray(x[k, 1])), U, k)
        n1, n2, cost, bad = np.broadcast_arrays(n1, n2, cost, bad)
        total = np.where(bad, np.inf, cost + interp2_inf(n1, n2, g1, g2, J[k + 1]))
        j = int(np.argmin(total))
        if not np.isfinite(total[j]):
            x[k + 1:] = np.nan
            total_cost, message = np.inf, f"no feasible control at step {k} from x = {x[k].tolist()}"
            break
        for n in U:
            u_traj[n][k] = U[n][j]
        total_cost += float(cost[j])
        x[k + 1] = (float(n1[j]), float(n2[j]))
    if np.isfinite(total_cost) and not (lo1 - 1e-9 <= x[-1, 0] <= hi1 + 1e-9 and lo2 - 1e-9 <= x[-1, 1] <= hi2 + 1e-9):
        total_cost, message = np.inf, f"the final state {x[-1].tolist()} misses the window"
    return DPSolution(cost=total_cost, x=x, u=u_traj, cost_to_go=J, x_grid=(g1, g2),
                      cells=n_steps * g1.size * g2.size * n_u, message=message)


def brute_force(model, u_grids: dict, n_steps: int, x0, x_final=(-np.inf, np.inf)):
    """Exhaustive search over all ``n_u ** n_steps`` control sequences (one state; for
    tests on small problems), vectorised over the sequences.

    Returns ``(cost, x_trajectory, control_sequence)`` of the best feasible sequence
    (``control_sequence`` a list of per-step control dicts).
    """
    U = control_mesh(u_grids)
    n_u = next(iter(U.values())).size
    x = np.array([float(x0)])
    cost = np.zeros(1)
    hist = [x]
    for k in range(n_steps):
        xs = np.repeat(x, n_u)
        us = {n: np.tile(U[n], x.size) for n in U}
        xn, g, bad = np.broadcast_arrays(*model(xs, us, k))
        cost = np.where(bad, np.inf, np.repeat(cost, n_u) + g)
        x = np.where(bad, np.nan, xn).astype(float)
        hist = [np.repeat(h, n_u) for h in hist] + [x]
    ok = np.isfinite(cost) & (x >= x_final[0] - 1e-9) & (x <= x_final[1] + 1e-9)
    if not np.any(ok):
        return np.inf, None, None
    best = int(np.argmin(np.where(ok, cost, np.inf)))
    digits = np.unravel_index(best, (n_u,) * n_steps) if n_steps else ()
    return float(cost[best]), np.array([h[best] for h in hist]), [{n: U[n][j] for n in U} for j in digits]
