"""Validation of a strategy in closed loop on the forward dynamic model.

``ems.validate(strategy, problem)`` solves the problem on the backward model (the prediction,
``.backward``), runs the strategy's causal ``controller(problem)`` in the loop of
:class:`models.forward.ForwardModel` with a driver following the cycle, and compares:

* speed error: maximum and RMS [km/h], and the time outside the regulatory tolerance band
  (+-2 km/h around the cycle within +-1 s, as UN ECE R83 / GTR 15 allow);
* fuel [g] (starts included) and final SOC against the backward prediction, and the fuel
  error at equal battery energy (both SOC-corrected by the energy method with the backward
  run's efficiency, ``soc_corrected_fuel_error``);
* engine starts and gear changes; steps where the torque had to be reduced.

Verdict (``passed``, with ``reasons``): the speed stays within 2 km/h of the band, no step
violates a limit, and the backward prediction holds, judged by what the strategy predicts:

* a strategy that steers to the problem's final SOC (``Strategy.targets_final_soc``: DP,
  ECMS, A-ECMS, OCP): fuel within 3 % of the backward prediction and final SOC within 0.01
  of it;
* a rule-based controller (thermostat, rules: ``targets_final_soc = False``): its final SOC is
  wherever its SOC hysteresis happens to leave the battery, not a prediction. A forward run
  that charges a per cent slower than the backward one (clutch-open gear changes, engine
  starts and lags the backward model does not see) switches its engine a little later, and
  after a few passes through the hysteresis band it ends at another point of the band
  (measured in ``docs/defaults.md``). The fuel is therefore compared at equal battery energy
  (``soc_corrected_fuel_error`` within 3 %); the final SOC difference is reported, not judged.

Where the vehicle physically cannot follow the cycle (the backward model says so), the
verdict says so and reports the deficit (time, power asked and available) instead of
comparing fuel.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from models.forward import ForwardModel, ForwardRun, ForwardSettings

from .result import Result

SPEED_TOL_KMH = 2.0
FUEL_TOL = 0.03
SOC_TOL = 0.01


@dataclass(frozen=True, eq=False)
class ForwardResult:
    """Outcome of :func:`validate` (see the module docstring)."""

    strategy: str
    backward: object
    run: ForwardRun | None
    passed: bool
    reasons: tuple
    computation_time_s: float
    deficit: str = ""
    targets_final_soc: bool = True  # judged on fuel and final SOC (True) or at equal battery energy

    @property
    def fuel_g(self) -> float:
        return float("nan") if self.run is None else self.run.fuel_g

    @property
    def fuel_l_per_100km(self) -> float:
        e = self.backward.problem.vehicle.engine
        return self.fuel_g / e.fuel_density_g_per_L / self.backward.problem.cycle.distance_km * 100.0

    @property
    def soc_final(self) -> float:
        return float("nan") if self.run is None else self.run.soc_final

    @property
    def speed_error_max_kmh(self) -> float:
        return float("nan") if self.run is None else float(np.max(np.abs(self.run.speed_error_kmh())))

    @property
    def speed_error_rms_kmh(self) -> float:
        return float("nan") if self.run is None else float(np.sqrt(np.mean(self.run.speed_error_kmh() ** 2)))

    @property
    def time_outside_band_s(self) -> float:
        return float("nan") if self.run is None else self.run.tolerance_band_violation_s(SPEED_TOL_KMH, 1.0)

    @property
    def fuel_error(self) -> float:
        """(forward - backward) / backward fuel [-]; relative to 1 g where the backward run
        burns less (a thermostat that never starts the engine on a short cycle)."""
        b = self.backward.fuel_g
        return (self.fuel_g - b) / max(b, 1.0) if np.isfinite(b) else float("nan")

    @property
    def soc_error(self) -> float:
        return self.soc_final - self.backward.soc_final

    @property
    def battery_energy_J(self) -> float:
        """Net stored energy taken from the battery in the forward run [J] (> 0 depleted)."""
        return float("nan") if self.run is None else float(self.run.books["battery_stored_power_J"])

    def soc_corrected_fuel(self, efficiency: float | None = None) -> float:
        """Forward fuel [g] corrected to zero battery energy change by the energy method
        (:mod:`ems.soc_correction`) with the efficiency of the backward run (its mean engine
        efficiency x 0.9, unless given), so forward and backward correct alike."""
        from .soc_correction import ELECTRICAL_PATH_EFFICIENCY, mean_engine_efficiency

        de = self.battery_energy_J
        if not np.isfinite(de) or de == 0.0:
            return self.fuel_g
        eta = efficiency
        if eta is None:
            eta = mean_engine_efficiency(self.backward) * ELECTRICAL_PATH_EFFICIENCY
            eta = eta if np.isfinite(eta) and eta > 0 else 0.3
        return self.fuel_g + de / (eta * self.backward.problem.vehicle.engine.lhv_J_per_g)

    @property
    def soc_corrected_fuel_error(self) -> float:
        """(forward - backward) / backward SOC-corrected fuel [-] (both by the backward run's
        efficiency): the fuel difference at equal battery energy."""
        if self.run is None or self.backward.trajectory is None:
            return float("nan")
        from .soc_correction import ELECTRICAL_PATH_EFFICIENCY, mean_engine_efficiency

        eta = mean_engine_efficiency(self.backward) * ELECTRICAL_PATH_EFFICIENCY
        eta = eta if np.isfinite(eta) and eta > 0 else 0.3
        b = self.backward.soc_corrected_fuel(eta)
        return (self.soc_corrected_fuel(eta) - b) / max(b, 1.0)

    @property
    def timeseries(self) -> pd.DataFrame:
        return pd.DataFrame() if self.run is None else self.run.to_frame()

    def summary(self) -> dict:
        r = self.run
        return {"vehicle": self.backward.problem.vehicle.name, "cycle": self.backward.problem.cycle.name,
                "strategy": self.strategy, "passed": self.passed, "reasons": "; ".join(self.reasons),
                "fuel_forward [g]": self.fuel_g, "fuel_backward [g]": self.backward.fuel_g,
                "fuel_error [-]": self.fuel_error, "soc_corrected_fuel_error [-]": self.soc_corrected_fuel_error,
                "fuel_judged": "as run" if self.targets_final_soc else "at equal battery energy",
                "soc_final_forward [-]": self.soc_final,
                "soc_final_backward [-]": self.backward.soc_final, "soc_error [-]": self.soc_error,
                "speed_error_max [km/h]": self.speed_error_max_kmh, "speed_error_rms [km/h]": self.speed_error_rms_kmh,
                "time_outside_band [s]": self.time_outside_band_s,
                "engine_starts_forward [-]": np.nan if r is None else r.engine_starts,
                "engine_starts_backward [-]": self.backward.engine_starts,
                "gear_changes [-]": np.nan if r is None else r.gear_changes,
                "torque_limited_steps [-]": np.nan if r is None else r.torque_limited_steps,
                "energy_balance_residual [-]": np.nan if r is None else r.books["relative_residual"],
                "computation_time [s]": self.computation_time_s, "deficit": self.deficit}

    def __repr__(self) -> str:
        v = "passed" if self.passed else "failed: " + "; ".join(self.reasons)
        return f"ForwardResult({self.strategy!r}, {self.backward.problem.describe()}, {v})"


def validate(strategy, problem=None, settings: ForwardSettings | None = None, **setting_overrides) -> ForwardResult:
    """Validate a strategy in closed loop (see the module docstring).

    ``validate(result)`` runs the forward model on a solved :class:`ems.Result` with the
    policy its solve built (no second solve); ``validate(strategy, problem)`` solves once
    and does the same.

    Parameters
    ----------
    strategy : ems.Strategy or ems.Result
    problem : ems.Problem (with a strategy)
    settings : models.forward.ForwardSettings, optional
    **setting_overrides
        Fields of :class:`~models.forward.ForwardSettings` (e.g. ``dt_s=0.05``).

    Examples
    --------
    >>> import ems
    >>> fwd = ems.validate(ems.Thermostat(), ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6))
    >>> fwd.passed, fwd.speed_error_max_kmh < 2.0
    (True, True)
    """
    t0 = time.perf_counter()
    settings = replace(settings or ForwardSettings(), **setting_overrides)
    if isinstance(strategy, Result):
        if problem is not None:
            raise TypeError("validate(result) takes no problem: the result has its own")
        backward = strategy
    else:
        if problem is None:
            raise TypeError("validate(strategy, problem): give the problem to solve")
        backward = strategy.solve(problem)
    problem, targeted = backward.problem, bool(backward.targets_final_soc)
    if backward.status == "cycle_infeasible":
        return ForwardResult(strategy=backward.strategy, backward=backward, run=None, passed=False,
                             reasons=("the vehicle cannot follow the cycle",),
                             computation_time_s=time.perf_counter() - t0,
                             deficit=backward.message, targets_final_soc=targeted)
    model = ForwardModel(problem.vehicle, problem.cycle, settings, demand=problem.demand)
    run = model.simulate(backward.controller(), soc_init=problem.soc_init)
    reasons = []
    # a manual gearbox's shifts: the forward model's clutch opens at each; the backward model books
    # those of the strategy's chosen gear and of the shift rule's (models.shift), not a schedule's
    booked = backward.trajectory.shifts if backward.trajectory is not None else 0
    shifts = (f"; {run.gear_changes} gear changes through the clutch in the closed loop, the backward "
              f"model books {booked} shifts"
              if problem.vehicle.powertrain.manual_gearbox and run.gear_changes else "")
    res = ForwardResult(strategy=backward.strategy, backward=backward, run=run, passed=True, reasons=(),
                        computation_time_s=0.0, targets_final_soc=targeted)
    band = res.time_outside_band_s
    if band > 0:
        reasons.append(f"{band:.1f} s outside the +-{SPEED_TOL_KMH:g} km/h band "
                       f"(max error {res.speed_error_max_kmh:.2f} km/h)")
    if backward.success and targeted and not abs(res.fuel_error) <= FUEL_TOL:
        reasons.append(f"fuel {res.fuel_g:.1f} g is {100 * res.fuel_error:+.1f} % off the backward "
                       f"{backward.fuel_g:.1f} g{shifts}")
    if backward.success and targeted and not abs(res.soc_error) <= SOC_TOL:
        reasons.append(f"final SOC {res.soc_final:.4f} vs backward {backward.soc_final:.4f}")
    if backward.success and not targeted and not abs(res.soc_corrected_fuel_error) <= FUEL_TOL:
        reasons.append(f"fuel at equal battery energy {100 * res.soc_corrected_fuel_error:+.1f} % off the backward "
                       f"(as run {res.fuel_g:.1f} g vs {backward.fuel_g:.1f} g, final SOC {res.soc_final:.4f} vs "
                       f"{backward.soc_final:.4f}){shifts}")
    if run.infeasible_steps:
        reasons.append(f"{run.infeasible_steps} step(s) violate a component or battery limit even at reduced torque "
                       f"(first {'; '.join(run.violations[:3])})")
    if not backward.success:
        reasons.append(f"the backward solution failed ({backward.status}): {backward.message}")
    return ForwardResult(strategy=backward.strategy, backward=backward, run=run, passed=not reasons,
                         reasons=tuple(reasons), computation_time_s=time.perf_counter() - t0,
                         targets_final_soc=targeted)
