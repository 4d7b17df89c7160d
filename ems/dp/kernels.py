"""Compiled (numba) kernels of the HEV dynamic programming (see :mod:`ems.dp.hev`).

One backward stage for all SOC grid points (in parallel) and all controls:

    I     = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P))             (Rint current, R by the sign of P)
    SOC'  = SOC - eta(I) I dt / (3600 Q)                    (eta = eta_c when charging, else 1)
    J_k(SOC, m) = min_j [ fuel_kj + start(m, j) + J_{k+1}(SOC', m'(m, j)) ]

exactly the equations of :meth:`models.Battery.step` (``V_oc``, ``R`` at the SOC at the
start of the step), with the same limits: powertrain infeasibility of the (step, control)
pair, ``V_oc^2 < 4 R P``, the current limits, the SOC window and the boundary lines.
``J_{k+1}`` is interpolated linearly on the uniform SOC grid from values already extended
with the boundary lines (:func:`ems.dp.core.extend_with_boundary`); infinities are carried
as ``BIG`` so that the loop stays free of inf/NaN arithmetic (any positive weight on a
``BIG`` value gives at least ``BIG * 1e-16``, far above ``BIG_LIMIT``, and is infeasible,
like the conservative rule of the numpy core).

Engine modes ``m``: 0 = off, ``1..n_on`` = on for that many steps (``n_on`` saturates).
Switching on from 0 costs ``start_penalty``; switching off is allowed only from ``n_on``
(the minimum on-time). With ``n_modes == 1`` there is no engine state.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

BIG = 1e200
BIG_LIMIT = 1e100
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}  # no 'nnan'/'ninf': limits are compared


@njit(cache=True, inline="always")
def _next_mode(m, on, n_on):
    """(next mode, switching on?) or (-1, False) when the transition is not allowed."""
    if on:
        if m == 0:
            return 1, True
        return min(m + 1, n_on), False
    if m == 0 or m == n_on:
        return 0, False
    return -1, False


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def stage(J_out, J_next, soc, ocv, r_dis, r_chg, power, fuel, feasible, engine_on, dt, cap_factor, eta_c,
          i_dis_max, i_chg_max, soc_min, soc_max, lo, hi, x0, inv_dx, n_on, start_penalty):
    """One backward stage: fill ``J_out[m, i]`` from ``J_next[m, i]`` (both ``BIG`` where
    infeasible). ``power``, ``fuel``, ``feasible``, ``engine_on`` are the control table's
    row of this step; ``cap_factor = 1 / (3600 Q)``; ``lo``/``hi`` the boundary lines at the
    next sample (or -/+inf); current limits already include the battery's 1e-9 tolerance."""
    n_m, n_x = J_out.shape
    n_u = power.size
    n_x1 = J_next.shape[1]
    tol = 1e-12
    lo_lim = max(soc_min, lo) - tol
    hi_lim = min(soc_max, hi) + tol
    for i in prange(n_x):
        x = soc[i]
        v = ocv[i]
        vv = v * v
        best0 = BIG
        best = np.full(n_m, BIG)
        for j in range(n_u):
            if not feasible[j]:
                continue
            p = power[j]
            r = r_dis[i] if p > 0 else r_chg[i]
            disc = vv - 4.0 * r * p
            if disc < 0.0:
                continue
            cur = 2.0 * p / (v + np.sqrt(disc))
            if cur > i_dis_max or cur < -i_chg_max:
                continue
            eff = eta_c if cur < 0 else 1.0
            xn = x - eff * cur * dt * cap_factor
            if xn < lo_lim or xn > hi_lim:
                continue
            t = (xn - x0) * inv_dx
            idx = int(t)
            if idx < 0:
                idx = 0
            elif idx > n_x1 - 2:
                idx = n_x1 - 2
            w = t - idx
            if w < 0.0:
                w = 0.0
            elif w > 1.0:
                w = 1.0
            f = fuel[j]
            if n_m == 1:
                a = J_next[0, idx]
                c = f + a + w * (J_next[0, idx + 1] - a)
                if c < best0:
                    best0 = c
                continue
            on = engine_on[j]
            for m in range(n_m):
                mn, started = _next_mode(m, on, n_on)
                if mn < 0:
                    continue
                a = J_next[mn, idx]
                c = f + a + w * (J_next[mn, idx + 1] - a)
                if started:
                    c += start_penalty
                if c < best[m]:
                    best[m] = c
        if n_m == 1:
            best[0] = best0
        for m in range(n_m):
            J_out[m, i] = best[m] if best[m] < BIG_LIMIT else BIG
    return J_out


@njit(cache=True, fastmath=FASTMATH)
def _interp_table(x, xs, ys):
    """``np.interp(x, xs, ys)`` for a scalar (clamped at the ends)."""
    n = xs.size
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    return ys[lo] + (ys[hi] - ys[lo]) * (x - xs[lo]) / (xs[hi] - xs[lo])


@njit(cache=True)
def battery_row(x, power, feasible, tab_soc, tab_ocv, tab_rd, tab_rc, dt, cap_factor, eta_c, i_dis_max, i_chg_max,
                soc_min, soc_max):
    """Next SOC for every control at one exact SOC ``x`` (NaN where infeasible): the
    battery step of :meth:`models.Battery.step` with its limits, for the boundary lines."""
    n_u = power.size
    out = np.full(n_u, np.nan)
    v = _interp_table(x, tab_soc, tab_ocv)
    rd = _interp_table(x, tab_soc, tab_rd)
    rc = _interp_table(x, tab_soc, tab_rc)
    for j in range(n_u):
        if not feasible[j]:
            continue
        p = power[j]
        r = rd if p > 0 else rc
        disc = v * v - 4.0 * r * p
        if disc < 0.0:
            continue
        cur = 2.0 * p / (v + np.sqrt(disc))
        if cur > i_dis_max or cur < -i_chg_max:
            continue
        eff = eta_c if cur < 0 else 1.0
        xn = x - eff * cur * dt * cap_factor
        if xn < soc_min - 1e-12 or xn > soc_max + 1e-12:
            continue
        out[j] = xn
    return out


@njit(cache=True, fastmath=FASTMATH)
def point_costs(x, tab_soc, tab_ocv, tab_rd, tab_rc, mode, power, fuel, feasible, engine_on, J_next, dt, cap_factor, eta_c, i_dis_max,
                i_chg_max, soc_min, soc_max, lo, hi, x0, inv_dx, n_on, start_penalty):
    """Look-ahead cost of every control at one exact SOC ``x`` in engine mode ``mode``
    (battery tables as in :func:`battery_row`): the cell of :func:`stage` for one state,
    every control's value instead of the minimum (``BIG`` where infeasible), and every
    control's next SOC. Used by the forward pass."""
    v = _interp_table(x, tab_soc, tab_ocv)
    rd = _interp_table(x, tab_soc, tab_rd)
    rc = _interp_table(x, tab_soc, tab_rc)
    n_u = power.size
    n_m = J_next.shape[0]
    n_x1 = J_next.shape[1]
    tol = 1e-12
    lo_lim = max(soc_min, lo) - tol
    hi_lim = min(soc_max, hi) + tol
    out = np.full(n_u, BIG)
    x_next = np.full(n_u, np.nan)
    for j in range(n_u):
        if not feasible[j]:
            continue
        p = power[j]
        r = rd if p > 0 else rc
        disc = v * v - 4.0 * r * p
        if disc < 0.0:
            continue
        cur = 2.0 * p / (v + np.sqrt(disc))
        if cur > i_dis_max or cur < -i_chg_max:
            continue
        eff = eta_c if cur < 0 else 1.0
        xn = x - eff * cur * dt * cap_factor
        x_next[j] = xn
        if xn < lo_lim or xn > hi_lim:
            continue
        mn, started = (0, False) if n_m == 1 else _next_mode(mode, engine_on[j], n_on)
        if mn < 0:
            continue
        t = (xn - x0) * inv_dx
        idx = min(max(int(t), 0), n_x1 - 2)
        w = min(max(t - idx, 0.0), 1.0)
        a = J_next[mn, idx]
        c = fuel[j] + a + w * (J_next[mn, idx + 1] - a)
        if started:
            c += start_penalty
        out[j] = c if c < BIG_LIMIT else BIG
    return out, x_next
