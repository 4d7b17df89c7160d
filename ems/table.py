"""The SOC-independent part of the backward model on a control grid, for every step.

For the hybrids the stage fuel and the DC-bus power depend on the control (and the cycle
step) only; the SOC enters only through the battery. Dynamic programming and ECMS
therefore evaluate the powertrain once per (step, control) pair and then only the battery
over the SOC values; this table holds that first part:

    fuel_g[k, j]       fuel over step k with control j [g]
    bus_power_W[k, j]  battery terminal power (> 0 discharging) [W]
    infeasible[k, j]   bit mask of :class:`models.Infeasible` reasons (0 = feasible)
    engine_on[k, j]    engine fuelled / running

Controls are the grid the topology decides on (``Powertrain.decision_grid(n)``: its default
grid, or, for a manual parallel hybrid, engine loads from 0 to full load, in every gear
unless the cycle prescribes the gears),
one column per value or combination; ``decisions=False`` takes the default grid of the engine
(genset) power alone (``Powertrain.control_grid(n)``, what the rule-based strategies use). A
vehicle with nothing to control (the conventional car) has a single column.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from models.topologies.base import StepDemand

CHUNK_PAIRS = 400_000  # (step, control) pairs per evaluate call: bounds the memory


@dataclass(frozen=True)
class ControlTable:
    """Per-step, per-control powertrain results (see the module docstring)."""

    controls: dict
    fuel_g: np.ndarray
    bus_power_W: np.ndarray
    infeasible: np.ndarray
    engine_on: np.ndarray
    dt_s: np.ndarray

    @property
    def n_controls(self) -> int:
        return self.fuel_g.shape[1]

    def control(self, j) -> dict:
        """Control values of column(s) ``j``."""
        return {n: np.asarray(v)[j] for n, v in self.controls.items()}

    @classmethod
    def build(cls, problem, control_points: int, decisions: bool = True) -> ControlTable:
        """Evaluate the powertrain of ``problem.vehicle`` on its grid of ``control_points``
        values per control (module docstring), for every step of ``problem.cycle``."""
        pt = problem.vehicle.powertrain
        demand = problem.demand
        raw = (pt.decision_grid(control_points, not demand.gear_schedule) if decisions
               else pt.control_grid(control_points))
        grid = {n: np.ravel(np.asarray(v, dtype=float)) for n, v in raw.items()}
        n_u = next(iter(grid.values())).size if grid else 1
        n = demand.n_steps
        out = {k: np.empty((n, n_u), dtype=t) for k, t in
               (("fuel_g", float), ("bus_power_W", float), ("infeasible", np.int64), ("engine_on", bool))}
        rows = max(1, CHUNK_PAIRS // n_u)
        dt = np.asarray(demand.steps.dt_s, dtype=float)
        for a in range(0, n, rows):
            idx = np.arange(a, min(n, a + rows))
            s = demand[idx]
            s = StepDemand(**{f.name: np.asarray(getattr(s, f.name))[:, None] for f in fields(StepDemand)})
            op = pt.evaluate(s, {k: v[None, :] for k, v in grid.items()})
            shape = (idx.size, n_u)
            out["fuel_g"][idx] = np.broadcast_to(op.fuel_rate_g_s, shape) * dt[idx, None]
            out["bus_power_W"][idx] = np.broadcast_to(op.bus_power_W, shape)
            out["infeasible"][idx] = np.broadcast_to(op.infeasible, shape)
            out["engine_on"][idx] = np.broadcast_to(op.engine_on, shape)
        for v in out.values():
            v.flags.writeable = False
        return cls(controls=grid, dt_s=dt, **out)
