"""What a strategy returns: status, the backward-model time series and the KPIs.

Every strategy's controls are evaluated on the exact backward model
(:func:`models.evaluate_trajectory`), so all results are comparable: the same physics, the
same books. Fuel includes ``start_fuel_g`` of the engine data per engine start: an interval
where the engine turns on after an interval off (it is off before the cycle) and was at rest
(:meth:`models.topologies.Powertrain.starts_from_rest`); refuelling an engine that already
turns (the Insight's after a fuel cut while it moves) is no start.

Units and signs: the time series names its unit in every column; battery power is
``battery_discharge_power [W]`` (> 0 discharging); machine torques > 0 motoring.

KPIs (``summary()``): fuel [g] and [L/100km], CO2 [g/km] (3.17 g CO2 per g gasoline), SOC
start/end/change, SOC-corrected fuel (see :mod:`ems.soc_correction`), engine starts and
on-time, regenerated energy (battery charging while the wheels brake), the energy books
and computation time.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

CO2_PER_FUEL = 3.17  # g CO2 per g gasoline (carbon mass fraction 0.865 x 44/12)

MODES = ("standstill", "electric", "engine", "assist", "charge", "regen", "brake")


def operating_modes(op) -> np.ndarray:
    """Mode of each interval from an operation (strings of :data:`MODES`).

    standstill: wheels at rest and engine off; electric: propelling with the engine off;
    engine: engine on and the battery within +-100 W; assist: engine on, battery
    discharging; charge: engine on, battery charging; regen: braking with the battery
    charging; brake: braking without recuperation.
    """
    on = np.asarray(op.engine_on, bool)
    bus = np.asarray(op.bus_power_W, float)
    wheel = np.asarray(op.wheel_power_W, float)
    mode = np.full(on.shape, "standstill", dtype=object)
    mode[~on & (wheel > 0)] = "electric"
    mode[~on & (wheel < 0)] = "brake"
    mode[~on & (wheel < 0) & (bus < -1e-6)] = "regen"
    mode[on] = "engine"
    mode[on & (bus > 100.0)] = "assist"
    mode[on & (bus < -100.0)] = "charge"
    return mode


@dataclass(frozen=True, eq=False)
class Result:
    """Outcome of ``strategy.solve(problem)``.

    Attributes
    ----------
    strategy : str
        Registry name of the strategy (``"dp"``, ``"ecms"``, ...).
    settings : dict
        The settings used (a copy).
    success : bool
        True when a feasible trajectory was found (every step within every limit).
    status : str
        ``"ok"``, ``"soc_target_missed"`` (feasible, final SOC outside the window),
        ``"infeasible"`` (some step violates a limit), ``"cycle_infeasible"`` (the vehicle
        cannot follow the cycle at all) or ``"no_solution"`` (e.g. an unreachable SOC target).
    message : str
        What happened, in words; names the time, value and limit on failure.
    problem : ems.Problem
    trajectory : models.Trajectory or None
        The controls evaluated on the backward model (None when nothing was computed).
    columns : dict
        Extra per-step series of the strategy (e.g. ``"equivalence_factor [-]"``).
    info : dict
        Strategy-specific figures (``grid_cells``, tuned equivalence factor, ...).
    computation_time_s : float
    targets_final_soc : bool
        Whether the strategy steers to the problem's final SOC window.

    :meth:`controller` gives the strategy's causal policy from the solve's own work.
    """

    strategy: str
    settings: dict
    success: bool
    status: str
    message: str
    problem: object
    trajectory: object = None
    columns: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    computation_time_s: float = 0.0
    policy_factory: object = field(default=None, repr=False, compare=False)
    targets_final_soc: bool = True

    def controller(self):
        """The strategy's causal policy ``u = policy(t, state, demand)`` built from this
        solve's own work (no second solve), a fresh one per call."""
        if self.policy_factory is None:
            raise ValueError(f"the {self.strategy} result ({self.status}) carries no policy")
        return self.policy_factory()

    # -- fuel -------------------------------------------------------------------------
    @property
    def _engine(self):
        return self.problem.vehicle.engine

    @property
    def engine_starts(self) -> int:
        """Engine starts from rest (module docstring)."""
        if self.trajectory is None:
            return 0
        from .restart import count_starts

        return count_starts(self.trajectory.operation.engine_on, self.problem.starts_from_rest)

    @property
    def shortest_off_before_start_s(self) -> float:
        """The shortest time [s] the engine was off before a start from rest (``inf`` where it
        starts at most once, off since before the cycle; NaN when nothing was computed):
        what the engine restart restriction's ``min_off_s`` bounds (:mod:`ems.restart`)."""
        if self.trajectory is None:
            return float("nan")
        from .restart import off_before_starts

        off = off_before_starts(self.trajectory.operation.engine_on, self.problem.starts_from_rest,
                                self.trajectory.dt_s)
        return float(np.min(off)) if off.size else float("inf")

    @property
    def engine_on_time_s(self) -> float:
        if self.trajectory is None:
            return 0.0
        return float(np.sum(self.trajectory.dt_s[np.asarray(self.trajectory.operation.engine_on, bool)]))

    @property
    def start_fuel_g(self) -> float:
        """Fuel booked for engine starts [g] (``engine.start_fuel_g`` per start from rest)."""
        return self.engine_starts * self._engine.start_fuel_g

    @property
    def fuel_g(self) -> float:
        """Fuel over the cycle [g], starts included (NaN when nothing was computed)."""
        if self.trajectory is None:
            return float("nan")
        return self.trajectory.fuel_g + self.start_fuel_g

    @property
    def distance_km(self) -> float:
        return float(self.problem.cycle.distance_km)

    def _per_100km(self, grams) -> float:
        return grams / self._engine.fuel_density_g_per_L / self.distance_km * 100.0

    @property
    def fuel_l_per_100km(self) -> float:
        return self._per_100km(self.fuel_g)

    @property
    def co2_g_per_km(self) -> float:
        return self.fuel_g * CO2_PER_FUEL / self.distance_km

    # -- battery ----------------------------------------------------------------------
    @property
    def soc(self) -> np.ndarray:
        """SOC at every sample (``n_steps + 1`` values)."""
        if self.trajectory is None:
            return np.full(self.problem.n_steps + 1, np.nan)
        return self.trajectory.soc

    @property
    def soc_init(self) -> float:
        return self.problem.soc_init

    @property
    def soc_final(self) -> float:
        return float(self.soc[-1])

    @property
    def soc_change(self) -> float:
        return self.soc_final - self.soc_init

    @property
    def battery_energy_J(self) -> float:
        """Net stored energy taken from the battery [J] (> 0 depleted): ``sum eta V_oc I dt``
        = ``3600 Q sum V_oc (SOC_k - SOC_k+1)``, zero when the SOC returns to its start."""
        if self.trajectory is None:
            return float("nan")
        return self.trajectory.energy()["battery_stored_power_J"]

    @property
    def regenerated_energy_J(self) -> float:
        """Energy into the battery's terminals while the wheels brake [J]."""
        if self.trajectory is None:
            return float("nan")
        op = self.trajectory.operation
        braking = np.asarray(op.wheel_power_W) < 0
        return float(np.sum(np.maximum(-np.asarray(op.bus_power_W), 0.0)[braking] * self.trajectory.dt_s[braking]))

    @property
    def battery_throughput_Ah(self) -> float:
        """Charge throughput of the battery [Ah]: ``sum |I_k| dt_k / 3600``, discharge and charge
        alike (the duty a battery's wear is usually counted in); 0 without a battery."""
        if self.trajectory is None:
            return float("nan")
        current = getattr(self.trajectory.operation, "battery_current_A", None)
        if not self.problem.has_battery or current is None:
            return 0.0
        return float(np.sum(np.abs(np.asarray(current, float)) * self.trajectory.dt_s)) / 3600.0

    def soc_corrected_fuel(self, efficiency: float | None = None) -> float:
        """Fuel [g] corrected to zero battery energy change (energy method, see
        :func:`ems.soc_correction.energy_corrected_fuel`)."""
        from .soc_correction import energy_corrected_fuel

        return energy_corrected_fuel(self, efficiency)

    @property
    def soc_target_met(self) -> bool:
        lo, hi = self.problem.final_window
        return (not self.problem.has_battery) or bool(lo - 1e-9 <= self.soc_final <= hi + 1e-9)

    # -- tables -----------------------------------------------------------------------
    @property
    def timeseries(self) -> pd.DataFrame:
        """Per-interval time series, units in the column names (empty when nothing was
        computed). SOC is the value at the start of each interval."""
        if self.trajectory is None:
            return pd.DataFrame()
        df = self.trajectory.to_frame()
        df.insert(2, "speed [km/h]", df["speed [m/s]"] * 3.6)
        df["mode"] = operating_modes(self.trajectory.operation)
        df["fuel_cumulative [g]"] = np.cumsum(df["fuel_rate [g/s]"].to_numpy() * self.trajectory.dt_s)
        for name, values in self.columns.items():
            df[name] = values
        return df

    def energy(self) -> dict:
        """Energy books of the trajectory [J] (see :meth:`models.Trajectory.energy`)."""
        return {} if self.trajectory is None else self.trajectory.energy()

    def energy_shares(self) -> dict:
        """Where the input energy (fuel + net battery energy) went, as fractions."""
        e = self.energy()
        if not e:
            return {}
        total = e["fuel_power_J"] + e["battery_stored_power_J"]
        keys = ("wheel_power_J", "friction_brake_power_J", "aux_power_J", "engine_loss_J", "motor_loss_J",
                "generator_loss_J", "transmission_loss_J", "clutch_loss_J", "battery_loss_J",
                "battery_coulombic_loss_J", "engine_start_loss_J")
        return {k.replace("_power_J", "").replace("_J", ""): e[k] / total for k in keys} if total else {}

    def summary(self) -> dict:
        """KPIs as a flat dict (units in the keys)."""
        ok = self.trajectory is not None
        out = {
            "vehicle": self.problem.vehicle.name, "cycle": self.problem.cycle.name, "strategy": self.strategy,
            "success": self.success, "status": self.status,
            "fuel [g]": self.fuel_g, "fuel [L/100km]": self.fuel_l_per_100km, "CO2 [g/km]": self.co2_g_per_km,
            "soc_init [-]": self.soc_init, "soc_final [-]": self.soc_final, "soc_change [-]": self.soc_change,
            "soc_target_met": self.soc_target_met,
            "battery_energy [kJ]": self.battery_energy_J / 1e3,
            "fuel_soc_corrected [g]": self.soc_corrected_fuel() if ok else float("nan"),
            "fuel_soc_corrected [L/100km]": self._per_100km(self.soc_corrected_fuel()) if ok else float("nan"),
            "engine_starts [-]": self.engine_starts, "engine_on_time [s]": self.engine_on_time_s,
            "start_fuel [g]": self.start_fuel_g, "regenerated_energy [kJ]": self.regenerated_energy_J / 1e3,
            "battery_throughput [Ah]": self.battery_throughput_Ah,
            "energy_balance_residual [-]": self.energy().get("relative_residual", float("nan")),
            "computation_time [s]": self.computation_time_s,
        }
        if self.problem.engine_restart is not None:
            dist = float(self.problem.cycle.distance_km)
            out["engine_starts_per_km [1/km]"] = self.engine_starts / dist if dist > 0 else float("nan")
            out["shortest_off_before_start [s]"] = self.shortest_off_before_start_s
        out.update(self.info)
        return out

    def __repr__(self) -> str:
        s = f"Result({self.strategy!r}, {self.problem.describe()}, {self.status}"
        if self.trajectory is not None:
            s += f", {self.fuel_l_per_100km:.3f} L/100km, SOC end {self.soc_final:.4f}"
        return s + ")"
