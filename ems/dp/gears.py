"""The gear as a state of the HEV dynamic programming, for a manual gearbox whose gear DP chooses.

A gear change costs what opening the clutch costs (:mod:`models.shift`: the regeneration of a
braking lost to the friction brakes while the clutch is open, a driving interval's wheel
work delivered in the rest of it by an engine whose power rises again with its lag), so
the cost of a control depends on the gear engaged before: the state is (SOC, gear, engine
mode), the gear 0 at rest (the clutch open: the next gear engages without a shift) or
1..n. A control in gear ``g'`` leads to the gear state ``g'`` where the wheels turn, else to 0;
from gear ``g`` it costs its rows of the control table (:class:`ems.table.ControlTable`)
where ``g' == g`` or ``g == 0``, its shift rows (:attr:`ems.table.ControlTable.shift`) otherwise.

The recursion separates by the gear led to: per step and target gear ``g'``,

    A_g'(SOC, e) = min over the controls in g' of [cost + J_{k+1}(SOC', g', e')]   (rows)
    B_g'(SOC, e) = the same on the shift rows,

each one stage of the engine-mode kernel (:func:`ems.dp.kernels.stage`) on that gear's
controls, and ``J_k(SOC, g, e) = min(A_g, min over g' != g of B_g')`` (``min over g' of A_g'``
from gear 0): about twice the work of the problem without the gear state, not ``n`` times.
Where a shift out of ``g`` is forced (:func:`models.shift.forced`: ``g`` cannot turn the engine
at the step's speed), ``g`` takes ``C_g'``, the shift rows with each control's own row where
only that is feasible (:func:`models.shift.quick`), in place of ``B_g'``: a third stage per
target gear at the steps where some gear is forced.
The boundary lines (:func:`ems.dp.kernels.boundary_lines`) are found the same way, per target
gear on its rows, and the line of ``(g, e)`` is the outermost of the lines it may take.
"""
from __future__ import annotations

import numba
import numpy as np

from models.jit import noalloc

from . import core


def gear_columns(table) -> np.ndarray:
    """Per control of ``table``, its gear (a whole number)."""
    return np.rint(np.asarray(table.controls["gear"], dtype=float)).astype(int)


def shift_allowed(problem, table):
    """``(allowed, banned, reserve)`` of the shift rows (:func:`ems.dp.hev._button` on them):
    those the powertrain allows (the electric-mode button's bans aside), those the button bans,
    the SOC from which it holds."""
    from ..electric import bans

    relaxed, banned, reserve = bans(problem, table.shift["infeasible"])
    return relaxed == 0, banned, reserve


def n_gears(table) -> int:
    """The gears of the gear state of ``table`` (0: none, where it has no shift rows)."""
    return int(gear_columns(table).max()) if table.shift is not None else 0


def backward(problem, table, grid, J, ext, bnd, battery_tables, n_on, n_off, free, pen, start, allowed, banned,
             reserve) -> int:
    """The backward recursion with the gear state (module docstring), in place: ``J`` and
    ``ext`` ``(n + 1, (n_gears + 1) n_e, n_x)`` (mode ``g n_e + e``; ``J[n]`` given), the
    boundary lines ``bnd`` per mode (given at ``n``; None: none), ``battery_tables`` the
    battery's ``(V_oc, R_dis, R_chg)`` on the grid. Returns the cells evaluated."""
    from .kernels import BIG, BIG_LIMIT, PARALLEL_STAGE_CELLS, band, boundary_lines, stage, stage_serial

    b = problem.vehicle.battery
    n, n_x = problem.n_steps, grid.size
    n_e = n_on + n_off if n_on else 1
    gear_of = gear_columns(table)
    n_g = n_gears(table)
    n_m = (n_g + 1) * n_e
    move = table.shift["moving"]
    s_allowed, s_banned, _ = shift_allowed(problem, table)
    plain = (table.bus_power_W, table.fuel_g, table.engine_on, np.asarray(allowed & table.distinct),
             np.asarray(banned))
    shifted = (table.shift["bus_power_W"], table.shift["fuel_g"], table.shift["engine_on"],
               np.asarray(s_allowed & table.distinct), np.asarray(s_banned))
    quick, force = table.quick, table.shift["forced"]
    ocv, rd, rc = battery_tables
    lines = bnd is not None
    L = [bnd.lo, bnd.hi, bnd.cost_lo, bnd.cost_hi] if lines else None
    n_blocks = 4 * max(1, numba.get_num_threads())
    # (a stage has the controls of one gear)
    threads = numba.get_num_threads() > 1 and n_x * (table.n_controls // max(n_g, 1)) * n_e >= PARALLEL_STAGE_CELLS
    run = stage if threads else stage_serial
    x0, inv_dx = float(grid[0]), float((n_x - 1) / (grid[-1] - grid[0]))
    dt = np.asarray(table.dt_s, dtype=float)
    start = np.zeros(n) if start is None else np.asarray(start, dtype=float)
    out = np.empty((n_e, n_x))
    tmp = [np.empty((2, n_e)) for _ in range(4)]
    cells = 0
    for k in range(n - 1, -1, -1):
        for m in range(n_m):
            if lines:
                core.extend_into(grid, J[k + 1, m], L[0][k + 1, m], L[2][k + 1, m], L[1][k + 1, m], L[3][k + 1, m],
                                 ext[k + 1, m])
            else:
                ext[k + 1, m] = J[k + 1, m]
        ext[k + 1][~np.isfinite(ext[k + 1])] = BIG
        # the candidates: (target gear, rows: "plain", "shift", "forced") -> (J part, lines part)
        cand = {}
        targets = range(1, n_g + 1) if move[k] else (0,)
        kinds = (("plain", "shift") + (("forced",) if force[k].any() else ())) if move[k] else ("plain",)
        for g2 in targets:
            in_g = (gear_of == g2) if move[k] else np.ones(gear_of.size, bool)
            blk = slice(g2 * n_e, (g2 + 1) * n_e)
            for kind in kinds:
                if kind == "forced":  # a forced shift: its own row where only that is feasible
                    power, fuel, on, ok, ban = (np.where(quick[k], a[k], s[k]) for a, s in zip(plain, shifted))
                else:
                    power, fuel, on, ok, ban = (x[k] for x in (plain if kind == "plain" else shifted))
                feas = np.ascontiguousarray(ok & in_g)
                if not feas.any():
                    continue
                if lines:
                    for i in range(4):
                        tmp[i][1] = L[i][k + 1, blk]
                    boundary_lines(0, grid, *tmp, J[k + 1, blk], np.ascontiguousarray(power, dtype=float),
                                   np.ascontiguousarray(fuel, dtype=float), feas,
                                   np.ascontiguousarray(on), max(n_on, 1), n_off, bool(free[k]), float(pen[k]),
                                   float(start[k]), b.record, float(dt[k]))
                    part_lines = [t[0].copy() for t in tmp]
                    i_first, i_last = band(grid, part_lines[0], part_lines[1])
                    l1, h1 = np.maximum(L[0][k + 1, blk], -1e300), np.minimum(L[1][k + 1, blk], 1e300)
                else:
                    part_lines = None
                    i_first, i_last = 0, n_x - 1
                    l1, h1 = np.full(n_e, -1e300), np.full(n_e, 1e300)
                cells += run(out, ext[k + 1, blk], grid, ocv, rd, rc, np.ascontiguousarray(power, dtype=float),
                             np.ascontiguousarray(fuel, dtype=float), feas, np.ascontiguousarray(on),
                             np.ascontiguousarray(ban & feas), reserve, float(dt[k]), b.record, l1, h1, x0,
                             inv_dx, max(n_on, 1), n_off, bool(free[k]), float(pen[k]), float(start[k]), i_first,
                             i_last, n_blocks)
                cand[(g2, kind)] = (np.where(out >= BIG_LIMIT, np.inf, out), part_lines)
        for g in range(n_g + 1):  # the gear before: which candidates it may take
            if not move[k]:
                mine = list(cand.values())
            elif g == 0:
                mine = [c for (g2, kind), c in cand.items() if kind == "plain"]
            else:
                other = "forced" if force[k, g] else "shift"
                mine = [c for (g2, kind), c in cand.items() if (kind == "plain") if g2 == g] + \
                    [c for (g2, kind), c in cand.items() if kind == other and g2 != g]
            blk = slice(g * n_e, (g + 1) * n_e)
            if not mine:
                continue  # (J stays inf, the lines unreachable)
            J[k, blk] = np.min([c[0] for c in mine], axis=0)
            if lines:
                _outermost(L, k, blk, [c[1] for c in mine])
    return cells


def _outermost(L, k, blk, parts):
    """The lines of the modes ``blk`` at sample ``k``: per engine mode, the lowest lower line
    (the highest upper line) of ``parts`` (each ``[lo, hi, cost_lo, cost_hi]`` per engine
    mode), with its cost; NaN (unreachable) where every part's is (:func:`_outermost_into`)."""
    _outermost_into(L[0], L[1], L[2], L[3], k, blk.start, np.asarray(parts, dtype=float))


@noalloc
def _outermost_into(lo, hi, cost_lo, cost_hi, k, first, parts):
    """:func:`_outermost` into the lines ``lo``, ``hi`` and their costs at sample ``k``, modes
    ``first ..``, from ``parts`` ``(n_parts, 4, n_e)``; the cost of the outermost line is the
    least of the parts' that have it (NaN where none of them has a cost)."""
    n_p, n_e = parts.shape[0], parts.shape[2]
    for e in range(n_e):
        for side in range(2):
            best = np.nan
            for p in range(n_p):
                x = parts[p, side, e]
                if x == x and (best != best or (x < best if side == 0 else x > best)):
                    best = x
            line, cost = (lo, cost_lo) if side == 0 else (hi, cost_hi)
            line[k, first + e] = best
            if best != best:  # (every part's unreachable: its cost as it was)
                continue
            c = np.nan
            for p in range(n_p):
                cp = parts[p, side + 2, e]
                if parts[p, side, e] == best and cp == cp and (c != c or cp < c):
                    c = cp
            cost[k, first + e] = c
