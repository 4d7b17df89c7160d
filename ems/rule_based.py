"""The framework of the rule-based strategies (:mod:`ems.thermostat`, :mod:`ems.rules`).

A rule-based strategy is a :class:`RuleStrategy` whose causal :class:`RulePolicy` decides,
at each step and from the measured SOC alone, the engine (or genset) power: the rule asks
for a power, and the policy checks it on the backward model of the step at the current SOC
(every component limit, the battery's power and current limits and its SOC window). Where
the request is infeasible, the feasible candidate nearest to it is used instead; the
candidates are the topology's control grid plus the rule's own points. The rule and that
check are one compiled step (:mod:`ems.rule_kernels`): the backward run over a whole cycle
(``solve``) is one compiled loop over it, and the forward model's controller
(``controller``) calls it once per interval.
"""
from __future__ import annotations

import abc
import functools

import numpy as np

from models import shift
from models.physics.evaluate import table_width
from models.topologies.base import BRAKE_SHARE

from . import restart
from . import rule_kernels as K
from .base import Plan, Strategy, check_setting
from .errors import SettingsError

#: Fraction of the battery's SOC window kept between each window edge and the default thresholds.
DEFAULT_SOC_INSET = 0.25


def soc_band(battery, lo_name, lo, hi_name, hi, lo_default, hi_default):
    """Resolve two SOC thresholds (None = default) and check them against the window."""
    if battery is None:
        return None, None
    w_lo, w_hi = battery.soc_min, battery.soc_max
    lo = round(float(lo_default if lo is None else lo), 12)
    hi = round(float(hi_default if hi is None else hi), 12)
    for name, v in ((lo_name, lo), (hi_name, hi)):
        if not w_lo <= v <= w_hi:
            raise SettingsError(f"setting {name} = {v!r} lies outside the SOC window [{w_lo}, {w_hi}] of battery "
                                f"{battery.name}")
    if not lo < hi:
        raise SettingsError(f"setting {lo_name} = {lo!r} must be below {hi_name} = {hi!r}")
    return lo, hi


class RulePolicy(abc.ABC):
    """Causal step policy shared by the rule-based strategies.

    A subclass names its rule (``rule``, the ``kind`` of :mod:`ems.rule_kernels`), resolves its
    settings in :meth:`setup` and gives the rule's parameters (:meth:`parameters`), its own
    candidates (:meth:`own_candidates`), and the names of the rule's state
    (:meth:`state_columns`). :meth:`run` runs the rule over the problem's cycle on the
    backward model (one compiled loop); calling the policy decides one interval of the
    forward model (the same compiled step), carrying the rule's state from call to call.
    """

    rule: int = -1

    def __init__(self, problem, settings):
        self.problem = problem
        self.vehicle = problem.vehicle
        self.pt = self.vehicle.powertrain
        self.engine = self.vehicle.engine
        self.battery = self.vehicle.battery
        self.s = dict(settings)
        self.series = not self.pt.engine_drives_wheels  # a genset: the engine only charges the bus
        self.control_name = self.pt.power_control
        self.control_points = int(self.s["control_points"])
        self.grid = np.asarray(self.pt.control_grid(self.control_points)[self.control_name], dtype=float)
        self.control_keys = (self.control_name,)  # what (a, b) of a candidate are (mode 1: two keys)
        self.control_mode = 0
        self.message = ""
        self.setup()
        ga, gb, gp = self.grid_candidates()
        oa, ob, op = self.own_candidates()
        self._cand = tuple(np.ascontiguousarray(np.concatenate([np.broadcast_to(g, self.grid.shape), o]), dtype=float)
                           for g, o in ((ga, oa), (gb, ob), (gp, op)))
        self._par = np.ascontiguousarray(self.parameters(), dtype=float)
        self.reset()

    # -- to override ---------------------------------------------------------------------
    def setup(self):  # noqa: B027 (intentional optional hook)
        """Resolve the vehicle-dependent settings (raise SettingsError where impossible)."""

    @abc.abstractmethod
    def parameters(self) -> list:
        """The rule's parameters (``par`` of :mod:`ems.rule_kernels`)."""

    def grid_candidates(self) -> tuple:
        """``(a, b, power)`` of the grid columns (``(n_grid,)`` arrays; column 0 engine off)."""
        return self.grid, np.zeros_like(self.grid), self.grid

    def own_candidates(self) -> tuple:
        """``(a, b, power)`` of the rule's own candidates (set per step by the mode rules)."""
        return np.zeros(0), np.zeros(0), np.zeros(0)

    def state_columns(self, state) -> dict:
        """Result columns of the rule's state, ``state`` its ``(n_steps, N_STATE)`` values."""
        return {}

    def extra_columns(self, state) -> dict:
        return {}

    def info(self) -> dict:
        return {}

    # -- the compiled step -----------------------------------------------------------------
    def _args(self):
        """The compiled step's candidates: copies (the mode rules write their own columns),
        with their candidate tables (:func:`ems.rule_kernels.prepare`)."""
        ca, cb, cp = (np.array(x) for x in self._cand)
        rec = self.pt.record
        n_c, width = ca.size, table_width(rec)
        tabs = (np.zeros((n_c, width)), np.zeros((n_c, width), np.int64), np.zeros((n_c, width), np.bool_),
                np.zeros(n_c, np.bool_))
        K.prepare(rec, ca, 0, n_c, tabs)
        return rec, self.battery.record, int(self.control_mode), ca, cb, cp, int(self.grid.size), tabs

    def _controls(self, a, b) -> dict:
        if self.control_mode == 1:
            return {self.control_keys[0]: a, self.control_keys[1]: b}
        return {self.control_name: a}

    def reset(self) -> None:
        """Start afresh: the rule's state at zero (engine off, hysteresis off)."""
        args = self._args()
        n_c = args[3].size
        self._step_args = (*args, np.empty((n_c, K.N_OUT)), np.zeros(n_c, np.bool_), np.empty(K.N_OUT))
        self._no_shift = (np.zeros(shift.N_STEP_COLUMNS), np.empty((2, K.N_OUT)))  # (the forward model shifts
        # through its clutch)
        self._st = np.zeros(K.N_STATE)
        self._res = np.zeros(K.N_RES)
        self._hold = restart.Hold(self.problem)
        self.engine_on = False  # whether the last decision runs the engine
        self.last_mode = ""

    def __call__(self, t, state, demand):
        """The controls of one interval (``demand``: one step) at the measured ``state["soc"]``,
        the engine off before it unless ``state["engine_on"]``."""
        w, tq, dw = (float(np.asarray(x)) for x in (demand.wheel_speed_rad_s, demand.wheel_torque_Nm,
                                                    demand.wheel_acceleration_rad_s2))
        gear = int(np.ravel(np.asarray(demand.gear))[0])
        start = float(np.ravel(self.pt.start_power_W(demand))[0])
        soc, was_on, dt = float(state["soc"]), bool(state.get("engine_on", False)), float(np.asarray(demand.dt_s))
        rest = bool(np.ravel(self.pt.starts_from_rest(demand))[0]) if self._hold.active else True
        K.step(self.rule, self._par, self._st, *self._step_args, w, tq, dw, gear, dt,
               float(np.asarray(demand.speed_mps)), w * tq, start, soc, was_on, self.problem.electric_requested_at(t),
               self.problem.electric_reserve_soc, self._hold(t, soc, rest), *self._no_shift, self._res)
        self.engine_on = bool(self._res[5] > 0)
        self._hold.record(t, self.engine_on, rest)
        self.last_mode = K.MODE_NAMES[int(self._res[3])]
        return self._controls(float(self._res[0]), float(self._res[1]))

    def run(self) -> Plan:
        """Run the policy over the problem's cycle on the backward model (exact SOC)."""
        steps = self.problem.demand.steps
        f = lambda x, d=float: np.ascontiguousarray(np.asarray(x), dtype=d)  # noqa: E731
        w, t, dt = f(steps.wheel_speed_rad_s), f(steps.wheel_torque_Nm), f(steps.dt_s)
        dw = f(steps.wheel_acceleration_rad_s2)
        n = dt.size
        res, state = np.empty((n, K.N_RES)), np.empty((n, K.N_STATE))
        ev = self.problem.electric_steps
        K.run(self.rule, self._par, *self._args(), w, t, dw, f(steps.gear, np.int64), dt, f(steps.speed_mps), w * t,
              f(self.problem.start_power_W), np.zeros(n, np.bool_) if ev is None else f(ev, np.bool_),
              self.problem.electric_reserve_soc, restart.parameters(self.problem),
              f(self.problem.starts_from_rest, np.bool_), restart.distance_km(self.problem),
              shift.step_columns(steps, self.problem.demand.rule_shifts, BRAKE_SHARE in self.pt.accepted_controls),
              float(self.problem.soc_init), res, state)
        names = np.array(K.MODE_NAMES, dtype=object)
        modes, requested = names[res[:, 3].astype(np.int64)], names[res[:, 4].astype(np.int64)]
        columns = {"mode_rule": modes, "mode_requested": requested, **self.state_columns(state),
                   **self.extra_columns(state)}
        info = {"control_points": self.control_points, **self.info()}
        extra = (("electric_request",) if ev is not None else ()) + (
            ("restart_hold",) if self.problem.restart is not None else ())
        for name in ("forced", "limited", "infeasible") + extra:
            info[f"steps_{name} [-]"] = int(np.count_nonzero(modes == name))
        return Plan(controls=self._controls(res[:, 0].copy(), res[:, 1].copy()), columns=columns, info=info,
                    message=self.message)


class ConventionalPolicy:
    """The conventional car has no controls: nothing to decide."""

    def __call__(self, t, state, demand):
        return {}


class RuleStrategy(Strategy):
    """A strategy whose ``_solve`` runs its own causal policy on the backward model. It
    does not steer to the problem's final SOC (its SOC hysteresis decides where the battery
    ends): ``targets_final_soc = False``."""

    _policy_class = RulePolicy
    targets_final_soc = False
    checks_by_running = True

    def _policy(self, problem):
        if problem.vehicle.powertrain.power_control is None:
            return None
        return self._policy_class(problem, self._settings)

    def _solve(self, problem) -> Plan:
        pol = self._policy(problem)
        if pol is None:
            n = problem.n_steps
            return Plan(controls={}, columns={"mode_rule": np.full(n, "engine", dtype=object)},
                        info={"note": "conventional car: no battery and no controls, nothing to decide"},
                        policy=ConventionalPolicy)
        plan = pol.run()
        plan.policy = functools.partial(self._policy, problem)  # a fresh rule state for each run
        return plan

    def controller(self, problem):
        """Causal policy ``u = policy(t, state, demand)``: ``state["soc"]`` [-] is read;
        the rule's own state (hysteresis) lives in the policy, so make one policy per run
        and call it once per interval, in time order. Intervals equal to the problem's use
        its precomputed candidates; any other interval is evaluated on the spot."""
        pol = self._policy(problem)
        return ConventionalPolicy() if pol is None else pol


def check_soc_pair(s, lo, hi):
    check_setting(s, lo, 0.0, 1.0)
    check_setting(s, hi, 0.0, 1.0)
    if s[lo] is not None and s[hi] is not None and not s[lo] < s[hi]:
        raise SettingsError(f"setting {lo} = {s[lo]!r} must be below {hi} = {s[hi]!r}")


def check_control_points(s):
    check_setting(s, "control_points", 3, 1001, integer=True)
    if s["control_points"] is None:
        raise SettingsError("setting control_points = None must be a whole number between 3 and 1001")
