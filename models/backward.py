"""Evaluate a whole control trajectory on the backward model: time series and energy books.

The powertrain part is evaluated for all intervals at once (it does not depend on SOC);
the battery is then stepped interval by interval from ``soc_init``. An interval in which the
engine goes from off to on (the engine is off before the first interval) draws the engine's
start energy from the bus (:meth:`models.topologies.Powertrain.start_power_W`): it is added
to ``bus_power_W`` and booked as ``engine_start_loss_W``. An interval of a manual gearbox that
starts with a change of the engaged gear is a shift (:mod:`models.shift`: the clutch open for
part of it): a change of the gear the strategy chooses (a ``gear`` control), or of the shift
rule's gear (:attr:`models.topologies.Demand.rule_shifts`); a cycle's prescribed gears are
driven as the schedule gives them.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import pandas as pd

from . import shift
from .physics import battery
from .physics.vector import flat
from .topologies.base import Operation, balance_residual, reasons

COLUMNS = {
    "time [s]": None, "speed [m/s]": None, "fuel_rate [g/s]": "fuel_rate_g_s", "engine_on [-]": "engine_on",
    "engine_speed [rad/s]": "engine_speed_rad_s", "engine_torque [N m]": "engine_torque_Nm",
    "motor_speed [rad/s]": "motor_speed_rad_s", "motor_torque [N m]": "motor_torque_Nm",
    "generator_speed [rad/s]": "generator_speed_rad_s", "generator_torque [N m]": "generator_torque_Nm",
    "battery_discharge_power [W]": "bus_power_W", "battery_current [A]": "battery_current_A",
    "battery_voltage [V]": "battery_voltage_V", "soc [-]": "soc", "gear [-]": "gear", "ratio [-]": "ratio",
    "wheel_power [W]": "wheel_power_W", "friction_brake_power [W]": "friction_brake_power_W",
    "driveline_kinetic_power [W]": "driveline_kinetic_W", "geared_inertia [kg m^2]": "geared_inertia_kgm2",
}

_BATTERY_FIELDS = ("soc", "soc_next", "battery_current_A", "battery_voltage_V", "battery_loss_W",
                   "battery_chemical_power_W", "battery_stored_power_W", "battery_coulombic_loss_W")

ENERGY_TERMS = ("fuel_power_W", "battery_stored_power_W", "battery_chemical_power_W", "wheel_power_W",
                "driveline_kinetic_W", "friction_brake_power_W", "aux_power_W", "engine_loss_W", "motor_loss_W",
                "generator_loss_W", "transmission_loss_W", "clutch_loss_W", "battery_loss_W",
                "battery_coulombic_loss_W", "engine_start_loss_W")


@dataclass(frozen=True)
class Trajectory:
    """A control trajectory evaluated on the backward model.

    Attributes
    ----------
    operation : Operation
        Per-interval operating points (arrays of length ``n_steps``), battery included.
    dt_s : numpy.ndarray
        Interval lengths [s].
    soc : numpy.ndarray
        SOC at every sample (length ``n_steps + 1``).
    shifts : int
        Intervals booked as a shift of a manual gearbox's gear, the strategy's or the shift
        rule's (:mod:`models.shift`; not a cycle's prescribed gears).
    open_share : numpy.ndarray or None
        Per interval, the share of it with the clutch open for such a shift (0 elsewhere, and
        where a forced shift keeps the traction, :func:`models.shift.quick`; None: all 0).
    """

    operation: Operation
    dt_s: np.ndarray
    time_s: np.ndarray
    speed_mps: np.ndarray
    soc: np.ndarray
    shifts: int = 0
    open_share: np.ndarray | None = None

    def __post_init__(self):
        if self.open_share is None:
            object.__setattr__(self, "open_share", np.zeros(np.size(self.dt_s)))

    @property
    def fuel_g(self) -> float:
        return float(np.sum(self.operation.fuel_rate_g_s * self.dt_s))

    @property
    def feasible(self) -> bool:
        return bool(np.all(self.operation.infeasible == 0))

    def violations(self) -> list[str]:
        """One line per infeasible interval: time and reasons."""
        bad = np.flatnonzero(self.operation.infeasible)
        return [f"t = {self.time_s[k]:g} s: {', '.join(reasons(self.operation.infeasible[k]))}" for k in bad]

    def energy(self) -> dict:
        """Energy of each term over the trajectory [J] and the relative balance error.

        Keys are the :data:`ENERGY_TERMS` with ``_W`` replaced by ``_J``, plus
        ``residual_J`` (fuel + battery stored - wheel - the geared parts' kinetic energy
        ``driveline_kinetic_J`` - brakes - aux - losses, the battery's resistive and coulombic
        losses included) and ``relative_residual`` (residual over
        fuel + |battery| + positive wheel energy). ``battery_stored_power_J`` is the net
        stored energy taken from the battery (> 0 depleted); it equals
        ``3600 Q sum V_oc(SOC_k) (SOC_k - SOC_k+1)``.
        """
        op = self.operation
        out = {t.replace("_W", "_J"): float(np.sum(np.asarray(getattr(op, t)) * self.dt_s)) for t in ENERGY_TERMS}
        res = float(np.sum(balance_residual(op) * self.dt_s))
        scale = out["fuel_power_J"] + abs(out["battery_stored_power_J"]) + float(
            np.sum(np.maximum(op.wheel_power_W, 0) * self.dt_s))
        out["residual_J"] = res
        out["relative_residual"] = res / scale if scale > 0 else 0.0
        return out

    def to_frame(self) -> pd.DataFrame:
        """Time series per interval, units in the column names."""
        op = self.operation
        data = {"time [s]": self.time_s, "speed [m/s]": self.speed_mps}
        for col, f in COLUMNS.items():
            if f is not None:
                data[col] = np.asarray(getattr(op, f))
        return pd.DataFrame(data)


def _book_shifts(pt, demand, ctrl, op, k, forced):
    """``(op, open share)``: ``op`` with the intervals ``k`` (those that start with a change of
    the engaged gear) evaluated as shifts into the gear of ``op`` (:func:`models.shift.evaluate`;
    ``forced`` per interval of ``k``: the shift cannot be put off), and per interval the share
    of it with the clutch open."""
    share = np.zeros(np.size(op.fuel_rate_g_s))
    if not k.size:
        return op, share
    controls = {n: v[k] for n, v in ctrl.items()}
    controls["gear"] = np.asarray(op.gear)[k]
    part, share[k] = shift.evaluate(pt, demand[k], controls, forced, with_share=True)
    values = {}
    for f in fields(Operation):
        a = getattr(op, f.name)
        if a is not None:
            a = np.array(a)
            a[k] = getattr(part, f.name)
        values[f.name] = a
    return Operation(**values), share


def evaluate_trajectory(vehicle, cycle_or_demand, controls: dict | None = None, soc_init: float = 0.6) -> Trajectory:
    """Evaluate per-interval controls on the backward model.

    Parameters
    ----------
    vehicle : models.Vehicle
    cycle_or_demand : cycles.Cycle or models.topologies.Demand
    controls : dict of str to array_like, optional
        One value per interval for each control (scalars broadcast).
    soc_init : float
        SOC at the start [-].

    Returns
    -------
    Trajectory
    """
    pt = vehicle.powertrain
    demand = cycle_or_demand if hasattr(cycle_or_demand, "steps") else pt.demand(cycle_or_demand)
    n = demand.n_steps
    ctrl = {k: np.broadcast_to(np.asarray(v), (n,)) for k, v in (controls or {}).items()}
    op = pt.evaluate(demand.steps, ctrl)
    shifted, forced = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    if "gear" in ctrl and pt.gear_ratios.size:  # a chosen gear: its changes through the clutch
        shifted = shift.shifts(op.gear)
        forced[1:] = shift.forced(pt, demand.steps.wheel_speed_rad_s[1:], np.asarray(op.gear)[:-1])
    elif demand.rule_shifts is not None:  # the shift rule's
        shifted, forced = demand.rule_shifts != shift.NO_SHIFT, demand.rule_shifts == shift.FORCED
    k = np.flatnonzero(shifted)
    op, open_share = _book_shifts(pt, demand, ctrl, op, k, forced[k])
    dt = np.asarray(demand.steps.dt_s, dtype=float)
    on = np.asarray(op.engine_on, bool)
    start_W = np.where(on & ~np.concatenate([[False], on[:-1]]), pt.start_power_W(demand.steps), 0.0)
    op = replace(op, bus_power_W=np.asarray(op.bus_power_W, float) + start_W, engine_start_loss_W=start_W)
    if pt.battery is None:
        s = pt.step_battery(op, soc_init, dt)
        soc = np.full(n + 1, float(soc_init))
        parts = {k: np.asarray(getattr(s, k)) for k in _BATTERY_FIELDS}
        flags = np.asarray(s.infeasible)
    else:
        soc = np.empty(n + 1)
        names = ("battery_current_A", "battery_voltage_V", "soc_next", "battery_loss_W", "battery_chemical_power_W",
                 "battery_stored_power_W", "battery_coulombic_loss_W")
        parts = {k: np.empty(n) for k in names}
        battery_flags = np.zeros(n, dtype=np.int64)
        battery.trajectory(pt.battery.record, float(soc_init), flat(op.bus_power_W), flat(dt), soc,
                           *(parts[k] for k in names), battery_flags)
        parts["soc"] = soc[:-1].copy()
        flags = np.asarray(op.infeasible).astype(np.int64) | battery_flags
    values = {f.name: getattr(op, f.name) for f in fields(Operation)}
    values.update(parts)
    values["infeasible"] = flags
    return Trajectory(operation=Operation(**values), dt_s=dt, time_s=np.asarray(demand.steps.time_s),
                      speed_mps=np.asarray(demand.steps.speed_mps), soc=soc, shifts=int(np.sum(shifted)),
                      open_share=open_share)
