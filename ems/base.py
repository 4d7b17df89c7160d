"""The one interface every energy-management strategy shares.

A strategy is a :class:`Strategy` subclass with a registry name and default settings. It
implements the algorithm only (:meth:`Strategy._solve`, returning a :class:`Plan`: one
control value per cycle step); the base class validates the problem, times the run,
evaluates the plan on the exact backward model and builds the :class:`ems.Result`.

``controller(problem)`` returns a causal feedback policy ``u = policy(t, state, demand)``:
``t`` the time [s], ``state`` a dict with at least ``"soc"`` (and ``"engine_on"``), ``demand``
the interval's :class:`models.topologies.StepDemand`; ``u`` a dict of the topology's
controls. The forward model runs it in the loop; :func:`run_policy` runs it on the backward
model.

Settings are keyword arguments, validated when the strategy is made (an unknown name or an
impossible value raises :class:`ems.errors.SettingsError` naming it and what is allowed);
``strategy.settings`` returns a copy, so nothing a caller holds is ever mutated.
"""
from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field, replace

import numpy as np

from models.errors import CycleInfeasibleError
from models.settings import check_keys, check_value

from .errors import SettingsError
from .problem import Problem
from .result import Result


@dataclass
class Plan:
    """What an algorithm returns: per-step controls (or None) and what it wants to report."""

    controls: dict | None
    status: str = "ok"
    message: str = ""
    columns: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    #: ``policy()`` builds a fresh causal policy from the algorithm's own work (DP's
    #: cost-to-go, the tuned ECMS factor, the OCP's plan): :meth:`ems.Result.controller`
    policy: object = None


class Strategy(abc.ABC):
    """Base class of the strategies (see the module docstring).

    Subclasses set ``name`` (registry name), ``defaults`` (dict of settings with their
    default values) and implement :meth:`_solve`; they may override :meth:`_check_settings`
    and :meth:`controller`.
    """

    name: str = ""
    defaults: dict = {}
    #: the strategy steers to the problem's final SOC window (its final SOC is a prediction
    #: the forward validation checks, :func:`ems.validate`); False for rule-based controllers
    targets_final_soc: bool = True
    #: a causal strategy whose run takes a control within every limit at each step has shown
    #: that the vehicle can follow the cycle: ``solve`` then checks the cycle
    #: (:meth:`ems.Problem.check`) only after a run with an infeasible step, and reports
    #: ``cycle_infeasible`` where the check fails (the others check before they start)
    checks_by_running: bool = False

    def __init__(self, **settings):
        check_keys(settings, self.defaults, f"strategy '{self.name}'", "setting", error=SettingsError)
        self._settings = {**self.defaults, **settings}
        self._check_settings(self._settings)

    @property
    def settings(self) -> dict:
        """The settings (a copy)."""
        return dict(self._settings)

    def _check_settings(self, s: dict) -> None:  # noqa: B027 (intentional optional hook)
        """Raise :class:`SettingsError` for impossible values (subclasses extend)."""

    def __repr__(self) -> str:
        changed = {k: v for k, v in self._settings.items() if self.defaults.get(k) != v}
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in changed.items())})"

    # -- the interface -----------------------------------------------------------------
    def solve(self, problem: Problem) -> Result:
        """Solve ``problem`` on the backward model and return a :class:`ems.Result`."""
        if not isinstance(problem, Problem):
            raise TypeError(f"solve() takes an ems.Problem, got {type(problem).__name__}")
        t0 = time.perf_counter()

        def cycle_infeasible():
            try:
                problem.check()
            except CycleInfeasibleError as e:
                return self._result(problem, Plan(None, "cycle_infeasible", str(e)), t0)
            return None

        if not self.checks_by_running and (bad := cycle_infeasible()) is not None:
            return bad
        res = self._result(problem, self._solve(problem), t0)
        if self.checks_by_running and not res.success:  # can the vehicle follow the cycle at all?
            return cycle_infeasible() or res
        return res

    @abc.abstractmethod
    def _solve(self, problem: Problem) -> Plan:
        """The algorithm: per-step controls for ``problem``."""

    @abc.abstractmethod
    def controller(self, problem: Problem):
        """A causal feedback policy ``u = policy(t, state, demand)`` for ``problem``."""

    # -- building the result -----------------------------------------------------------
    def _result(self, problem: Problem, plan: Plan, t0: float) -> Result:
        from models.backward import evaluate_trajectory

        traj, status, message = None, plan.status, plan.message
        if plan.controls is not None:
            traj = evaluate_trajectory(problem.vehicle, problem.demand, plan.controls, problem.soc_init)
            if not traj.feasible:
                v = traj.violations()
                status = "infeasible"
                message = (f"{len(v)} interval(s) violate a limit, first {'; '.join(v[:3])}"
                           + (f"; {plan.message}" if plan.message else ""))
        res = Result(strategy=self.name, settings=self.settings, success=False, status=status, message=message,
                     problem=problem, trajectory=traj, columns=plan.columns, info=dict(plan.info),
                     computation_time_s=time.perf_counter() - t0, policy_factory=plan.policy,
                     targets_final_soc=self.targets_final_soc)
        if traj is not None and status == "ok":
            ok_soc = res.soc_target_met
            lo, hi = problem.final_window
            status = "ok" if ok_soc else "soc_target_missed"
            message = message or ("final SOC within the target window" if ok_soc else
                                  f"final SOC {res.soc_final:.4f} outside the target window [{lo:.4f}, {hi:.4f}]")
            object.__setattr__(res, "status", status)
            object.__setattr__(res, "message", message)
        object.__setattr__(res, "success", traj is not None and traj.feasible)
        return res


def no_control(t, state, demand) -> dict:
    """The causal policy of a vehicle without a battery: nothing to decide (no controls)."""
    return {}


def fixed_policy(policy):
    """``policy`` itself: ``functools.partial(fixed_policy, p)`` is a picklable
    :attr:`Plan.policy` factory of a policy without state."""
    return policy


def run_policy(problem: Problem, policy) -> dict:
    """Run a causal ``policy(t, state, demand)`` over the problem's cycle on the backward
    model (exact SOC carried from step to step, an engine start's energy on the bus in the
    interval it starts, as :func:`models.evaluate_trajectory` books it); returns the
    per-step controls."""
    if hasattr(policy, "reset"):  # a stateful policy starts afresh
        policy.reset()
    pt = problem.vehicle.powertrain
    demand = problem.demand
    start = problem.start_power_W
    soc, on = problem.soc_init, False
    rows = []
    for k in range(demand.n_steps):
        step = demand[k]
        u = policy(float(step.time_s), {"soc": soc, "engine_on": on}, step)
        op = pt.evaluate(step, u)
        started = bool(op.engine_on) and not on
        op = pt.step_battery(replace(op, bus_power_W=op.bus_power_W + (start[k] if started else 0.0)), soc, step.dt_s)
        soc, on = float(op.soc_next), bool(op.engine_on)
        rows.append(u)
    names = rows[0].keys() if rows else ()
    return {n: np.array([float(r[n]) for r in rows]) for n in names}


def check_setting(s: dict, name: str, low=None, high=None, integer=False, choices=None) -> None:
    """Validate one setting (None allowed unless ``choices`` are given); raise
    :class:`SettingsError` naming it and the limit (:func:`models.settings.check_value`)."""
    check_value(f"setting {name}", s[name], low=low, high=high, integer=integer, choices=choices, optional=True,
                error=SettingsError)
