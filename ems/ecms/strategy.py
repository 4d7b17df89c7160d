"""The ECMS strategy (``"ecms"``): a constant equivalence factor, given or tuned."""
from __future__ import annotations

import functools
import time

import numpy as np

from ..base import Plan, Strategy, check_setting, fixed_policy, no_control
from ..errors import SettingsError
from ..registry import register
from .decision import BATTERY_POWERS, EcmsModel
from .policy import BackwardRun, EcmsPolicy, run_table
from .tuning import nominal_equivalence_factor, plant_gain, tune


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
    check_setting(s, "decide_gear", choices=(True, False))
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
        SOC trajectory (default 25; None: constant ``s``; :meth:`controller`).
    decide_gear : bool
        A manual gearbox (the Insight): False (default), in the shift rule's gears, as a
        driver shifts; True, ECMS chooses the gear too, a change costing its shift
        (:mod:`models.shift`) from the gear engaged before. Causal and one step at a time,
        it then keeps a gear as the demand rises until no shift out of it can make up the
        open clutch's traction (the Insight meets such a step on the UDDS, HWFET, FTP-75 and
        WLTC 3b); dynamic programming, which plans the gear, does not.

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
                "tracking_time_constant_s": 25.0, "decide_gear": False}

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
        table = problem.table(st["control_points"], gears=st["decide_gear"])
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

        With ``tracking_time_constant_s = tau`` (default 25 s) the policy also corrects
        ``s`` in proportion to the deviation of the measured SOC from the SOC trajectory
        that this ECMS plans on the backward model, ``s = s0 + K_p (SOC_plan(t) - SOC)``
        with ``K_p = 1 / (b tau)`` (``b = d(dSOC/dt)/ds``, :func:`plant_gain`): a
        first-order loop around the plan with time constant ``tau``, proportional only
        (no integrator, so no overshoot). On the backward model the deviation is zero and
        the policy is the constant-``s`` ECMS; on a plant that the backward model does not
        describe exactly (the forward model's engine starts, lags and cranking energy) a
        constant ``s`` lets the SOC drift (measured per vehicle and cycle in
        ``docs/defaults.md``, ``ecms-tracking``). Why 25 s: a steady SOC-rate mismatch ``d``
        leaves ``d tau`` of SOC error, while a shorter ``tau`` makes ``s`` chase the
        seconds-long swings of single accelerations and costs fuel at equal battery energy
        (both measured in ``docs/defaults.md``, ``ecms-tracking``)."""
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
        (:meth:`controller`), from a solve's own work; its loop gain is found when the
        policy is first made (:func:`_tracking`), not by the solve."""
        st = self._settings
        tau = st["tracking_time_constant_s"]
        if tau is None:
            return functools.partial(EcmsPolicy, problem, model, table.controls, s)
        return functools.partial(_tracking, problem, model, st["control_points"], s, tau, run.soc,
                                 st["equivalence_factor_min"], st["equivalence_factor_max"], st["decide_gear"])


def _tracking(problem, model, control_points, s, tau, soc_plan, s_min, s_max, gears=False) -> EcmsPolicy:
    """The ECMS policy at factor ``s`` with the proportional correction towards the planned
    SOC ``soc_plan`` (per sample) of time constant ``tau`` [s], ``K_p = 1 / (b tau)``
    (:meth:`ECMS.controller`; constant ``s`` where the plant gain ``b`` is not positive)."""
    table = problem.table(control_points, gears=gears)
    b = plant_gain(problem, table, model, s)[1]
    if not b > 0:
        return EcmsPolicy(problem, model, table.controls, s)
    steps = problem.demand.steps
    t = np.append(np.asarray(steps.time_s, float), float(steps.time_s[-1] + steps.dt_s[-1]))
    return EcmsPolicy(problem, model, table.controls, s, kp=1.0 / (b * tau), s_min=s_min, s_max=s_max,
                      soc_trajectory=(t, soc_plan))
