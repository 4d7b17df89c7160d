"""The traction battery's internal-resistance ("Rint") step, written once.

Sign convention: terminal power ``P`` and current ``I`` > 0 discharging.

    I = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P))      (the physical root; R by the sign of P)
    V_oc^2 < 4 R P: the battery cannot deliver P (BATTERY_POWER and SOC_WINDOW set)
    SOC' = SOC - (eta I + I_leak) dt / (3600 Q)  (eta = eta_c while charging, else 1)
    U = V_oc - R I (R by the sign of I), loss R I^2, chemical power V_oc I,
    stored power (eta I + I_leak) V_oc, coulombic loss ((eta - 1) I + I_leak) V_oc
    (V_oc: its mean over the step, below)

``I_leak`` [A] is the self-discharge (leakage) current, 0 for the batteries' data, a
supercapacitor's leakage current for one (:class:`models.components.Supercapacitor`); the
charge it takes is a side loss like the coulombic one, so ``stored = chemical + coulombic``.

``V_oc`` and ``R`` are taken at the SOC at the start of the step, linear in the pack
tables over SOC (:meth:`models.Battery.soc_tables`); within the step the open-circuit voltage
moves with the charge drawn, and its mean over the step, ``V_oc - R_d I`` with

    R_d = (dV_oc/dSOC) dt / (2 * 3600 Q)         (the "drift resistance", :func:`drift_resistance`)

is what the current meets (exact for an open-circuit voltage linear in SOC, a capacitor's;
about 1 mohm against 1 ohm for the NiMH packs at 1 s, and for the series HEV's
supercapacitor 18 mohm against its 38 mohm ESR). With the SOC's own change, the mean is
``V_m = V_oc - R_d (eta I + I_leak)`` (:func:`step_tables`): ``I`` as above with ``V_oc - R_d
I_leak`` behind ``R + eta R_d``, ``U = V_m - R I``, chemical power ``V_m I``, stored and
coulombic power at ``V_m``; the loss is ``R I^2``. Limits: ``-I_chg (1 + RTOL) <= I <=
I_dis (1 + RTOL)`` (BATTERY_CURRENT), the terminal voltage window ``U_min (1 - RTOL) <= U <=
U_max (1 + RTOL)`` (BATTERY_VOLTAGE; the cells' voltage limits times the cells in series),
``SOC_min - SOC_ATOL <= SOC' <= SOC_max + SOC_ATOL`` for a discharging, resp. charging, current
(SOC_WINDOW): the window limits what the current does, so a storage left idle at its floor that
self-discharges below it (a supercapacitor's leakage) is not outside it. The voltage window is a
current limit that depends on the SOC: ``I <= (V_oc - U_min) / R_dis`` discharging,
``-I <= (U_max - V_oc) / R_chg`` charging (:func:`current_limits_at`).
"""

import numpy as np

from ..jit import njit, noalloc
from .limits import BATTERY_CURRENT, BATTERY_POWER, BATTERY_VOLTAGE, RTOL, SOC_ATOL, SOC_WINDOW
from .record import record
from .tables import interp, slope_at

#: pack tables over SOC (soc, ocv [V], r_discharge, r_charge [ohm]), capacity [Ah],
#: coulombic efficiency [-], current limits [A] (> 0), SOC window [-], terminal voltage
#: window [V] (0 and inf where the data give none), self-discharge current [A] (>= 0)
RintRecord = record("RintRecord", "soc ocv r_discharge r_charge capacity_Ah coulombic_efficiency "
                                      "max_discharge_current max_charge_current soc_min soc_max v_min v_max "
                                      "leakage_current")

#: one battery step (:func:`step`); ``flags``: the battery's infeasibility bits
BatteryPoint = record("BatteryPoint", "current voltage ocv soc_next loss chemical_power stored_power "
                                          "coulombic_loss flags")


@njit(noalloc=True, inline="always")
def rint_current(v, r, p):
    """``(I, deliverable)``: the Rint current [A] for terminal power ``p`` [W] at open-circuit
    voltage ``v`` [V] and resistance ``r`` [ohm]; where ``V_oc^2 < 4 R P`` the power cannot be
    delivered (``deliverable`` False, ``I`` then that of ``sqrt(0)``)."""
    disc = v * v - 4.0 * r * p
    return 2.0 * p / (v + np.sqrt(max(disc, 0.0))), disc >= 0.0


@njit(noalloc=True, inline="always")
def soc_change(i, eta_c, leak, dt_per_capacity):
    """SOC change over a step of the current ``i`` [A]; ``dt_per_capacity = dt / (3600 Q)``
    [1/A] (coulombic efficiency ``eta_c`` on charge, self-discharge current ``leak`` [A])."""
    eff = eta_c if i < 0 else 1.0
    return -(eff * i + leak) * dt_per_capacity


@noalloc
def dt_per_capacity(b, dt):
    """``dt / (3600 Q)`` [1/A] of battery ``b`` for a step of ``dt`` [s]."""
    return dt / (3600.0 * b.capacity_Ah)


@noalloc
def current_limits(b):
    """``(lowest, highest)`` admissible current [A] (tolerance included)."""
    return -b.max_charge_current * (1 + RTOL), b.max_discharge_current * (1 + RTOL)


@noalloc
def current_limits_at(b, v, r_dis, r_chg):
    """``(lowest, highest)`` current [A] within the current limits and the terminal voltage
    window at open-circuit voltage ``v`` and resistances ``r_dis``, ``r_chg`` (no tolerance)."""
    hi = min(b.max_discharge_current, max((v - b.v_min) / r_dis, 0.0))
    lo = -min(b.max_charge_current, max((b.v_max - v) / r_chg, 0.0))
    return lo, hi


@noalloc
def current_window(b, v, r_dis, r_chg):
    """``(lowest, highest)`` admissible current [A] at open-circuit voltage ``v`` and
    resistances ``r_dis``, ``r_chg``: the current limits and the terminal voltage window
    ``v_min <= V_oc - R I <= v_max``, with the tolerances of :func:`step_at` (a current
    inside is flagged neither ``BATTERY_CURRENT`` nor ``BATTERY_VOLTAGE``)."""
    i_lo, i_hi = current_limits(b)
    return max(i_lo, -(b.v_max * (1 + RTOL) - v) / r_chg), min(i_hi, (v - b.v_min * (1 - RTOL)) / r_dis)


@noalloc
def soc_limits(b):
    """``(lowest, highest)`` admissible next SOC [-] (tolerance included)."""
    return b.soc_min - SOC_ATOL, b.soc_max + SOC_ATOL


@noalloc
def ocv(b, soc):
    """Open-circuit voltage [V] at ``soc``."""
    return interp(soc, b.soc, b.ocv)


@noalloc
def resistance(b, soc, discharging):
    """Internal resistance [ohm] at ``soc`` (discharge or charge table)."""
    return interp(soc, b.soc, b.r_discharge) if discharging else interp(soc, b.soc, b.r_charge)


@noalloc
def drift_resistance(b, soc, dt):
    """``R_d = (dV_oc/dSOC) dt / (2 * 3600 Q)`` [ohm] at ``soc`` for a step of ``dt`` [s]: the
    open-circuit voltage's change within the step as a resistance (module docstring)."""
    return 0.5 * slope_at(soc, b.soc, b.ocv) * dt_per_capacity(b, dt)


@noalloc
def step_tables(b, soc, v, r_dis, r_chg, dt):
    """``(V, R_dis, R_chg)`` the step's current meets, from the tables at its start (:func:`at_soc`):
    the open-circuit voltage's mean over the step is ``V_oc - R_d (eta I + I_leak)``, so the
    current sees ``V_oc - R_d I_leak`` behind ``R_dis + R_d`` discharging and ``R_chg + eta_c
    R_d`` charging (:func:`drift_resistance`; module docstring)."""
    rd = drift_resistance(b, soc, dt)
    return v - rd * b.leakage_current, r_dis + rd, r_chg + b.coulombic_efficiency * rd


@noalloc
def at_soc(b, soc):
    """``(V_oc, R_discharge, R_charge)`` at ``soc`` (a step's tables, looked up once for all
    the powers tried at that SOC)."""
    return ocv(b, soc), resistance(b, soc, True), resistance(b, soc, False)


@noalloc
def step_at(b, soc, v, r_dis, r_chg, p, dt):
    """The battery step (module docstring) from ``soc`` with its tables ``v``, ``r_dis``,
    ``r_chg`` (:func:`at_soc`) as a :class:`BatteryPoint` (``ocv``: at the step's start)."""
    ve, rde, rce = step_tables(b, soc, v, r_dis, r_chg, dt)
    i, deliverable, soc_next, u, vm, r, eff = step_core(b, soc, ve, rde, rce, r_dis, r_chg, p, dt)
    if not deliverable:
        nan = np.nan
        return BatteryPoint(nan, nan, v, nan, nan, nan, nan, nan, BATTERY_POWER | SOC_WINDOW)
    leak = b.leakage_current
    chemical, stored = chemical_and_stored(i, vm, eff, leak)
    return BatteryPoint(i, u, v, soc_next, r * i * i, chemical, stored, (eff - 1.0) * vm * i + leak * vm,
                        limit_flags(b, i, u, soc_next))


@njit(noalloc=True, inline="always")
def chemical_and_stored(i, vm, eff, leak):
    """``(V_m I, (eta I + I_leak) V_m)`` [W]: the chemical and the stored power of a step of
    current ``I`` [A] (> 0 discharging) at the open-circuit voltage's mean ``V_m`` [V], ``eta``
    the coulombic factor of its direction, ``I_leak`` the self-discharge current [A] (module
    docstring)."""
    return vm * i, eff * vm * i + leak * vm


@njit(noalloc=True, inline="always")
def step_core(b, soc, ve, rde, rce, r_dis, r_chg, p, dt):
    """The step's arithmetic (module docstring) at terminal power ``p`` [W] from ``soc``, with
    the step's tables ``ve``, ``rde``, ``rce`` (:func:`step_tables`) and the resistances
    ``r_dis``, ``r_chg`` at ``soc``: ``(I [A], deliverable, SOC' [-], U [V], V_m [V], R [ohm],
    eta [-])``, ``I > 0`` discharging, ``U`` the terminal voltage, ``V_m`` the open-circuit
    voltage's mean over the step, ``R`` the resistance and ``eta`` the coulombic factor of the
    current's direction; where ``p`` cannot be delivered, the values of
    ``sqrt(0)`` (:func:`rint_current`). No branches, so that a loop over powers that calls it
    vectorises (:func:`step_at` for one point; the decisions of ECMS and DP's boundary lines
    over a row)."""
    i, deliverable = rint_current(ve, rde if p > 0 else rce, p)
    r, r_e = (r_dis, rde) if i > 0 else (r_chg, rce)
    eff = b.coulombic_efficiency if i < 0 else 1.0
    soc_next = soc + soc_change(i, b.coulombic_efficiency, b.leakage_current, dt_per_capacity(b, dt))
    u = ve - r_e * i
    return i, deliverable, soc_next, u, u + r * i, r, eff


@njit(noalloc=True, inline="always")
def limit_flags(b, i, u, soc_next):
    """The limits a step of current ``i`` [A] to terminal voltage ``u`` [V] and SOC
    ``soc_next`` violates (module docstring): ``BATTERY_CURRENT``, ``BATTERY_VOLTAGE``,
    ``SOC_WINDOW`` bits, 0 within them (without branches, so that a loop over powers that
    calls it vectorises)."""
    i_lo, i_hi = current_limits(b)
    s_lo, s_hi = soc_limits(b)
    current = (i > i_hi) | (i < i_lo)
    voltage = (u < b.v_min * (1 - RTOL)) | (u > b.v_max * (1 + RTOL))
    window = ((soc_next < s_lo) & (i > 0.0)) | ((soc_next > s_hi) & (i < 0.0))
    return BATTERY_CURRENT * current | BATTERY_VOLTAGE * voltage | SOC_WINDOW * window


@noalloc
def step(b, soc, p, dt):
    """The battery step (module docstring) as a :class:`BatteryPoint`."""
    v, r_dis, r_chg = at_soc(b, soc)
    return step_at(b, soc, v, r_dis, r_chg, p, dt)


@noalloc
def step_loop(b, soc, p, dt, current, voltage, ocv_, soc_next, loss, chemical, stored, coulombic, flags):
    """:func:`step` at every point of the flat arrays ``soc``, ``p``, ``dt``."""
    for k in range(soc.size):
        s = step(b, soc[k], p[k], dt[k])
        current[k], voltage[k], ocv_[k], soc_next[k] = s.current, s.voltage, s.ocv, s.soc_next
        loss[k], chemical[k], stored[k], coulombic[k], flags[k] = (s.loss, s.chemical_power, s.stored_power,
                                                                    s.coulombic_loss, s.flags)


@noalloc
def at_soc_loop(b, soc, v, r_dis, r_chg):
    """:func:`at_soc` at every point of the flat array ``soc``."""
    for k in range(soc.size):
        v[k], r_dis[k], r_chg[k] = at_soc(b, soc[k])


@noalloc
def step_at_loop(b, soc, v, r_dis, r_chg, p, dt, current, voltage, ocv_, soc_next, loss, chemical, stored, coulombic,
                 flags):
    """:func:`step_at` at every point of the flat arrays (the tables from :func:`at_soc_loop`)."""
    for k in range(soc.size):
        s = step_at(b, soc[k], v[k], r_dis[k], r_chg[k], p[k], dt[k])
        current[k], voltage[k], ocv_[k], soc_next[k] = s.current, s.voltage, s.ocv, s.soc_next
        loss[k], chemical[k], stored[k], coulombic[k], flags[k] = (s.loss, s.chemical_power, s.stored_power,
                                                                    s.coulombic_loss, s.flags)


@noalloc
def soc_next_row(b, soc, power, dt, soc_next, flags):
    """:func:`step` at one SOC for each terminal power of ``power``: next SOC and flags."""
    v, r_dis, r_chg = at_soc(b, soc)
    for j in range(power.size):
        s = step_at(b, soc, v, r_dis, r_chg, power[j], dt)
        soc_next[j] = s.soc_next
        flags[j] = s.flags


@noalloc
def max_discharge_power(b, soc):
    """Largest terminal power [W] within the current limit, the voltage window and
    ``V_oc^2 / 4R`` (``U I`` rises with ``I`` up to ``V_oc / 2R``)."""
    v, r_dis, r_chg = at_soc(b, soc)
    i = min(current_limits_at(b, v, r_dis, r_chg)[1], v / (2 * r_dis))
    return (v - r_dis * i) * i


@noalloc
def max_charge_power(b, soc):
    """Largest charging terminal power as a negative number [W] (current limit and voltage
    window)."""
    v, r_dis, r_chg = at_soc(b, soc)
    i = current_limits_at(b, v, r_dis, r_chg)[0]
    return (v - r_chg * i) * i


@noalloc
def current_loop(b, soc, p, current, undeliverable):
    for k in range(soc.size):
        i, ok = rint_current(ocv(b, soc[k]), resistance(b, soc[k], p[k] > 0), p[k])
        current[k] = i if ok else np.nan
        undeliverable[k] = not ok


@noalloc
def ocv_loop(b, soc, out):
    for k in range(out.size):
        out[k] = ocv(b, soc[k])


@noalloc
def resistance_loop(b, soc, discharging, out):
    for k in range(out.size):
        out[k] = resistance(b, soc[k], discharging[k] != 0)


@noalloc
def max_discharge_power_loop(b, soc, out):
    for k in range(out.size):
        out[k] = max_discharge_power(b, soc[k])


@noalloc
def max_charge_power_loop(b, soc, out):
    for k in range(out.size):
        out[k] = max_charge_power(b, soc[k])


@noalloc
def trajectory(b, soc0, power, dt, soc, current, voltage, soc_next, loss, chemical, stored, coulombic, flags):
    """The battery carried through a sequence of steps from ``soc0``: ``soc[k]`` at the start
    of step ``k`` (``soc`` has one entry more than ``power``), the other outputs per step."""
    soc[0] = soc0
    for k in range(power.size):
        s = step(b, soc[k], power[k], dt[k])
        current[k], voltage[k], soc_next[k], loss[k] = s.current, s.voltage, s.soc_next, s.loss
        chemical[k], stored[k], coulombic[k], flags[k] = s.chemical_power, s.stored_power, s.coulombic_loss, s.flags
        soc[k + 1] = s.soc_next
