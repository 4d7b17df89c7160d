"""Compiled evaluation of one operating point (or one step's row of controls) of a topology.

The forward dynamic model (:mod:`models.forward`) evaluates the powertrain at one scalar
operating point per integration step, some 12 000 times per NEDC; through the broadcast
numpy code of :meth:`Powertrain.evaluate` each such call costs 0.3-0.8 ms of interpreter
and array overhead. :class:`ScalarPowertrain` evaluates the same equations on plain floats
in a numba kernel (a few microseconds per point):

* the kernels are line-by-line ports of the topologies' ``_evaluate`` / ``_evaluate_at``
  (the same operations in the same order, no fast-math), of :class:`models.maps.Map2D`
  (the cell ``searchsorted`` gives, the same bilinear formula) and of ``np.interp``
  (numpy's algorithm: ``slope * (x - x_j) + y_j``), so the results are the same floats
  (``tests/models/test_forward_speed_equivalence.py`` checks them bit for bit against
  :meth:`Powertrain.evaluate` on random points of every shipped vehicle);
* the power split's least-fuel engine speed (no ``engine_speed_rad_s`` given) applies the
  specification of :meth:`PowerSplit._evaluate_reference` (least ``fuel + 1e-12 P_bus``
  among the feasible candidates, the first on ties, the first candidate where none is
  feasible), visiting the candidates in increasing fuel and stopping once no further
  candidate can cost as little (its cost is at least ``fuel + 1e-12 P_bus,floor``);
* the component data are packed once per powertrain into one flat float array and an
  offset table (a single argument pair, so a call's dispatch stays cheap, and one compiled
  kernel, cached on disk, serves every vehicle).

Supported: engines with fuel maps, :class:`MapMachine` and :class:`DCMachine` machines, the
four shipped topologies. Anything else (a user-defined machine or topology) reports
``supported = False`` and callers use :meth:`Powertrain.evaluate`.

Output: :class:`PointOperation`, the fields of :class:`~models.topologies.base.Operation`
(before the battery step) as floats (``engine_on`` 0/1, ``gear`` and ``infeasible`` whole
numbers as floats).
"""
from __future__ import annotations

from collections import namedtuple
from dataclasses import fields

import numpy as np
from ..jit import njit

from .base import Operation

POINT_FIELDS = tuple(f.name for f in fields(Operation))[:23]
N_OUT = len(POINT_FIELDS)
PointOperation = namedtuple("PointOperation", POINT_FIELDS)
PointOperation.__doc__ = "One operating point: the fields of Operation (before the battery step) as floats."

# output columns
(O_FUEL, O_ON, O_WE, O_TE, O_WM, O_TM, O_PM, O_WG, O_TG, O_PG, O_BUS, O_GEAR, O_RATIO, O_WHEEL, O_BRAKE, O_ELOSS,
 O_MLOSS, O_GLOSS, O_TLOSS, O_CLOSS, O_AUX, O_PFUEL, O_FLAGS) = range(23)

# slots of the flat data pack
E_MX, E_MY, E_MZ, E_CW, E_TMAX, E_TCT, E_SC = range(7)  # engine (ext. fuel map, curves, scalars)
M0, G0 = 7, 14  # motor and generator: +0 scalars, +1..3 loss map x y z, +4 curve speed, +5 max, +6 min
T_SC, T_A1, T_A2, T_A3, T_A4 = 21, 22, 23, 24, 25  # topology scalars and arrays
N_SLOTS = 26

KIND_CONVENTIONAL, KIND_PARALLEL, KIND_SERIES, KIND_POWER_SPLIT = 0, 1, 2, 3
NAN = np.nan
INF = np.inf

ENGINE_TORQUE, ENGINE_SPEED, MOTOR_TORQUE, MOTOR_SPEED = 1, 2, 4, 8
GENERATOR_TORQUE, GENERATOR_SPEED, CONTROL_RANGE, DRIVELINE_OPEN = 16, 32, 512, 1024
BUS_TIE_WEIGHT = 1e-12
COST_ROUNDING = 1e-12


# -- elementary functions (same floats as numpy) ----------------------------------------
@njit(cache=True)
def _seg(P, I, k):
    o = I[2 * k]
    return P[o:o + I[2 * k + 1]]


@njit(cache=True)
def interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` for one float (numpy's algorithm and rounding)."""
    n = xp.size
    if x != x:
        return x
    if n == 1:
        return fp[0]
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    j = np.searchsorted(xp, x, side="right") - 1
    if j >= n - 1:
        return fp[n - 1]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if r != r:
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if r != r and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


@njit(cache=True)
def _locate(a, q):
    n = a.size
    qc = min(max(q, a[0]), a[n - 1])
    i = np.searchsorted(a, qc, side="right") - 1
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, (qc - a[i]) / (a[i + 1] - a[i])


@njit(cache=True)
def map2d(x, y, z, xq, yq):
    """:class:`models.maps.Map2D` at one point (``z`` flattened row-major)."""
    if xq != xq or yq != yq:
        return NAN
    i, tx = _locate(x, xq)
    j, ty = _locate(y, yq)
    ny = y.size
    z00 = z[i * ny + j]
    z01 = z[i * ny + j + 1]
    z10 = z[(i + 1) * ny + j]
    z11 = z[(i + 1) * ny + j + 1]
    return (1 - tx) * ((1 - ty) * z00 + ty * z01) + tx * ((1 - ty) * z10 + ty * z11)


@njit(cache=True)
def _right(P, o, n, x):
    """``np.searchsorted(P[o:o + n], x, side="right")`` (no NaN)."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) >> 1
        if P[o + mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _interp_at(P, I, kx, ky, x):
    """:func:`interp` of slot ``ky`` over slot ``kx`` of the pack (without slicing)."""
    ox, n, oy = I[2 * kx], I[2 * kx + 1], I[2 * ky]
    if x != x:
        return x
    if n == 1:
        return P[oy]
    if x < P[ox]:
        return P[oy]
    if x > P[ox + n - 1]:
        return P[oy + n - 1]
    j = _right(P, ox, n, x) - 1
    if j >= n - 1:
        return P[oy + n - 1]
    if P[ox + j] == x:
        return P[oy + j]
    slope = (P[oy + j + 1] - P[oy + j]) / (P[ox + j + 1] - P[ox + j])
    r = slope * (x - P[ox + j]) + P[oy + j]
    if r != r:
        r = slope * (x - P[ox + j + 1]) + P[oy + j + 1]
        if r != r and P[oy + j] == P[oy + j + 1]:
            r = P[oy + j]
    return r


@njit(cache=True)
def _locate_at(P, o, n, q):
    qc = min(max(q, P[o]), P[o + n - 1])
    i = _right(P, o, n, qc) - 1
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, (qc - P[o + i]) / (P[o + i + 1] - P[o + i])


@njit(cache=True)
def _map_at(P, I, kx, ky, kz, xq, yq):
    """:func:`map2d` on slots ``kx``, ``ky``, ``kz`` of the pack (without slicing)."""
    if xq != xq or yq != yq:
        return NAN
    i, tx = _locate_at(P, I[2 * kx], I[2 * kx + 1], xq)
    ny = I[2 * ky + 1]
    j, ty = _locate_at(P, I[2 * ky], ny, yq)
    oz = I[2 * kz]
    z00 = P[oz + i * ny + j]
    z01 = P[oz + i * ny + j + 1]
    z10 = P[oz + (i + 1) * ny + j]
    z11 = P[oz + (i + 1) * ny + j + 1]
    return (1 - tx) * ((1 - ty) * z00 + ty * z01) + tx * ((1 - ty) * z10 + ty * z11)


@njit(cache=True)
def _val(P, I, k, j):
    """Element ``j`` of slot ``k``."""
    return P[I[2 * k] + j]


@njit(cache=True)
def _stage_in(t, ratio, eff):
    return t / (ratio * eff) if t >= 0 else t * eff / ratio


@njit(cache=True)
def _stage_out(t, ratio, eff):
    return t * ratio * eff if t >= 0 else t * ratio / eff


@njit(cache=True)
def _fuel_rate(P, I, w, t):
    v = _map_at(P, I, E_MX, E_MY, E_MZ, w, t)
    return v if v != v else max(v, 0.0)


@njit(cache=True)
def _engine_max_torque(P, I, w):
    return _interp_at(P, I, E_CW, E_TMAX, w)


@njit(cache=True)
def _engine_ct_torque(P, I, w):
    return _interp_at(P, I, E_CW, E_TCT, w)


@njit(cache=True)
def _engine_bad(P, I, w, t):
    bad_speed = (w < _val(P, I, E_SC, 1) * (1 - 1e-9)) or (w > _val(P, I, E_SC, 2) * (1 + 1e-9))
    bad_torque = t > _engine_max_torque(P, I, w) + 1e-9
    return bad_speed, bad_torque


@njit(cache=True)
def _m_curve_speed(P, I, b, w):
    return abs(w) if _val(P, I, b, 3) > 0 else w


@njit(cache=True)
def _m_max_torque(P, I, b, w):
    if _val(P, I, b, 0) == 1.0:  # DC machine
        sc = _seg(P, I, b)
        wa = abs(w)
        i_volt = (sc[7] - sc[4] * wa) / sc[5]
        return sc[4] * max(min(sc[6], i_volt), 0.0)
    return _interp_at(P, I, b + 4, b + 5, _m_curve_speed(P, I, b, w))


@njit(cache=True)
def _m_min_torque(P, I, b, w):
    if _val(P, I, b, 0) == 1.0:
        return -_val(P, I, b, 4) * _val(P, I, b, 6) + 0.0 * w
    return _interp_at(P, I, b + 4, b + 6, _m_curve_speed(P, I, b, w))


@njit(cache=True)
def _m_loss(P, I, b, w, t):
    if _val(P, I, b, 0) == 1.0:
        i = t / _val(P, I, b, 4)
        return _val(P, I, b, 5) * i * i + 0.0 * w
    return _map_at(P, I, b + 1, b + 2, b + 3, w, t)


@njit(cache=True)
def _m_power(P, I, b, w, t):
    return t * w + _m_loss(P, I, b, w, t)


@njit(cache=True)
def _m_bad(P, I, b, w, t):
    bad_speed = (w > _val(P, I, b, 2) * (1 + 1e-9)) or (w < _val(P, I, b, 1) * (1 + 1e-9) - 1e-9)
    bad_torque = (t > _m_max_torque(P, I, b, w) + 1e-6) or (t < _m_min_torque(P, I, b, w) - 1e-6)
    return bad_speed, bad_torque


@njit(cache=True)
def _regen_limit(P, I, b, w, p_max):
    a = _m_min_torque(P, I, b, w)
    c = -p_max / w if w > 0 else 0.0
    if a != a or c != c:
        return NAN
    return max(a, c)


# -- topologies ----------------------------------------------------------------------
@njit(cache=True)
def _conventional(P, I, w_wheel, t_wheel, gear_in, out):
    sc = _seg(P, I, T_SC)
    ratios = _seg(P, I, T_A1)
    esc = _seg(P, I, E_SC)
    n_gears, fd_r, fd_eta, gb_eta, aux = int(sc[0]), sc[1], sc[2], sc[3], sc[4]
    idle, cutoff, lhv = esc[0], esc[3], esc[4]
    gear = 0 if gear_in < 0 else gear_in
    bad_gear = gear < 0 or gear > n_gears
    g_safe = min(max(gear, 0), n_gears)
    ratio = NAN if g_safe == 0 else ratios[g_safe - 1]
    engaged = g_safe > 0 and w_wheel > 0
    r = ratio if engaged else 1.0
    w_fd_in = w_wheel * fd_r
    t_fd_in = _stage_in(t_wheel, fd_r, fd_eta)
    w_gb = w_fd_in * r
    t_gb = _stage_in(t_fd_in, r, gb_eta)
    driving = t_gb > 0
    below_idle = w_gb < idle
    open_clutch = (not engaged) or (below_idle and not driving)
    slip = engaged and below_idle and driving
    w_e = idle if (open_clutch or slip) else w_gb
    if open_clutch:
        t_gb = 0.0
    t_aux = aux / w_e
    t_e_req = t_gb + t_aux
    t_ct = _engine_ct_torque(P, I, w_e)
    dragged = t_e_req < t_ct
    t_e = t_ct if dragged else t_e_req
    fuel = _fuel_rate(P, I, w_e, t_e)
    if dragged and w_e >= cutoff:
        fuel = 0.0
    t_gb_eff = t_e - t_aux
    t_fd_eff = _stage_out(t_gb_eff, r, gb_eta)
    t_wheel_eff = _stage_out(t_fd_eff, fd_r, fd_eta)
    if open_clutch:
        t_wheel_eff = 0.0
    brake_torque = t_wheel - t_wheel_eff
    p_wheel = t_wheel * w_wheel
    p_brake = -brake_torque * w_wheel
    p_gb_in = 0.0 if open_clutch else t_gb_eff * w_gb
    p_fd_in = 0.0 if open_clutch else t_fd_eff * w_fd_in
    p_wheel_drv = t_wheel_eff * w_wheel
    p_clutch = t_gb_eff * (w_e - w_gb) if slip else 0.0
    p_e = t_e * w_e
    p_fuel = fuel * lhv
    bad_speed, bad_torque = _engine_bad(P, I, w_e, t_e)
    flags = 0
    if bad_torque:
        flags |= ENGINE_TORQUE
    if bad_speed:
        flags |= ENGINE_SPEED
    if bad_gear:
        flags |= CONTROL_RANGE
    if t_wheel > 1e-9 and w_wheel > 0 and not engaged:
        flags |= DRIVELINE_OPEN
    if brake_torque > 1e-6 * (1 + abs(t_wheel)):
        flags |= ENGINE_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0, w_e, t_e
    out[O_BUS] = 0.0
    out[O_GEAR] = g_safe if engaged else 0
    out[O_RATIO] = ratio if engaged else NAN
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS] = p_wheel, p_brake, p_fuel - p_e
    out[O_TLOSS] = (p_gb_in - p_fd_in) + (p_fd_in - p_wheel_drv)
    out[O_CLOSS], out[O_AUX], out[O_PFUEL], out[O_FLAGS] = p_clutch, aux + 0.0 * p_e, p_fuel, flags


@njit(cache=True)
def _parallel_at(P, I, w_wheel, t_wheel, p_e, x, out):
    """``Parallel._evaluate_at`` at one point (``x``: CVT ratio or gear)."""
    sc = _seg(P, I, T_SC)
    esc = _seg(P, I, E_SC)
    is_cvt, r_min, r_max, eta, n_gears = sc[0] > 0, sc[1], sc[2], sc[3], int(sc[4])
    fd_r, fd_eta, engine_clutch, motor_ratio, max_regen, aux = sc[5], sc[6], sc[7] > 0, sc[8], sc[9], sc[10]
    idle, lhv = esc[0], esc[4]
    flags = 0
    if p_e < 0:
        flags |= CONTROL_RANGE
    fuelled = p_e > 0
    if is_cvt:
        r = x
        if (r < r_min * (1 - 1e-9)) or (r > r_max * (1 + 1e-9)):
            flags |= CONTROL_RANGE
        gear = -1
        engaged = w_wheel > 0
    else:
        gear = 0 if x < 0 else int(x)
        if gear > n_gears:
            flags |= CONTROL_RANGE
        gsafe = min(max(gear, 0), n_gears)
        r = NAN if gsafe == 0 else _seg(P, I, T_A3)[gsafe - 1]
        engaged = gsafe > 0 and w_wheel > 0
    r_eff = r if engaged else 1.0
    w_out = w_wheel * fd_r
    t_out = _stage_in(t_wheel, fd_r, fd_eta)
    w_tx_in = w_out * r_eff
    t_s = _stage_in(t_out, r_eff, eta) if engaged else 0.0
    if t_wheel > 1e-9 and w_wheel > 0 and not engaged:
        flags |= DRIVELINE_OPEN
    launch = idle
    if is_cvt and fuelled:
        w_ool = _interp_at(P, I, T_A1, T_A2, p_e)
        w_free = w_ool if w_ool != w_ool else max(w_ool, launch)
    else:
        w_free = launch
    slip = engaged and (w_tx_in < launch) and fuelled
    if engaged and not slip:
        w_s = w_tx_in
    else:
        w_s = w_free if fuelled else w_tx_in
    if not engaged:
        w_s = w_free if fuelled else 0.0
    dragged = (not fuelled) and (not engine_clutch) and engaged and (w_tx_in >= launch)
    stopped_nc = (not fuelled) and (not engine_clutch) and (not dragged)
    w_e = w_s if (fuelled or dragged) else 0.0
    if fuelled:
        t_e = p_e / w_e if w_e > 0 else NAN
    else:
        t_e = 0.0
    if dragged:
        t_e = _engine_ct_torque(P, I, w_e)
    if stopped_nc:
        w_s = w_tx_in if engaged else 0.0
        if w_s > 0 and abs(t_s) > 0 and t_s > 0:
            flags |= ENGINE_SPEED
    w_m = motor_ratio * w_s
    t_m_req = (t_s - t_e) / motor_ratio
    regen_lim = _regen_limit(P, I, M0, w_m, max_regen)
    braking = (not fuelled) and (t_m_req < 0)
    t_m_clamped = regen_lim if t_m_req < regen_lim else t_m_req
    t_m = t_m_clamped if braking else t_m_req
    if stopped_nc and not engaged:
        t_m = 0.0
    fuel = _fuel_rate(P, I, w_e, t_e) if fuelled else 0.0
    p_el = _m_power(P, I, M0, w_m, t_m)
    p_bus = p_el + aux
    t_s_eff = t_e + motor_ratio * t_m if engaged else 0.0
    w_tx = w_tx_in if engaged else 0.0
    t_out_eff = _stage_out(t_s_eff, r_eff, eta)
    t_wh_eff = _stage_out(t_out_eff, fd_r, fd_eta)
    if not engaged:
        t_wh_eff = 0.0
    p_wheel = t_wheel * w_wheel
    p_brake = (t_wh_eff - t_wheel) * w_wheel
    p_tx_in = t_s_eff * w_tx
    p_fd_in = t_out_eff * w_out * (1.0 if engaged else 0.0)
    p_clutch = t_s_eff * (w_s - w_tx) if (engaged and not stopped_nc) else 0.0
    p_e_brake = t_e * w_e
    p_fuel = fuel * lhv
    bad_es, bad_et = _engine_bad(P, I, w_e, t_e)
    if fuelled and bad_et:
        flags |= ENGINE_TORQUE
    if (fuelled or dragged) and bad_es:
        flags |= ENGINE_SPEED
    bad_ms, bad_mt = _m_bad(P, I, M0, w_m, t_m)
    if bad_ms:
        flags |= MOTOR_SPEED
    if bad_mt:
        flags |= MOTOR_TORQUE
    if p_brake < -1e-6 * (1.0 + abs(p_wheel)):
        flags |= MOTOR_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0 if fuelled else 0.0, w_e, t_e
    out[O_WM], out[O_TM], out[O_PM], out[O_BUS] = w_m, t_m, p_el, p_bus
    out[O_GEAR] = gear if is_cvt else (gear if engaged else 0)
    out[O_RATIO] = r if engaged else NAN
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS], out[O_MLOSS] = p_wheel, p_brake, p_fuel - p_e_brake, p_el - t_m * w_m
    out[O_TLOSS] = (p_tx_in - p_fd_in) + (p_fd_in - t_wh_eff * w_wheel)
    out[O_CLOSS], out[O_AUX], out[O_PFUEL], out[O_FLAGS] = p_clutch, aux + 0.0 * p_e, p_fuel, flags


@njit(cache=True)
def _parallel(P, I, w_wheel, t_wheel, p_e, x, default_ratio, out):
    """``Parallel._evaluate``: ``default_ratio`` (CVT without a ratio control) picks the
    ratio of :meth:`Parallel._default_cvt_ratio`."""
    if not default_ratio:
        _parallel_at(P, I, w_wheel, t_wheel, p_e, x, out)
        return
    sc = _seg(P, I, T_SC)
    r_min, r_max, fd_r = sc[1], sc[2], sc[5]
    w_out = w_wheel * fd_r
    w_ool = _interp_at(P, I, T_A1, T_A2, p_e)
    r_on = w_ool / (w_out if w_out > 0 else NAN)
    if r_on == r_on:
        r_on = min(max(r_on, r_min), r_max)
    if not (r_on - r_on == 0.0):  # not finite
        r_on = r_max
    if not p_e <= 0:
        _parallel_at(P, I, w_wheel, t_wheel, p_e, r_on, out)
        return
    ratios = _seg(P, I, T_A4)
    best, jb = INF, 0
    for j in range(ratios.size):  # least bus power of the nine (argmin: the first on ties)
        _parallel_at(P, I, w_wheel, t_wheel, p_e, ratios[j], out)
        s = out[O_BUS] if out[O_FLAGS] == 0 else INF
        if s < best:
            best, jb = s, j
    _parallel_at(P, I, w_wheel, t_wheel, p_e, ratios[jb], out)


@njit(cache=True)
def _series(P, I, w_wheel, t_wheel, p, w_e_in, t_e_in, explicit, out):
    sc = _seg(P, I, T_SC)
    esc = _seg(P, I, E_SC)
    red_r, red_eta, max_regen, aux, p_line_max = sc[0], sc[1], sc[2], sc[3], sc[4]
    lhv = esc[4]
    flags = 0
    if explicit:
        on = (w_e_in > 0) and (t_e_in > 0)
        w_e = w_e_in if on else 0.0
        t_e = t_e_in if on else 0.0
    else:
        on = p > 0
        if (p < 0) or (p > p_line_max * (1 + 1e-9)):
            flags = CONTROL_RANGE
        w_e = _interp_at(P, I, T_A1, T_A2, p) if on else 0.0
        t_e = _interp_at(P, I, T_A1, T_A3, p) if on else 0.0
        ws = w_e if on else 1.0
        for _ in range(6):
            t_e = (p + _m_loss(P, I, G0, ws, -t_e)) / ws if on else 0.0
    fuel = _fuel_rate(P, I, w_e, t_e) if on else 0.0
    p_gen = -_m_power(P, I, G0, w_e, -t_e) if on else 0.0
    w_m = w_wheel * red_r
    t_m_req = _stage_in(t_wheel, red_r, red_eta)
    lim = _regen_limit(P, I, M0, w_m, max_regen)
    t_m = lim if t_m_req < lim else t_m_req
    if not w_m > 0:
        t_m = t_m_req if t_m_req > 0 else 0.0
    p_m = _m_power(P, I, M0, w_m, t_m)
    p_bus = p_m - p_gen + aux
    t_wh_eff = _stage_out(t_m, red_r, red_eta)
    p_wheel = t_wheel * w_wheel
    p_brake = (t_wh_eff - t_wheel) * w_wheel
    p_fuel = fuel * lhv
    p_e = t_e * w_e
    bad_es, bad_et = _engine_bad(P, I, w_e, t_e)
    bad_gs, bad_gt = _m_bad(P, I, G0, w_e, -t_e)
    bad_ms, bad_mt = _m_bad(P, I, M0, w_m, t_m)
    if on and bad_es:
        flags |= ENGINE_SPEED
    if on and bad_et:
        flags |= ENGINE_TORQUE
    if on and bad_gs:
        flags |= GENERATOR_SPEED
    if on and bad_gt:
        flags |= GENERATOR_TORQUE
    if bad_ms:
        flags |= MOTOR_SPEED
    if bad_mt:
        flags |= MOTOR_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0 if on else 0.0, w_e, t_e
    out[O_WM], out[O_TM], out[O_PM] = w_m, t_m, p_m
    out[O_WG], out[O_TG], out[O_PG], out[O_BUS] = w_e, -t_e, -p_gen, p_bus
    out[O_GEAR], out[O_RATIO] = -1.0, red_r
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS], out[O_MLOSS] = p_wheel, p_brake, p_fuel - p_e, p_m - t_m * w_m
    out[O_GLOSS], out[O_TLOSS] = p_e - p_gen, t_m * w_m - t_wh_eff * w_wheel
    out[O_AUX], out[O_PFUEL], out[O_FLAGS] = aux + 0.0 * p_e, p_fuel, flags


@njit(cache=True)
def _split_at(P, I, w_wheel, t_wheel, p_e, w_e_on, w_e_off, out):
    """``PowerSplit._evaluate_at`` at one point (``w_e_off`` NaN: the default unfuelled speed)."""
    sc = _seg(P, I, T_SC)
    esc = _seg(P, I, E_SC)
    gsc = _seg(P, I, G0)
    ns, nr, fd_r, fd_eta, max_regen, aux = sc[0], sc[1], sc[2], sc[3], sc[4], sc[5]
    e_max_speed, lhv = esc[2], esc[4]
    on = p_e > 0
    w_r = w_wheel * fd_r
    w_spin0 = (nr * w_r + ns * gsc[1]) / (ns + nr)
    w_spin = w_spin0 if w_spin0 != w_spin0 else max(0.0, w_spin0)
    w_off = w_spin if w_e_off != w_e_off else w_e_off
    spun = (not on) and (w_off > 0)
    w_e = w_e_on if on else w_off
    if on:
        t_e = p_e / w_e if w_e > 0 else NAN
    else:
        t_e = _engine_ct_torque(P, I, w_off) if spun else 0.0
    t_r_req = _stage_in(t_wheel, fd_r, fd_eta)
    t_sun = t_e * ns / (ns + nr)
    t_ring = t_e * nr / (ns + nr)
    t_g = -t_sun
    w_g = ((ns + nr) * w_e - nr * w_r) / ns
    t_m_req = t_r_req - t_ring
    lim = _regen_limit(P, I, M0, w_r, max_regen)
    braking = (not on) and (t_m_req < 0)
    t_m_cl = lim if t_m_req < lim else t_m_req
    t_m = t_m_cl if braking else t_m_req
    if (w_r <= 0) and (t_m < 0):
        t_m = 0.0
    fuel = _fuel_rate(P, I, w_e, t_e) if on else 0.0
    p_g = _m_power(P, I, G0, w_g, t_g)
    p_m = _m_power(P, I, M0, w_r, t_m)
    p_bus = p_g + p_m + aux
    t_r_eff = t_ring + t_m
    t_wh_eff = _stage_out(t_r_eff, fd_r, fd_eta)
    p_wheel = t_wheel * w_wheel
    p_brake = (t_wh_eff - t_wheel) * w_wheel
    p_fuel = fuel * lhv
    p_e_b = t_e * w_e
    bad_es, bad_et = _engine_bad(P, I, w_e, t_e)
    bad_gs, bad_gt = _m_bad(P, I, G0, w_g, t_g)
    bad_ms, bad_mt = _m_bad(P, I, M0, w_r, t_m)
    flags = 0
    if p_e < 0:
        flags |= CONTROL_RANGE
    if (on and bad_es) or (spun and (w_e > e_max_speed)):
        flags |= ENGINE_SPEED
    if on and bad_et:
        flags |= ENGINE_TORQUE
    if bad_gs:
        flags |= GENERATOR_SPEED
    if bad_gt:
        flags |= GENERATOR_TORQUE
    if bad_ms:
        flags |= MOTOR_SPEED
    if bad_mt:
        flags |= MOTOR_TORQUE
    if p_brake < -1e-6 * (1.0 + abs(p_wheel)):
        flags |= MOTOR_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0 if on else 0.0, w_e, t_e
    out[O_WM], out[O_TM], out[O_PM] = w_r, t_m, p_m
    out[O_WG], out[O_TG], out[O_PG], out[O_BUS] = w_g, t_g, p_g, p_bus
    out[O_GEAR], out[O_RATIO] = -1.0, NAN
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS], out[O_MLOSS] = p_wheel, p_brake, p_fuel - p_e_b, p_m - t_m * w_r
    out[O_GLOSS], out[O_TLOSS] = p_g - t_g * w_g, t_r_eff * w_r - t_wh_eff * w_wheel
    out[O_AUX], out[O_PFUEL], out[O_FLAGS] = aux + 0.0 * p_e, p_fuel, flags


@njit(cache=True)
def _split_candidates(P, I, p_e, fuel, order, ok):
    """Per candidate engine speed at a fuelled power ``p_e``: the fuel rate
    ``F(w_k, p_e / w_k)`` (as :func:`_split_at` computes it), the candidates by increasing
    fuel (``order``) and ``ok``: within the engine's speed range and full-load torque (the
    others are flagged infeasible by :func:`_split_at`)."""
    cand = _seg(P, I, T_A1)
    n = cand.size
    for k in range(n):
        t_e = p_e / cand[k]
        fuel[k] = _fuel_rate(P, I, cand[k], t_e)
        bad_s, bad_t = _engine_bad(P, I, cand[k], t_e)
        ok[k] = not (bad_s or bad_t)
        order[k] = k
    for a in range(1, n):  # insertion sort by fuel (stable)
        k = order[a]
        b = a - 1
        while b >= 0 and fuel[order[b]] > fuel[k]:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = k


@njit(cache=True)
def _split_search(P, I, w_wheel, t_wheel, p_e, fuel, order, ok, out):
    """The least-cost candidate speed at a fuelled power (module docstring) into ``out``;
    ``fuel``, ``order``, ``ok`` from :func:`_split_candidates`."""
    cand = _seg(P, I, T_A1)
    sc = _seg(P, I, T_SC)
    gsc = _seg(P, I, G0)
    msc = _seg(P, I, M0)
    ns, nr, fd_r, floor = sc[0], sc[1], sc[2], sc[6]
    w_r = w_wheel * fd_r
    bad_m = (w_r > msc[2] * (1 + 1e-9)) or (w_r < msc[1] * (1 + 1e-9) - 1e-9)
    best, kb = INF, 0
    if not bad_m:  # else every candidate is infeasible (MG2 speed): the first
        for a in range(cand.size):
            k = order[a]
            if best < INF and fuel[k] + BUS_TIE_WEIGHT * floor > best + COST_ROUNDING * (1.0 + abs(best)):
                break  # this and every later candidate costs more than the best
            if not ok[k]:
                continue
            w_g = ((ns + nr) * cand[k] - nr * w_r) / ns
            if (w_g > gsc[2] * (1 + 1e-9)) or (w_g < gsc[1] * (1 + 1e-9) - 1e-9):
                continue  # MG1 out of its speed range: infeasible
            _split_at(P, I, w_wheel, t_wheel, p_e, cand[k], NAN, out)
            c = out[O_FUEL] + BUS_TIE_WEIGHT * out[O_BUS] if out[O_FLAGS] == 0 else INF
            if c < best or (c == best and k < kb):
                best, kb = c, k
    _split_at(P, I, w_wheel, t_wheel, p_e, cand[kb], NAN, out)


@njit(cache=True)
def _split(P, I, w_wheel, t_wheel, p_e, w_e_on, explicit, out):
    """``PowerSplit._evaluate``: with ``explicit`` the given engine speed, else the
    candidate speed of least cost (module docstring)."""
    cand = _seg(P, I, T_A1)
    if explicit:
        _split_at(P, I, w_wheel, t_wheel, p_e, w_e_on, w_e_on, out)
        return
    if not p_e > 0:  # unfuelled: the candidate does not matter, the first
        _split_at(P, I, w_wheel, t_wheel, p_e, cand[0], NAN, out)
        return
    n = cand.size
    fuel, order, ok = np.empty(n), np.empty(n, np.int64), np.empty(n, np.bool_)
    _split_candidates(P, I, p_e, fuel, order, ok)
    _split_search(P, I, w_wheel, t_wheel, p_e, fuel, order, ok, out)


@njit(cache=True)
def split_tables(P, I, powers, fuel, order, ok):
    """:func:`_split_candidates` for each power of a fixed grid (rows)."""
    for j in range(powers.size):
        if powers[j] > 0:
            _split_candidates(P, I, powers[j], fuel[j], order[j], ok[j])


@njit(cache=True)
def split_row(P, I, w_wheel, t_wheel, powers, fuel, order, ok, out):
    """:func:`evaluate_row` of the power split with the candidate tables of
    :func:`split_tables` for the same powers."""
    cand = _seg(P, I, T_A1)
    for j in range(powers.size):
        if powers[j] > 0:
            _split_search(P, I, w_wheel, t_wheel, powers[j], fuel[j], order[j], ok[j], out[j])
        else:
            _split_at(P, I, w_wheel, t_wheel, powers[j], cand[0], NAN, out[j])


@njit(cache=True)
def evaluate_point(P, I, kind, mode, w_wheel, t_wheel, a, b, gear, out):
    """One operating point into ``out`` (``N_OUT`` floats). ``a``: the engine / genset
    power (or, series explicit, the engine speed), ``b``: CVT ratio / engine speed /
    engine torque of the explicit modes; ``mode`` 1: explicit (CVT ratio or gear given,
    series engine point, power-split engine speed), 0: the topology's default."""
    if kind == KIND_CONVENTIONAL:
        _conventional(P, I, w_wheel, t_wheel, gear, out)
    elif kind == KIND_PARALLEL:
        if mode == 1:
            _parallel(P, I, w_wheel, t_wheel, a, b, False, out)
        else:
            cvt = _seg(P, I, T_SC)[0] > 0
            _parallel(P, I, w_wheel, t_wheel, a, float(gear), cvt, out)
    elif kind == KIND_SERIES:
        _series(P, I, w_wheel, t_wheel, a, a, b, mode == 1, out)
    else:
        _split(P, I, w_wheel, t_wheel, a, b, mode == 1, out)


@njit(cache=True)
def evaluate_row(P, I, kind, w_wheel, t_wheel, powers, gear, out):
    """The topology's default evaluation for each engine / genset power of ``powers`` at one
    step: ``out[j]`` (``len(powers) x N_OUT``)."""
    for j in range(powers.size):
        evaluate_point(P, I, kind, 0, w_wheel, t_wheel, powers[j], 0.0, gear, out[j])


@njit(cache=True)
def battery_row(soc, power, dt, tab_soc, tab_ocv, tab_rd, tab_rc, cap_Ah, eta_c, i_dis, i_chg, soc_min, soc_max,
                soc_next, flags):
    """:meth:`models.components.battery.Battery.step` at one SOC for each terminal power
    (tables: :meth:`Battery.soc_tables`): the next SOC and the battery's infeasibility bits
    (BATTERY_POWER 64, BATTERY_CURRENT 128, SOC_WINDOW 256)."""
    v = interp(soc, tab_soc, tab_ocv)
    r_d = interp(soc, tab_soc, tab_rd)
    r_c = interp(soc, tab_soc, tab_rc)
    for j in range(power.size):
        p = power[j]
        r = r_d if p > 0 else r_c
        disc = v * v - 4.0 * r * p
        f = 0
        if disc < 0:
            soc_next[j] = NAN
            flags[j] = 64 | 256
            continue
        i = 2.0 * p / (v + np.sqrt(disc))
        eff = eta_c if i < 0 else 1.0
        sn = soc - eff * i * dt / (3600.0 * cap_Ah)
        if (i > i_dis * (1 + 1e-9)) or (i < -i_chg * (1 + 1e-9)):
            f |= 128
        if (sn < soc_min - 1e-12) or (sn > soc_max + 1e-12):
            f |= 256
        soc_next[j] = sn
        flags[j] = f


# -- Python side ---------------------------------------------------------------------
class _Pack:
    def __init__(self):
        self.slots = [np.zeros(1)] * N_SLOTS

    def put(self, slot, a):
        self.slots[slot] = np.ascontiguousarray(np.asarray(a, dtype=float).ravel())

    def build(self):
        sizes = [s.size for s in self.slots]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        index = np.empty(2 * N_SLOTS, dtype=np.int64)
        index[0::2], index[1::2] = offsets, sizes
        return np.concatenate(self.slots), index


def _pack_machine(pack, base, m):
    from ..components.electric_machine import DCMachine, MapMachine

    if type(m) is MapMachine:
        lm = m.loss_map
        pack.put(base, [0.0, m.min_speed_rad_s, m.max_speed_rad_s, 1.0 if m.curve_speed_rad_s[0] >= 0 else 0.0,
                        0.0, 0.0, 0.0, 0.0])
        pack.put(base + 1, lm.x)
        pack.put(base + 2, lm.y)
        pack.put(base + 3, lm.z)
        pack.put(base + 4, m.curve_speed_rad_s)
        pack.put(base + 5, m.max_motor_torque_Nm)
        pack.put(base + 6, m.max_generator_torque_Nm)
        return True
    if type(m) is DCMachine:
        pack.put(base, [1.0, m.min_speed_rad_s, m.max_speed_rad_s, 1.0, m.k_Vs_per_rad, m.resistance_ohm,
                        m.max_current_A, m.max_voltage_V])
        return True
    return False


class ScalarPowertrain:
    """Compiled scalar evaluation of ``pt`` (see the module docstring)."""

    def __init__(self, pt):
        from ..components.engine import Engine
        from ..components.transmission import CVT

        self.pt, self.kind, self.supported = pt, pt.kind, False
        kinds = {"conventional": KIND_CONVENTIONAL, "parallel": KIND_PARALLEL, "series": KIND_SERIES,
                 "power_split": KIND_POWER_SPLIT}
        from . import Conventional, Parallel, PowerSplit, Series

        classes = {"conventional": Conventional, "parallel": Parallel, "series": Series, "power_split": PowerSplit}
        if pt.kind not in kinds or type(pt) is not classes[pt.kind] or type(pt.engine) is not Engine:
            return
        self.code = kinds[pt.kind]
        e, pack = pt.engine, _Pack()
        m = e._ext_map
        pack.put(E_MX, m.x)
        pack.put(E_MY, m.y)
        pack.put(E_MZ, m.z)
        pack.put(E_CW, e.curve_speed_rad_s)
        pack.put(E_TMAX, e.max_torque_Nm)
        pack.put(E_TCT, e.closed_throttle_torque_Nm)
        pack.put(E_SC, [e.idle_speed_rad_s, e.min_speed_rad_s, e.max_speed_rad_s, e.fuel_cutoff_speed_rad_s,
                        e.lhv_J_per_g])
        if pt.kind == "conventional":
            gb, fd = pt.gearbox, pt.final_drive
            pack.put(T_SC, [gb.n_gears, fd.ratio, fd.efficiency, gb.efficiency, pt.aux_mech_W])
            pack.put(T_A1, gb.ratios)
        elif pt.kind == "parallel":
            if not _pack_machine(pack, M0, pt.motor):
                return
            tx, fd = pt.transmission, pt.final_drive
            cvt = isinstance(tx, CVT)
            pack.put(T_SC, [1.0 if cvt else 0.0, tx.ratio_min if cvt else 0.0, tx.ratio_max if cvt else 0.0,
                            tx.efficiency, 0 if cvt else tx.n_gears, fd.ratio, fd.efficiency,
                            1.0 if pt.engine_clutch else 0.0, pt.motor_ratio, pt.max_regen_power_W, pt.aux_elec_W])
            p, w, _, _ = pt._ool
            ok = np.isfinite(w)
            pack.put(T_A1, p[ok])
            pack.put(T_A2, w[ok])
            if cvt:
                pack.put(T_A4, np.linspace(tx.ratio_min, tx.ratio_max, 9))
            else:
                pack.put(T_A3, tx.ratios)
        elif pt.kind == "series":
            if not (_pack_machine(pack, M0, pt.motor) and _pack_machine(pack, G0, pt.generator)):
                return
            red = pt.reduction
            pl, wl, tl, _ = pt._line
            ok = np.isfinite(wl)
            pack.put(T_SC, [red.ratio, red.efficiency, pt.max_regen_power_W, pt.aux_elec_W, pl[ok][-1]])
            pack.put(T_A1, pl[ok])
            pack.put(T_A2, wl[ok])
            pack.put(T_A3, tl[ok])
        else:
            if not (_pack_machine(pack, M0, pt.motor) and _pack_machine(pack, G0, pt.generator)):
                return
            pg, fd = pt.planetary, pt.final_drive
            pack.put(T_SC, [pg.sun_teeth, pg.ring_teeth, fd.ratio, fd.efficiency, pt.max_regen_power_W,
                            pt.aux_elec_W, pt._bus_floor_W])
            pack.put(T_A1, pt.speed_candidates)
        self.P, self.I = pack.build()
        self._out = np.zeros(N_OUT)
        self._tables = None
        self.supported = True
        self.power_name = {"series": "genset_power_W", "conventional": None}.get(pt.kind, "engine_power_W")

    def point(self, w_wheel: float, t_wheel: float, gear: int, controls) -> PointOperation:
        """``pt.evaluate(StepDemand(wheel_speed_rad_s=w_wheel, wheel_torque_Nm=t_wheel,
        gear=gear, ...), controls)`` as a :class:`PointOperation`."""
        mode, a, b = 0, 0.0, 0.0
        k = self.kind
        if k == "conventional":
            gear = int(controls.get("gear", gear))
        elif k == "parallel":
            a = float(controls.get("engine_power_W", 0.0))
            if "cvt_ratio" in controls:
                mode, b = 1, float(controls["cvt_ratio"])
            elif "gear" in controls:
                mode, b = 1, float(controls["gear"])
        elif k == "series":
            if "engine_speed_rad_s" in controls or "engine_torque_Nm" in controls:
                mode, a, b = 1, float(controls["engine_speed_rad_s"]), float(controls["engine_torque_Nm"])
            else:
                a = float(controls.get("genset_power_W", 0.0))
        else:
            a = float(controls.get("engine_power_W", 0.0))
            if "engine_speed_rad_s" in controls:
                mode, b = 1, float(controls["engine_speed_rad_s"])
        out = self._out
        evaluate_point(self.P, self.I, self.code, mode, float(w_wheel), float(t_wheel), a, b, int(gear), out)
        return PointOperation._make(out.tolist())

    def row(self, w_wheel: float, t_wheel: float, gear: int, powers) -> np.ndarray:
        """The default evaluation at each power of ``powers`` (1-D): ``len(powers) x N_OUT``
        (the power split's candidate tables are kept for the last grid of powers)."""
        powers = np.ascontiguousarray(powers, dtype=float)
        out = np.empty((powers.size, N_OUT))
        if self.code == KIND_POWER_SPLIT:
            if self._tables is None or self._tables[0] is not powers:
                n_k = self.pt.speed_candidates.size
                tabs = (np.zeros((powers.size, n_k)), np.zeros((powers.size, n_k), np.int64),
                        np.zeros((powers.size, n_k), np.bool_))
                split_tables(self.P, self.I, powers, *tabs)
                self._tables = (powers,) + tabs
            split_row(self.P, self.I, float(w_wheel), float(t_wheel), powers, *self._tables[1:], out)
            return out
        evaluate_row(self.P, self.I, self.code, float(w_wheel), float(t_wheel), powers, int(gear), out)
        return out


def battery_arrays(b):
    """Arguments of :func:`battery_row` for battery ``b``, or None where it has no tables."""
    tabs = b.soc_tables()
    if tabs is None:
        return None
    return tuple(np.ascontiguousarray(a, dtype=float) for a in tabs) + (
        float(b.capacity_Ah), float(b.coulombic_efficiency), float(b.max_discharge_current_A),
        float(b.max_charge_current_A), float(b.soc_min), float(b.soc_max))


@njit(cache=True)
def battery_point(soc, p, dt, tab_soc, tab_ocv, tab_rd, tab_rc, cap_Ah, eta_c, i_dis, i_chg, soc_min, soc_max):
    """:meth:`models.components.battery.Battery.step_scalar` (the same tuple, the same floats)."""
    v = interp(soc, tab_soc, tab_ocv)
    r = interp(soc, tab_soc, tab_rd) if p > 0 else interp(soc, tab_soc, tab_rc)
    disc = v * v - 4.0 * r * p
    if disc < 0:
        return NAN, NAN, NAN, NAN, NAN, NAN, NAN, True, False, True
    i = 2.0 * p / (v + np.sqrt(disc))
    r = interp(soc, tab_soc, tab_rd) if i > 0 else interp(soc, tab_soc, tab_rc)
    eff = eta_c if i < 0 else 1.0
    soc_next = soc - eff * i * dt / (3600.0 * cap_Ah)
    bad_i = (i > i_dis * (1 + 1e-9)) or (i < -i_chg * (1 + 1e-9))
    bad_soc = (soc_next < soc_min - 1e-12) or (soc_next > soc_max + 1e-12)
    return i, v - r * i, soc_next, r * i * i, v * i, eff * v * i, (eff - 1.0) * v * i, False, bad_i, bad_soc


def table_battery(b):
    """:func:`battery_arrays` for the shipped table batteries (:class:`TableBattery`,
    :class:`ModulePack`, whose ``ocv`` / ``resistance`` are ``np.interp`` in
    :meth:`Battery.soc_tables`), else None."""
    from ..components.battery import ModulePack, TableBattery

    if b is None or type(b) not in (TableBattery, ModulePack):
        return None
    return battery_arrays(b)
