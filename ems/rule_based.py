"""The framework of the rule-based strategies (:mod:`ems.thermostat`, :mod:`ems.rules`).

A rule-based strategy is a :class:`RuleStrategy` whose causal :class:`RulePolicy` decides,
at each step and from the measured SOC alone, the engine (or genset) power: the rule asks
for a power, and the policy checks it on the backward model of the step at the current SOC
(every component limit, the battery's power and current limits and its SOC window). Where
the request is infeasible, the feasible candidate nearest to it is used instead; the
candidates are the topology's control grid plus the rule's special points
(:meth:`RulePolicy.special_columns`). The same policy runs over a whole cycle on the
backward model (``solve``) and in closed loop on the forward model (``controller``).
"""
from __future__ import annotations

import abc
import functools
from dataclasses import dataclass, fields

import numpy as np

from models.physics.point import O_BUS, O_FLAGS, O_ON
from models.topologies.base import StepDemand

from .base import Plan, Strategy, check_setting
from .errors import SettingsError

#: Fraction of the battery's SOC window kept between each window edge and the default thresholds.
DEFAULT_SOC_INSET = 0.25


@dataclass
class Candidates:
    """Candidate controls of a run of steps, evaluated on the SOC-independent backward model.

    ``power``, ``bus_W`` and ``infeasible`` are ``(n_steps, n_candidates)``: the candidate's
    power [W] (genset electrical output for the series HEV, engine brake power otherwise),
    the battery terminal power [W] (> 0 discharging) and the powertrain flags. The first
    ``n_grid`` columns are the control grid (column 0: engine off); ``columns`` names the
    strategy's own columns; ``controls`` holds each control's value per candidate; ``extra``
    per-step figures of the strategy (e.g. the engine-alone power); ``steps`` the steps;
    ``engine_on`` (``(n_steps, n_candidates)``) whether a candidate runs the engine and
    ``start_W`` (``(n_steps,)``) the bus power a start adds in each step
    (:meth:`models.topologies.Powertrain.start_power_W`).
    """

    power: np.ndarray
    bus_W: np.ndarray
    infeasible: np.ndarray
    controls: dict
    n_grid: int
    columns: dict
    extra: dict
    steps: StepDemand | None = None
    engine_on: np.ndarray | None = None
    start_W: np.ndarray | None = None

    def step(self, i) -> StepDemand:
        """Step ``i`` as a run of one step."""
        return StepDemand(**{f.name: np.asarray(getattr(self.steps, f.name))[i:i + 1] for f in fields(StepDemand)})


def as_steps(demand) -> StepDemand:
    """One interval (0-d fields) as a run of one step (1-d fields)."""
    return StepDemand(**{f.name: np.atleast_1d(np.asarray(getattr(demand, f.name))) for f in fields(StepDemand)})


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

    Subclasses implement :meth:`request` (the rule: desired candidate and mode, updating the
    rule's own state), and may add candidate columns (:meth:`special_columns`), map grid
    columns to other controls (:meth:`grid_controls`) and override :meth:`override_mode`.
    The same :meth:`decide` serves ``_solve`` (candidates precomputed for the whole cycle)
    and the controller (candidates of the interval it is given, or the precomputed row when
    the interval is one of the problem's).
    """

    columns_names: tuple = ()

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
        self.control_keys = (self.control_name,)
        self.message = ""
        self.engine_on = False  # whether the last decision runs the engine
        self._fast = None
        self._times = None
        self.by_row = True  # one step's grid by Powertrain.row / point (False: Powertrain.evaluate)
        self.setup()

    # -- to override ---------------------------------------------------------------------
    def setup(self):  # noqa: B027 (intentional optional hook)
        """Resolve the vehicle-dependent settings (raise SettingsError where impossible)."""

    @abc.abstractmethod
    def request(self, c, i, soc, speed, wheel_power):
        """The rule: ``(power, column or None, mode)``; None = an off-grid power."""

    def special_columns(self, steps, power, bus, infeasible, extra) -> dict:
        """Extra candidates ``{label: {control: value or (n,) array}}`` of the steps, given the
        grid part (``(n, n_grid)`` arrays); per-step figures go into ``extra``."""
        return {}

    def grid_controls(self) -> dict:
        """Control values of the grid columns (``{name: (n_grid,) array}``)."""
        return {self.control_name: self.grid}

    def column_power(self, controls: dict, op) -> np.ndarray:
        """The candidate power [W] of an evaluated special column."""
        return np.asarray(controls[self.control_name], dtype=float)

    def override_mode(self, mode, power):
        """Mode of a step whose request was infeasible: ``"forced"`` (engine on though the
        rule asked for it off) or ``"limited"`` (another engine power than the rule's)."""
        return "limited" if power > 0 else "forced"

    def state_columns(self) -> dict:
        return {}

    def info(self) -> dict:
        return {}

    # -- candidates ----------------------------------------------------------------------
    def candidates(self, steps, table=None) -> Candidates:
        """Candidates of every step of ``steps`` (1-d fields); ``table`` an
        :class:`ems.table.ControlTable` of the same grid to reuse."""
        pt, grid = self.pt, self.grid
        n, m = int(np.size(steps.time_s)), grid.size
        rows = self._compiled_row(steps) if table is None else None
        if table is not None:
            bus, inf, on = np.asarray(table.bus_power_W), np.asarray(table.infeasible), np.asarray(table.engine_on)
        elif rows is not None:
            bus, inf, on = rows[None, :, O_BUS], rows[None, :, O_FLAGS].astype(np.int64), rows[None, :, O_ON] > 0
        else:
            s2 = StepDemand(**{f.name: np.asarray(getattr(steps, f.name))[:, None] for f in fields(StepDemand)})
            op = pt.evaluate(s2, {self.control_name: grid[None, :]})
            bus = np.broadcast_to(op.bus_power_W, (n, m))
            inf = np.broadcast_to(op.infeasible, (n, m))
            on = np.broadcast_to(op.engine_on, (n, m))
        power = np.broadcast_to(grid, (n, m))
        extra = {}
        specials = self.special_columns(steps, power, bus, inf, extra)
        cols = {}
        p_cols, b_cols, f_cols, on_cols = [power], [bus], [inf], [np.asarray(on, bool)]
        ctrl_cols = {k: [np.broadcast_to(np.asarray(v, dtype=float), (n, m))] for k, v in self.grid_controls().items()}
        for j, (label, ctrl) in enumerate(specials.items()):
            ctrl = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in ctrl.items()}
            op = self.evaluate(steps, {k: np.array(v) for k, v in ctrl.items()})
            cols[label] = m + j
            p_cols.append(np.broadcast_to(self.column_power(ctrl, op), (n,))[:, None])
            b_cols.append(np.broadcast_to(np.asarray(op.bus_power_W, dtype=float), (n,))[:, None])
            f_cols.append(np.broadcast_to(np.asarray(op.infeasible), (n,)).astype(np.int64)[:, None])
            on_cols.append(np.broadcast_to(np.asarray(op.engine_on, bool), (n,))[:, None])
            for k in ctrl_cols:
                ctrl_cols[k].append(ctrl[k][:, None])
        start = self.problem.start_power_W if table is not None else pt.start_power_W(steps)
        return Candidates(power=np.hstack(p_cols), bus_W=np.hstack(b_cols), infeasible=np.hstack(f_cols),
                          controls={k: np.hstack(v) for k, v in ctrl_cols.items()}, n_grid=m, columns=cols,
                          extra=extra, steps=steps, engine_on=np.hstack(on_cols),
                          start_W=np.broadcast_to(np.asarray(start, float), (n,)))

    def _one_step(self, steps):
        """The step's ``(wheel speed, wheel torque, gear)`` where ``steps`` is one step and the
        grid is the powertrain's engine or genset power (then :meth:`Powertrain.point` and
        :meth:`Powertrain.row` evaluate it without the array overhead: the forward model calls
        the policy once a second), else None."""
        if not self.by_row or np.size(steps.time_s) != 1 or self.pt.power_control != self.control_name:
            return None
        g = np.ravel(np.asarray(steps.gear))
        return (float(np.ravel(steps.wheel_speed_rad_s)[0]), float(np.ravel(steps.wheel_torque_Nm)[0]),
                int(g[0]) if g.size else -1)

    def _compiled_row(self, steps):
        """The grid at one step by :meth:`Powertrain.row`, or None (:meth:`_one_step`)."""
        at = self._one_step(steps)
        return None if at is None else self.pt.row(*at, np.ascontiguousarray(self.grid, dtype=float))

    def evaluate(self, steps, controls):
        """``Powertrain.evaluate(steps, controls)``; at one step with the engine / genset power
        alone by :meth:`Powertrain.point` (:meth:`_one_step`)."""
        at = self._one_step(steps) if set(controls) == {self.control_name} else None
        if at is None:
            return self.pt.evaluate(steps, controls)
        return self.pt.point(*at, {self.control_name: float(np.ravel(controls[self.control_name])[0])})

    def fast(self) -> Candidates:
        """Candidates over the problem's cycle (built once, on the problem's cached table)."""
        if self._fast is None:
            self._fast = self.candidates(self.problem.demand.steps,
                                         self.problem.table(self.control_points, decisions=False))
        return self._fast

    def _match(self, demand):
        """Index of the problem's step equal to ``demand``, else None."""
        steps = self.problem.demand.steps
        if self._times is None:
            self._times = {float(t): k for k, t in enumerate(np.asarray(steps.time_s))}
        if np.ndim(demand.time_s) != 0:
            return None
        k = self._times.get(float(demand.time_s))
        if k is None:
            return None
        for f in fields(StepDemand):
            if not np.array_equal(np.asarray(getattr(demand, f.name)), np.asarray(getattr(steps, f.name))[k]):
                return None
        return k

    # -- the decision ----------------------------------------------------------------------
    def _battery(self, soc, bus, dt):
        """Battery feasibility (power, current, SOC window) and next SOC of bus powers."""
        if self.battery is None:
            return np.ones(np.shape(bus), dtype=bool), np.full(np.shape(bus), soc)
        if np.ndim(bus) == 0:
            b = self.battery.step_point(soc, bus, dt)
            return b.flags == 0, b.soc_next
        soc_next, flags = self.battery.step_row(soc, bus, dt)
        return flags == 0, soc_next

    def _controls_of(self, c, i, j) -> dict:
        """The controls of candidate ``j`` at step ``i`` (and whether it runs the engine, in
        ``engine_on``)."""
        self.engine_on = bool(c.engine_on[i, j])
        return {k: float(v[i, j]) for k, v in c.controls.items()}

    def decide(self, c, i, soc, dt, speed, wheel_power, was_on=False):
        """Controls, SOC at the end of the step, mode and requested mode of step ``i`` of ``c``
        (the engine off in the previous step unless ``was_on``: a candidate that starts it
        has the start energy's power on the bus)."""
        p_des, col, mode = self.request(c, i, soc, speed, wheel_power)
        row_p, row_b, row_f = c.power[i], c.bus_W[i], c.infeasible[i]
        start = 0.0 if was_on else float(c.start_W[i])
        if start:
            row_b = row_b + start * c.engine_on[i]
        bat_ok, soc_next = self._battery(soc, row_b, dt)
        ok = (row_f == 0) & bat_ok
        if col is not None:
            if ok[col]:
                return self._controls_of(c, i, col), float(soc_next[col]), mode, mode
            target = float(row_p[col])
        else:  # off-grid power (series): bus power is linear in the genset output between grid points
            g = c.n_grid
            bus = float(np.interp(p_des, row_p[:g], c.bus_W[i][:g])) + (start if p_des > 0 else 0.0)
            j = int(np.clip(np.searchsorted(row_p[:g], p_des), 1, g - 1))
            one_ok, one_next = self._battery(soc, bus, dt)
            # the point itself within the limits too: between two operating-line points on full
            # load the interpolated speed can ask a little more than the full-load torque
            if (row_f[j - 1] | row_f[j]) == 0 and bool(one_ok) and (
                    c.steps is None or int(np.ravel(self.evaluate(c.step(i), {self.control_name: np.array([p_des])})
                                                    .infeasible)[0]) == 0):
                self.engine_on = p_des > 0
                return {self.control_name: float(p_des)}, float(one_next), mode, mode
            target = float(p_des)
        if ok.any():
            idx = np.flatnonzero(ok)
            j = int(idx[np.lexsort((row_p[idx], np.abs(row_p[idx] - target)))[0]])
            return self._controls_of(c, i, j), float(soc_next[j]), self.override_mode(mode, target), mode
        mech = np.flatnonzero(row_f == 0)
        if mech.size and self.battery is not None:
            hi = float(self.battery.max_discharge_power(soc))
            lo = float(self.battery.max_charge_power(soc))
            viol = np.maximum(row_b[mech] - hi, 0.0) + np.maximum(lo - row_b[mech], 0.0)
            j = int(mech[np.argmin(viol)])
        elif wheel_power > 0:  # more traction asked than any candidate gives (a driver catching up
            j = int(np.argmax(row_p))  # in the forward model): the most engine power comes nearest
        elif col is not None:
            j = col
        else:
            j = int(np.argmin(np.abs(row_p[:c.n_grid] - target)))
        nxt = float(soc_next[j]) if np.isfinite(soc_next[j]) else soc
        return self._controls_of(c, i, j), nxt, "infeasible", mode

    # -- causal policy -------------------------------------------------------------------
    def __call__(self, t, state, demand):
        k = self._match(demand)
        if k is not None:
            c, i = self.fast(), k
        else:
            c, i = self.candidates(as_steps(demand)), 0
        u, _, mode, _ = self.decide(c, i, float(state["soc"]), float(np.asarray(demand.dt_s)),
                                    float(np.asarray(demand.speed_mps)), float(np.asarray(demand.wheel_power_W)),
                                    bool(state.get("engine_on", False)))
        self.last_mode = mode
        return u

    def run(self) -> Plan:
        """Run the policy over the problem's cycle on the backward model (exact SOC)."""
        c = self.fast()
        steps = self.problem.demand.steps
        dt = np.asarray(steps.dt_s, dtype=float)
        v = np.asarray(steps.speed_mps, dtype=float)
        pw = np.asarray(steps.wheel_power_W, dtype=float)
        n = dt.size
        ctrl = {k: np.empty(n) for k in c.controls}
        modes = np.empty(n, dtype=object)
        requested = np.empty(n, dtype=object)
        states = {}
        soc, on = self.problem.soc_init, False  # the engine is off before the cycle
        for k in range(n):
            u, soc_next, modes[k], requested[k] = self.decide(c, k, soc, dt[k], v[k], pw[k], on)
            on = self.engine_on
            for name, val in u.items():
                ctrl[name][k] = val
            for name, val in self.state_columns().items():
                states.setdefault(name, np.empty(n, dtype=type(val)))[k] = val
            soc = soc_next
        columns = {"mode_rule": modes, "mode_requested": requested, **states, **self.extra_columns(c)}
        info = {"control_points": self.control_points, **self.info()}
        for name in ("forced", "limited", "infeasible"):
            info[f"steps_{name} [-]"] = int(np.count_nonzero(modes == name))
        return Plan(controls=ctrl, columns=columns, info=info, message=self.message)

    def extra_columns(self, c) -> dict:
        return {}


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
