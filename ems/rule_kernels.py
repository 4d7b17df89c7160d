"""The rule-based strategies' step, compiled: one function for the backward run over a whole
cycle and for the forward model's controller (:mod:`ems.rule_based`).

A step, from the measured SOC ``s``, the rule's state and what the interval asks (wheel speed,
torque and angular acceleration, gear, ``dt``, vehicle speed, wheel power, the bus power of an
engine start):

1. the rule (:func:`thermostat_request`, :func:`modes_request`, :func:`follower_request`;
   their equations are in :mod:`ems.thermostat` and :mod:`ems.rules`) asks for a candidate
   (a column of the control grid or one of the rule's own) or an off-grid genset power;
2. that candidate is evaluated on the backward model of the step (the topology's compiled
   operating point, :func:`models.physics.evaluate.operating_point`, and the battery step
   :func:`models.physics.battery.step_at` at ``s`` with the start energy's power on the bus
   where the candidate starts the engine); within every limit, it is taken;
3. otherwise the feasible candidate whose power is nearest to the request is taken (the lower
   power on equal distance, then the first column; mode ``forced`` where the rule asked for
   the engine off, ``limited`` otherwise): the candidates are visited in that order and the
   first feasible one is it; where none is feasible, the one with the least battery-power
   violation among those the powertrain allows, else (more traction asked than any
   candidate gives) the most engine power, else the request (mode ``infeasible``).

Candidates are evaluated only when needed (step 3, or a rule that reads the grid), so a step
whose request is feasible costs one operating point and one battery step. Fixed candidates
have their candidate tables (:func:`models.physics.evaluate.prepare_point`: the power
split's engine speeds by fuel) filled once per run, the mode rules' per-step ones where
they are evaluated.

Candidates: ``n_grid`` grid columns (column 0: engine off) and the rule's own, each a control
``(a, b)`` of the policy's compiled control mode (engine or genset power ``a`` in mode 0; an
explicit engine speed ``a`` and torque ``b`` in mode 1) with its power ``p`` [W] (what "nearest"
measures). The thermostat's own candidate is its working point; the mode rules' are the
engine-alone power, the charge power and the assist power, found at each step (the engine
alone: where the grid's bus power crosses zero, refined by one secant step on the exact
model, :func:`engine_alone`).
"""
from __future__ import annotations

import numpy as np

from models.jit import njit, noalloc
from models.physics.battery import at_soc, max_charge_power, max_discharge_power, step_at
from models.physics.evaluate import operating_point, prepare_point, prepared_point
from models.physics.point import N_OUT, O_BUS, O_FLAGS, O_ON
from models.shift import NO_SHIFT, shift_point

from .restart import advance, held

#: the rules (``kind``)
THERMOSTAT, MODES, FOLLOWER = 0, 1, 2
#: a step's mode (``mode_rule``, ``mode_requested``): the code is the index
MODE_NAMES = ("off", "on", "brake_off", "forced", "limited", "infeasible", "regen", "standstill", "charge",
              "electric", "assist", "engine", "follow", "follow_min", "follow_max", "electric_request", "restart_hold")
(OFF, ON, BRAKE_OFF, FORCED, LIMITED, INFEASIBLE, REGEN, STANDSTILL, CHARGE, ELECTRIC, ASSIST, ENGINE, FOLLOW,
 FOLLOW_MIN, FOLLOW_MAX, ELECTRIC_REQUEST, RESTART_HOLD) = range(len(MODE_NAMES))
#: the rule's state (``st``) and its parameters (``par``), by rule
N_STATE = 2
#: the thermostat: st = [h]; par = [soc_on, soc_off, series (0/1), working-point power]
#: the mode rules: st = [c, engine-alone power]; par = [soc_charge_on, soc_charge_off,
#: electric speed [m/s], electric power, assist power, charge power, engine max power]
#: the follower: st = [genset on, request]; par = [soc_target, k_soc, p_lo, p_hi, p_off]
#: ``res`` of :func:`step`: a, b, next SOC, mode, requested mode, engine on
N_RES = 6


@noalloc
def thermostat_request(par, st, n_grid, soc, speed, wheel_power):
    """``(power, column, mode)`` of the thermostat (:mod:`ems.thermostat`); updates ``h``."""
    if soc < par[0]:
        st[0] = 1.0
    elif soc > par[1]:
        st[0] = 0.0
    if st[0] == 0.0:
        return 0.0, 0, OFF
    if wheel_power < 0 and par[2] == 0.0:
        return 0.0, 0, BRAKE_OFF
    return par[3], n_grid, ON


@noalloc
def charge_state(par, st, soc):
    """The mode rules' charge state ``c`` after the SOC ``soc`` (hysteresis, :mod:`ems.rules`)."""
    if soc < par[0]:
        st[0] = 1.0
    elif soc > par[1]:
        st[0] = 0.0


@noalloc
def needs_alone(par, st, speed, wheel_power):
    """Whether the mode rules read the engine-alone power at this step (charge state ``c``
    already updated): traction, and charging or at or above the electric speed."""
    return wheel_power >= 0 and speed > 0 and (st[0] != 0.0 or speed >= par[2])


@noalloc
def modes_request(par, st, n_grid, soc, speed, wheel_power, p_alone, p_charge):
    """``(power, column, mode)`` of the mode rules (:mod:`ems.rules`), the charge state
    ``c`` updated (:func:`charge_state`). The rule's own columns follow the grid: engine
    alone, charge, assist. ``p_alone`` and ``p_charge`` are read only where
    :func:`needs_alone`."""
    if wheel_power < 0:
        return 0.0, 0, REGEN
    if speed <= 0:
        return 0.0, 0, STANDSTILL
    if st[0] != 0.0:
        return p_charge, n_grid + 1, CHARGE
    if speed < par[2] or p_alone < par[3]:
        return 0.0, 0, ELECTRIC
    if p_alone > par[4]:
        return par[4], n_grid + 2, ASSIST
    return p_alone, n_grid, ENGINE


@noalloc
def follower_request(par, st, soc, speed, wheel_power, p_dem):
    """``(power, column or -1 for an off-grid power, mode)`` of the series power follower
    (:mod:`ems.rules`), ``p_dem`` the bus power with the genset off; updates its state."""
    p_req = p_dem + par[1] * (par[0] - soc)
    st[1] = p_req
    if st[0] != 0.0 and p_req < par[4]:
        st[0] = 0.0
    elif st[0] == 0.0 and p_req >= par[2]:
        st[0] = 1.0
    if st[0] == 0.0:
        return 0.0, 0, (REGEN if wheel_power < 0 else STANDSTILL if speed <= 0 else ELECTRIC)
    if p_req <= par[2]:
        return par[2], -1, FOLLOW_MIN
    if p_req >= par[3]:
        return par[3], -1, FOLLOW_MAX
    return p_req, -1, FOLLOW


@noalloc
def _eval(rec, mode, ca, cb, j, w, t, dw, gear, tabs, rows, have, sh, buf):
    """Candidate ``j``'s operating point into ``rows[j]`` (once per step: ``have``), with its
    candidate tables ``tabs`` (:func:`prepare`); in an interval that starts with a shift of the
    shift rule's gear (``sh``, a row of :func:`models.shift.step_columns`), the shift's
    (:func:`models.shift.shift_point`, ``buf`` its buffers)."""
    if not have[j] and sh[0] != NO_SHIFT:
        shift_point(rec, mode, w, t, dw, ca[j], cb[j], gear, sh, buf, rows[j])
        have[j] = True
    elif not have[j]:
        fuel, order, ok, ready = tabs
        if not ready[j]:
            prepare_point(rec, ca[j], fuel[j], order[j], ok[j])
            ready[j] = True
        prepared_point(rec, mode, w, t, dw, ca[j], cb[j], gear, fuel[j], order[j], ok[j], rows[j])
        have[j] = True


@noalloc
def prepare(rec, ca, j0, j1, tabs):
    """The candidate tables ``tabs`` (``fuel``, ``order``, ``ok``,
    :func:`models.physics.evaluate.prepare_point`, and ``ready``: whether they are filled) of
    candidates ``j0..j1-1``."""
    fuel, order, ok, ready = tabs
    for j in range(j0, j1):
        prepare_point(rec, ca[j], fuel[j], order[j], ok[j])
        ready[j] = True


@noalloc
def _battery_ok(battery, soc, v, r_dis, r_chg, p, dt):
    """``(within every battery limit, next SOC)`` of terminal power ``p``."""
    s = step_at(battery, soc, v, r_dis, r_chg, p, dt)
    return s.flags == 0, s.soc_next


@noalloc
def crossing(power, bus, flags, n):
    """Where ``bus`` (over increasing ``power``, the first ``n`` entries) first falls to zero
    among the entries with ``flags`` 0, interpolated linearly from the last such entry above
    zero: ``(x, p_a, f_a, p_b, f_b, bracketed)``; ``x = inf`` where no entry reaches zero, the
    first entry at or below zero where none lies above it."""
    jb = -1
    for j in range(n):
        if flags[j] == 0 and bus[j] <= 0:
            jb = j
            break
    if jb < 0:
        return np.inf, 0.0, 0.0, 0.0, 0.0, False
    ja = -1
    for j in range(jb):
        if flags[j] == 0:
            ja = j
    pb, fb = power[jb], bus[jb]
    if ja < 0:
        return pb, pb, fb, pb, fb, False
    pa, fa = power[ja], bus[ja]
    return pa + fa * (pb - pa) / (fa - fb), pa, fa, pb, fb, True


@njit  # the power split's operating point allocates its candidate tables
def engine_alone(rec, cp, n_grid, rows, w, t, dw, gear, tmp, p_max):
    """The engine-alone power [W] at this step: :func:`crossing` of the grid's bus power
    (``rows``, the first ``n_grid`` grid columns evaluated, powers ``cp``), then one secant
    step on the exact model (``tmp``: a row buffer) inside that bracket; ``inf`` where no
    feasible column reaches zero."""
    x, pa, fa, pb, fb, bracketed = crossing(cp, rows[:, O_BUS], rows[:, O_FLAGS], n_grid)
    p1 = x if np.isfinite(x) else p_max
    operating_point(rec, 0, w, t, dw, p1, 0.0, gear, tmp)
    f1 = tmp[O_BUS]
    if not (bracketed and tmp[O_FLAGS] == 0 and pb > pa):
        return x
    if f1 > 0:
        lo_p, lo_f, hi_p, hi_f = p1, f1, pb, fb
    else:
        lo_p, lo_f, hi_p, hi_f = pa, fa, p1, f1
    p2 = lo_p + lo_f * (hi_p - lo_p) / (lo_f - hi_f)
    if np.isfinite(p2) and hi_p > lo_p:
        return min(max(p2, lo_p), hi_p)
    return x


@njit  # the power split's operating point allocates its candidate tables
def _mode_candidates(par, st, rec, mode, ca, cb, cp, n_grid, tabs, rows, have, tmp, w, t, dw, gear, sh, buf):
    """The mode rules' own candidates at this step: the engine-alone power (:func:`engine_alone`,
    into ``st[1]``), the charge power, the assist power (columns ``n_grid..n_grid + 2``)."""
    n = n_grid  # the grid up to its first feasible column at or below zero bus power: all the crossing reads
    for j in range(n_grid):
        _eval(rec, mode, ca, cb, j, w, t, dw, gear, tabs, rows, have, sh, buf)
        if rows[j, O_FLAGS] == 0 and rows[j, O_BUS] <= 0:
            n = j + 1
            break
    alone = engine_alone(rec, cp, n, rows, w, t, dw, gear, tmp, par[6])
    st[1] = alone
    col_alone = alone if np.isfinite(alone) else par[6]
    ca[n_grid], ca[n_grid + 1], ca[n_grid + 2] = col_alone, min(col_alone + par[5], par[6]), par[4]
    for k in range(3):
        cp[n_grid + k] = ca[n_grid + k]
    tabs[3][n_grid] = tabs[3][n_grid + 1] = False  # prepared where evaluated (the assist power is fixed)


@njit  # the power split's operating point allocates its candidate tables
def step(kind, par, st, rec, battery, mode, ca, cb, cp, n_grid, tabs, rows, have, tmp, w, t, dw, gear, dt, speed,
         wheel_power, start_w, soc, was_on, electric, reserve, hold, sh, buf, res):
    """One step of rule ``kind`` (module docstring): the chosen control ``(a, b)``, the next
    SOC, the mode and the requested mode, and whether it runs the engine, into ``res``. Where
    the driver's electric-mode button is pressed (``electric``, :mod:`ems.electric`) and the
    SOC is at or above its ``reserve``, the request is the engine off (column 0) whatever the
    rule asks, within the same fallback when it is infeasible (the rule's state still follows
    the SOC); where the engine restart restriction holds a start back (``hold``,
    :mod:`ems.restart`), the same with mode ``restart_hold``. Where the interval starts with a
    shift of the shift rule's gear (``sh``, :func:`models.shift.step_columns`), every candidate
    is evaluated as the shift (``buf``: its buffers). The rule's own candidates
    (columns ``n_grid..``) of ``ca``, ``cb``, ``cp`` are set here for the mode rules (their
    candidate tables too, ``tabs``: :func:`prepare`); ``rows``, ``have``, ``tmp`` are buffers."""
    n_c = ca.size
    for j in range(n_c):
        have[j] = False
    v, r_dis, r_chg = at_soc(battery, soc)
    start = 0.0 if was_on else start_w
    ready = kind != MODES  # the rule's own candidates are set
    if kind == MODES:
        charge_state(par, st, soc)
        st[1] = np.nan
        if needs_alone(par, st, speed, wheel_power):
            _mode_candidates(par, st, rec, mode, ca, cb, cp, n_grid, tabs, rows, have, tmp, w, t, dw, gear, sh, buf)
            ready = True
        p_des, col, req = modes_request(par, st, n_grid, soc, speed, wheel_power, st[1], ca[n_grid + 1])
    elif kind == THERMOSTAT:
        p_des, col, req = thermostat_request(par, st, n_grid, soc, speed, wheel_power)
    else:
        _eval(rec, mode, ca, cb, 0, w, t, dw, gear, tabs, rows, have, sh, buf)
        p_des, col, req = follower_request(par, st, soc, speed, wheel_power, rows[0, O_BUS])
    if electric and soc >= reserve:
        p_des, col, req = 0.0, 0, ELECTRIC_REQUEST
    elif hold and p_des > 0:
        p_des, col, req = 0.0, 0, RESTART_HOLD
    if col >= 0:
        _eval(rec, mode, ca, cb, col, w, t, dw, gear, tabs, rows, have, sh, buf)
        on = rows[col, O_ON] > 0
        ok, nxt = _battery_ok(battery, soc, v, r_dis, r_chg, rows[col, O_BUS] + (start if on else 0.0), dt)
        if ok and rows[col, O_FLAGS] == 0:
            res[0], res[1], res[2], res[3], res[4], res[5] = ca[col], cb[col], nxt, req, req, rows[col, O_ON]
            return
        target = cp[col]
    else:  # off-grid genset power: the bus power is linear in it between two grid points
        j = n_grid - 1
        for k in range(n_grid):
            if cp[k] >= p_des:
                j = k
                break
        j = min(max(j, 1), n_grid - 1)
        _eval(rec, mode, ca, cb, j - 1, w, t, dw, gear, tabs, rows, have, sh, buf)
        _eval(rec, mode, ca, cb, j, w, t, dw, gear, tabs, rows, have, sh, buf)
        x0, x1, y0, y1 = cp[j - 1], cp[j], rows[j - 1, O_BUS], rows[j, O_BUS]
        if p_des >= x1:  # (as numpy.interp computes it)
            bus = y1
        elif p_des <= x0:
            bus = y0
        else:
            bus = (y1 - y0) / (x1 - x0) * (p_des - x0) + y0
        bus += start if p_des > 0 else 0.0
        ok, nxt = _battery_ok(battery, soc, v, r_dis, r_chg, bus, dt)
        if ok and rows[j - 1, O_FLAGS] == 0 and rows[j, O_FLAGS] == 0:
            operating_point(rec, 0, w, t, dw, p_des, 0.0, gear, tmp)
            if tmp[O_FLAGS] == 0:
                res[0], res[1], res[2], res[3], res[4], res[5] = p_des, 0.0, nxt, req, req, 1.0 if p_des > 0 else 0.0
                return
        target = p_des
    # the request is infeasible: every candidate
    if not ready:
        _mode_candidates(par, st, rec, mode, ca, cb, cp, n_grid, tabs, rows, have, tmp, w, t, dw, gear, sh, buf)
    # the feasible one nearest to the request (then the lower power, then the first column):
    # visited in that order, so that the first feasible one is it
    order, dist = np.empty(n_c, np.int64), np.empty(n_c)
    for j in range(n_c):
        dist[j] = abs(cp[j] - target)
        a = j
        while a > 0 and (dist[order[a - 1]] > dist[j] or (dist[order[a - 1]] == dist[j] and cp[order[a - 1]] > cp[j])):
            order[a] = order[a - 1]
            a -= 1
        order[a] = j
    for a in range(n_c):
        j = order[a]
        _eval(rec, mode, ca, cb, j, w, t, dw, gear, tabs, rows, have, sh, buf)
        if rows[j, O_FLAGS] != 0:
            continue
        ok, nxt = _battery_ok(battery, soc, v, r_dis, r_chg, rows[j, O_BUS] + (start if rows[j, O_ON] > 0 else 0.0),
                              dt)
        if ok:
            res[0], res[1], res[2], res[3], res[4], res[5] = (ca[j], cb[j], nxt, LIMITED if target > 0 else FORCED,
                                                              req, rows[j, O_ON])
            return
    hi = max_discharge_power(battery, soc)
    lo = max_charge_power(battery, soc)
    j, best_v = -1, np.inf
    for k in range(n_c):
        if rows[k, O_FLAGS] == 0:
            b = rows[k, O_BUS] + (start if rows[k, O_ON] > 0 else 0.0)
            viol = max(b - hi, 0.0) + max(lo - b, 0.0)
            if viol < best_v:
                j, best_v = k, viol
    if j < 0:
        if wheel_power > 0:  # more traction asked than any candidate gives: the most engine power
            j = 0
            for k in range(n_c):
                if cp[k] > cp[j]:
                    j = k
        elif col >= 0:
            j = col
        else:
            j, best_d = 0, np.inf
            for k in range(n_grid):
                if abs(cp[k] - target) < best_d:
                    j, best_d = k, abs(cp[k] - target)
    ok, nxt = _battery_ok(battery, soc, v, r_dis, r_chg, rows[j, O_BUS] + (start if rows[j, O_ON] > 0 else 0.0), dt)
    res[0], res[1], res[2], res[3], res[4], res[5] = (ca[j], cb[j], nxt if np.isfinite(nxt) else soc, INFEASIBLE,
                                                      req, rows[j, O_ON])


@njit
def run(kind, par, rec, battery, mode, ca, cb, cp, n_grid, tabs, w, t, dw, gear, dt, speed, wheel_power, start_w,
        electric, reserve, rpar, from_rest, dist, shifting, soc0, out_res, out_state):
    """:func:`step` over a whole cycle from ``soc0`` (the engine off before it, the rule's
    state at zero; ``tabs``: the candidates' tables, :func:`prepare`; ``electric``: where the
    electric-mode button is pressed, ``reserve`` the SOC it needs; ``rpar``, ``from_rest``,
    ``dist``: the restart restriction's hold, :func:`ems.restart.held`, where a start is one
    from rest, the distance [km] at each step; ``shifting``: the shift rule's shifts,
    :func:`models.shift.step_columns`): row ``k`` of ``out_res`` is step ``k``'s
    ``res``, of ``out_state`` the rule's state after it."""
    n_c = ca.size
    rows = np.empty((n_c, N_OUT))
    have = np.zeros(n_c, np.bool_)
    tmp = np.empty(N_OUT)
    buf = np.empty((2, N_OUT))
    st = np.zeros(N_STATE)
    res = np.zeros(N_RES)
    rst = np.array([np.inf, 0.0])
    soc, on = soc0, False
    for k in range(w.size):
        hold = (not on) and from_rest[k] and held(rpar, rst[0], rst[1], dist[k], soc)
        step(kind, par, st, rec, battery, mode, ca, cb, cp, n_grid, tabs, rows, have, tmp, w[k], t[k], dw[k], gear[k],
             dt[k], speed[k], wheel_power[k], start_w[k], soc, on, electric[k], reserve, hold, shifting[k], buf, res)
        for i in range(N_RES):
            out_res[k, i] = res[i]
        for i in range(N_STATE):
            out_state[k, i] = st[i]
        advance(rst, res[5] > 0, on, from_rest[k], dt[k])
        soc, on = res[2], res[5] > 0
