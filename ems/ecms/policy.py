"""The causal ECMS policy and its backward runs over a problem's control table."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models import shift
from models.jit import njit, noalloc
from models.physics.point import O_BUS, O_FLAGS, O_FUEL, O_ON
from models.physics.tables import interp

from .. import restart
from ..electric import bans, electric_button
from ..restart import advance, held
from .decision import Decision, EcmsModel, decide, decide_lane, penalty

#: the kinds of SOC reference of :class:`EcmsPolicy`
REF_CONSTANT, REF_SPEED, REF_TRAJECTORY = 0, 1, 2


@noalloc
def soc_reference(kind, soc_ref, speed, t, xs, ys):
    """The SOC reference [-] (:class:`EcmsPolicy`): ``soc_ref``; lowered by ``R(v)`` at the
    speed ``speed`` [m/s] (``xs``, ``ys`` the table of :func:`~ems.ecms.adaptive.regen_soc`);
    or the planned trajectory at time ``t`` [s] (``xs`` time, ``ys`` SOC)."""
    if kind == REF_TRAJECTORY:
        return interp(t, xs, ys)
    if kind == REF_SPEED:
        return soc_ref - interp(speed, xs, ys)
    return soc_ref


@noalloc
def pi_factor(s0, kp, ki, s_min, s_max, integral, has_prev, t_prev, e_prev, sat_prev, t, e):
    """One step of the PI law of :class:`EcmsPolicy` at time ``t`` [s] with the SOC error
    ``e``: the integral advances by the previous error over the time since the previous
    step (frozen while ``s`` sat at a limit and that error drove it further out); returns
    ``(s, integral, sat)``, ``sat`` = +1 / -1 where the raw law is above / below the range."""
    if has_prev:
        dt = max(0.0, t - t_prev)
        if not (sat_prev > 0 and e_prev > 0) and not (sat_prev < 0 and e_prev < 0):
            integral += e_prev * dt
    raw = s0 + kp * e + ki * integral
    s = min(max(raw, s_min), s_max)
    sat = 1 if raw > s_max else (-1 if raw < s_min else 0)
    return s, integral, sat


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
    (``powertrain.evaluate(demand, grid)``, compiled by :meth:`Powertrain.decision_row` at a
    scalar demand)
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
        self.problem = problem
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
        self.regen = None if regen is None else tuple(np.ascontiguousarray(a, dtype=float) for a in regen)
        self.trajectory = (None if soc_trajectory is None
                           else tuple(np.ascontiguousarray(a, dtype=float) for a in soc_trajectory))
        none = (np.zeros(1), np.zeros(1))
        self._reference = ((REF_TRAJECTORY, *self.trajectory) if self.trajectory is not None
                           else (REF_SPEED, *self.regen) if self.regen is not None else (REF_CONSTANT, *none))
        #: evaluate the grid at a scalar demand by the compiled decision row (False: through
        #: Powertrain.evaluate, the reference)
        self.compiled = bool(self.grid) and all(v.ndim == 1 for v in self.grid.values())
        self._grid_flat = {k: np.ascontiguousarray(v, dtype=float).ravel() for k, v in self.grid.items()}
        self.hold = restart.Hold(problem)
        #: per control its gear, where the gear of a manual gearbox is a control (a change
        #: shifts: :mod:`models.shift`); None otherwise
        self.gear_of = (np.rint(self._grid_flat["gear"]).astype(int)
                        if "gear" in self._grid_flat and self.powertrain.gear_ratios.size else None)
        self.reset()

    def reset(self) -> None:
        """Clear the integrator, the restart hold and the memory of the last call."""
        self.hold.reset()
        self.gear = 0  # the gear engaged (0: none, at rest)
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
        kind, xs, ys = self._reference
        return float(soc_reference(kind, self.soc_ref, float(speed_mps), float(t), xs, ys))

    def equivalence_factor(self, t: float, soc, speed_mps: float = 0.0):
        """Advance the PI law to time ``t`` [s] with the measured ``soc`` [-] at the speed
        ``speed_mps`` [m/s]; return ``s``."""
        if self.constant:
            return self.last_s
        ref = self.reference(speed_mps, t)
        e = ref - float(soc)
        s, self.integral, self._sat = pi_factor(self.s0, self.kp, self.ki, self.s_min, self.s_max, self.integral,
                                                self._t is not None, 0.0 if self._t is None else float(self._t),
                                                self._e, self._sat, float(t), e)
        self._t, self._e = t, e
        self.last_s, self.last_reference = s, ref
        return s

    def choose(self, t, soc, fuel_g, bus_power_W, infeasible, dt_s, speed_mps: float = 0.0, engine_on=None,
               was_on=False, start_power_W: float = 0.0, from_rest: bool = True, hold: bool = False) -> Decision:
        """``s`` at the measured SOC and speed, then :func:`decide` on one row of controls
        (fuel [g], bus power [W], infeasibility mask, engine on) with the engine's state, the
        bus power of a start, whether the engine is at rest and whether the restart
        restriction holds a start back."""
        s = self.equivalence_factor(t, soc, speed_mps)
        self.last = decide(self.model, fuel_g, bus_power_W, infeasible, soc, dt_s, s, engine_on, was_on,
                           start_power_W, from_rest, hold)
        return self.last

    def _evaluate(self, demand, shifted=None):
        """Fuel [g] over the interval, bus power [W], infeasibility mask and engine on of every
        control of the grid at ``demand`` (compiled row, or ``powertrain.evaluate``), those
        that ``shifted`` marks as shifts (:mod:`models.shift`)."""
        dt = float(demand.dt_s)
        shifts = shifted is not None and bool(np.any(shifted))
        forced = shifts and bool(np.all(shift.forced(self.powertrain, demand.wheel_speed_rad_s, self.gear)))
        if self.compiled and np.size(demand.wheel_speed_rad_s) == 1 and np.size(demand.wheel_torque_Nm) == 1:
            args = (float(demand.wheel_speed_rad_s), float(demand.wheel_torque_Nm))
            dw = float(demand.wheel_acceleration_rad_s2)
            rows = self.powertrain.decision_row(*args, int(demand.gear), self._grid_flat, dw)
            if shifts:
                rows = np.where(shifted[:, None], shift.decision_rows(self.powertrain, *args, self._grid_flat, dw, dt,
                                                                      rows if forced else None), rows)
            return rows[:, O_FUEL] * dt, rows[:, O_BUS], rows[:, O_FLAGS].astype(np.int64), rows[:, O_ON] > 0
        op = self.powertrain.evaluate(demand, self.grid)
        if shifts:
            op = shift.choose(shifted, shift.evaluate(self.powertrain, demand, self.grid, forced), op)
        n_u = next(iter(self.grid.values())).size
        fuel = np.broadcast_to(op.fuel_rate_g_s, (n_u,)) * dt
        bus = np.broadcast_to(op.bus_power_W, (n_u,))
        inf = np.broadcast_to(op.infeasible, (n_u,))
        on = np.broadcast_to(op.engine_on, (n_u,))
        return fuel, bus, inf, on

    def __call__(self, t, state, demand) -> dict:
        moving = bool(np.all(np.asarray(demand.wheel_speed_rad_s) > 0))
        shifted = None
        if self.gear_of is not None:  # the gear engaged: the forward model's, or the last chosen
            if state.get("gear") is not None:
                self.gear = int(state["gear"])
            shifted = (self.gear_of != self.gear) & (self.gear > 0) & moving
        fuel, bus, inf, on = self._evaluate(demand, shifted)
        if self.problem.electric_requested_at(t, float(state["soc"])):  # the electric-mode button
            inf = electric_button(inf, on, bus, self.problem.vehicle.battery, float(state["soc"]))
        dt = float(demand.dt_s)
        was_on = bool(state.get("engine_on", False))
        rest, start = True, 0.0
        if not was_on or self.hold.active:
            rest = bool(np.ravel(self.powertrain.starts_from_rest(demand))[0])
        if not was_on:
            start = float(np.ravel(self.powertrain.start_power_W(demand, rest))[0])
        soc = float(state["soc"])
        hold = self.hold(float(t), soc, rest)
        j = self.choose(float(t), soc, fuel, bus, inf, dt, float(demand.speed_mps), on, was_on, start, rest,
                        hold).index
        self.hold.record(float(t), bool(on[j]), rest)
        if self.gear_of is not None:
            self.gear = int(self.gear_of[j]) if moving else 0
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


@njit  # (it returns arrays: not noalloc, which has no reference counting)
def shift_row(k, g_prev, rows, shifts, gear, moving, forced, quick, buf):
    """The row of step ``k`` from the gear ``g_prev`` engaged before (0: none): each control's
    entries of ``rows`` (fuel, bus, flags, relaxed flags, engine on), or of ``shifts`` where it
    shifts into another gear (:attr:`ems.table.ControlTable.shift_inputs`), into ``buf``
    (returned; ``rows`` at step ``k`` where no control shifts); where the shift is ``forced``
    (``(steps, gears + 1)``, :func:`models.shift.forced`), its own row where only that is
    feasible (``quick``, :attr:`ems.table.ControlTable.quick`)."""
    fuel, bus, inf, rel, on = rows
    if g_prev <= 0 or not moving[k]:
        return fuel[k], bus[k], inf[k], rel[k], on[k]
    s_fuel, s_bus, s_inf, s_rel, s_on = shifts
    b_fuel, b_bus, b_inf, b_rel, b_on = buf
    must = forced[k, g_prev]
    for j in range(gear.size):
        sh = gear[j] != g_prev and not (must and quick[k, j])
        b_fuel[j] = s_fuel[k, j] if sh else fuel[k, j]
        b_bus[j] = s_bus[k, j] if sh else bus[k, j]
        b_inf[j] = s_inf[k, j] if sh else inf[k, j]
        b_rel[j] = s_rel[k, j] if sh else rel[k, j]
        b_on[j] = s_on[k, j] if sh else on[k, j]
    return b_fuel, b_bus, b_inf, b_rel, b_on


@njit
def _run_constant(fuel, bus, infeasible, relaxed, reserve, engine_on, dt, start_W, soc0, s, lhv, target, half_window,
                  k_p, start_g, battery, stored, rpar, from_rest, dist, shifts, gear, moving, forced, quick):
    """:func:`run_table` at constant factors ``s`` (one lane each), compiled: per lane and
    step, :func:`~ems.ecms.decision.decide_lane` with ``w = s p(SOC) dt / LHV`` on the row of
    ``infeasible``, or of ``relaxed`` (the electric-mode button's bans lifted) where the SOC
    is below the button's ``reserve``; a start from rest (``from_rest``) held back where the
    restart restriction (``rpar``, :func:`ems.restart.held`; ``dist`` the distance [km] at
    each step) holds it; a control that shifts from the gear engaged before on its rows of
    ``shifts`` (:func:`shift_row`)."""
    n, n_l = fuel.shape[0], s.size
    idx = np.empty((n, n_l), np.int64)
    soc = np.empty((n + 1, n_l))
    eq, pen = np.empty((n, n_l)), np.empty((n, n_l))
    ok = np.empty((n, n_l), np.bool_)
    rows = (fuel, bus, infeasible, relaxed, engine_on)
    n_u = fuel.shape[1]
    buf = (np.empty(n_u), np.empty(n_u), np.empty(n_u, np.int64), np.empty(n_u, np.int64), np.empty(n_u, np.bool_))
    work = np.empty((3, n_u))  # (decide_lane's scratch)
    for lane in range(n_l):
        x = soc0
        soc[0, lane] = x
        was_on = False  # the engine is off before the cycle
        g_prev = 0
        rst = np.array([np.inf, 0.0])
        for k in range(n):
            p = penalty(x, target, half_window, k_p)
            w = s[lane] * p * (dt[k] / lhv)
            f_k, b_k, i_k, r_k, o_k = shift_row(k, g_prev, rows, shifts, gear, moving, forced, quick, buf)
            row = i_k if x >= reserve else r_k
            hold = from_rest[k] and held(rpar, rst[0], rst[1], dist[k], x)
            j, feasible, c, _, x = decide_lane(f_k, b_k, row, o_k, work, x, was_on, start_g[k],
                                               start_W[k], w, dt[k], battery, half_window, stored, hold)
            idx[k, lane], ok[k, lane], eq[k, lane], pen[k, lane] = j, feasible, c, p
            soc[k + 1, lane] = x
            advance(rst, o_k[j], was_on, from_rest[k], dt[k])
            was_on = o_k[j]
            g_prev = gear[j] if moving[k] else 0
    return idx, soc, eq, pen, ok


@njit
def _run_pi(fuel, bus, infeasible, relaxed, reserve, engine_on, dt, start_W, t, v, soc0, s0, kp, ki, s_min, s_max, kind,
            soc_ref, xs, ys, lhv, target, half_window, k_p, start_g, battery, stored, rpar, from_rest, dist, shifts,
            gear, moving, forced, quick):
    """:func:`run_table` with the PI law (one lane), compiled: per step the reference
    (:func:`soc_reference`), the factor (:func:`pi_factor`) and the decision (on the rows
    of ``infeasible`` or ``relaxed`` and the restart hold as :func:`_run_constant`)."""
    n = fuel.shape[0]
    idx = np.empty(n, np.int64)
    soc = np.empty(n + 1)
    s_out, eq, pen, ref = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    ok = np.empty(n, np.bool_)
    x = soc0
    soc[0] = x
    was_on = False  # the engine is off before the cycle
    integral, has_prev, t_prev, e_prev, sat = 0.0, False, 0.0, 0.0, 0
    rst = np.array([np.inf, 0.0])
    rows = (fuel, bus, infeasible, relaxed, engine_on)
    n_u = fuel.shape[1]
    buf = (np.empty(n_u), np.empty(n_u), np.empty(n_u, np.int64), np.empty(n_u, np.int64), np.empty(n_u, np.bool_))
    work = np.empty((3, n_u))  # (decide_lane's scratch)
    g_prev = 0
    for k in range(n):
        r = soc_reference(kind, soc_ref, v[k], t[k], xs, ys)
        e = r - x
        s, integral, sat = pi_factor(s0, kp, ki, s_min, s_max, integral, has_prev, t_prev, e_prev, sat, t[k], e)
        has_prev, t_prev, e_prev = True, t[k], e
        p = penalty(x, target, half_window, k_p)
        w = s * p * (dt[k] / lhv)
        f_k, b_k, i_k, r_k, o_k = shift_row(k, g_prev, rows, shifts, gear, moving, forced, quick, buf)
        row = i_k if x >= reserve else r_k
        hold = from_rest[k] and held(rpar, rst[0], rst[1], dist[k], x)
        j, feasible, c, _, x = decide_lane(f_k, b_k, row, o_k, work, x, was_on, start_g[k],
                                           start_W[k], w, dt[k], battery, half_window, stored, hold)
        idx[k], ok[k], eq[k], pen[k], s_out[k], ref[k] = j, feasible, c, p, s, r
        soc[k + 1] = x
        advance(rst, o_k[j], was_on, from_rest[k], dt[k])
        was_on = o_k[j]
        g_prev = gear[j] if moving[k] else 0
    return idx, soc, s_out, eq, pen, ok, ref


def run_table(problem, table, policy: EcmsPolicy) -> BackwardRun:
    """Run ``policy`` over ``table`` (the :class:`ems.table.ControlTable` of ``problem``):
    per step ``s`` from the policy at the SOC and the interval's speed, then the decision on
    the table row; the SOC and the engine state (off before the cycle, as
    :func:`ems.run_policy` and the result's start count have it) carried exactly. In one
    compiled loop (:func:`_run_constant` for constant factors, any number of lanes;
    :func:`_run_pi` for the PI law), the same functions as the causal policy calls. The
    policy is reset first; its ``last_s`` and ``last_reference`` are then those of the
    last step."""
    policy.reset()
    lanes = np.shape(policy.last_s)
    n = table.fuel_g.shape[0]
    dt = np.array(table.dt_s, dtype=float)
    fuel, bus, inf, engine_on = table.kernel_inputs  # repeated columns skipped like infeasible ones
    relaxed, _, reserve = bans(problem, inf)
    s_fuel, s_bus, s_inf, s_on, gear, moving, forced, quick = table.shift_inputs  # a chosen gear's shifts
    shifts = (s_fuel, s_bus, s_inf, bans(problem, s_inf)[0], s_on)
    start_W = np.array(problem.start_power_W, dtype=float)
    m = policy.model
    start_g = np.where(problem.starts_from_rest, m.start_fuel_g, 0.0)  # per step: only a start from rest
    common = (m.lhv_J_per_g, m.soc_target, m.soc_half_window, m.soc_penalty, start_g, m.battery.record, m.stored,
              restart.parameters(problem), np.ascontiguousarray(problem.starts_from_rest, dtype=np.bool_),
              restart.distance_km(problem), shifts, gear, moving, forced, quick)
    if policy.constant:
        s_lanes = np.array(np.atleast_1d(policy.last_s), dtype=float)
        out = _run_constant(fuel, bus, inf, relaxed, reserve, engine_on, dt, start_W, float(problem.soc_init), s_lanes,
                            *common)
        idx, soc, eq, pen, ok = (a if lanes else a[:, 0] for a in out)
        s = np.broadcast_to(np.asarray(policy.last_s, dtype=float), (n,) + lanes).copy()
        return BackwardRun(idx, soc, s, eq, pen, ok, np.full(n, policy.last_reference))
    steps = problem.demand.steps
    t = np.array(steps.time_s, dtype=float)
    v = np.array(steps.speed_mps, dtype=float)
    kind, xs, ys = policy._reference
    idx, soc, s, eq, pen, ok, ref = _run_pi(fuel, bus, inf, relaxed, reserve, engine_on, dt, start_W, t, v,
                                            float(problem.soc_init),
                                            float(policy.s0), policy.kp, policy.ki, policy.s_min, policy.s_max,
                                            kind, policy.soc_ref, xs, ys, *common)
    policy.last_s, policy.last_reference = float(s[-1]), float(ref[-1])
    return BackwardRun(idx, soc, s, eq, pen, ok, ref)
