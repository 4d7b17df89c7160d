"""The engine's cold start as the backward model and dynamic programming see it.

The forward model's cold start (:class:`models.forward.ForwardSettings` ``cold_start``) makes
the engine's temperature a state: the cold oil's friction and the enrichment raise the fuel of
every fuelled step, and the fuel's heat warms the engine
(:class:`models.components.engine_thermal.EngineThermal`, whose :meth:`cold_fuel_rate` and
:meth:`step_C` both models call). Dynamic programming on SOC (and the engine mode) cannot
carry a third state cheaply; here the temperature enters as a schedule and its costate:

* along a trajectory (the warm optimum to begin with), the engine's temperature ``T_k`` at each
  step from the cold fuel's heat (:func:`temperature_trace`);
* the value of heat ``lambda_k`` [g of fuel per J]: how much cold-start fuel a joule of heat in
  the engine at step ``k`` saves later, ``lambda_k = sum_{j>k} -(dF_j/dT) / C exp(-hA (t_j -
  t_k) / C)`` over the steps before the thermostat opens (``F_j`` the step's cold fuel
  [g], ``C`` the engine's heat capacity; :func:`heat_value`);
* the control table DP decides on (:class:`WarmUp`, ``Problem(warm_up=...)``): the fuel of
  each fuelled cell is the cold engine's at ``T_k``, less the value of the heat it puts into
  the engine, ``F_cold (1 - lambda_k x_c LHV)`` (``x_c`` the coolant's share of the fuel power);
* :func:`solve` repeats DP and the trace until the fuel stops moving (a fixed point of the
  first-order conditions for the temperature state, linearised along the trajectory).

So DP sees both sides of the warm-up: running the engine while it is cold costs more, and
its heat makes the later running cheaper. What it cannot see is the thermostat's opening moved
by its own choice within one solve (the schedule is fixed in each iteration).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from models import shift

from .errors import ProblemError


@dataclass(frozen=True, eq=False)
class WarmUp:
    """A temperature schedule and the heat's value per step (module docstring).

    Attributes
    ----------
    temperature_C : the engine's temperature at each step's start [deg C].
    heat_value_g_per_J : ``lambda_k`` [g/J].
    """

    temperature_C: np.ndarray
    heat_value_g_per_J: np.ndarray

    def check(self, problem) -> None:
        n = problem.n_steps
        for name in ("temperature_C", "heat_value_g_per_J"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise ProblemError(f"warm_up.{name}: {v.shape} values, needs {n} finite ones (one per step)")
        if problem.vehicle.thermal is None:
            raise ProblemError(f"warm_up: vehicle {problem.vehicle.name} has no [engine_thermal] section")

    def adjust(self, table, problem):
        """``table`` with the cold engine's fuel less the value of its heat in every fuelled cell."""
        veh = problem.vehicle
        th, e = veh.thermal, veh.engine
        dt = np.asarray(table.dt_s, dtype=float)[:, None]
        temp = np.asarray(self.temperature_C, dtype=float)[:, None]
        credit = np.asarray(self.heat_value_g_per_J, dtype=float)[:, None] * th.coolant_heat_share * e.lhv_J_per_g

        def cold(rows, engaged=1.0):
            rate = th.cold_fuel_rate(e, rows["engine_speed_rad_s"], rows["engine_torque_Nm"],
                                     np.nan_to_num(rows["fuel_g"] / dt), temp, engaged)
            out = np.where(np.isfinite(rows["fuel_g"]), rate * (1.0 - credit) * dt, rows["fuel_g"])
            out.flags.writeable = False
            return out

        shifted = None
        if table.shift is not None:  # a shift's rows: the engine runs in their engaged part
            shifted = {**table.shift, "fuel_g": cold(table.shift, 1.0 - shift.open_fraction(dt))}
        engaged = 1.0 if table.open_share is None else 1.0 - table.open_share  # the shift rule's shifts
        return replace(table, fuel_g=cold(vars(table), engaged), shift=shifted)


def _trajectory_point(result):
    """``(engine speed, torque, fuel rate, dt, engaged share)`` per step of a result."""
    tr = result.trajectory
    op = tr.operation
    return (np.asarray(op.engine_speed_rad_s, dtype=float), np.asarray(op.engine_torque_Nm, dtype=float),
            np.asarray(op.fuel_rate_g_s, dtype=float), np.asarray(tr.dt_s, dtype=float), 1.0 - tr.open_share)


def temperature_trace(vehicle, speed, torque, warm_fuel, dt, start_C: float, ambient_C: float, engaged=None):
    """The engine's temperature at each step's start [deg C] and its cold fuel rate [g/s]
    along a trajectory (arrays per step), from ``start_C``; ``engaged``: per step the share
    the engine runs at its point (a shift's, :mod:`models.shift`; None: all)."""
    th, e = vehicle.thermal, vehicle.engine
    n = len(dt)
    temp, cold = np.empty(n), np.empty(n)
    share = np.ones(n) if engaged is None else np.asarray(engaged, dtype=float)
    t = float(start_C)
    for k in range(n):
        temp[k] = t
        cold[k] = th.cold_fuel_rate(e, speed[k], torque[k], warm_fuel[k], t, float(share[k]))
        t = th.step_C(t, cold[k] * e.lhv_J_per_g, ambient_C, float(dt[k]))
    return temp, cold


def heat_value(vehicle, speed, torque, warm_fuel, dt, temperature_C, ambient_C: float = 23.0,
               engaged=None) -> np.ndarray:
    """``lambda_k`` [g/J] along a trajectory (module docstring): the cold fuel a joule of heat
    put into the engine during step ``k`` saves over the rest of the trajectory, its operating
    points held. The costate of the temperature, ``mu_k = dF_k/dT + mu_k+1 (a_k + x_c LHV
    dF_k/dT / C)`` (``a_k = exp(-hA dt_k / C)``; the second term: a warmer engine burns less,
    so heats less), 0 through a step that ends at the thermostat; ``lambda_k = -mu_k+1 / C``;
    ``engaged`` as :func:`temperature_trace`."""
    th, e = vehicle.thermal, vehicle.engine
    c, d = th.heat_capacity_J_per_K, 0.01  # (K: the bilinear map has kinks in torque)
    t = np.asarray(temperature_C, dtype=float)
    share = np.ones(len(dt)) if engaged is None else np.asarray(engaged, dtype=float)
    up = th.cold_fuel_rate(e, speed, torque, warm_fuel, t + d, share)
    down = th.cold_fuel_rate(e, speed, torque, warm_fuel, t - d, share)
    fp = np.where(t < th.thermostat_C, (up - down) / (2 * d) * dt, 0.0)  # [g/K] (< 0: warmer is cheaper)
    decay = np.exp(-th.heat_loss_W_per_K * dt / c)
    n = len(dt)
    ends = np.empty(n)  # the temperature at each step's end
    ends[:-1] = t[1:]
    cold_last = th.cold_fuel_rate(e, speed[-1], torque[-1], warm_fuel[-1], t[-1], float(share[-1]))
    ends[-1] = th.step_C(t[-1], cold_last * e.lhv_J_per_g, ambient_C, float(dt[-1]))
    capped = ends >= th.thermostat_C - 1e-9
    lam = np.zeros(n)
    mu_next = 0.0
    for k in range(n - 1, -1, -1):
        lam[k] = -mu_next / c
        carry = 0.0 if capped[k] else decay[k] + th.coolant_heat_share * e.lhv_J_per_g * fp[k] / c
        mu_next = fp[k] + mu_next * carry
    return lam


def cold_fuel_g(vehicle, result, start_C: float, ambient_C: float) -> float:
    """The cold-start fuel [g] of a solved trajectory of ``vehicle`` (its own temperature trace)."""
    w, t, f, dt, s = _trajectory_point(result)
    _, cold = temperature_trace(vehicle, w, t, f, dt, start_C, ambient_C, s)
    return float(np.sum(cold * dt))


@dataclass
class ColdSolution:
    """:func:`solve`'s outcome: the last DP result on the cold table, its warm-up, the
    iterations (``history``: cold fuel per iteration) and the cold fuel [g]."""

    result: object
    warm_up: WarmUp
    history: pd.DataFrame
    cold_fuel_g: float
    temperature_C: np.ndarray


def solve(problem, strategy=None, start_C: float | None = None, ambient_C: float = 23.0, iterations: int = 6,
          tol: float = 1e-3, warm_result=None) -> ColdSolution:
    """Dynamic programming (or ``strategy``) with the engine's warm-up from ``start_C``
    (None: ``ambient_C``), iterated to a fixed point (module docstring): the schedule and
    heat value from the last trajectory, a new problem with them, solved again, until the
    cold fuel moves by less than ``tol`` (relative) or after ``iterations``. The fixed point
    starts from ``warm_result`` (the warm problem's solution) where the caller has it."""
    from . import DynamicProgramming

    strategy = strategy or DynamicProgramming()
    veh = problem.vehicle
    if veh.thermal is None:
        raise ProblemError(f"cold start: vehicle {veh.name} has no [engine_thermal] section")
    start = ambient_C if start_C is None else float(start_C)
    result = strategy.solve(problem) if warm_result is None else warm_result
    rows, last, warm = [], None, None
    for it in range(iterations + 1):
        if result.trajectory is None:
            raise ProblemError(f"cold start: iteration {it} found no solution ({result.status}: {result.message})")
        w, t, f, dt, s = _trajectory_point(result)
        temp, cold = temperature_trace(veh, w, t, f, dt, start, ambient_C, s)
        fuel = float(np.sum(cold * dt))
        rows.append({"iteration": it, "cold fuel [g]": fuel, "warm fuel [g]": float(np.sum(f * dt)),
                     "soc_final [-]": result.soc_final,
                     "engine on, first 300 s [s]": float(np.sum((f > 0) * dt * (np.cumsum(dt) - dt < 300)))})
        if last is not None and abs(fuel - last) <= tol * last or it == iterations:
            break
        last = fuel
        lam = heat_value(veh, w, t, f, dt, temp, ambient_C, s)
        if warm is not None:  # damped: half the new heat value, half the last
            lam = 0.5 * (lam + warm.heat_value_g_per_J)
        warm = WarmUp(temperature_C=temp, heat_value_g_per_J=lam)
        result = strategy.solve(replace(problem, warm_up=warm))  # (its own tables: replace does not copy them)
    return ColdSolution(result=result, warm_up=warm, history=pd.DataFrame(rows), cold_fuel_g=fuel,
                        temperature_C=temp)
