"""The ECMS decision: one compiled function for the backward runs and the causal policies.

At the measured SOC, over one row of controls ``j`` (fuel ``m_f,j dt`` [g], battery terminal
power ``P_j`` [W], the powertrain's infeasibility mask, engine on):

    min_j  m_f,j dt + w P_b,j  [+ m_start if the engine was off],   w = s p(SOC) dt / LHV

``P_b`` the stored (``eta V_oc I``) or chemical (``V_oc I``) battery power of the Rint step
of :mod:`models.physics.battery` at the terminal power ``P_j`` (plus, for a control that
starts the engine, the start energy's power, :meth:`models.topologies.Powertrain.start_power_W`,
as the result's books have it), ``p(SOC)`` the SOC penalty (:func:`penalty`); controls
that the powertrain or the battery step forbids are excluded, and where none is left the
least-infeasible control is taken (package docstring).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.jit import njit, noalloc
from models.physics.battery import (
    at_soc,
    chemical_and_stored,
    current_limits_at,
    limit_flags,
    step_core,
    step_tables,
)

BATTERY_POWERS = ("stored", "chemical")


@noalloc
def penalty(soc, target, half_window, k_p):
    """SOC penalty factor ``p(SOC) = max(0, 1 - k_p ((SOC - SOC_target) / h)^3)`` [-]."""
    x = (soc - target) / half_window
    return max(0.0, 1.0 - k_p * x * x * x)


@noalloc
def _penalty_loop(soc, target, half_window, k_p, out):
    for k in range(out.size):
        out[k] = penalty(soc[k], target, half_window, k_p)


@dataclass(frozen=True)
class EcmsModel:
    """The constants of the decision: battery, SOC target and penalty, fuel LHV.

    Build it with :meth:`of` from a problem, ``soc_penalty`` (``k_p``), ``battery_power``
    (``"stored"`` or ``"chemical"``) and ``start_fuel`` (charge the engine's start fuel to a
    control that starts it).
    """

    battery: object
    lhv_J_per_g: float
    soc_target: float
    soc_half_window: float
    soc_penalty: float
    stored: bool
    start_fuel_g: float

    @classmethod
    def of(cls, problem, soc_penalty: float = 1.0, battery_power: str = "stored",
           start_fuel: bool = False) -> EcmsModel:
        b = problem.vehicle.battery
        if battery_power not in BATTERY_POWERS:
            raise ValueError(f"battery_power = {battery_power!r} must be one of {list(BATTERY_POWERS)}")
        return cls(battery=b, lhv_J_per_g=float(problem.vehicle.engine.lhv_J_per_g),
                   soc_target=float(problem.target_soc), soc_half_window=0.5 * (b.soc_max - b.soc_min),
                   soc_penalty=float(soc_penalty), stored=battery_power == "stored",
                   start_fuel_g=float(problem.vehicle.engine.start_fuel_g) * float(start_fuel))

    def penalty(self, soc):
        """SOC penalty factor ``p(SOC)`` [-] (:func:`penalty`) at ``soc`` (any shape)."""
        x = np.asarray(soc, dtype=float)
        out = np.empty(x.size)
        _penalty_loop(np.ascontiguousarray(x).reshape(-1), self.soc_target, self.soc_half_window, self.soc_penalty,
                      out)
        return out.reshape(x.shape)[()]


@dataclass(frozen=True)
class Decision:
    """What :func:`decide` chose (scalars, or arrays of shape ``(K,)`` for ``K`` SOC lanes).

    ``index`` into the row of controls, ``feasible``, ``equivalent_fuel_g`` [g],
    ``battery_power_W`` (``P_b``, stored or chemical) [W], ``soc_next`` [-] and ``penalty``
    ``p(SOC)`` [-] of the chosen control.
    """

    index: np.ndarray
    feasible: np.ndarray
    equivalent_fuel_g: np.ndarray
    battery_power_W: np.ndarray
    soc_next: np.ndarray
    penalty: np.ndarray


@noalloc
def _feasible_min(fuel, bus, infeasible, engine_on, work, hold, x, vl, r_dis, r_chg, start, start_bus, w, dt, battery,
                  stored):
    """The least equivalent fuel over the feasible controls (those that run the engine left
    out where ``hold``): ``(j or -1, cost, P_b, next SOC)``; the first of equal costs.

    The battery step of :func:`models.physics.battery.step_at` with its limits
    (:func:`~models.physics.battery.step_core`, :func:`~models.physics.battery.limit_flags`) in
    a loop without branches over every control (so that the compiler vectorises it: 4x
    faster than a loop that steps and compares one control at a time), the costs into
    ``work[0]`` (inf where infeasible), ``P_b`` and the next SOC into ``work[1]``, ``work[2]``;
    then the least cost."""
    ve, rde, rce = step_tables(battery, x, vl, r_dis, r_chg, dt)  # (as step_at: the OCV's mean over the step)
    leak = battery.leakage_current
    cost, p_b, x_next = work[0], work[1], work[2]
    for j in range(fuel.size):
        on = engine_on[j]
        p = bus[j] + start_bus if on else bus[j]
        i, deliverable, xn, u, vm, _, eff = step_core(battery, x, ve, rde, rce, r_dis, r_chg, p, dt)
        chemical, stored_p = chemical_and_stored(i, vm, eff, leak)
        pb = stored_p if stored else chemical
        bad = (not deliverable) | (limit_flags(battery, i, u, xn) != 0) | (infeasible[j] != 0) | (hold & on)
        c = fuel[j] + w * pb + (start if on else 0.0)
        cost[j] = np.inf if bad else c
        p_b[j] = pb
        x_next[j] = xn
    best_j, best = -1, np.inf
    for j in range(fuel.size):
        if cost[j] < best:
            best, best_j = cost[j], j
    if best_j < 0:
        return -1, np.inf, 0.0, 0.0
    return best_j, best, p_b[best_j], x_next[best_j]


@noalloc
def decide_lane(fuel, bus, infeasible, engine_on, work, x, was_on, start_g, start_W, w, dt, battery, half_window,
                stored, hold=False):
    """The ECMS minimum at SOC ``x`` over the controls ``j`` (module docstring) with the
    weight ``w = s p(SOC) dt / LHV`` [g/J]: ``(j, feasible, equivalent fuel [g], P_b [W],
    next SOC)``. The battery arithmetic is that of :mod:`models.physics.battery`
    (``battery``: its record) with ``V_oc`` and ``R`` at ``x``; a control that runs the
    engine costs ``start_g`` more and has ``start_W`` more on the bus when the engine was off
    (``was_on`` False). ``hold``: the engine restart restriction holds a start back
    (:mod:`ems.restart`): the engine-off controls only, if one of them is feasible.
    ``work``: scratch, ``(3, n_u)`` floats (:func:`_feasible_min`)."""
    n_u = fuel.size
    leak = battery.leakage_current
    vl, r_dis, r_chg = at_soc(battery, x)
    start = 0.0 if was_on else start_g
    start_bus = 0.0 if was_on else start_W
    args = (x, vl, r_dis, r_chg, start, start_bus, w, dt, battery, stored)
    best_j, best, pb_best, xn_best = _feasible_min(fuel, bus, infeasible, engine_on, work, hold and not was_on, *args)
    if best_j < 0 and hold and not was_on:  # the hold gives way
        best_j, best, pb_best, xn_best = _feasible_min(fuel, bus, infeasible, engine_on, work, False, *args)
    if best_j >= 0:
        return best_j, True, best, pb_best, xn_best
    # nothing feasible: the least-infeasible control (current and voltage limits as one
    # current window at this SOC, the SOC window)
    ve, rde, rce = step_tables(battery, x, vl, r_dis, r_chg, dt)  # the OCV's mean over the step (as step_at)
    i_lo, i_hi = current_limits_at(battery, ve, rde, rce)
    i_dis, i_chg = max(i_hi, 1e-9), max(-i_lo, 1e-9)
    soc_min, soc_max = battery.soc_min, battery.soc_max
    best_v = np.inf
    for j in range(n_u):
        p = bus[j] + start_bus if engine_on[j] else bus[j]
        cur, deliverable, xn, _, vm, _, eff = step_core(battery, x, ve, rde, rce, r_dis, r_chg, p, dt)
        viol = 1000.0 if infeasible[j] != 0 else 0.0
        if not deliverable:  # at the edge of the deliverable power (reported only)
            viol += 100.0
        if deliverable:
            viol += (max(cur - i_dis, 0.0) / i_dis + max(-i_chg - cur, 0.0) / i_chg
                     + (max(soc_min - xn, 0.0) + max(xn - soc_max, 0.0)) / half_window)
        chemical, stored_p = chemical_and_stored(cur, vm, eff, leak)
        pb = stored_p if stored else chemical
        c = fuel[j] + w * pb
        if engine_on[j]:
            c += start
        if viol < best_v - 1e-12 or (viol <= best_v + 1e-12 and c < best):
            best_v, best, best_j = viol, c, j
            pb_best, xn_best = pb, xn
    return best_j, False, best, pb_best, xn_best


@njit
def _decide_kernel(fuel, bus, infeasible, engine_on, soc, was_on, start_g, start_W, w, dt, battery, half_window,
                   stored, hold):
    """:func:`decide_lane` for each SOC lane (``soc``, ``was_on``, ``w`` of one size)."""
    n_l = soc.size
    idx = np.zeros(n_l, np.int64)
    ok = np.zeros(n_l, np.bool_)
    cost = np.zeros(n_l)
    pbat = np.zeros(n_l)
    nxt = np.zeros(n_l)
    work = np.empty((3, fuel.size))
    for lane in range(n_l):
        idx[lane], ok[lane], cost[lane], pbat[lane], nxt[lane] = decide_lane(
            fuel, bus, infeasible, engine_on, work, soc[lane], was_on[lane], start_g, start_W, w[lane], dt, battery,
            half_window, stored, hold)
    return idx, ok, cost, pbat, nxt


def _arr(a, dtype):
    """``a`` as a C-contiguous, writable array of ``dtype`` (one compiled signature of the
    kernel for table rows, read-only as they are, and freshly evaluated rows alike)."""
    a = np.asarray(a, dtype=dtype)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, dtype=dtype)


def decide(m: EcmsModel, fuel_g, bus_power_W, infeasible, soc, dt_s: float, s, engine_on=None,
           was_on=False, start_power_W: float = 0.0, from_rest: bool = True, hold: bool = False) -> Decision:
    """The ECMS choice over one row of controls: the one decision function of every path.

    Parameters
    ----------
    m : EcmsModel
    fuel_g : numpy.ndarray, shape (n_u,)
        Fuel over the interval for each control [g] (``fuel rate * dt``).
    bus_power_W : numpy.ndarray, shape (n_u,)
        Battery terminal power of each control [W] (> 0 discharging).
    infeasible : numpy.ndarray, shape (n_u,)
        Powertrain infeasibility bit mask of each control (0 = feasible).
    soc : float or numpy.ndarray of shape (K,)
        Measured SOC at the start of the interval [-]; several values are independent
        lanes (e.g. backward runs with different ``s`` side by side).
    dt_s : float
        Interval length [s].
    s : float or numpy.ndarray of shape (K,)
        Equivalence factor [-].
    engine_on : numpy.ndarray of bool, shape (n_u,), optional
        Whether each control runs the engine (None: none does).
    was_on : bool or numpy.ndarray of bool, shape (K,)
        Whether the engine ran in the previous interval: where it did not, a control that
        runs it is charged the start fuel ``m.start_fuel_g`` (where ``from_rest``), and its
        battery step has ``start_power_W`` more on the bus.
    start_power_W : float
        Bus power of an engine start in this interval [W]
        (:meth:`models.topologies.Powertrain.start_power_W`).
    from_rest : bool
        Whether an engine off before this interval is at rest, so that turning it on is a
        start (:meth:`models.topologies.Powertrain.starts_from_rest`); False: it already
        turns, and turning it on costs no start fuel.
    hold : bool
        The engine restart restriction holds a start back (:mod:`ems.restart`): where the
        engine was off, the engine-off controls only, if one of them is feasible.

    Returns
    -------
    Decision
        ``index`` minimises ``fuel_g + s p(SOC) P_b dt / LHV (+ start fuel)`` over the
        feasible controls (the first on ties); where none is feasible, the least-infeasible
        control.
    """
    scalar = np.ndim(soc) == 0
    x = np.array([soc], dtype=float) if scalar else _arr(soc, float)
    b = m.battery
    pen = m.penalty(x)
    w = _arr(np.broadcast_to(np.asarray(s, dtype=float) * pen * (dt_s / m.lhv_J_per_g), x.shape), float)
    n_u = np.shape(fuel_g)[0]
    on = np.zeros(n_u, np.bool_) if engine_on is None else _arr(engine_on, np.bool_)
    was = _arr(np.broadcast_to(np.asarray(was_on, dtype=np.bool_), x.shape), np.bool_)
    idx, ok, cost, pb, nxt = _decide_kernel(
        _arr(fuel_g, float), _arr(bus_power_W, float), _arr(infeasible, np.int64), on, x, was,
        m.start_fuel_g if from_rest else 0.0, float(start_power_W), w, float(dt_s), b.record, m.soc_half_window,
        m.stored, bool(hold))
    if scalar:
        return Decision(int(idx[0]), bool(ok[0]), float(cost[0]), float(pb[0]), float(nxt[0]), float(pen[0]))
    return Decision(idx, ok, cost, pb, nxt, pen)

