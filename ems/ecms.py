"""Equivalent consumption minimisation (ECMS): tuned and adaptive.

ECMS (Paganelli et al. 2002) replaces the whole-cycle fuel minimisation by an
instantaneous one. At every interval ``k`` it picks, from the topology's control grid
(``Powertrain.control_grid(n)``; its value 0 is the engine-off option), the control ``u``
that minimises the equivalent fuel of the interval

    m_eq(u) = m_f(u) dt + s p(SOC) P_b(u) dt / LHV  [+ m_start]            [g]

``m_f`` fuel rate [g/s], ``dt`` interval [s], ``LHV`` the fuel's lower heating value
[J/g], ``s`` the equivalence factor [-] and ``P_b`` the battery power [W], > 0
discharging (the toolbox's sign convention), from the battery's Rint model at the
measured SOC for the control's terminal (bus) power. A discharging control is charged
``s p P_b dt / LHV`` grams of future fuel, a charging one (``P_b < 0``) credited as much.
With the setting ``start_fuel`` (a fraction ``f`` in [0, 1]) a control that starts the
engine (off in the previous interval) also pays ``f`` times the engine's ``start_fuel_g``,
the fuel the result books per start. It is a hysteresis against on/off chatter. The full
charge (f = 1) is too greedy: ECMS cannot see that the engine then stays on and amortises
its start. Measured SOC-corrected fuel over DP's (charge-sustaining, defaults otherwise;
``f`` = 0 / 0.25 / 0.5 / 1): NEDC parallel HEV 1.061 / 1.010 / 1.015 / 1.035 (76 / 22 / 17
/ 13 starts), Prius 1.013 / 1.009 / 1.016 / 1.035, series 1.019 / 1.003 / 1.008 / 1.023,
Insight 1.001 / 1.005 / 1.005 / 1.052; WLTC3b all within 1.003-1.011 for f <= 0.5. The
default is f = 0.25.

Battery power. ``P_b`` is by default the **stored power** ``eta V_oc I`` (``eta`` the
coulombic efficiency on charge, 1 on discharge), setting ``battery_power="stored"``;
``"chemical"`` gives the chemical power ``V_oc I``. Why not the terminal power: the
chemical power contains the battery's ``R I^2`` losses, so a high-current discharge costs
more and a high-current charge stores less than its terminal power says, which the
terminal power would hide from the minimisation. Why stored rather than chemical: the
stored power is exactly the SOC rate in watts, ``eta V_oc I = -3600 Q V_oc dSOC/dt``;
Pontryagin's principle for the fuel-optimal problem with the SOC as state has the
Hamiltonian ``m_f + lambda dSOC/dt``, so ECMS with the stored power *is* the PMP
minimisation with ``s = -lambda LHV / (3600 Q V_oc)`` (``V_oc`` nearly constant over the
window), whereas ``V_oc I`` over-credits every charging joule by ``1 / eta_c`` (10 % for
the NiMH packs). Tuned and charge-sustaining on the NEDC and the WLTC, the stored power
uses 0 to 0.7 % less fuel than the chemical power (series and parallel HEV most).

SOC penalty (Onori, Serrao and Rizzoni 2016; setting ``soc_penalty`` = k_p):

    p(SOC) = max(0, 1 - k_p ((SOC - SOC_target) / h)^3),   h = (SOC_max - SOC_min) / 2

It makes electric energy dearer below the target and cheaper above, odd-symmetrically; near
the target it is ~1 (a deviation of 10 % of ``h`` moves it by ``k_p / 1000``), so ``s``
alone sets the charge balance and the penalty only keeps the SOC off the window's edges
(k_p = 1: ``p`` = 2 at the lower edge and 0 at the upper edge of a centred window; clipped
at 0 beyond). ``k_p = 0`` switches it off.

Feasibility. Controls that the powertrain (table mask) or the battery step declares
infeasible (power beyond ``V_oc^2/4R``, current limits, SOC window) are excluded. Where
nothing is feasible the least-infeasible control is taken: a feasible powertrain first,
then the smallest battery violation (relative current excess plus the SOC excess over the
window in units of ``h``; power beyond ``V_oc^2/4R`` worst), then the least equivalent
fuel. The evaluated result reports the violated limit (``status = "infeasible"``) and
``info["infeasible_steps"]`` counts such steps.

One decision function. :func:`decide` (compiled, exactly the arithmetic of
:meth:`models.Battery.step`) makes every choice: the backward runs on the precomputed
control table (:func:`run_table`) and the causal controllers, which evaluate the
powertrain at the measured demand and SOC (:class:`EcmsPolicy`).

Strategies
----------
:class:`ECMS` (``"ecms"``): constant ``s``, given or tuned on the backward model by a
bracketing root search on the final SOC (:func:`tune`).

:class:`AdaptiveECMS` (``"aecms"``): the causal A-ECMS (Onori, Serrao, Rizzoni 2016):
``s`` from a PI law on the SOC error, designed with python-control
(:func:`design_pi`), against a speed-dependent SOC reference (Ambuehl and Guzzella 2009);
it needs no knowledge of the cycle ahead.

References
----------
G. Paganelli, S. Delprat, T. M. Guerra, J. Rimaux, J. J. Santin, "Equivalent consumption
minimization strategy for parallel hybrid powertrains", IEEE VTC Spring 2002.
S. Onori, L. Serrao, G. Rizzoni, "Hybrid Electric Vehicles: Energy Management
Strategies", Springer Briefs, 2016.
D. Ambuehl, L. Guzzella, "Predictive reference signal generator for hybrid electric
vehicles", IEEE Trans. Vehicular Technology 58(9), 2009.

Examples
--------
>>> import ems
>>> from ems.ecms import ECMS, AdaptiveECMS
>>> p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6, soc_tolerance=0.005)
>>> res = ECMS(control_points=41).solve(p)
>>> res.status, abs(res.soc_final - 0.6) < 0.005
('ok', True)
>>> 1.0 < res.info["equivalence_factor"] < 5.0
True
>>> AdaptiveECMS(control_points=41).solve(p).success
True
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from models.jit import njit
from models.physics.battery import (
    current_limits,
    dt_per_capacity,
    ocv,
    resistance,
    rint_current,
    soc_change,
    soc_limits,
)
from models.physics.point import O_BUS, O_FLAGS, O_FUEL, O_ON

from .base import Plan, Strategy, check_setting, fixed_policy, no_control
from .errors import SettingsError
from .registry import register

BATTERY_POWERS = ("stored", "chemical")

#: Values of ``s`` run side by side in each round of :func:`tune`.
TUNE_LANES = 16
#: The first round of :func:`tune` spans ``s_init exp(+-TUNE_SPREAD)``.
TUNE_SPREAD = 0.5
#: Deceleration of the braking manoeuvre behind the A-ECMS SOC reference [m/s^2] (the
#: regulatory cycles brake at 0.7 to 1.5 m/s^2).
REFERENCE_DECELERATION_MPS2 = 1.0


# ----------------------------------------------------------------------------------------
# the decision: one function for the backward runs and the causal controllers
# ----------------------------------------------------------------------------------------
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
        """SOC penalty factor ``p(SOC)`` [-] (module docstring)."""
        x = (np.asarray(soc, dtype=float) - self.soc_target) / self.soc_half_window
        return np.maximum(0.0, 1.0 - self.soc_penalty * x * x * x)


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


@njit(cache=True)
def _decide_kernel(fuel, bus, infeasible, engine_on, soc, was_on, start_g, w, dt, battery, half_window, stored):
    """The ECMS minimum for each SOC lane ``l`` over the controls ``j`` (module docstring).

    The battery arithmetic is that of :mod:`models.physics.battery` (``battery``: the record),
    with ``V_oc`` and ``R`` (discharging or charging) at the lane's SOC;
    a control that runs the engine costs ``start_g`` more in a lane whose engine was off.
    """
    n_l = soc.size
    n_u = fuel.size
    idx = np.zeros(n_l, np.int64)
    ok = np.zeros(n_l, np.bool_)
    cost = np.zeros(n_l)
    pbat = np.zeros(n_l)
    nxt = np.zeros(n_l)
    i_lo, i_hi = current_limits(battery)
    lo, hi = soc_limits(battery)
    eta_c = battery.coulombic_efficiency
    kk = dt_per_capacity(battery, dt)
    i_dis, i_chg = battery.max_discharge_current, battery.max_charge_current
    soc_min, soc_max = battery.soc_min, battery.soc_max
    for lane in range(n_l):
        x, wl = soc[lane], w[lane]
        vl = ocv(battery, x)
        r_dis, r_chg = resistance(battery, x, True), resistance(battery, x, False)
        start = 0.0 if was_on[lane] else start_g
        best_j = -1
        best = np.inf
        for j in range(n_u):
            if infeasible[j] != 0:
                continue
            p = bus[j]
            cur, deliverable = rint_current(vl, r_dis if p > 0 else r_chg, p)
            if not deliverable or cur > i_hi or cur < i_lo:
                continue
            xn = x + soc_change(cur, eta_c, kk)
            if xn < lo or xn > hi:
                continue
            eff = eta_c if cur < 0 else 1.0
            pb = eff * vl * cur if stored else vl * cur
            c = fuel[j] + wl * pb
            if engine_on[j]:
                c += start
            if c < best:
                best, best_j = c, j
                pbat[lane], nxt[lane] = pb, xn
        if best_j >= 0:
            idx[lane], ok[lane], cost[lane] = best_j, True, best
            continue
        # nothing feasible: the least-infeasible control
        best_v = np.inf
        for j in range(n_u):
            p = bus[j]
            cur, deliverable = rint_current(vl, r_dis if p > 0 else r_chg, p)
            viol = 1000.0 if infeasible[j] != 0 else 0.0
            if not deliverable:  # at the edge of the deliverable power (reported only)
                viol += 100.0
            eff = eta_c if cur < 0 else 1.0
            xn = x + soc_change(cur, eta_c, kk)
            if deliverable:
                viol += (max(cur - i_dis, 0.0) / i_dis + max(-i_chg - cur, 0.0) / i_chg
                         + (max(soc_min - xn, 0.0) + max(xn - soc_max, 0.0)) / half_window)
            pb = eff * vl * cur if stored else vl * cur
            c = fuel[j] + wl * pb
            if engine_on[j]:
                c += start
            if viol < best_v - 1e-12 or (viol <= best_v + 1e-12 and c < best):
                best_v, best, best_j = viol, c, j
                pbat[lane], nxt[lane] = pb, xn
        idx[lane], cost[lane] = best_j, best
    return idx, ok, cost, pbat, nxt




def _arr(a, dtype):
    """``a`` as a C-contiguous, writable array of ``dtype`` (one compiled signature of the
    kernel for table rows, read-only as they are, and freshly evaluated rows alike)."""
    a = np.asarray(a, dtype=dtype)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, dtype=dtype)


def decide(m: EcmsModel, fuel_g, bus_power_W, infeasible, soc, dt_s: float, s, engine_on=None,
           was_on=False) -> Decision:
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
        runs it is charged the start fuel ``m.start_fuel_g``.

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
        _arr(fuel_g, float), _arr(bus_power_W, float), _arr(infeasible, np.int64), on, x, was, m.start_fuel_g,
        w, float(dt_s), b.record, m.soc_half_window, m.stored)
    if scalar:
        return Decision(int(idx[0]), bool(ok[0]), float(cost[0]), float(pb[0]), float(nxt[0]), float(pen[0]))
    return Decision(idx, ok, cost, pb, nxt, pen)


# ----------------------------------------------------------------------------------------
# the causal policy
# ----------------------------------------------------------------------------------------
class EcmsPolicy:
    """Causal ECMS policy ``u = policy(t, state, demand)``, ``s`` from a PI law on the SOC
    error (zero gains: the constant ``s0`` of the tuned ECMS):

        e(t) = SOC_ref(v) - SOC(t),   SOC_ref(v) = SOC_ref,0 - R(v)
        s(t) = clip(s0 + K_p e(t) + K_i int_0^t e dt,  s_min, s_max)

    ``R(v)`` lowers the reference by the SOC that braking from the interval's speed ``v``
    [m/s] to rest would regenerate (``regen``: arrays ``(speed, SOC gain)`` from
    :func:`regen_soc`; None: a constant reference). With ``soc_trajectory`` (arrays
    ``(time [s], SOC [-])``, e.g. the tuned ECMS's own backward run) the reference is that
    planned trajectory, interpolated in time, instead. Anti-windup by conditional
    integration: the integral is frozen while ``s`` sits at a limit and the error would
    drive it further out. The integral advances with the time between calls (rectangle
    rule on the previous error), so the policy works at any call rate. :meth:`reset`
    clears the state; a new policy starts reset.

    Calling the policy evaluates the powertrain at the given demand over the control grid
    (``powertrain.evaluate(demand, {name: grid})``, by :meth:`Powertrain.row` where the grid
    is the engine or genset power alone)
    and then :func:`decide` at the measured SOC; :func:`run_table` feeds it the precomputed
    table rows instead. The last decision is in ``last``, the last ``s`` in ``last_s``, the
    last reference in ``last_reference``.

    With zero gains ``s0`` may be an array of ``K`` values (lanes: the tuning runs several
    ``s`` side by side); the SOC is then an array of ``K`` values.
    """

    def __init__(self, problem, model: EcmsModel, grid: dict, s0, kp: float = 0.0, ki: float = 0.0,
                 s_min: float = 0.0, s_max: float = np.inf, soc_ref: float | None = None, regen=None,
                 soc_trajectory=None):
        self.powertrain = problem.vehicle.powertrain
        self.model = model
        self.grid = {k: np.asarray(v, dtype=float) for k, v in grid.items()}
        self.kp, self.ki = float(kp), float(ki)
        self.s_min, self.s_max = float(s_min), float(s_max)
        self.constant = self.kp == 0.0 and self.ki == 0.0
        s0 = np.asarray(s0, dtype=float)
        if s0.ndim and not self.constant:
            raise ValueError("EcmsPolicy: several s0 values (lanes) need zero PI gains")
        self.s0 = np.clip(s0, self.s_min, self.s_max) if s0.ndim else float(s0)
        self.soc_ref = float(model.soc_target if soc_ref is None else soc_ref)
        self.regen = None if regen is None else tuple(np.asarray(a, dtype=float) for a in regen)
        self.trajectory = None if soc_trajectory is None else tuple(np.asarray(a, dtype=float) for a in soc_trajectory)
        self._powers = False  # the grid's powers for Powertrain.row: found at the first call
        self.reset()

    def reset(self) -> None:
        """Clear the integrator and the memory of the last call."""
        self.integral = 0.0
        self._t = None
        self._e = 0.0
        self._sat = 0
        self.last = None
        self.last_reference = self.soc_ref
        self.last_s = self.s0 if self.constant else min(max(self.s0, self.s_min), self.s_max)

    def reference(self, speed_mps: float, t: float = 0.0) -> float:
        """The SOC reference at the speed ``speed_mps`` [m/s] and time ``t`` [s]: the planned
        trajectory where one is given, otherwise the constant or speed-dependent one."""
        if self.trajectory is not None:
            return float(np.interp(t, *self.trajectory))
        return self.soc_ref if self.regen is None else self.soc_ref - float(np.interp(speed_mps, *self.regen))

    def equivalence_factor(self, t: float, soc, speed_mps: float = 0.0):
        """Advance the PI law to time ``t`` [s] with the measured ``soc`` [-] at the speed
        ``speed_mps`` [m/s]; return ``s``."""
        if self.constant:
            return self.last_s
        ref = self.reference(speed_mps, t)
        e = ref - float(soc)
        if self._t is not None:
            dt = max(0.0, t - self._t)
            if not (self._sat > 0 and self._e > 0) and not (self._sat < 0 and self._e < 0):
                self.integral += self._e * dt
        raw = self.s0 + self.kp * e + self.ki * self.integral
        s = min(max(raw, self.s_min), self.s_max)
        self._sat = 1 if raw > self.s_max else (-1 if raw < self.s_min else 0)
        self._t, self._e = t, e
        self.last_s, self.last_reference = s, ref
        return s

    def choose(self, t, soc, fuel_g, bus_power_W, infeasible, dt_s, speed_mps: float = 0.0, engine_on=None,
               was_on=False) -> Decision:
        """``s`` at the measured SOC and speed, then :func:`decide` on one row of controls
        (fuel [g], bus power [W], infeasibility mask, engine on) with the engine's state."""
        s = self.equivalence_factor(t, soc, speed_mps)
        self.last = decide(self.model, fuel_g, bus_power_W, infeasible, soc, dt_s, s, engine_on, was_on)
        return self.last

    def _power_grid(self):
        """The grid's engine (genset) powers where the grid is that control alone (then
        :meth:`__call__` evaluates it by :meth:`Powertrain.row`), else None."""
        name = self.powertrain.power_control
        if name is None or tuple(self.grid) != (name,):
            return None
        powers = np.ascontiguousarray(self.grid[name], dtype=float).ravel()
        return powers if powers.shape == self.grid[name].shape else None

    def _evaluate(self, demand):
        """Fuel [g] over the interval, bus power [W], infeasibility mask and engine on of every
        control of the grid at ``demand`` (compiled row, or ``powertrain.evaluate``)."""
        if self._powers is False:
            self._powers = self._power_grid()
        dt = float(demand.dt_s)
        if self._powers is not None and np.size(demand.wheel_speed_rad_s) == 1 and np.size(demand.wheel_torque_Nm) == 1:
            rows = self.powertrain.row(float(demand.wheel_speed_rad_s), float(demand.wheel_torque_Nm), int(demand.gear),
                                       self._powers)
            return rows[:, O_FUEL] * dt, rows[:, O_BUS], rows[:, O_FLAGS].astype(np.int64), rows[:, O_ON] > 0
        op = self.powertrain.evaluate(demand, self.grid)
        n_u = next(iter(self.grid.values())).size
        fuel = np.broadcast_to(op.fuel_rate_g_s, (n_u,)) * dt
        bus = np.broadcast_to(op.bus_power_W, (n_u,))
        inf = np.broadcast_to(op.infeasible, (n_u,))
        on = np.broadcast_to(op.engine_on, (n_u,))
        return fuel, bus, inf, on

    def __call__(self, t, state, demand) -> dict:
        fuel, bus, inf, on = self._evaluate(demand)
        dt = float(demand.dt_s)
        j = self.choose(float(t), float(state["soc"]), fuel, bus, inf, dt, float(demand.speed_mps), on,
                        bool(state.get("engine_on", False))).index
        return {k: float(v[j]) for k, v in self.grid.items()}


@dataclass(frozen=True)
class BackwardRun:
    """A policy run over the control table, the SOC carried exactly from step to step.

    Per step (first axis; a second axis of ``K`` lanes for a lane run): the chosen column
    ``index``, ``s``, ``equivalent_fuel_g`` [g], ``penalty`` [-], ``feasible``,
    ``soc_reference`` [-] (one lane); ``soc`` has ``n_steps + 1`` rows.
    """

    index: np.ndarray
    soc: np.ndarray
    s: np.ndarray
    equivalent_fuel_g: np.ndarray
    penalty: np.ndarray
    feasible: np.ndarray
    soc_reference: np.ndarray

    @property
    def soc_final(self):
        return self.soc[-1]

    def lane(self, i: int) -> BackwardRun:
        """Lane ``i`` of a lane run."""
        return BackwardRun(*(a[:, i] if a.ndim > 1 else a for a in
                             (self.index, self.soc, self.s, self.equivalent_fuel_g, self.penalty, self.feasible,
                              self.soc_reference)))


def run_table(problem, table, policy: EcmsPolicy) -> BackwardRun:
    """Run ``policy`` over ``table`` (the :class:`ems.table.ControlTable` of ``problem``):
    per step ``s`` from the policy at the SOC and the interval's speed, then one
    :func:`decide` on the table row; the SOC and the engine state (off before the cycle, as
    :func:`ems.run_policy` and the result's start count have it) carried exactly. The
    policy is reset first."""
    policy.reset()
    lanes = np.shape(policy.last_s)
    n = table.fuel_g.shape[0]
    dt = np.asarray(table.dt_s, dtype=float)
    steps = problem.demand.steps
    t = np.asarray(steps.time_s, dtype=float)
    v = np.asarray(steps.speed_mps, dtype=float)
    fuel = np.array(table.fuel_g, dtype=float)  # writable contiguous copies: one compiled signature
    bus = np.array(table.bus_power_W, dtype=float)
    inf = np.array(table.infeasible, dtype=np.int64)
    engine_on = np.array(table.engine_on, dtype=np.bool_)
    idx = np.empty((n,) + lanes, dtype=np.int64)
    soc = np.empty((n + 1,) + lanes)
    s, eq, pen = np.empty((n,) + lanes), np.empty((n,) + lanes), np.empty((n,) + lanes)
    ok = np.empty((n,) + lanes, dtype=bool)
    ref = np.empty(n)
    soc[0] = problem.soc_init
    x = soc[0].copy() if lanes else float(soc[0])
    was_on = np.zeros(lanes, np.bool_) if lanes else False  # the engine is off before the cycle
    for k in range(n):
        d = policy.choose(float(t[k]), x, fuel[k], bus[k], inf[k], float(dt[k]), float(v[k]), engine_on[k], was_on)
        idx[k], s[k], eq[k], pen[k], ok[k] = d.index, policy.last_s, d.equivalent_fuel_g, d.penalty, d.feasible
        ref[k] = policy.last_reference
        soc[k + 1] = x = d.soc_next
        was_on = engine_on[k][d.index]
    return BackwardRun(idx, soc, s, eq, pen, ok, ref)


# ----------------------------------------------------------------------------------------
# the constant equivalence factor: nominal value and tuning
# ----------------------------------------------------------------------------------------
def nominal_equivalence_factor(vehicle) -> float:
    """A cycle-independent equivalence factor from the vehicle data: ``1 / eta_e`` [-].

    Paganelli et al. (2002) bound the charge-sustaining factor by the cost of electric
    energy on discharge and on charge: a joule taken from the battery gives ``eta_el`` J at
    the shaft and saves the ``eta_el / eta_e`` J of fuel the engine would have burnt, a
    joule put into it costs ``1 / (eta_el eta_e)`` J of fuel, so
    ``eta_el / eta_e <= s <= 1 / (eta_el eta_e)``. Their geometric mean is ``1 / eta_e``,
    independent of the electric path's efficiency ``eta_el``; ``eta_e`` is taken as the
    engine's best brake efficiency on its map (an ECMS moves the engine towards it).
    About 2.5 for the shipped engines (tuned values on the NEDC: 2.1 to 3.4).
    """
    e = vehicle.engine
    w = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, 60)
    tq = np.linspace(0.05, 1.0, 40)[:, None] * e.max_torque(w)[None, :]
    eta = float(np.nanmax(e.efficiency(np.broadcast_to(w, tq.shape), tq)))
    return 1.0 / eta


@dataclass(frozen=True)
class Tuning:
    """Outcome of :func:`tune`: the chosen ``s``, its run, the number of search rounds and
    of backward runs (values of ``s``), whether the final SOC was accepted, a message
    (empty when it was) and the history ``((s, SOC_end), ...)`` of every run."""

    s: float
    run: BackwardRun
    rounds: int
    runs: int
    converged: bool
    message: str
    history: tuple


def tune(problem, table, model: EcmsModel, grid: dict, s_init: float, s_min: float, s_max: float,
         tolerance: float, max_runs: int = 200, lanes: int = TUNE_LANES) -> Tuning:
    """Tune a constant ``s`` so that the backward ECMS run ends on the target SOC.

    ``f(s) = SOC_end(s) - SOC_aim`` rises with ``s`` (dearer electric energy, more
    charging). A final SOC is accepted in ``[max(lo, target - tol), min(hi, target + tol)]``
    (``lo, hi`` the problem's final window, ``tol = tolerance``); ``SOC_aim`` is the middle.

    A bracketing root search whose evaluations come ``lanes`` at a time (one backward pass
    carries ``lanes`` values of ``s`` side by side, for little more than the price of one):

    1. first round: ``lanes`` values log-spaced over ``s_init exp(+-0.5)`` (within
       ``[s_min, s_max]``);
    2. while ``f`` has the same sign in every run: expand, a round log-spaced from the
       outermost run to the bracket limit on the side of the root (``s_max`` when the SOC
       ends low, ``s_min`` when high); at the limit without a sign change it gives up;
    3. with a bracket (neighbouring runs with ``f(s_a) < 0 < f(s_b)``; of several, the one
       next to the run closest to the aim): a round of ``lanes`` values evenly inside it,
       which shrinks it ``lanes + 1`` times per round (a multi-point bisection; a secant
       or Brent step buys nothing on a step function).

    It stops at the first round with an accepted run (the one closest to the aim is kept).
    On a discrete control grid ``SOC_end(s)`` is a step function: each decision flips at a
    threshold of ``s`` and its effect propagates through the SOC. Where it jumps across the
    accepted interval the bracket shrinks onto the jump (width below ``1e-9 s``) and the
    run closest to the aim is returned with a message saying so, as it is without a bracket
    or after ``max_runs`` runs.
    """
    target = problem.target_soc
    lo_w, hi_w = problem.final_window
    lo, hi = max(lo_w, target - tolerance), min(hi_w, target + tolerance)
    if lo > hi:  # the target outside the final window (not possible for a valid Problem)
        lo, hi = lo_w, hi_w
    aim = 0.5 * (lo + hi)
    hist_s, hist_f, runs = [], [], []
    rounds = 0

    def evaluate(ss):
        nonlocal rounds
        ss = np.unique(np.clip(np.asarray(ss, dtype=float), s_min, s_max))
        rounds += 1
        r = run_table(problem, table, EcmsPolicy(problem, model, grid, ss))
        for i, s in enumerate(ss):
            hist_s.append(float(s))
            hist_f.append(float(r.soc_final[i]) - aim)
            runs.append((r, i))

    def accepted():
        return [k for k, f in enumerate(hist_f) if lo - 1e-12 <= f + aim <= hi + 1e-12]

    def result(msg=""):
        good = accepted()
        k = min(good or range(len(hist_f)), key=lambda k: (abs(hist_f[k]), hist_s[k]))
        r, i = runs[k]
        return Tuning(hist_s[k], r.lane(i), rounds, len(hist_s), bool(good), "" if good else msg,
                      tuple(zip(hist_s, (f + aim for f in hist_f))))

    s_init = min(max(float(s_init), s_min), s_max)
    evaluate(s_init * np.exp(np.linspace(-TUNE_SPREAD, TUNE_SPREAD, lanes)))
    while not accepted():
        if len(hist_s) >= max_runs:
            return result(f"equivalence factor tuning stopped after {len(hist_s)} runs (tune_max_runs) with the final "
                          f"SOC outside [{lo:.4f}, {hi:.4f}]; the run closest to the target is kept")
        order = np.argsort(hist_s)
        s_sorted, f_sorted = np.asarray(hist_s)[order], np.asarray(hist_f)[order]
        change = np.flatnonzero((f_sorted[:-1] < 0) & (f_sorted[1:] > 0))
        if change.size == 0:
            if np.all(f_sorted < 0) and s_sorted[-1] < s_max:
                edge, limit = s_sorted[-1], s_max
            elif np.all(f_sorted > 0) and s_sorted[0] > s_min:
                edge, limit = s_sorted[0], s_min
            else:
                side = "below" if np.all(f_sorted < 0) else ("above" if np.all(f_sorted > 0) else "around")
                return result(f"equivalence factor tuning could not bracket the target: for s in [{s_min:g}, "
                              f"{s_max:g}] the final SOC stays {side} the target {aim:.4f} ({f_sorted.min() + aim:.4f} "
                              f"to {f_sorted.max() + aim:.4f}); the run closest to the target is kept")
            evaluate(edge * np.exp(np.log(limit / edge) * np.arange(1, lanes + 1) / lanes))
        else:
            best = int(np.argmin(np.abs(f_sorted)))
            c = int(change[np.argmin(np.abs(change + 0.5 - best))])
            a, b = s_sorted[c], s_sorted[c + 1]
            if b - a < 1e-9 * b:
                return result(f"the final SOC jumps across the accepted interval [{lo:.4f}, {hi:.4f}] at "
                              f"s = {a:.9g} on this control grid (from {f_sorted[c] + aim:.4f} to "
                              f"{f_sorted[c + 1] + aim:.4f}); the run closest to the target is kept")
            evaluate(a + (b - a) * np.arange(1, lanes + 1) / (lanes + 1))
    return result()


# ----------------------------------------------------------------------------------------
# A-ECMS: SOC reference and PI design
# ----------------------------------------------------------------------------------------
def regen_soc(vehicle, soc: float, v_max_mps: float = 60.0, deceleration_mps2: float = REFERENCE_DECELERATION_MPS2):
    """SOC that braking to rest regenerates, as a function of the initial speed: ``R(v)``.

    A synthetic deceleration at ``deceleration_mps2`` from ``v_max_mps`` to rest (flat road,
    the topology's own gear choice) through the vehicle's backward model with the engine off
    (value 0 of every control), the battery stepped from ``soc`` in each interval
    (auxiliaries included; infeasible intervals count zero). ``R(v)`` sums the SOC gains of
    the intervals below ``v``, so it follows the machines' and the regeneration power
    limits (the Insight's 10 kW motor recovers a far smaller share from 120 km/h than from
    50 km/h). It depends on the vehicle alone, not on the cycle: a causal controller may
    use it.

    Returns ``(speed_mps, soc_gain)``: increasing speeds from 0, ``soc_gain[0] = 0``.
    """
    from cycles.cycle import Cycle

    n = int(np.ceil(v_max_mps / deceleration_mps2))
    t = np.arange(n + 1, dtype=float)
    v = np.maximum(v_max_mps - deceleration_mps2 * t, 0.0)
    pt = vehicle.powertrain
    dem = pt.demand(Cycle(name="reference deceleration", time_s=t, speed_mps=v))
    op = pt.evaluate(dem.steps, {k: np.zeros(dem.n_steps) for k in pt.control_grid(2)})
    st = vehicle.battery.step(soc, op.bus_power_W, dem.steps.dt_s)
    ok = (op.infeasible == 0) & ~st.current_infeasible & ~st.soc_infeasible
    gain = np.where(ok, st.soc_next - soc, 0.0)
    # interval k brakes from v[k] to v[k+1]: R(v[k]) = the gains from k to rest
    r = np.concatenate([np.cumsum(gain[::-1])[::-1], [0.0]])
    return v[::-1].copy(), np.maximum(r[::-1], 0.0)


def plant_gain(problem, table, model: EcmsModel, s0: float, spread: float = 0.25, points: int = 9) -> tuple:
    """``dP_b/ds`` [W] and ``b = d(dSOC/dt)/ds`` [1/s], estimated from the control table.

    The ECMS choice is made for every step of the cycle at once at the target SOC
    (``p = 1``) for ``points`` values of ``s`` in ``s0 [1 - spread, 1 + spread]``; the
    time-weighted means over the cycle of the battery power and of the SOC rate are fitted
    with straight lines in ``s`` (least squares: on a discrete grid the response is a step
    function). Returns ``(dP_b/ds, b)``; ``b > 0`` (more ``s``, more charging).
    """
    b = model.battery
    soc = model.soc_target
    dt = table.dt_s[:, None]
    st = b.step(soc, table.bus_power_W, dt)
    ok = (table.infeasible == 0) & ~st.current_infeasible & ~st.soc_infeasible
    pb = np.where(ok, st.chemical_power_W * np.where(st.current_A < 0, model.battery.coulombic_efficiency, 1.0)
                  if model.stored else st.chemical_power_W, 0.0)
    rate = np.where(ok, (st.soc_next - soc) / dt, 0.0)
    ss = s0 * np.linspace(1 - spread, 1 + spread, points)
    total = float(np.sum(table.dt_s))
    rows = np.arange(table.fuel_g.shape[0])
    p_mean, r_mean = [], []
    for s in ss:
        cost = np.where(ok, table.fuel_g + s * dt * pb / model.lhv_J_per_g, np.inf)
        j = np.argmin(cost, axis=1)
        good = np.isfinite(cost[rows, j])
        p_mean.append(np.sum(np.where(good, pb[rows, j], 0.0) * table.dt_s) / total)
        r_mean.append(np.sum(np.where(good, rate[rows, j], 0.0) * table.dt_s) / total)
    return float(np.polyfit(ss, p_mean, 1)[0]), float(np.polyfit(ss, r_mean, 1)[0])


@dataclass(frozen=True)
class PIDesign:
    """Outcome of :func:`design_pi` (SOC [-], time [s], equivalence factor [-]).

    Attributes
    ----------
    kp : float
        Proportional gain ``K_p`` [1 per unit SOC error].
    ki : float
        Integral gain ``K_i`` [1/s per unit SOC error].
    s0 : float
        Equivalence factor of the operating point.
    power_gain_W : float
        ``-dP_b/ds`` [W]: the cycle-mean battery power falls by this much per unit of ``s``.
    plant_gain : float
        ``b = d(dSOC/dt)/ds`` [1/s]; the plant is ``G(z) = b / z`` (``z`` the Laplace variable).
    time_constant_s, damping : float
        The design targets ``tau`` and ``zeta``.
    plant, loop, closed_loop : control.TransferFunction
        ``G``; the loop ``L = C G D`` with the one-interval measurement delay ``D`` (first-order
        Padé); the closed loop from the SOC reference to the SOC, ``C G / (1 + C G)``.
    phase_margin_deg, gain_margin, crossover_rad_s : float
        From ``control.stability_margins(L)`` (the gain margin is set by the delay).
    bandwidth_rad_s : float
        ``control.bandwidth`` of the closed loop (-3 dB).
    step : dict
        ``control.step_info`` of the closed loop (``RiseTime``, ``SettlingTime`` [s],
        ``Overshoot`` [%], ...).
    stable : bool
        All poles of ``L / (1 + L)`` in the left half plane.
    """

    kp: float
    ki: float
    s0: float
    power_gain_W: float
    plant_gain: float
    time_constant_s: float
    damping: float
    plant: object
    loop: object
    closed_loop: object
    phase_margin_deg: float
    gain_margin: float
    crossover_rad_s: float
    bandwidth_rad_s: float
    step: dict
    stable: bool


def design_pi(problem, time_constant_s: float = 100.0, damping: float = 0.7, s0: float | None = None,
              control_points: int = 101, soc_penalty: float = 1.0, battery_power: str = "stored") -> PIDesign:
    """Design the A-ECMS PI law for ``problem`` and analyse the loop with python-control.

    Plant. With ``s`` the input and the SOC the output, the SOC integrates its rate
    ``dSOC/dt = -eta I / (3600 Q)``, whose cycle mean responds to ``s`` with the gain
    ``b = d(dSOC/dt)/ds > 0`` (:func:`plant_gain`, around ``s0``; ``b`` is about
    ``-(dP_b/ds) / (3600 Q V_oc)``). Linearised: ``G(z) = b / z``.

    Controller. ``C(z) = K_p + K_i / z`` on ``e = SOC_ref - SOC``. The closed loop
    ``b (K_p z + K_i) / (z^2 + b K_p z + b K_i)`` has ``w_n^2 = b K_i`` and
    ``2 zeta w_n = b K_p``; for the damping ``zeta`` and the envelope time constant
    ``tau = 1 / (zeta w_n)`` of the closed-loop poles:

        w_n = 1 / (zeta tau),   K_p = 2 zeta w_n / b,   K_i = w_n^2 / b.

    Why ``tau`` = 100 s and ``zeta`` = 0.7 (the defaults): accelerations and stops last
    5 to 30 s and swing the SOC by tenths of a percent, which ``s`` should ride through
    (the speed-dependent reference takes the kinetic-energy part out of the error), while
    the SOC must come back within one phase of a cycle (the NEDC's EUDC lasts 400 s; the
    high-speed phases of the WLTC 300 to 450 s). Measured on the NEDC: with ``tau`` = 200
    to 300 s the parallel HEV and the Prius end 3 to 6 % SOC above the target; with 50 s
    they end within 1 % but ``s`` chases single accelerations and the series HEV burns
    4.5 % more fuel; 100 s ends all four hybrids within 1.2 %. ``zeta = 0.7`` places the
    poles well damped (the PI zero at ``K_i / K_p = w_n / (2 zeta)`` still gives the
    reference step a 21 % overshoot, rise time 0.6 ``tau``); the loop has a phase margin of
    64 degrees (the 1 s measurement delay costs under 2 degrees at the crossover of
    0.022 rad/s for ``tau`` = 100 s) and a gain margin of about 100, set by the delay alone.
    The gains scale as ``1 / b``: the same loop shape for every vehicle.

    Returns
    -------
    PIDesign
    """
    import control

    if not problem.has_battery:
        raise ValueError(f"design_pi: vehicle '{problem.vehicle.name}' has no battery, so there is no SOC loop")
    if not (np.isfinite(time_constant_s) and time_constant_s > 0):
        raise ValueError(f"design_pi: time_constant_s = {time_constant_s} must be > 0")
    if not (np.isfinite(damping) and damping > 0):
        raise ValueError(f"design_pi: damping = {damping} must be > 0")
    model = EcmsModel.of(problem, soc_penalty, battery_power)
    table = problem.table(control_points)
    s0 = nominal_equivalence_factor(problem.vehicle) if s0 is None else float(s0)
    dp, b = plant_gain(problem, table, model, s0)
    if not b > 0:
        raise ValueError(f"design_pi: the SOC rate of '{problem.vehicle.name}' on '{problem.cycle.name}' does not rise "
                         f"with the equivalence factor around s0 = {s0:.3g} (d(dSOC/dt)/ds = {b:.3g} 1/s)")
    wn = 1.0 / (damping * time_constant_s)
    kp, ki = 2.0 * damping * wn / b, wn * wn / b
    dt = float(np.median(table.dt_s))
    plant = control.tf([b], [1.0, 0.0])
    pi = control.tf([kp, ki], [1.0, 0.0])
    loop = control.series(pi, plant, control.tf(*control.pade(dt, 1)))
    closed = control.feedback(control.series(pi, plant), 1)
    gm, pm, _, _, wgc, _ = control.stability_margins(loop)
    info = control.step_info(closed, T=np.linspace(0.0, 20.0 * time_constant_s, 4001))
    poles = control.poles(control.feedback(loop, 1))
    return PIDesign(kp=float(kp), ki=float(ki), s0=s0, power_gain_W=-dp, plant_gain=b,
                    time_constant_s=float(time_constant_s), damping=float(damping), plant=plant, loop=loop,
                    closed_loop=closed, phase_margin_deg=float(pm), gain_margin=float(gm), crossover_rad_s=float(wgc),
                    bandwidth_rad_s=float(control.bandwidth(closed)), step={k: float(v) for k, v in info.items()},
                    stable=bool(np.all(np.real(poles) < 0)))


# ----------------------------------------------------------------------------------------
# the strategies
# ----------------------------------------------------------------------------------------
def _check_common(s: dict) -> None:
    for k in ("control_points", "soc_penalty", "equivalence_factor_min", "equivalence_factor_max"):
        if s[k] is None:
            raise SettingsError(f"setting {k} = None must be a number")
    check_setting(s, "control_points", low=2, high=100_000, integer=True)
    check_setting(s, "soc_penalty", low=0.0, high=100.0)
    check_setting(s, "battery_power", choices=BATTERY_POWERS)
    if isinstance(s["start_fuel"], bool):
        s["start_fuel"] = float(s["start_fuel"])
    check_setting(s, "start_fuel", low=0.0, high=1.0)
    check_setting(s, "initial_equivalence_factor", low=1e-3, high=1e3)
    check_setting(s, "equivalence_factor_min", low=1e-3, high=1e3)
    check_setting(s, "equivalence_factor_max", low=1e-3, high=1e3)
    if not s["equivalence_factor_min"] < s["equivalence_factor_max"]:
        raise SettingsError(f"setting equivalence_factor_min = {s['equivalence_factor_min']!r} must be below "
                            f"equivalence_factor_max = {s['equivalence_factor_max']!r}")


def _model(problem, st) -> EcmsModel:
    return EcmsModel.of(problem, st["soc_penalty"], st["battery_power"], st["start_fuel"])


def _columns(table, run: BackwardRun) -> dict:
    return {"equivalence_factor [-]": run.s, "soc_penalty [-]": run.penalty,
            "equivalent_fuel_rate [g/s]": run.equivalent_fuel_g / table.dt_s}


def _controls(table, run: BackwardRun) -> dict:
    return {k: np.asarray(v)[run.index] for k, v in table.controls.items()}


def _no_battery_plan(problem, table) -> Plan:
    """Nothing to split (the conventional car): the single column of the table."""
    return Plan(controls={}, columns={"equivalence_factor [-]": np.full(problem.n_steps, np.nan),
                                      "equivalent_fuel_rate [g/s]": table.fuel_g[:, 0] / table.dt_s},
                info={"equivalence_factor": float("nan"), "tuning_iterations": 0},
                policy=functools.partial(fixed_policy, no_control))


@register
class ECMS(Strategy):
    """Equivalent consumption minimisation with a constant equivalence factor
    (Paganelli et al. 2002; equations in the module docstring).

    Settings
    --------
    equivalence_factor : float or None
        ``s`` [-]; None (default) tunes it on the backward model so that the final SOC is
        within ``tune_tolerance`` of the target and inside the problem's final window
        (:func:`tune`).
    control_points : int
        Values on the topology's control grid (default 101; 0 = engine off is one of them).
    soc_penalty : float
        ``k_p`` of the penalty ``p(SOC)`` (default 1; 0 switches it off).
    battery_power : {"stored", "chemical"}
        ``P_b`` = ``eta V_oc I`` (default) or ``V_oc I`` (module docstring).
    start_fuel : float
        Fraction of the engine's start fuel (``engine.start_fuel_g``, the fuel the result
        books per start) charged to a control that starts the engine (default 0.25; True/False
        mean 1/0; module docstring).
    tune_tolerance : float
        Largest accepted ``|SOC_end - SOC_target|`` of the tuning [-] (default 0.005; the
        problem's final window applies as well, so a default problem aims at +-0.001).
    initial_equivalence_factor : float or None
        Where the tuning starts (None: :func:`nominal_equivalence_factor`).
    equivalence_factor_min, equivalence_factor_max : float
        Bracket limits of the tuning (default 0.5 and 10).
    tune_max_runs : int
        Most backward runs of the tuning (default 200; :data:`TUNE_LANES` per round).
    tracking_time_constant_s : float or None
        Time constant [s] of the causal controller's correction of ``s`` towards the planned
        SOC trajectory (default 200; None: constant ``s``; :meth:`controller`).

    ``info``: ``equivalence_factor``, ``tuning_iterations`` (search rounds; each is one
    backward pass carrying :data:`TUNE_LANES` values of ``s``), ``tuning_runs`` (values of
    ``s`` tried), ``tuning_converged``, ``tuning_time_s``, ``infeasible_steps`` (steps where
    no control was feasible). Columns: ``equivalence_factor [-]``, ``soc_penalty [-]``,
    ``equivalent_fuel_rate [g/s]`` (of the chosen control). A tuning that cannot meet the
    tolerance keeps the closest run and says why in the result's message.
    """

    name = "ecms"
    defaults = {"equivalence_factor": None, "control_points": 101, "soc_penalty": 1.0, "battery_power": "stored",
                "start_fuel": 0.25, "tune_tolerance": 0.005, "initial_equivalence_factor": None,
                "equivalence_factor_min": 0.5, "equivalence_factor_max": 10.0, "tune_max_runs": 200,
                "tracking_time_constant_s": 200.0}

    def _check_settings(self, s):
        _check_common(s)
        check_setting(s, "equivalence_factor", low=0.0, high=1e3)
        check_setting(s, "tracking_time_constant_s", low=1.0, high=1e7)
        if s["tune_tolerance"] is None or s["tune_max_runs"] is None:
            raise SettingsError(f"settings tune_tolerance = {s['tune_tolerance']!r} and tune_max_runs = "
                                f"{s['tune_max_runs']!r} must be numbers")
        check_setting(s, "tune_tolerance", low=1e-9, high=1.0)
        check_setting(s, "tune_max_runs", low=1, high=100_000, integer=True)

    def _tuned(self, problem):
        """``(s, Tuning or None, table, model)``: ``s`` given or tuned."""
        st = self._settings
        table = problem.table(st["control_points"])
        model = _model(problem, st)
        if st["equivalence_factor"] is not None:
            return float(st["equivalence_factor"]), None, table, model
        s_init = st["initial_equivalence_factor"] or nominal_equivalence_factor(problem.vehicle)
        tun = tune(problem, table, model, table.controls, s_init, st["equivalence_factor_min"],
                   st["equivalence_factor_max"], st["tune_tolerance"], st["tune_max_runs"])
        return tun.s, tun, table, model

    def _solve(self, problem):
        if not problem.has_battery:
            return _no_battery_plan(problem, problem.table(self._settings["control_points"]))
        t0 = time.perf_counter()
        s, tun, table, model = self._tuned(problem)
        tuning_time = time.perf_counter() - t0
        run = tun.run if tun is not None else run_table(problem, table, EcmsPolicy(problem, model, table.controls, s))
        policy = self._tracking_policy(problem, s, table, model, run)
        info = {"equivalence_factor": s, "tuning_iterations": 0 if tun is None else tun.rounds,
                "tuning_runs": 0 if tun is None else tun.runs,
                "tuning_converged": None if tun is None else tun.converged, "tuning_time_s": tuning_time,
                "infeasible_steps": int(np.count_nonzero(~run.feasible))}
        return Plan(controls=_controls(table, run), message="" if tun is None else tun.message,
                    columns=_columns(table, run), info=info, policy=policy)

    def controller(self, problem):
        """The causal policy with the tuned (or given) ``s``, deciding on the measured SOC and
        the actual demand (:class:`EcmsPolicy`).

        With ``tracking_time_constant_s = tau`` (default 200 s) the policy also corrects
        ``s`` in proportion to the deviation of the measured SOC from the SOC trajectory
        that this ECMS plans on the backward model, ``s = s0 + K_p (SOC_plan(t) - SOC)``
        with ``K_p = 1 / (b tau)`` (``b = d(dSOC/dt)/ds``, :func:`plant_gain`): a
        first-order loop around the plan with time constant ``tau``, proportional only
        (no integrator, so no overshoot). On the backward model the deviation is zero and
        the policy is the constant-``s`` ECMS; on a plant that the backward model does not
        describe exactly (the forward model's engine starts, lags and cranking energy) a
        constant ``s`` lets the SOC drift: measured on the forward model (final SOC
        against the backward run) WLTC3b series -0.078, parallel -0.016, Prius -0.013,
        Insight on the NEDC -0.015 with the constant ``s`` (``tracking_time_constant_s =
        None``). Why 200 s: a steady SOC-rate mismatch ``d`` leaves ``d tau`` of SOC error
        (4e-5 /s on the series HEV's WLTC3b: 0.009), while ``s`` should not chase the
        seconds-long swings of single accelerations (the A-ECMS discussion in
        :func:`design_pi`)."""
        if not problem.has_battery:
            return no_control
        s, tun, table, model = self._tuned(problem)
        run = None
        if self._settings["tracking_time_constant_s"] is not None:
            run = tun.run if tun is not None else run_table(problem, table,
                                                            EcmsPolicy(problem, model, table.controls, s))
        return self._tracking_policy(problem, s, table, model, run)()

    def _tracking_policy(self, problem, s, table, model, run):
        """A factory of the causal policy at factor ``s`` tracking the backward ``run``'s SOC
        (:meth:`controller`), from a solve's own work."""
        tau = self._settings["tracking_time_constant_s"]
        b = plant_gain(problem, table, model, s)[1] if tau is not None else 0.0
        if tau is None or not b > 0:
            return functools.partial(EcmsPolicy, problem, model, table.controls, s)
        steps = problem.demand.steps
        t = np.append(np.asarray(steps.time_s, float), float(steps.time_s[-1] + steps.dt_s[-1]))
        st = self._settings
        return functools.partial(EcmsPolicy, problem, model, table.controls, s, kp=1.0 / (b * tau),
                                 s_min=st["equivalence_factor_min"], s_max=st["equivalence_factor_max"],
                                 soc_trajectory=(t, run.soc))


@register
class AdaptiveECMS(Strategy):
    """Adaptive ECMS: ``s`` from a PI law on the SOC error; causal.

        SOC_ref(v) = SOC_ref,0 - R(v)
        s(t) = clip(s0 + K_p (SOC_ref - SOC) + K_i int (SOC_ref - SOC) dt,  s_min, s_max)

    (Onori, Serrao and Rizzoni 2016), anti-windup by conditional integration
    (:class:`EcmsPolicy`), the decision of :class:`ECMS` (:func:`decide`).

    Gains: by :func:`design_pi` unless given. The SOC loop ``b / z`` (``b = d(dSOC/dt)/ds``
    estimated from the control table over the cycle) is closed to a damping of 0.7 and an
    envelope time constant of 100 s: ``K_p = 2 zeta w_n / b``, ``K_i = w_n^2 / b`` with
    ``w_n = 1 / (zeta tau)``; phase margin 64 degrees. On the NEDC this gives ``K_p`` of
    34 (Prius) to 94 (Insight) per unit SOC and ``K_i`` of 0.34 to 0.96 per unit SOC and
    second (the Insight's small battery responds least to ``s`` and gets the largest gains;
    on the WLTC the gains are some 30 % lower): a 1 % SOC error moves ``s`` by 0.3 to 0.9 at
    once and by as much again in 100 s.

    Reference: a PI law alone cannot know that the final deceleration will regenerate (on
    the NEDC, 120 km/h to rest puts some 5 % SOC back into the Prius' battery) and ends that
    much above the target. The reference is lowered by the SOC that braking from the present
    speed would regenerate, ``R(v)`` (:func:`regen_soc`; setting
    ``kinetic_energy_reference``, after Ambuehl and Guzzella 2009); at rest it is the target.

    ``s0`` cannot be the tuned ECMS factor (that needs the whole cycle ahead); it defaults to
    :func:`nominal_equivalence_factor`, ``1 / eta_e,max`` from the vehicle data alone, and the
    integrator corrects it.

    Settings
    --------
    initial_equivalence_factor : float or None
        ``s0`` [-] (None: nominal).
    proportional_gain, integral_gain : float or None
        ``K_p`` [1/SOC], ``K_i`` [1/(SOC s)]; None: from :func:`design_pi`.
    time_constant_s, damping : float
        Closed-loop design targets (defaults 100 s, 0.7).
    soc_reference : float or None
        ``SOC_ref,0`` (None: the problem's target SOC).
    kinetic_energy_reference : bool
        Lower the reference by ``R(v)`` (default True).
    equivalence_factor_min, equivalence_factor_max : float
        Range of ``s`` (defaults 0.5, 10).
    control_points, soc_penalty, battery_power, start_fuel : as :class:`ECMS`.

    ``info``: ``equivalence_factor`` (mean over the cycle), ``initial_equivalence_factor``,
    ``final_equivalence_factor``, ``proportional_gain``, ``integral_gain``,
    ``infeasible_steps`` and, with designed gains, ``phase_margin_deg``, ``crossover_rad_s``,
    ``plant_gain``. Columns as :class:`ECMS` plus ``soc_reference [-]``.
    """

    name = "aecms"
    defaults = {"initial_equivalence_factor": None, "proportional_gain": None, "integral_gain": None,
                "time_constant_s": 100.0, "damping": 0.7, "soc_reference": None, "kinetic_energy_reference": True,
                "control_points": 101, "soc_penalty": 1.0, "battery_power": "stored", "start_fuel": 0.25,
                "equivalence_factor_min": 0.5,
                "equivalence_factor_max": 10.0}

    def _check_settings(self, s):
        _check_common(s)
        for k in ("time_constant_s", "damping"):
            if s[k] is None:
                raise SettingsError(f"setting {k} = None must be a number")
        check_setting(s, "proportional_gain", low=0.0, high=1e6)
        check_setting(s, "integral_gain", low=0.0, high=1e6)
        check_setting(s, "time_constant_s", low=1e-3, high=1e7)
        check_setting(s, "damping", low=1e-3, high=100.0)
        check_setting(s, "soc_reference", low=0.0, high=1.0)
        check_setting(s, "kinetic_energy_reference", choices=(True, False))

    def design(self, problem) -> PIDesign:
        """The PI design for ``problem`` with this strategy's settings (:func:`design_pi`)."""
        st = self._settings
        return design_pi(problem, st["time_constant_s"], st["damping"], self._s0(problem), st["control_points"],
                         st["soc_penalty"], st["battery_power"])

    def _s0(self, problem):
        s0 = self._settings["initial_equivalence_factor"]
        return float(s0) if s0 is not None else nominal_equivalence_factor(problem.vehicle)

    def _policy(self, problem):
        """``(policy factory, table, PI design or None)``."""
        st = self._settings
        table = problem.table(st["control_points"])
        kp, ki, des = st["proportional_gain"], st["integral_gain"], None
        if kp is None or ki is None:
            des = self.design(problem)
            kp = des.kp if kp is None else kp
            ki = des.ki if ki is None else ki
        regen = regen_soc(problem.vehicle, problem.target_soc) if st["kinetic_energy_reference"] else None
        model, s0 = _model(problem, st), self._s0(problem)
        factory = functools.partial(EcmsPolicy, problem, model, table.controls, s0, kp, ki,
                                    st["equivalence_factor_min"], st["equivalence_factor_max"],
                                    st["soc_reference"], regen)
        return factory, table, des

    def _solve(self, problem):
        if not problem.has_battery:
            return _no_battery_plan(problem, problem.table(self._settings["control_points"]))
        factory, table, des = self._policy(problem)
        pol = factory()
        run = run_table(problem, table, pol)
        info = {"equivalence_factor": float(np.mean(run.s)), "initial_equivalence_factor": pol.s0,
                "final_equivalence_factor": float(run.s[-1]), "proportional_gain": pol.kp, "integral_gain": pol.ki,
                "infeasible_steps": int(np.count_nonzero(~run.feasible))}
        if des is not None:
            info.update(phase_margin_deg=des.phase_margin_deg, crossover_rad_s=des.crossover_rad_s,
                        plant_gain=des.plant_gain)
        columns = _columns(table, run)
        columns["soc_reference [-]"] = run.soc_reference
        return Plan(controls=_controls(table, run), columns=columns, info=info, policy=factory)

    def controller(self, problem):
        """The stateful causal policy (:class:`EcmsPolicy`: integrator inside, ``reset()``
        clears it)."""
        if not problem.has_battery:
            return no_control
        return self._policy(problem)[0]()
