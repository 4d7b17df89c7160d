"""Compiled (numba) kernels of the HEV dynamic programming (see :mod:`ems.dp.hev`).

One backward stage for all SOC grid points (in parallel) and all controls:

    SOC'  = SOC + dSOC(SOC, P_jk)          (the battery step of models.physics.battery)
    J_k(SOC, m) = min_j [ fuel_kj + start(m, j) + J_{k+1}(SOC', m'(m, j)) ]

with the battery's Rint current and SOC change (``V_oc``, ``R`` at the SOC at the start of
the step) and its limits (current and terminal voltage,
:func:`models.physics.battery.current_window`), plus the powertrain infeasibility of the
(step, control) pair and the boundary lines.
``J_{k+1}`` is interpolated linearly on the uniform SOC grid from values already extended
with the boundary lines (:func:`ems.dp.core.extend_with_boundary`); infinities are carried
as ``BIG`` so that the loop stays free of inf/NaN arithmetic (any positive weight on a
``BIG`` value gives at least ``BIG * 1e-16``, far above ``BIG_LIMIT``, and is infeasible,
like the conservative rule of the numpy core).

Engine modes ``m``: 0 = off (a start allowed), ``1..n_on`` = on for that many steps
(``n_on`` saturates), ``n_on + c`` for ``c = 1..n_off - 1`` = off for ``c`` steps, held off
(the engine restart restriction's minimum off-time, :mod:`ems.restart`; none where
``n_off == 1``). Switching on from 0 costs ``start_penalty`` and puts the engine's start
energy on the bus (``start_power``, the step's :meth:`models.topologies.Powertrain.start_power_W`:
the battery step of a starting transition is taken at ``P_jk + start_power``); switching off
is allowed only from ``n_on`` (the minimum on-time) and leads to the first held mode (or to
0); a held mode counts up to 0 with the engine off, and may switch on only at a step where
turning it on is no start from rest (``free``: the engine already turns; the transition is
then that of mode 0, whose penalty and start power are zero there). :func:`_next_mode` is
the one statement of these transitions. With ``n_modes == 1`` there is no engine state.
"""
from __future__ import annotations

import types

import numpy as np
from numba import prange

from models.jit import njit, noalloc
from models.physics.battery import (
    at_soc,
    current_window,
    dt_per_capacity,
    limit_flags,
    rint_current,
    soc_change,
    soc_limits,
    step_core,
    step_tables,
)

from .core import boundary_target, extend_into

BIG = 1e200
BIG_LIMIT = 1e100
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}  # no 'nnan'/'ninf': limits are compared


@njit(cache=True, inline="always")
def _next_mode(m, on, n_on, n_off, free):
    """(next mode, switching on from off?) or (-1, False) where the transition is not allowed
    (module docstring); ``free``: a start is unrestricted at this step."""
    held = m > n_on
    if on:
        if m == 0 or (held and free):
            return 1, True
        if held:
            return -1, False
        return min(m + 1, n_on), False
    if m == 0:
        return 0, False
    if m == n_on:
        return (n_on + 1 if n_off > 1 else 0), False
    if held:
        return (m + 1 if m - n_on + 1 < n_off else 0), False
    return -1, False


def transitions(n_on: int, n_off: int, free: bool):
    """``(next, started)`` of every engine mode (rows) for a control that leaves the engine
    off (column 0) or runs it (column 1): :func:`_next_mode` as tables (-1: not allowed)."""
    n_m = 1 + n_on + n_off - 1
    nxt, started = np.empty((n_m, 2), int), np.zeros((n_m, 2), bool)
    for m in range(n_m):
        for on in (0, 1):
            nxt[m, on], started[m, on] = _next_mode(m, bool(on), n_on, n_off, bool(free))
    return nxt, started


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def stage(J_out, J_next, soc, ocv, r_dis, r_chg, power, fuel, feasible, engine_on, banned, reserve, dt, battery, lo,
          hi, x0, inv_dx, n_on, n_off, free, start_penalty, start_power, i_first, i_last, n_blocks):
    """One backward stage: fill ``J_out[m, i]`` from ``J_next[m, i]`` (both ``BIG`` where
    infeasible). ``power``, ``fuel``, ``feasible``, ``engine_on`` are the control table's
    row of this step; ``battery`` the battery's record (:class:`models.physics.battery.RintRecord`),
    ``ocv``, ``r_dis``, ``r_chg`` its tables at the grid's SOC values; ``lo``/``hi`` the
    boundary lines at the next sample, one per engine mode (or -/+inf): a transition must
    land between the lines of the mode it leads to. ``banned`` marks the controls the
    driver's electric-mode button forbids at this step (:mod:`ems.electric`), from the SOC
    points at or above ``reserve`` (below it the button gives way). ``n_on``, ``n_off``,
    ``free``: the engine modes' transitions at this step (module docstring).
    Only grid points ``i_first..i_last`` are evaluated (the others are ``BIG``: outside the
    boundary lines of this sample nothing reaches the final window).

    Work is split into ``n_blocks`` blocks of SOC points (one per thread); per SOC point a
    first loop over the controls computes the battery step and the interpolation position
    (no data-dependent loads: vectorised by LLVM), a second loop gathers the cost-to-go.
    """
    n_m, n_x = J_out.shape
    n_x1 = J_next.shape[1]
    tol = 1e-12
    s_lo, s_hi = soc_limits(battery)
    lo_lim = np.empty(n_m)
    hi_lim = np.empty(n_m)
    for m in range(n_m):
        lo_lim[m] = max(s_lo, lo[m] - tol)
        hi_lim[m] = min(s_hi, hi[m] + tol)
    eta_c = battery.coulombic_efficiency
    leak = battery.leakage_current
    kk = dt_per_capacity(battery, dt)
    t_max = n_x1 - 1 - 1e-9
    # the feasible controls of this step, packed
    n_u = 0
    for j in range(power.size):
        if feasible[j]:
            n_u += 1
    cols = np.empty(n_u, np.int64)
    q = 0
    for j in range(power.size):
        if feasible[j]:
            cols[q] = j
            q += 1
    p_c = power[cols]
    f_c = fuel[cols]
    on_c = engine_on[cols]
    ban_c = banned[cols]
    J_out[:, :] = BIG
    n_eval = max(0, i_last - i_first + 1)
    bs = (n_eval + n_blocks - 1) // n_blocks if n_eval > 0 else 1
    starts = n_m > 1 and start_power != 0.0  # a starting transition steps the battery at P + start_power
    start_on = np.empty(n_u)
    for q in range(n_u):
        start_on[q] = start_power if on_c[q] else 0.0
    for blk in prange(n_blocks):
        tt = np.empty(n_u)
        pen = np.empty(n_u)
        pen_b = np.empty(n_u)
        xq = np.empty(n_u)
        tt_s = np.empty(n_u)
        pen_s = np.empty(n_u)
        xq_s = np.empty(n_u)
        best = np.empty(n_m)
        for i in range(i_first + blk * bs, min(i_last + 1, i_first + (blk + 1) * bs)):
            x = soc[i]
            v, rd, rc = step_tables(battery, x, ocv[i], r_dis[i], r_chg[i], dt)  # the OCV's mean over the step
            i_lo, i_hi = current_window(battery, v, rd, rc)  # current limits and voltage window
            held = x >= reserve  # the electric-mode button holds at this SOC
            for q in range(n_u):
                p = p_c[q]
                cur, deliverable = rint_current(v, rd if p > 0 else rc, p)
                xn = x + soc_change(cur, eta_c, leak, kk)
                t = (xn - x0) * inv_dx
                tt[q] = min(max(t, 0.0), t_max)
                xq[q] = xn
                limit = (not deliverable) | (cur > i_hi) | (cur < i_lo) | (ban_c[q] & held)
                pen_b[q] = BIG if limit else 0.0  # the battery's limits (the lines per mode below)
                pen[q] = BIG if limit | (xn < lo_lim[0]) | (xn > hi_lim[0]) else 0.0
            if n_m == 1:
                b0 = BIG
                for q in range(n_u):
                    t = tt[q]
                    idx = int(t)
                    a = J_next[0, idx]
                    c = f_c[q] + pen[q] + a + (t - idx) * (J_next[0, idx + 1] - a)
                    b0 = min(b0, c)
                J_out[0, i] = b0 if b0 < BIG_LIMIT else BIG
                continue
            # engine modes: the SOC window and the battery limits as above, the lines per next mode
            if starts:  # the battery step of a start: the start energy on the bus too (branch-free)
                for q in range(n_u):
                    p = p_c[q] + start_on[q]
                    cur, deliverable = rint_current(v, rd if p > 0 else rc, p)
                    xn = x + soc_change(cur, eta_c, leak, kk)
                    t = (xn - x0) * inv_dx
                    tt_s[q] = min(max(t, 0.0), t_max)
                    xq_s[q] = xn
                    pen_s[q] = BIG if (not deliverable) | (cur > i_hi) | (cur < i_lo) | (ban_c[q] & held) else 0.0
            best[:] = BIG
            for q in range(n_u):
                t = tt[q]
                xn = xq[q]
                idx = int(t)
                w = t - idx
                if not on_c[q]:  # off: to the off mode from itself and from the mode before it
                    if lo_lim[0] <= xn <= hi_lim[0]:  # (the last on mode, or the last held mode)
                        a = J_next[0, idx]
                        c = f_c[q] + pen_b[q] + a + w * (J_next[0, idx + 1] - a)
                        best[0] = min(best[0], c)
                        best[n_m - 1] = min(best[n_m - 1], c)
                    for mn in range(n_on + 1, n_m):  # to a held mode from the one before it
                        if lo_lim[mn] <= xn <= hi_lim[mn]:
                            a = J_next[mn, idx]
                            c = f_c[q] + pen_b[q] + a + w * (J_next[mn, idx + 1] - a)
                            best[mn - 1] = min(best[mn - 1], c)
                    continue
                # on, from an on mode m: to min(m + 1, n_on), no start
                for m in range(1, n_on + 1):
                    mn = min(m + 1, n_on)
                    if lo_lim[mn] <= xn <= hi_lim[mn]:
                        a = J_next[mn, idx]
                        c = f_c[q] + pen_b[q] + a + w * (J_next[mn, idx + 1] - a)
                        best[m] = min(best[m], c)
                # on, from the off mode (and from a held one where free): a start (its own battery
                # step: the start energy on the bus)
                if starts:
                    t_s, x_s, p_s = tt_s[q], xq_s[q], pen_s[q]
                else:
                    t_s, x_s, p_s = t, xn, pen_b[q]
                if lo_lim[1] <= x_s <= hi_lim[1]:
                    i_s = int(t_s)
                    a = J_next[1, i_s]
                    c = f_c[q] + p_s + start_penalty + a + (t_s - i_s) * (J_next[1, i_s + 1] - a)
                    best[0] = min(best[0], c)
                    if free:
                        for m in range(n_on + 1, n_m):
                            best[m] = min(best[m], c)
            for m in range(n_m):
                J_out[m, i] = best[m] if best[m] < BIG_LIMIT else BIG
    return n_eval * n_u * n_m


def _serial_twin(dispatcher, name: str):
    """The function of ``dispatcher`` compiled without threads, under its own ``name`` (so that
    its cache entry is not the threaded one's)."""
    f = getattr(dispatcher, "py_func", dispatcher)  # (a plain function with NUMBA_DISABLE_JIT)
    g = types.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    g.__qualname__, g.__doc__, g.__module__ = name, f.__doc__, f.__module__
    return njit(cache=True, fastmath=FASTMATH)(g)


#: :func:`stage` on the calling thread alone (the same source, compiled without threads): for
#: stages too small to pay for waking the other threads (:data:`PARALLEL_STAGE_CELLS`)
stage_serial = _serial_twin(stage, "stage_serial")
#: (SOC points x controls x engine modes) of a stage from which it runs on every thread
#: (waking the threads that :mod:`models.jit` lets sleep costs about 60 us per stage on this
#: 2-core virtual machine, an empty parallel loop's time, and the boundary lines between the
#: stages run on one thread; measured, ``parallel_hev`` on the NEDC, threaded / serial: 1001 x 201
#: 0.51 / 0.73 s, with the engine state 1.26 / 1.53 s; 401 x 101 with the engine state, 81,002
#: cells, 0.38 / 0.35 s; the Insight's gear state, 162,000 cells per gear, 4.9 / 3.6 s)
PARALLEL_STAGE_CELLS = 200_000


@njit(cache=True)
def battery_row(battery, x, power, feasible, dt):
    """Next SOC for every control at one exact SOC ``x`` (NaN where infeasible): the battery
    step (:func:`models.physics.battery.step`) with its limits, for the boundary lines."""
    out = np.empty(power.size)
    v, r_dis, r_chg = at_soc(battery, x)
    ve, rde, rce = step_tables(battery, x, v, r_dis, r_chg, dt)
    for j in range(power.size):  # (no branches: vectorised)
        i, deliverable, xn, u, _, _, _ = step_core(battery, x, ve, rde, rce, r_dis, r_chg, power[j], dt)
        ok = feasible[j] & deliverable & (limit_flags(battery, i, u, xn) == 0)
        out[j] = xn if ok else np.nan
    return out


@njit(cache=True, fastmath=FASTMATH)
def point_costs(x, battery, mode, power, fuel, feasible, engine_on, J_next, dt, lo, hi, x0, inv_dx, n_on, n_off,
                free, start_penalty, start_power):
    """Look-ahead cost of every control at one exact SOC ``x`` in engine mode ``mode``
    (``battery``: its record): the cell of :func:`stage` for one state,
    every control's value instead of the minimum (``BIG`` where infeasible), and every
    control's next SOC (:func:`battery_row`; a control that starts the engine from mode 0 at
    ``power + start_power``; a held mode starts only where ``free``, where the start power is
    zero); ``lo``/``hi`` the lines at the next sample per engine mode. Used by the forward pass."""
    n_m = J_next.shape[0]
    if n_m > 1 and mode == 0 and start_power != 0.0:
        power = power + start_power * engine_on
    x_next = battery_row(battery, x, power, feasible, dt)
    return lookahead_row(x_next, feasible, mode, fuel, engine_on, J_next, lo, hi, x0, inv_dx, n_on, n_off, free,
                         start_penalty), x_next


@njit(cache=True, fastmath=FASTMATH)
def lookahead_row(x_next, feasible, mode, fuel, engine_on, J_next, lo, hi, x0, inv_dx, n_on, n_off, free,
                  start_penalty):
    """Look-ahead cost of every control from engine mode ``mode`` whose next SOC is ``x_next``
    (NaN, or not ``feasible``: ``BIG``): its fuel, the start penalty where it starts the engine,
    and ``J_next`` of the mode it leads to (extended by the boundary lines) interpolated at its
    next SOC, which must lie between that mode's lines ``lo``/``hi`` (:func:`point_costs`; the
    causal policy's look-ahead on the SOC it measured)."""
    n_m = J_next.shape[0]
    n_x1 = J_next.shape[1]
    tol = 1e-12
    out = np.full(x_next.size, BIG)
    for j in range(x_next.size):
        xn = x_next[j]
        if xn != xn or not feasible[j]:
            continue
        mn, started = (0, False) if n_m == 1 else _next_mode(mode, engine_on[j], n_on, n_off, free)
        if mn < 0 or xn < lo[mn] - tol or xn > hi[mn] + tol:
            continue
        t = (xn - x0) * inv_dx
        idx = min(max(int(t), 0), n_x1 - 2)
        w = min(max(t - idx, 0.0), 1.0)
        a = J_next[mn, idx]
        c = fuel[j] + a + w * (J_next[mn, idx + 1] - a)
        if started:
            c += start_penalty
        out[j] = c if c < BIG_LIMIT else BIG
    return out


@njit(cache=True)
def extreme_move(x, sense, power, fuel, feasible, battery, dt):
    """The feasible control that raises (``sense`` +1) or lowers (-1) the SOC most from the
    exact SOC ``x``: ``(next SOC, fuel, column)``, or ``(nan, nan, -1)`` when none is feasible
    (for the boundary-line root search)."""
    xn = battery_row(battery, x, power, feasible, dt)
    best, jb = np.nan, -1
    for j in range(xn.size):
        v = xn[j]
        if v == v and (jb < 0 or sense * v > sense * best):
            best, jb = v, j
    if jb < 0:
        return np.nan, np.nan, -1
    return best, fuel[jb], jb


@njit(cache=True)
def boundary_state(target, sense, grid_lo, grid_hi, power, fuel, feasible, battery, dt):
    """Compiled :func:`ems.dp.core._boundary_state` for the HEV step: the SOC whose extreme
    move reaches ``target`` (secant from ``x = target`` with slope 1, then a search
    bracketed by the grid's edges). Returns ``(x, fuel, column)``; ``x = -inf * sense``:
    inactive, ``nan``: unreachable."""
    args = (power, fuel, feasible, battery, dt)
    tol = 1e-13 * (1.0 + abs(target)) + 1e-13 * (grid_hi - grid_lo)
    x0 = min(max(target, grid_lo), grid_hi)
    xn, c0, j0 = extreme_move(x0, sense, *args)
    r0 = xn - target
    if r0 == r0:
        if abs(r0) <= tol:
            return x0, c0, j0
        x1 = x0 - r0
        for _ in range(6):
            if not (grid_lo <= x1 <= grid_hi):
                break
            xn, c1, j1 = extreme_move(x1, sense, *args)
            r1 = xn - target
            if r1 != r1:
                break
            if abs(r1) <= tol:
                return x1, c1, j1
            if r1 == r0:
                break
            x_new = x1 - r1 * (x1 - x0) / (r1 - r0)
            x0, r0, x1 = x1, r1, x_new
    # bracketed search: h = sense * (f_extreme - target) increases towards the near edge
    far, near = (grid_lo, grid_hi) if sense > 0 else (grid_hi, grid_lo)
    xn, _, _ = extreme_move(far, sense, *args)
    h_far = sense * (xn - target) if xn == xn else -np.inf
    if h_far >= 0:
        return -np.inf * sense, np.nan, -1
    xn, cb, jb = extreme_move(near, sense, *args)
    h_near = sense * (xn - target) if xn == xn else -np.inf
    if h_near < 0:
        return np.nan, np.nan, -1
    a, ha, b, hb = far, h_far, near, h_near
    for _ in range(30):
        if np.isfinite(ha) and hb != ha:
            x = b - hb * (b - a) / (hb - ha)
        else:
            x = 0.5 * (a + b)
        if not (min(a, b) < x < max(a, b)):
            x = 0.5 * (a + b)
        xn, c, jx = extreme_move(x, sense, *args)
        hx = sense * (xn - target) if xn == xn else -np.inf
        if hx >= 0:
            b, hb, cb, jb = x, hx, c, jx
            if hx <= tol:
                break
        else:
            a, ha = x, hx
    return b, cb, jb


@njit(cache=True)
def boundary_lines(k, grid, lo, hi, cost_lo, cost_hi, J_next, power, fuel, feasible, on_row, n_on, n_off, free, pen,
                   start_power, battery, dt):
    """Boundary lines at sample ``k`` (in place in ``lo``, ``hi``, ``cost_lo``, ``cost_hi``,
    each ``(n_steps + 1, n_modes)``), one pair per engine mode ``m``, from those at ``k + 1``
    and the grid cost-to-go ``J_next`` there: as in :func:`ems.dp.core._boundary_step`, over
    the controls allowed from ``m`` (``feasible``; ``power``, ``fuel``, ``on_row``: the
    table's row), split by the mode each leads to (engine on or off): each group's extreme
    move (:func:`boundary_state`) must reach the line of its next mode (or the grid's edge,
    :func:`ems.dp.core.boundary_target`), a start from the off mode with the start energy
    ``start_power`` on the bus and the start penalty ``pen`` in its cost. The line of ``m``
    is the outermost of its groups' (the lowest for the lower line), with that group's cost;
    a mode none of whose groups has a target keeps its line. Groups: every feasible control
    without an engine state (one mode), else those that leave the engine off, then those
    that run it."""
    n_m = J_next.shape[0]
    n_x = grid.size
    groups = np.zeros((3, power.size), np.bool_)  # all, off, on
    present = np.zeros(3, np.bool_)
    for j in range(power.size):
        groups[0, j] = feasible[j]
        groups[1, j] = feasible[j] and not on_row[j]
        groups[2, j] = feasible[j] and on_row[j]
        for g in range(3):
            present[g] = present[g] or groups[g, j]
    started_power = power + start_power
    g_first, g_last = (0, 1) if n_m == 1 else (1, 3)
    for side in range(2):
        sense = 1.0 if side == 0 else -1.0
        edge = 0 if side == 0 else n_x - 1
        line = lo if side == 0 else hi
        cost = cost_lo if side == 0 else cost_hi
        # the searches, shared by the modes that need the same: (group, next mode, started)
        status = np.zeros((3, n_m, 2), np.int64)  # 0 not yet, 1 no target, 2 found
        found_x = np.zeros((3, n_m, 2))
        found_c = np.zeros((3, n_m, 2))
        for m in range(n_m):
            has_best, reached = False, False
            best_x, best_c = np.nan, np.nan
            for g in range(g_first, g_last):
                if n_m == 1:
                    mn, started = 0, False
                else:
                    mn, started = _next_mode(m, g == 2, n_on, n_off, free)
                if mn < 0 or not present[g]:
                    continue
                s_i = 1 if (started and start_power != 0.0) else 0
                if status[g, mn, s_i] == 0:
                    ok, target, c_target = boundary_target(line[k + 1, mn], cost[k + 1, mn], grid[edge],
                                                           J_next[mn, edge])
                    if not ok:
                        status[g, mn, s_i] = 1
                    else:
                        xb, c, _ = boundary_state(target, sense, grid[0], grid[n_x - 1],
                                                  started_power if s_i else power, fuel, groups[g], battery, dt)
                        status[g, mn, s_i] = 2
                        found_x[g, mn, s_i] = xb
                        found_c[g, mn, s_i] = c + c_target if np.isfinite(xb) else np.nan
                if status[g, mn, s_i] == 1:
                    continue
                reached = True
                xb = found_x[g, mn, s_i]
                cb = found_c[g, mn, s_i] + (pen if started else 0.0)
                if xb != xb:
                    continue
                if not has_best or sense * xb < sense * best_x or (xb == best_x and cb < best_c):
                    has_best, best_x, best_c = True, xb, cb
            if not reached:
                line[k, m] = line[k + 1, m]
                continue
            line[k, m] = best_x
            cost[k, m] = best_c


@noalloc
def band(grid, lo, hi):
    """Index range ``(first, last)`` of the grid points within ``[lo[m], hi[m]]`` (the lines of
    the engine modes at one sample), their union over the modes; all where a line is
    inactive, an empty range where no mode's lines are known (NaN: nothing reaches)."""
    tol = 1e-12
    any_pair = False
    a, b = np.inf, -np.inf
    for m in range(lo.size):
        if lo[m] != lo[m] or hi[m] != hi[m]:
            continue
        any_pair = True
        a, b = min(a, lo[m]), max(b, hi[m])
    if not any_pair:
        return 0, -1
    first = np.searchsorted(grid, a - tol, side="left") if np.isfinite(a) else 0
    last = np.searchsorted(grid, b + tol, side="right") - 1 if np.isfinite(b) else grid.size - 1
    return first, last


@njit(cache=True)
def backward(J, ext, lo, hi, cost_lo, cost_hi, lines, grid, ocv, r_dis, r_chg, power, fuel, feasible, engine_on,
             banned, reserve, dt, battery, n_on, n_off, free, pen, start, threaded, n_blocks):
    """The backward recursion (module docstring) over every stage ``k = n - 1 .. 0``, in place:
    ``J[k]`` (``(n + 1, n_modes, n_x)``, ``J[n]`` given, ``inf`` where infeasible) from
    ``J[k + 1]`` by :func:`stage` (``threaded``) or :func:`stage_serial`, with the boundary
    lines (``lines``: ``lo``, ``hi``, ``cost_lo``, ``cost_hi``, ``(n + 1, n_modes)``, given at
    ``n``, found at each ``k`` by :func:`boundary_lines`) and ``ext[k + 1]`` the cost-to-go
    extended by them (:func:`ems.dp.core.extend_with_boundary`, ``BIG`` for ``inf``).
    ``power``, ``fuel``, ``feasible``, ``engine_on`` are the control table's rows, ``banned``
    the electric-mode button's bans from the SOC ``reserve`` up (:func:`stage`; the boundary
    lines ignore them, a wider band than the button allows), ``pen`` and ``start`` the start
    penalty [g] and the start's bus power [W] per step, ``n_on``, ``n_off`` and ``free`` (per
    step) the engine modes' transitions (module docstring). Returns the cells evaluated."""
    n = power.shape[0]
    n_m, n_x = J.shape[1], J.shape[2]
    x0 = grid[0]
    inv_dx = (n_x - 1) / (grid[n_x - 1] - grid[0])
    J_out = np.empty((n_m, n_x))
    l1 = np.empty(n_m)
    h1 = np.empty(n_m)
    cells = 0
    for k in range(n - 1, -1, -1):
        J_next = ext[k + 1]
        if lines:
            for m in range(n_m):
                extend_into(grid, J[k + 1, m], lo[k + 1, m], cost_lo[k + 1, m], hi[k + 1, m], cost_hi[k + 1, m],
                            J_next[m])
                l1[m], h1[m] = max(lo[k + 1, m], -1e300), min(hi[k + 1, m], 1e300)
            # the lines at k: only states between them can reach the final window
            boundary_lines(k, grid, lo, hi, cost_lo, cost_hi, J[k + 1], power[k], fuel[k], feasible[k],
                           engine_on[k], n_on, n_off, free[k], pen[k], start[k], battery, dt[k])
            i_first, i_last = band(grid, lo[k], hi[k])
        else:
            for m in range(n_m):
                for i in range(n_x):
                    J_next[m, i] = J[k + 1, m, i]
                l1[m], h1[m] = -1e300, 1e300
            i_first, i_last = 0, n_x - 1
        for m in range(n_m):
            for i in range(n_x):
                if not np.isfinite(J_next[m, i]):
                    J_next[m, i] = BIG
        args = (J_out, J_next, grid, ocv, r_dis, r_chg, power[k], fuel[k], feasible[k], engine_on[k], banned[k],
                reserve, dt[k], battery, l1, h1, x0, inv_dx, n_on, n_off, free[k], pen[k], start[k], i_first, i_last,
                n_blocks)
        cells += stage(*args) if threaded else stage_serial(*args)
        for m in range(n_m):
            for i in range(n_x):
                J[k, m, i] = np.inf if J_out[m, i] >= BIG_LIMIT else J_out[m, i]
    return cells
