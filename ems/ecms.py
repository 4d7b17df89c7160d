"""Equivalent consumption minimisation (ECMS), tuned and adaptive.

ECMS (Paganelli et al. 2002) replaces the whole-cycle fuel minimisation by an
instantaneous one: at every interval ``k`` it picks, from the topology's control grid
(the engine-off option, grid value 0, included), the control ``u`` that minimises the
equivalent fuel

    m_eq(u) = m_f(u) dt + s p(SOC) P_b(u) dt / LHV                       [g]

with ``m_f`` the fuel rate [g/s], ``dt`` the interval [s], ``LHV`` the fuel's lower heating
value [J/g], ``s`` the equivalence factor [-] (grams of fuel per gram-equivalent of
electric energy) and ``P_b`` the battery's **chemical power** ``V_oc(SOC) I`` [W], > 0
discharging (the sign convention of the toolbox), from the battery's Rint model at the
measured SOC for the control's terminal power. A discharging control is charged
``s P_b dt / LHV`` grams of future fuel; a charging one (``P_b < 0``) is credited as much.

Why chemical and not terminal power: ``V_oc I`` is the rate at which stored energy
changes (``dSOC/dt = -I / (3600 Q)``, so ``P_b`` is the SOC rate in watts, up to the
coulombic efficiency on charge), which is what the co-state of Pontryagin's principle
weighs and what charge sustaining balances; and it contains the battery's ``R I^2``
losses, so a high-current discharge costs more and a high-current charge stores less
than its terminal power says, which the terminal power would hide from the minimisation.

SOC penalty (Onori, Serrao and Rizzoni 2016, section 5.4): the factor

    p(SOC) = max(0, 1 - k_p ((SOC - SOC_target) / h)^3),   h = (SOC_max - SOC_min) / 2

raises the price of electric energy below the target and lowers it above, smoothly and
odd-symmetrically; near the target it is ~1 (a deviation of 10 % of ``h`` changes it by
``k_p / 1000``), so the charge balance is set by ``s`` and the penalty only keeps the SOC
away from the window's edges. ``k_p`` is the setting ``soc_penalty`` (0 switches it off).

Controls that the powertrain (table mask) or the battery step (power beyond ``V_oc^2/4R``,
current limits, SOC window) declares infeasible are excluded. Where nothing is feasible the
least-infeasible control is chosen (feasible powertrain first, then the smallest relative
battery violation, then the smallest equivalent fuel); the evaluated result then reports
the violated limit (``status = "infeasible"``) and ``info["infeasible_steps"]`` counts them.

:func:`decide` is the one decision function: the backward solution (table rows) and the
causal controllers (the powertrain evaluated at the measured demand) both call it.

Strategies
----------
:class:`ECMS` (``"ecms"``): a constant ``s``, given or tuned on the backward model by a
bracketing root search so that the final SOC meets the target (see :func:`tune`).

:class:`AdaptiveECMS` (``"aecms"``): the causal A-ECMS (Onori, Serrao, Rizzoni 2016,
chapter 6): ``s`` from a PI law on the SOC error, designed with python-control (see
:func:`design_pi`); it needs no knowledge of the cycle ahead.

Examples
--------
>>> import ems
>>> from ems.ecms import ECMS, AdaptiveECMS
>>> p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6, soc_tolerance=0.005)
>>> res = ECMS(control_points=41).solve(p)
>>> res.status, abs(res.soc_final - 0.6) < 0.005
('ok', True)
>>> 1.0 < res.info["equivalence_factor"] < 6.0
True
>>> AdaptiveECMS(control_points=41).solve(p).success
True
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .errors import SettingsError
from .registry import register
from .base import Plan, Strategy, check_setting

#: Efficiency of the electric path assumed by the nominal equivalence factor [-]
#: (machine, inverter and battery, one way).
ELECTRIC_PATH_EFFICIENCY = 0.85


# ----------------------------------------------------------------------------------------
# the decision (one function for the backward and the causal path)
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EcmsModel:
    """The constants the decision needs: battery, SOC target and penalty, fuel LHV.

    Build it with :meth:`of` from a problem and the strategy's ``soc_penalty``.
    """

    battery: object
    lhv_J_per_g: float
    soc_target: float
    soc_half_window: float
    soc_penalty: float
    capacity_As: float
    coulombic_efficiency: float
    max_discharge_current_A: float
    max_charge_current_A: float
    soc_min: float
    soc_max: float

    @classmethod
    def of(cls, problem, soc_penalty: float = 1.0) -> "EcmsModel":
        b = problem.vehicle.battery
        return cls(battery=b, lhv_J_per_g=float(problem.vehicle.engine.lhv_J_per_g),
                   soc_target=float(problem.target_soc), soc_half_window=0.5 * (b.soc_max - b.soc_min),
                   soc_penalty=float(soc_penalty), capacity_As=3600.0 * b.capacity_Ah,
                   coulombic_efficiency=float(b.coulombic_efficiency),
                   max_discharge_current_A=float(b.max_discharge_current_A),
                   max_charge_current_A=float(b.max_charge_current_A), soc_min=float(b.soc_min),
                   soc_max=float(b.soc_max))

    def penalty(self, soc):
        """SOC penalty factor ``p(SOC)`` [-] (module docstring)."""
        x = (np.asarray(soc, dtype=float) - self.soc_target) / self.soc_half_window
        return np.maximum(0.0, 1.0 - self.soc_penalty * x * x * x)


def battery_row(m: EcmsModel, soc, bus_power_W, dt_s: float):
    """Battery step for a row of terminal powers at one SOC (or at a few SOC "lanes").

    The equations and the operation order of :meth:`models.Battery.step` (Rint model,
    coulombic efficiency on charge, current and SOC-window limits, NaN current where the
    power exceeds ``V_oc^2 / 4R``), with ``V_oc`` and ``R`` looked up once per SOC value
    instead of once per control, which is what makes a per-step loop fast.

    ``soc`` is a float or an array of shape ``(K,)``; the results have the shape of
    ``bus_power_W`` (``(n_u,)``) or ``(K, n_u)``. Returns
    ``(chemical_power_W, soc_next, current_A, bad_power, bad_current, bad_soc)``.
    """
    b = m.battery
    p = bus_power_W
    if np.ndim(soc) == 0:
        soc = float(soc)
        v = float(b.ocv(soc))
        rd, rc = (float(x) for x in b.resistance(soc, _TRUE_FALSE))
    else:
        soc = np.asarray(soc, dtype=float)[:, None]
        v = b.ocv(soc)
        r2 = b.resistance(soc, _TRUE_FALSE)
        rd, rc = r2[:, :1], r2[:, 1:]
    r = np.where(p > 0, rd, rc)
    disc = v * v - 4.0 * r * p
    bad_p = disc < 0
    i = 2.0 * p / (v + np.sqrt(np.where(bad_p, 0.0, disc)))
    if bad_p.any():
        i = np.where(bad_p, np.nan, i)
    eff = np.where(i < 0, m.coulombic_efficiency, 1.0)
    soc_next = soc - eff * i * dt_s / m.capacity_As
    bad_i = (i > m.max_discharge_current_A * (1 + 1e-9)) | (i < -m.max_charge_current_A * (1 + 1e-9))
    bad_soc = (soc_next < m.soc_min - 1e-12) | (soc_next > m.soc_max + 1e-12) | bad_p
    return v * i, soc_next, i, bad_p, bad_i, bad_soc


_TRUE_FALSE = np.array([True, False])


@dataclass(frozen=True)
class Decision:
    """What :func:`decide` chose (scalars, or arrays of shape ``(K,)`` for SOC lanes)."""

    index: np.ndarray
    feasible: np.ndarray
    equivalent_fuel_g: np.ndarray
    chemical_power_W: np.ndarray
    soc_next: np.ndarray
    penalty: np.ndarray


def decide(m: EcmsModel, fuel_g, bus_power_W, infeasible, soc, dt_s: float, s) -> Decision:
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
        Measured SOC at the start of the interval [-] (several values: independent lanes,
        e.g. runs with different ``s`` side by side).
    dt_s : float
        Interval length [s].
    s : float or numpy.ndarray of shape (K,)
        Equivalence factor [-].

    Returns
    -------
    Decision
        ``index`` minimises ``fuel_g + s p(SOC) P_chem dt / LHV`` over the feasible
        controls (first index on ties); where none is feasible, the least-infeasible one
        (module docstring).
    """
    chem, soc_next, i, bad_p, bad_i, bad_soc = battery_row(m, soc, bus_power_W, dt_s)
    if np.ndim(soc) == 0:
        x = (float(soc) - m.soc_target) / m.soc_half_window
        pen = max(0.0, 1.0 - m.soc_penalty * x * x * x)
        w = float(s) * pen * dt_s / m.lhv_J_per_g
    else:
        pen = m.penalty(soc)
        w = (np.asarray(s, dtype=float) * pen * dt_s / m.lhv_J_per_g)[:, None]
    ok = (infeasible == 0) & ~bad_i & ~bad_soc
    cost = fuel_g + w * chem
    j = np.argmin(np.where(ok, cost, np.inf), axis=-1)
    at = j if np.ndim(soc) == 0 else (np.arange(j.size), j)
    pick = lambda a: a[at]  # noqa: E731
    feasible = pick(ok)
    if not np.all(feasible):
        j = np.where(feasible, j, _least_infeasible(m, cost, infeasible, i, soc_next, bad_p))
    return Decision(j, feasible, pick(cost), pick(chem), pick(soc_next), pen)


def _least_infeasible(m, cost, infeasible, current, soc_next, bad_p):
    """Index of the control with the smallest violation: feasible powertrain first (1000),
    then battery power beyond ``V_oc^2/4R`` (100), then the relative current excess plus
    the SOC excess over the window in units of the half window; ties by equivalent fuel."""
    excess = (np.maximum(current - m.max_discharge_current_A, 0.0) / m.max_discharge_current_A
              + np.maximum(-m.max_charge_current_A - current, 0.0) / m.max_charge_current_A
              + (np.maximum(m.soc_min - soc_next, 0.0) + np.maximum(soc_next - m.soc_max, 0.0)) / m.soc_half_window)
    v = np.where(infeasible != 0, 1000.0, 0.0) + np.where(bad_p, 100.0, excess)
    best = v <= v.min(axis=-1, keepdims=True) + 1e-12
    c = np.where(best & np.isfinite(cost), cost, np.inf)
    return np.where(np.isfinite(c).any(axis=-1), np.argmin(c, axis=-1), np.argmax(best, axis=-1))


# ----------------------------------------------------------------------------------------
# the causal policy (backward table rows or the measured demand)
# ----------------------------------------------------------------------------------------
class EcmsPolicy:
    """Causal ECMS policy ``u = policy(t, state, demand)`` with an equivalence factor from
    a PI law on the SOC error (zero gains: the constant ``s0`` of the tuned ECMS).

        e(t) = SOC_ref(v) - SOC(t),   SOC_ref(v) = SOC_ref,0 - R(v)
        s(t) = clip(s0 + K_p e(t) + K_i int_0^t e dt,  s_min, s_max)

    ``R(v)`` lowers the reference by the SOC that braking from the speed ``v`` [m/s] of the
    interval to rest would regenerate (``regen``: a pair of arrays ``(speed, SOC gain)``
    from :func:`regen_soc`; None: constant reference). Anti-windup by conditional integration: the integral is frozen while ``s`` sits at a
    limit and the error would drive it further out. The integral advances with the time
    between calls (rectangle rule on the previous error), so the policy works at any call
    rate. :meth:`reset` clears the state; the policy starts reset.

    Calling it evaluates the powertrain at the given demand over the control grid
    (``powertrain.evaluate(demand, {name: grid})``) and then :func:`decide` at the measured
    SOC; :meth:`choose` takes a precomputed row (the backward path). Both record the last
    decision in ``last`` and the last ``s`` in ``last_s``.

    With zero gains ``s0`` may be an array of ``K`` values: :meth:`choose` then takes ``K``
    SOC values (lanes) and decides for each (used by the tuning to run several ``s`` at once).
    """

    def __init__(self, problem, model: EcmsModel, grid: dict, s0, kp: float = 0.0, ki: float = 0.0,
                 s_min: float = 0.0, s_max: float = np.inf, soc_ref: float | None = None, regen=None):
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
        self.reset()

    def reset(self) -> None:
        """Clear the integrator and the memory of the last call."""
        self.integral = 0.0
        self._t = None
        self._e = 0.0
        self._sat = 0
        self.last_reference = self.soc_ref
        self.last = None
        self.last_s = self.s0 if self.constant else min(max(self.s0, self.s_min), self.s_max)

    def equivalence_factor(self, t: float, soc: float, speed_mps: float = 0.0):
        """Advance the PI law to time ``t`` [s] with the measured ``soc`` [-] at the speed
        ``speed_mps`` [m/s]; return ``s``."""
        if self.constant:
            return self.last_s
        ref = self.soc_ref if self.regen is None else self.soc_ref - float(np.interp(speed_mps, *self.regen))
        self.last_reference = ref
        e = ref - soc
        if self._t is not None:
            dt = max(0.0, t - self._t)
            # conditional integration: not while saturated with the error pushing outwards
            if not (self._sat > 0 and self._e > 0) and not (self._sat < 0 and self._e < 0):
                self.integral += self._e * dt
        raw = self.s0 + self.kp * e + self.ki * self.integral
        s = min(max(raw, self.s_min), self.s_max)
        self._sat = 1 if raw > self.s_max else (-1 if raw < self.s_min else 0)
        self._t, self._e = t, e
        self.last_s = s
        return s

    def choose(self, t, soc, fuel_g, bus_power_W, infeasible, dt_s, speed_mps: float = 0.0) -> Decision:
        """One decision from a precomputed row of controls (fuel [g], bus power [W],
        infeasibility mask) at the measured ``soc`` and speed."""
        s = self.equivalence_factor(t, soc, speed_mps)
        self.last = decide(self.model, fuel_g, bus_power_W, infeasible, soc, dt_s, s)
        return self.last

    def __call__(self, t, state, demand) -> dict:
        op = self.powertrain.evaluate(demand, self.grid)
        n_u = next(iter(self.grid.values())).size
        dt = float(demand.dt_s)
        fuel = np.broadcast_to(op.fuel_rate_g_s, (n_u,)) * dt
        bus = np.broadcast_to(op.bus_power_W, (n_u,))
        inf = np.broadcast_to(op.infeasible, (n_u,))
        j = int(self.choose(float(t), float(state["soc"]), fuel, bus, inf, dt, float(demand.speed_mps)).index)
        return {k: float(v[j]) for k, v in self.grid.items()}


@dataclass(frozen=True)
class BackwardRun:
    """A policy run over the control table (exact SOC carried from step to step).

    Arrays have the step as their first axis; with ``K`` lanes a second axis of size ``K``
    (``soc`` has ``n_steps + 1`` rows).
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

    def lane(self, i: int) -> "BackwardRun":
        """Lane ``i`` of a run with several lanes."""
        return BackwardRun(*(a[:, i] if a.ndim > 1 else a for a in
                             (self.index, self.soc, self.s, self.equivalent_fuel_g, self.penalty, self.feasible,
                              self.soc_reference)))


def compact_rows(table) -> list:
    """Per step, the columns of ``table`` the powertrain allows (the table mask is
    independent of SOC): ``(columns, fuel_g, bus_power_W)``. The ECMS minimum over the
    feasible controls is the same on these columns, and far fewer of them need the
    battery step where much of the grid is infeasible (the Insight's mild motor, the
    Prius' speed limits)."""
    ok = table.infeasible == 0
    rows = []
    for k in range(ok.shape[0]):
        c = np.flatnonzero(ok[k])
        rows.append((c, table.fuel_g[k, c], table.bus_power_W[k, c]))
    return rows


def run_table(problem, table, policy: EcmsPolicy, rows: list | None = None) -> BackwardRun:
    """Run ``policy`` over ``table`` (a :class:`ems.table.ControlTable` of ``problem``), the
    SOC carried exactly from step to step: per step the policy's ``s`` at the SOC
    (:meth:`EcmsPolicy.equivalence_factor`) and one :func:`decide`.

    Each step decides on the row's powertrain-feasible columns (:func:`compact_rows`; pass
    them as ``rows`` to reuse them), which gives the same choice as the whole row whenever
    one of them is feasible for the battery; otherwise it decides on the whole row (the
    least-infeasible control). The policy is reset first.
    """
    policy.reset()
    m = policy.model
    lanes = np.shape(policy.last_s)
    n = table.fuel_g.shape[0]
    dt = table.dt_s
    rows = compact_rows(table) if rows is None else rows
    t = np.asarray(problem.demand.steps.time_s, dtype=float)
    v = np.asarray(problem.demand.steps.speed_mps, dtype=float)
    idx = np.empty((n,) + lanes, dtype=np.int64)
    soc = np.empty((n + 1,) + lanes)
    s, eq, pen = np.empty((n,) + lanes), np.empty((n,) + lanes), np.empty((n,) + lanes)
    ok = np.empty((n,) + lanes, dtype=bool)
    ref = np.empty(n)
    soc[0] = problem.soc_init
    x = soc[0].copy() if lanes else float(soc[0])
    zero = np.zeros(table.n_controls, dtype=np.int64)
    for k in range(n):
        c, fuel, bus = rows[k]
        dtk = float(dt[k])
        sk = policy.equivalence_factor(float(t[k]), x, float(v[k]))
        if c.size:
            d = decide(m, fuel, bus, zero[:c.size], x, dtk, sk)
            j = c[d.index]
            if not np.all(d.feasible):
                full = decide(m, table.fuel_g[k], table.bus_power_W[k], table.infeasible[k], x, dtk, sk)
                f = d.feasible
                j = np.where(f, j, full.index)
                d = Decision(j, f | full.feasible, *(np.where(f, a, b) for a, b in zip(
                    (d.equivalent_fuel_g, d.chemical_power_W, d.soc_next, d.penalty),
                    (full.equivalent_fuel_g, full.chemical_power_W, full.soc_next, full.penalty))))
        else:
            d = decide(m, table.fuel_g[k], table.bus_power_W[k], table.infeasible[k], x, dtk, sk)
            j = d.index
        idx[k], s[k], eq[k], pen[k], ok[k], ref[k] = j, sk, d.equivalent_fuel_g, d.penalty, d.feasible, \
            policy.last_reference
        soc[k + 1] = x = d.soc_next
    return BackwardRun(idx, soc, s, eq, pen, ok, ref)


# ----------------------------------------------------------------------------------------
# tuning the constant equivalence factor
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tuning:
    """Outcome of :func:`tune`: the chosen ``s``, its run, the number of search rounds and
    of backward runs, whether the final SOC was accepted, a message (empty when it was) and
    the history ``((s, SOC_end), ...)`` of every run."""

    s: float
    run: BackwardRun
    rounds: int
    runs: int
    converged: bool
    message: str
    history: tuple


def nominal_equivalence_factor(vehicle) -> float:
    """A cycle-independent equivalence factor from the vehicle data [-].

    ``s0 = 1 / (eta_engine * eta_electric)``: one joule of chemical battery energy stands
    for the fuel the engine spends to make it or that it saves when it is used, with
    ``eta_engine`` the engine's best brake efficiency on its map (an ECMS runs the engine
    near it) and ``eta_electric`` = :data:`ELECTRIC_PATH_EFFICIENCY` (machine, inverter,
    battery). Typical values 2.5 to 3.5.
    """
    e = vehicle.engine
    w = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, 60)
    tq = np.linspace(0.05, 1.0, 40)[:, None] * e.max_torque(w)[None, :]
    eta = np.nanmax(e.efficiency(np.broadcast_to(w, tq.shape), tq))
    return float(1.0 / (eta * ELECTRIC_PATH_EFFICIENCY))


TUNE_LANES = 8  #: values of ``s`` run side by side in each round of :func:`tune`
TUNE_SPREAD = 0.5  #: the first round spans ``s_init exp(+-TUNE_SPREAD)``


def tune(problem, table, model: EcmsModel, grid: dict, s_init: float, s_min: float, s_max: float,
         tolerance: float, max_runs: int = 200, lanes: int = TUNE_LANES) -> Tuning:
    """Tune a constant ``s`` so that the backward ECMS run ends on the target SOC.

    ``f(s) = SOC_end(s) - SOC_aim`` rises with ``s`` (dearer electric energy, more
    charging). A final SOC is accepted inside ``[max(lo, target - tol), min(hi, target + tol)]``
    (``lo, hi`` the problem's final window, ``tol`` = ``tolerance``); ``SOC_aim`` is the
    middle of that interval.

    The search is a bracketing root search whose evaluations come ``lanes`` at a time
    (one backward pass carries ``lanes`` values of ``s`` side by side, for little more than
    the price of one, see :func:`decide`):

    1. first round: ``lanes`` values log-spaced over ``s_init exp(+-0.5)`` (clipped to
       ``[s_min, s_max]``);
    2. while ``f`` has one sign in all runs so far: a round log-spaced from the outermost
       run towards the limit (``s_max`` if the SOC ended low, ``s_min`` if high), up to
       it; at the limit without a sign change the tuning gives up (no bracket);
    3. with a bracket ``[s_a, s_b]`` (neighbouring runs with ``f(s_a) < 0 < f(s_b)``, the
       one nearest the run closest to the aim): a round of ``lanes`` values evenly inside
       it, which shrinks the bracket ``lanes + 1`` times per round (a multi-point bisection).

    It stops at the first round with an accepted run (the one closest to the aim is kept).
    On a discrete control grid ``SOC_end(s)`` is a step function (a decision flips at a
    threshold of ``s``, and its effect propagates through the SOC): where it jumps across
    the accepted interval the bracket shrinks to the jump (width below ``1e-9 s``) and the
    run closest to the aim is returned with a message, as it is without a bracket or after
    ``max_runs`` runs.
    """
    target = problem.target_soc
    lo_w, hi_w = problem.final_window
    lo, hi = max(lo_w, target - tolerance), min(hi_w, target + tolerance)
    if lo > hi:  # the target outside the final window (not possible for a valid Problem)
        lo, hi = lo_w, hi_w
    aim = 0.5 * (lo + hi)
    hist_s, hist_f, runs = [], [], []
    rounds = 0
    rows = compact_rows(table)

    def evaluate(ss):
        nonlocal rounds
        ss = np.unique(np.clip(np.asarray(ss, dtype=float), s_min, s_max))
        rounds += 1
        r = run_table(problem, table, EcmsPolicy(problem, model, grid, ss), rows)
        for i, s in enumerate(ss):
            hist_s.append(float(s))
            hist_f.append(float(r.soc_final[i]) - aim)
            runs.append((r, i))

    def result(msg=""):
        accepted = [k for k, f in enumerate(hist_f) if lo - 1e-12 <= f + aim <= hi + 1e-12]
        pool = accepted or range(len(hist_f))
        k = min(pool, key=lambda k: (abs(hist_f[k]), hist_s[k]))
        r, i = runs[k]
        return Tuning(hist_s[k], r.lane(i), rounds, len(hist_s), bool(accepted), "" if accepted else msg,
                      tuple(zip(hist_s, (f + aim for f in hist_f))))

    def accepted():
        return any(lo - 1e-12 <= f + aim <= hi + 1e-12 for f in hist_f)

    s_init = min(max(float(s_init), s_min), s_max)
    evaluate(s_init * np.exp(np.linspace(-TUNE_SPREAD, TUNE_SPREAD, lanes)))
    while not accepted():
        order = np.argsort(hist_s)
        s_sorted, f_sorted = np.asarray(hist_s)[order], np.asarray(hist_f)[order]
        change = np.flatnonzero((f_sorted[:-1] < 0) & (f_sorted[1:] > 0))
        if change.size == 0:
            if np.all(f_sorted < 0) and s_sorted[-1] < s_max:
                edge, limit = s_sorted[-1], s_max
            elif np.all(f_sorted > 0) and s_sorted[0] > s_min:
                edge, limit = s_sorted[0], s_min
            else:
                side = "low" if np.all(f_sorted < 0) else ("high" if np.all(f_sorted > 0) else "around the target")
                return result(f"equivalence factor tuning found no s in [{s_min:g}, {s_max:g}] where the final SOC "
                              f"crosses the target {aim:.4f} (it ends {side}: {f_sorted.min() + aim:.4f} to "
                              f"{f_sorted.max() + aim:.4f}); the run closest to the target is kept")
            ratio = np.log(limit / edge)
            evaluate(edge * np.exp(ratio * np.arange(1, lanes + 1) / lanes))
        else:
            best = int(np.argmin(np.abs(f_sorted)))
            c = int(change[np.argmin(np.abs(change + 0.5 - best))])
            a, b = s_sorted[c], s_sorted[c + 1]
            if b - a < 1e-9 * b:
                return result(f"the final SOC jumps across the accepted interval [{lo:.4f}, {hi:.4f}] at "
                              f"s = {a:.9g} on this control grid (from {f_sorted[c] + aim:.4f} to "
                              f"{f_sorted[c + 1] + aim:.4f}); the run closest to the target is kept")
            evaluate(a + (b - a) * np.arange(1, lanes + 1) / (lanes + 1))
        if len(hist_s) >= max_runs and not accepted():
            return result(f"equivalence factor tuning stopped after {len(hist_s)} runs (tune_max_runs) with the final "
                          f"SOC outside [{lo:.4f}, {hi:.4f}]; the run closest to the target is kept")
    return result()


# ----------------------------------------------------------------------------------------
# the PI design of A-ECMS
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PIDesign:
    """Outcome of :func:`design_pi` (units: SOC [-], time [s], equivalence factor [-]).

    Attributes
    ----------
    kp : float
        Proportional gain [1 per unit SOC error].
    ki : float
        Integral gain [1/s per unit SOC error].
    s0 : float
        Equivalence factor the plant was linearised at.
    power_gain_W : float
        ``-dP_b/ds``: mean chemical battery power over the cycle falls by this many watts
        per unit increase of ``s`` [W].
    plant_gain : float
        ``b = d(dSOC/dt)/ds`` [1/s]; the plant is ``G(z) = b / z`` (``z`` the Laplace variable).
    plant, loop, closed_loop : control.TransferFunction
        ``G``, ``L = C G`` (with a one-interval measurement delay, first-order Padé) and
        the closed loop from SOC reference to SOC.
    phase_margin_deg, gain_margin, crossover_rad_s, bandwidth_rad_s : float
        From ``control.stability_margins`` and ``control.bandwidth``.
    step : dict
        ``control.step_info`` of the closed loop (rise and settling time [s], overshoot [%]).
    stable : bool
        All closed-loop poles in the left half plane.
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


def plant_gain(problem, table, model: EcmsModel, s0: float, spread: float = 0.25, points: int = 9) -> tuple:
    """Estimate ``dP_b/ds`` and ``b = d(dSOC/dt)/ds`` from the control table over the cycle.

    The ECMS choice is made for every step at once at the target SOC (``p = 1``) for
    ``points`` values of ``s`` in ``s0 [1 - spread, 1 + spread]``; the mean chemical battery
    power and the mean SOC rate over the cycle (time-weighted) are fitted with a straight
    line in ``s`` (least squares; the response is a step function on a discrete grid).
    Returns ``(dP_b/ds [W], b [1/s])``.
    """
    b = model.battery
    soc = model.soc_target
    dt = table.dt_s[:, None]
    st = b.step(soc, table.bus_power_W, dt)
    ok = (table.infeasible == 0) & ~st.current_infeasible & ~st.soc_infeasible
    chem = st.chemical_power_W
    rate = (st.soc_next - soc) / dt
    ss = s0 * np.linspace(1 - spread, 1 + spread, points)
    p_mean, r_mean = [], []
    total = float(np.sum(table.dt_s))
    rows = np.arange(table.fuel_g.shape[0])
    for s in ss:
        with np.errstate(invalid="ignore"):
            cost = np.where(ok, table.fuel_g + s * dt * chem / model.lhv_J_per_g, np.inf)
        j = np.argmin(cost, axis=1)
        good = np.isfinite(cost[rows, j])
        p_mean.append(np.sum(np.where(good, chem[rows, j], 0.0) * table.dt_s) / total)
        r_mean.append(np.sum(np.where(good, rate[rows, j], 0.0) * table.dt_s) / total)
    dp = float(np.polyfit(ss, p_mean, 1)[0])
    db = float(np.polyfit(ss, r_mean, 1)[0])
    return dp, db


#: Deceleration of the braking manoeuvre behind the A-ECMS SOC reference [m/s^2] (the
#: regulatory cycles brake at 0.7 to 1.5 m/s^2).
REFERENCE_DECELERATION_MPS2 = 1.0


def regen_soc(vehicle, soc: float, v_max_mps: float = 60.0, deceleration_mps2: float = REFERENCE_DECELERATION_MPS2):
    """SOC that braking to rest regenerates, as a function of the initial speed: ``R(v)``.

    A synthetic deceleration at ``deceleration_mps2`` from ``v_max_mps`` to rest (flat road,
    no gear schedule) through the vehicle's backward model with the engine off (control
    value 0 of every control), the battery stepped from ``soc`` in each interval
    (auxiliaries included; infeasible intervals count zero). ``R(v)`` sums the SOC gains of
    the intervals below ``v``. It depends on the vehicle alone (machine and regeneration
    power limits, efficiencies, mass), not on the cycle, so a causal controller may use it.

    Returns ``(speed_mps, soc_gain)``, increasing speeds from 0, ``soc_gain[0] = 0``.
    """
    from cycles.cycle import Cycle

    n = int(np.ceil(v_max_mps / deceleration_mps2))
    t = np.arange(n + 1, dtype=float)
    v = np.maximum(v_max_mps - deceleration_mps2 * t, 0.0)
    cyc = Cycle(name="reference deceleration", time_s=t, speed_mps=v)
    pt = vehicle.powertrain
    dem = pt.demand(cyc)
    op = pt.evaluate(dem.steps, {k: np.zeros(dem.n_steps) for k in pt.control_grid(2)})
    st = vehicle.battery.step(soc, op.bus_power_W, dem.steps.dt_s)
    ok = (op.infeasible == 0) & ~st.current_infeasible & ~st.soc_infeasible
    gain = np.where(ok, st.soc_next - soc, 0.0)
    # interval k brakes from v[k] to v[k+1]; R(v[k]) = sum of the gains from k to the end
    r = np.concatenate([np.cumsum(gain[::-1])[::-1], [0.0]])
    return v[::-1].copy(), np.maximum(r[::-1], 0.0)


def design_pi(problem, time_constant_s: float = 200.0, damping: float = 0.7, s0: float | None = None,
              control_points: int = 101, soc_penalty: float = 1.0) -> PIDesign:
    """Design the A-ECMS PI law for ``problem`` and analyse the loop with python-control.

    Plant. With ``s`` the input and the SOC the output, the SOC integrates its rate,
    ``dSOC/dt = -eta I / (3600 Q)``, whose cycle-mean responds to ``s`` with the gain
    ``b = d(dSOC/dt)/ds > 0`` (estimated by :func:`plant_gain` around ``s0``; ``b ~ -(dP_b/ds)
    / (3600 Q V_oc)``). Around the operating point: ``G(z) = b / z``.

    Controller. ``C(z) = K_p + K_i / z`` on ``e = SOC_ref - SOC``. The closed loop
    ``b (K_p z + K_i) / (z^2 + b K_p z + b K_i)`` has ``w_n^2 = b K_i`` and ``2 zeta w_n = b K_p``;
    choosing the damping ``zeta`` and the envelope time constant ``tau = 1 / (zeta w_n)``:

        w_n = 1 / (zeta tau),   K_p = 2 zeta w_n / b,   K_i = w_n^2 / b.

    ``tau`` = 200 s by default: a cycle's accelerations last 5-30 s and swing the SOC by
    several tenths of a percent, which ``s`` should ride through rather than chase, while the
    loop should still pull the SOC back within a part of a 20-30 min cycle; ``zeta = 0.7`` for
    a well-damped return with little overshoot. The margins are computed on the loop with
    the one-interval (1 s) delay of the sampled measurement (first-order Padé), which costs
    only a degree of phase at this crossover.

    Returns
    -------
    PIDesign
    """
    import control

    if not problem.has_battery:
        raise ValueError(f"design_pi: vehicle '{problem.vehicle.name}' has no battery; there is no SOC loop")
    if not (np.isfinite(time_constant_s) and time_constant_s > 0):
        raise ValueError(f"design_pi: time_constant_s = {time_constant_s} must be > 0")
    if not (np.isfinite(damping) and damping > 0):
        raise ValueError(f"design_pi: damping = {damping} must be > 0")
    model = EcmsModel.of(problem, soc_penalty)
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
    delay = control.tf(*control.pade(dt, 1))
    loop = control.series(pi, plant, delay)
    closed = control.feedback(control.series(pi, plant), 1)
    gm, pm, _, _, wcp, _ = control.stability_margins(loop)
    info = control.step_info(closed, T=np.linspace(0.0, 20.0 * time_constant_s, 4001))
    poles = control.poles(control.feedback(loop, 1))
    return PIDesign(kp=float(kp), ki=float(ki), s0=s0, power_gain_W=-dp, plant_gain=b, time_constant_s=float(time_constant_s),
                    damping=float(damping), plant=plant, loop=loop, closed_loop=closed, phase_margin_deg=float(pm),
                    gain_margin=float(gm), crossover_rad_s=float(wcp), bandwidth_rad_s=float(control.bandwidth(closed)),
                    step={k: float(v) for k, v in info.items()}, stable=bool(np.all(np.real(poles) < 0)))


# ----------------------------------------------------------------------------------------
# the strategies
# ----------------------------------------------------------------------------------------
def _check_common(s: dict) -> None:
    check_setting(s, "control_points", low=2, high=100_000, integer=True)
    check_setting(s, "soc_penalty", low=0.0, high=100.0)
    check_setting(s, "initial_equivalence_factor", low=1e-3, high=1e3)
    check_setting(s, "equivalence_factor_min", low=1e-3, high=1e3)
    check_setting(s, "equivalence_factor_max", low=1e-3, high=1e3)
    if s["equivalence_factor_min"] is None or s["equivalence_factor_max"] is None:
        raise SettingsError("settings equivalence_factor_min and equivalence_factor_max must be numbers")
    if not s["equivalence_factor_min"] < s["equivalence_factor_max"]:
        raise SettingsError(f"setting equivalence_factor_min = {s['equivalence_factor_min']!r} must be below "
                            f"equivalence_factor_max = {s['equivalence_factor_max']!r}")


def _columns(problem, table, run: BackwardRun) -> dict:
    rows = np.arange(run.index.size)
    return {"equivalence_factor [-]": run.s, "soc_penalty [-]": run.penalty,
            "equivalent_fuel_rate [g/s]": run.equivalent_fuel_g / table.dt_s}


def _controls(table, run: BackwardRun) -> dict:
    return {k: np.asarray(v)[run.index] for k, v in table.controls.items()}


def _no_battery_plan(problem, table) -> Plan:
    """Nothing to split: the single column (the conventional car)."""
    fuel_rate = table.fuel_g[:, 0] / table.dt_s
    return Plan(controls={}, columns={"equivalence_factor [-]": np.full(problem.n_steps, np.nan),
                                      "equivalent_fuel_rate [g/s]": fuel_rate},
                info={"equivalence_factor": float("nan"), "tuning_iterations": 0},
                message="" if table.n_controls == 1 else "")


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
    tune_tolerance : float
        Largest accepted ``|SOC_end - SOC_target|`` of the tuning [-] (default 0.005).
    initial_equivalence_factor : float or None
        Where the tuning starts (None: :func:`nominal_equivalence_factor`).
    equivalence_factor_min, equivalence_factor_max : float
        Bracket limits of the tuning (default 0.5 and 10).
    tune_max_runs : int
        Most backward runs of the tuning (default 200; they come :data:`TUNE_LANES` at a time).

    ``info``: ``equivalence_factor``, ``tuning_iterations`` (search rounds, each one backward
    pass carrying :data:`TUNE_LANES` values of ``s``), ``tuning_runs`` (values of ``s`` tried),
    ``tuning_converged``, ``tuning_time_s``, ``infeasible_steps`` (steps where no control was
    feasible). Columns: ``equivalence_factor [-]``,
    ``soc_penalty [-]``, ``equivalent_fuel_rate [g/s]``.
    """

    name = "ecms"
    defaults = {"equivalence_factor": None, "control_points": 101, "soc_penalty": 1.0, "tune_tolerance": 0.005,
                "initial_equivalence_factor": None, "equivalence_factor_min": 0.5, "equivalence_factor_max": 10.0,
                "tune_max_runs": 200}

    def _check_settings(self, s):
        _check_common(s)
        check_setting(s, "equivalence_factor", low=0.0, high=1e3)
        check_setting(s, "tune_tolerance", low=1e-9, high=1.0)
        if s["tune_tolerance"] is None:
            raise SettingsError("setting tune_tolerance must be a number")
        check_setting(s, "tune_max_runs", low=1, high=100_000, integer=True)

    def _tuned(self, problem):
        """``(s, Tuning or None, table, model, grid)``; ``s`` given or tuned."""
        st = self._settings
        table = problem.table(st["control_points"])
        model = EcmsModel.of(problem, st["soc_penalty"])
        grid = table.controls
        if st["equivalence_factor"] is not None:
            return float(st["equivalence_factor"]), None, table, model, grid
        s_init = st["initial_equivalence_factor"] or nominal_equivalence_factor(problem.vehicle)
        tun = tune(problem, table, model, grid, s_init, st["equivalence_factor_min"], st["equivalence_factor_max"],
                   st["tune_tolerance"], st["tune_max_runs"])
        return tun.s, tun, table, model, grid

    def _solve(self, problem):
        table = problem.table(self._settings["control_points"])
        if not problem.has_battery:
            return _no_battery_plan(problem, table)
        t0 = time.perf_counter()
        s, tun, table, model, grid = self._tuned(problem)
        tuning_time = time.perf_counter() - t0
        run = tun.run if tun is not None else run_table(problem, table, EcmsPolicy(problem, model, grid, s))
        info = {"equivalence_factor": s, "tuning_iterations": 0 if tun is None else tun.rounds,
                "tuning_runs": 0 if tun is None else tun.runs,
                "tuning_converged": None if tun is None else tun.converged, "tuning_time_s": tuning_time,
                "infeasible_steps": int(np.count_nonzero(~run.feasible))}
        return Plan(controls=_controls(table, run), message="" if tun is None else tun.message,
                    columns=_columns(problem, table, run), info=info)

    def controller(self, problem):
        """The causal policy with the tuned (or given) ``s``: tuned once on the backward
        model, then deciding on the measured SOC and the actual demand (see
        :class:`EcmsPolicy`)."""
        if not problem.has_battery:
            return lambda t, state, demand: {}
        s, _, table, model, grid = self._tuned(problem)
        return EcmsPolicy(problem, model, grid, s)


@register
class AdaptiveECMS(Strategy):
    """Adaptive ECMS: the equivalence factor from a PI law on the SOC error (causal).

        SOC_ref(v) = SOC_ref,0 - c_kin v^2
        s(t) = clip(s0 + K_p (SOC_ref - SOC) + K_i int (SOC_ref - SOC) dt,  s_min, s_max)

    (Onori, Serrao and Rizzoni 2016, chapter 6; the speed-dependent reference after Ambuehl
    and Guzzella 2009), anti-windup by conditional integration (:class:`EcmsPolicy`).

    Gains: by :func:`design_pi` unless given. The SOC loop is ``b / z`` with
    ``b = d(dSOC/dt)/ds`` estimated from the control table over the cycle; it is closed to a
    damping of 0.7 and an envelope time constant of 200 s (slow against accelerations,
    quick against the cycle), which gives a phase margin of about 65 degrees.

    Reference: a PI law alone cannot know that the final deceleration will regenerate (on
    the NEDC, 120 km/h to rest puts some 5 % SOC back into the Prius' battery), and it ends
    that much above the target. The reference is therefore lowered by the SOC that braking
    from the present speed would regenerate, ``c_kin v^2`` (:func:`regen_soc_per_speed2`;
    setting ``kinetic_energy_reference``); at rest it is the target.

    ``s0`` cannot be the tuned ECMS factor (that needs the whole cycle ahead); it defaults to
    :func:`nominal_equivalence_factor`, ``1 / (eta_engine,max * eta_electric)`` from the
    vehicle data alone, and the integrator corrects it.

    Settings
    --------
    initial_equivalence_factor : float or None
        ``s0`` [-] (None: nominal).
    proportional_gain, integral_gain : float or None
        ``K_p`` [1/SOC], ``K_i`` [1/(SOC s)]; None: from :func:`design_pi`.
    time_constant_s, damping : float
        Closed-loop design targets (defaults 200 s, 0.7).
    soc_reference : float or None
        ``SOC_ref,0`` (None: the problem's target SOC).
    kinetic_energy_reference : bool
        Lower the reference by the regenerable kinetic energy (default True).
    equivalence_factor_min, equivalence_factor_max : float
        Range of ``s`` (defaults 0.5, 10).
    control_points, soc_penalty : as :class:`ECMS`.

    ``info``: ``equivalence_factor`` (mean), ``initial_equivalence_factor``,
    ``final_equivalence_factor``, ``proportional_gain``, ``integral_gain``,
    ``recuperation_efficiency``, ``infeasible_steps`` and, with designed gains,
    ``phase_margin_deg``, ``crossover_rad_s``, ``plant_gain``. Columns as :class:`ECMS` plus
    ``soc_reference [-]``.
    """

    name = "aecms"
    defaults = {"initial_equivalence_factor": None, "proportional_gain": None, "integral_gain": None,
                "time_constant_s": 200.0, "damping": 0.7, "soc_reference": None, "kinetic_energy_reference": True,
                "control_points": 101, "soc_penalty": 1.0, "equivalence_factor_min": 0.5,
                "equivalence_factor_max": 10.0}

    def _check_settings(self, s):
        _check_common(s)
        check_setting(s, "proportional_gain", low=0.0, high=1e6)
        check_setting(s, "integral_gain", low=0.0, high=1e6)
        check_setting(s, "time_constant_s", low=1e-3, high=1e7)
        check_setting(s, "damping", low=1e-3, high=100.0)
        check_setting(s, "soc_reference", low=0.0, high=1.0)
        check_setting(s, "kinetic_energy_reference", choices=(True, False))
        for k in ("time_constant_s", "damping"):
            if s[k] is None:
                raise SettingsError(f"setting {k} must be a number")

    def design(self, problem) -> PIDesign:
        """The PI design for ``problem`` with this strategy's settings (:func:`design_pi`)."""
        st = self._settings
        return design_pi(problem, st["time_constant_s"], st["damping"], self._s0(problem), st["control_points"],
                         st["soc_penalty"])

    def _s0(self, problem):
        s0 = self._settings["initial_equivalence_factor"]
        return float(s0) if s0 is not None else nominal_equivalence_factor(problem.vehicle)

    def _policy(self, problem):
        st = self._settings
        table = problem.table(st["control_points"])
        model = EcmsModel.of(problem, st["soc_penalty"])
        kp, ki, des = st["proportional_gain"], st["integral_gain"], None
        if kp is None or ki is None:
            des = self.design(problem)
            kp = des.kp if kp is None else kp
            ki = des.ki if ki is None else ki
        regen = regen_soc(problem.vehicle, problem.target_soc) if st["kinetic_energy_reference"] else None
        pol = EcmsPolicy(problem, model, table.controls, self._s0(problem), kp, ki, st["equivalence_factor_min"],
                         st["equivalence_factor_max"], st["soc_reference"], regen)
        return pol, table, des

    def _solve(self, problem):
        table = problem.table(self._settings["control_points"])
        if not problem.has_battery:
            return _no_battery_plan(problem, table)
        pol, table, des = self._policy(problem)
        run = run_table(problem, table, pol)
        info = {"equivalence_factor": float(np.mean(run.s)), "initial_equivalence_factor": pol.s0,
                "final_equivalence_factor": float(run.s[-1]), "proportional_gain": pol.kp, "integral_gain": pol.ki,
                "infeasible_steps": int(np.count_nonzero(~run.feasible))}
        if des is not None:
            info.update(phase_margin_deg=des.phase_margin_deg, crossover_rad_s=des.crossover_rad_s,
                        plant_gain=des.plant_gain)
        columns = _columns(problem, table, run)
        columns["soc_reference [-]"] = run.soc_reference
        return Plan(controls=_controls(table, run), columns=columns, info=info)

    def controller(self, problem):
        """The stateful causal policy (integrator inside; ``reset()`` clears it)."""
        if not problem.has_battery:
            return lambda t, state, demand: {}
        return self._policy(problem)[0]
