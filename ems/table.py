"""The SOC-independent part of the backward model on a control grid, for every step.

For the hybrids the stage fuel and the DC-bus power depend on the control (and the cycle
step) only; the SOC enters only through the battery. Dynamic programming and ECMS
therefore evaluate the powertrain once per (step, control) pair and then only the battery
over the SOC values; this table holds that first part:

    fuel_g[k, j]       fuel over step k with control j [g]
    bus_power_W[k, j]  battery terminal power (> 0 discharging) [W]
    infeasible[k, j]   bit mask of :class:`models.Infeasible` reasons (0 = feasible)
    engine_on[k, j]    engine fuelled / running

and, for a problem with the engine's warm-up (``Problem.warm_up``, :mod:`ems.cold_start`), the
engine's speed and torque ``engine_speed_rad_s[k, j]``, ``engine_torque_Nm[k, j]``, from which
the warm-up's fuel is computed (None otherwise).

Controls are the grid the topology decides on (``Powertrain.decision_grid(n)``: its default
grid, or, for a manual parallel hybrid, engine loads from 0 to full load, in every gear
unless the cycle prescribes the gears),
one column per value or combination, and, for a vehicle with a battery, each again with the
friction brakes taking a share of the braking (``friction_brake_share``,
:func:`models.topologies.base.with_brake_shares`: regeneration is a decision, not forced to
its limit); ``decisions=False`` takes the default grid of the engine
(genset) power alone (``Powertrain.control_grid(n)``, what the rule-based strategies use). A
vehicle with nothing to control (the conventional car) has a single column.

A manual gearbox in the shift rule's gears (the gear no control) shifts them through its
clutch: the rows of an interval that starts with a change of them are the shift's
(:mod:`models.shift`, :attr:`ControlTable.open_share`), as the trajectory books them.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numpy as np

from models import shift
from models.topologies.base import BRAKE_SHARE, StepDemand, parent_columns, with_brake_shares

CHUNK_PAIRS = 400_000  # (step, control) pairs per evaluate call: bounds the memory
#: a bit beyond every :class:`models.Infeasible` reason: "repeats an earlier control of the
#: step" (:attr:`ControlTable.distinct`), for loops that skip what is flagged
REPEATED = 1 << 40
#: controls that choose how a decision is carried out (the engine speed on equivalent fuel,
#: the friction brakes' share), not what: a column at 0 in them is its columns' parent
INNER_CHOICES = (BRAKE_SHARE, "speed_equivalence")


@dataclass(frozen=True)
class ControlTable:
    """Per-step, per-control powertrain results (see the module docstring)."""

    controls: dict
    fuel_g: np.ndarray
    bus_power_W: np.ndarray
    infeasible: np.ndarray
    engine_on: np.ndarray
    dt_s: np.ndarray
    engine_speed_rad_s: np.ndarray | None = None
    engine_torque_Nm: np.ndarray | None = None
    #: where the gear is a control of a manual gearbox: ``fuel_g``, ``bus_power_W``,
    #: ``infeasible`` and ``engine_on`` of every (step, control) pair in an interval that
    #: starts with a shift into the control's gear (:mod:`models.shift`; the pairs at rest as
    #: without one), ``moving`` per step (the wheels turn: a gear engages) and ``forced`` per
    #: step and gear engaged before (0..n: a shift out of it cannot be put off,
    #: :func:`models.shift.forced`); None otherwise
    shift: dict | None = None
    #: in the shift rule's gears (:attr:`models.topologies.Demand.rule_shifts`): per (step,
    #: control), the share of the interval with the clutch open (the rows of an interval that
    #: starts with a shift of the rule's gear are the shift's, :func:`_rule_shifts`); None
    #: where no interval does
    open_share: np.ndarray | None = None

    @property
    def n_controls(self) -> int:
        return self.fuel_g.shape[1]

    @functools.cached_property
    def distinct(self) -> np.ndarray:
        """``(steps, controls)`` bool: False where a control repeats, to the bit (fuel, bus
        power, engine state, flags), its parent column at the same step (:attr:`parents`): a
        brake share where the wheels do not brake, an equivalence factor that picks the
        least-fuel speed. Such a column can change no optimum (a chain of repeats ends at a
        column without inner choices, which is kept); dynamic programming and ECMS skip it."""
        parent = self.parents
        child = np.flatnonzero(parent != np.arange(parent.size))
        out = np.ones(self.fuel_g.shape, dtype=bool)
        if child.size:
            p = parent[child]
            same = np.ones((self.fuel_g.shape[0], child.size), dtype=bool)
            for a in (self.fuel_g, self.bus_power_W, self.engine_on, self.infeasible):
                x, y = a[:, child], a[:, p]
                same &= (x == y) | ((x != x) & (y != y))  # NaN repeats NaN
            out[:, child] = ~same
        return out

    @functools.cached_property
    def parents(self) -> np.ndarray:
        """Per control, its parent column: the same controls with the first non-zero inner
        choice of :data:`INNER_CHOICES` set to 0 (a brake-share column's parent has the same
        engine speed choice; an equivalence column's is at the least-fuel speed); itself
        where it has no inner choice or no such column exists
        (:func:`models.topologies.base.parent_columns`)."""
        return parent_columns(self.controls, INNER_CHOICES)

    @functools.cached_property
    def skip_flags(self) -> np.ndarray:
        """``infeasible`` with :data:`REPEATED` set where a column repeats an earlier one of its
        step (:attr:`distinct`): what a loop over the controls may skip (ECMS); read-only."""
        out = np.where(self.distinct, self.infeasible, self.infeasible | REPEATED)
        out.flags.writeable = False
        return out

    @functools.cached_property
    def kernel_inputs(self) -> tuple:
        """``(fuel_g, bus_power_W, skip_flags, engine_on)`` as contiguous writeable copies,
        made once per table: what the compiled ECMS loops read (one compiled signature for
        every table; the loops do not write into them)."""
        return (np.array(self.fuel_g, dtype=float), np.array(self.bus_power_W, dtype=float),
                np.array(self.skip_flags, dtype=np.int64), np.array(self.engine_on, dtype=np.bool_))

    @functools.cached_property
    def quick(self) -> np.ndarray:
        """``(steps, controls)``: where a forced shift into a control's gear keeps the traction
        (:func:`models.shift.keeps_traction` of its shift and its own row); read-only."""
        out = shift.keeps_traction(self.shift["infeasible"], self.infeasible)
        out.flags.writeable = False
        return out

    @functools.cached_property
    def shift_inputs(self) -> tuple:
        """``(fuel_g, bus_power_W, skip_flags, engine_on, gear, moving, forced, quick)``:
        :attr:`kernel_inputs` of the :attr:`shift` rows, each control's gear, per step whether
        the wheels turn, :attr:`shift` ``forced`` and :attr:`quick`; without shift rows the
        :attr:`kernel_inputs` themselves, gear 0 and no step moving (no control ever shifts)."""
        n, n_u = self.fuel_g.shape
        if self.shift is None:
            return (*self.kernel_inputs, np.zeros(n_u, np.int64), np.zeros(n, np.bool_), np.zeros((n, 1), np.bool_),
                    np.zeros((n, n_u), np.bool_))
        sh = self.shift
        flags = np.where(self.distinct, sh["infeasible"], sh["infeasible"] | REPEATED)
        gear = np.rint(np.asarray(self.controls["gear"], dtype=float)).astype(np.int64)
        return (np.array(sh["fuel_g"], dtype=float), np.array(sh["bus_power_W"], dtype=float),
                np.array(flags, dtype=np.int64), np.array(sh["engine_on"], dtype=np.bool_), gear,
                np.array(sh["moving"], dtype=np.bool_), np.array(sh["forced"], dtype=np.bool_),
                np.array(self.quick, dtype=np.bool_))

    def __getstate__(self):  # the derived arrays are rebuilt on demand, not pickled
        return {k: v for k, v in self.__dict__.items() if k not in ("distinct", "parents", "skip_flags",
                                                                     "kernel_inputs", "shift_inputs", "quick")}

    def control(self, j) -> dict:
        """Control values of column(s) ``j``."""
        return {n: np.asarray(v)[j] for n, v in self.controls.items()}

    @classmethod
    def build(cls, problem, control_points: int, decisions: bool = True, equivalences=None,
              gears: bool = True) -> ControlTable:
        """Evaluate the powertrain of ``problem.vehicle`` on its grid of ``control_points``
        values per control (module docstring; ``equivalences``: the factors of the engine
        speed's choice, :meth:`models.topologies.Powertrain.decision_grid`; ``gears=False``: a
        manual gearbox in the shift rule's gears), for every step of
        ``problem.cycle``. A brake-share column is evaluated only where the wheels brake;
        elsewhere it repeats its share-0 column (:func:`models.topologies.base.brake_split`
        leaves driving torques alone)."""
        pt = problem.vehicle.powertrain
        demand = problem.demand
        raw = (pt.decision_grid(control_points, gears and not demand.gear_schedule, equivalences) if decisions
               else pt.control_grid(control_points))
        grid = {n: np.ravel(np.asarray(v, dtype=float)) for n, v in raw.items()}
        n_b = next(iter(grid.values())).size if grid else 1
        n = demand.n_steps
        dt = np.asarray(demand.steps.dt_s, dtype=float)
        point = getattr(problem, "warm_up", None) is not None
        base = _evaluate_rows(pt.evaluate, demand, np.arange(n), grid, n_b, point)
        if not (decisions and problem.vehicle.battery is not None and grid):
            share = _rule_shifts(pt, demand, base, grid, point)
            return cls._frozen(grid, dt, _electric_request(problem, base), open_share=share)
        full = with_brake_shares(grid)
        out = _with_brake_shares(pt.evaluate, demand, np.arange(n), base, grid, full, point)
        share = None if "gear" in grid else _rule_shifts(pt, demand, out, full, point)
        shift_rows = None
        if "gear" in grid and pt.gear_ratios.size:  # the chosen gear of a manual gearbox: its shifts
            moving = np.flatnonzero(np.asarray(demand.steps.wheel_speed_rad_s, dtype=float) > 0)
            evaluate = functools.partial(shift.evaluate, pt)
            shift_rows = {k: np.array(v) for k, v in out.items()}
            moved = _with_brake_shares(evaluate, demand, moving, _evaluate_rows(evaluate, demand, moving, grid, n_b,
                                                                                  point), grid, full, point)
            for k, v in moved.items():
                shift_rows[k][moving] = v
            shift_rows = _electric_request(problem, shift_rows)
            w = np.asarray(demand.steps.wheel_speed_rad_s, dtype=float)
            shift_rows["moving"] = w > 0
            shift_rows["forced"] = shift.forced(pt, w[:, None], np.arange(pt.gear_ratios.size + 1)[None, :])
            for v in shift_rows.values():
                v.flags.writeable = False
        return cls._frozen(full, dt, _electric_request(problem, out), shift_rows, share)

    @classmethod
    def _frozen(cls, grid, dt, out, shift_rows=None, open_share=None) -> ControlTable:
        for v in (*out.values(), *(() if open_share is None else (open_share,))):
            v.flags.writeable = False
        return cls(controls=grid, dt_s=dt, shift=shift_rows, open_share=open_share, **out)

    def rows(self, k: int, shifted=None, forced: bool = False) -> tuple:
        """``(fuel_g, bus_power_W, infeasible, engine_on, quick)`` of step ``k``, each control's
        from :attr:`shift` where ``shifted`` (a bool per control) is set, and, for a ``forced``
        shift, from its own row where only that is feasible (``quick``, per control;
        :func:`models.shift.quick`)."""
        base = (self.fuel_g[k], self.bus_power_W[k], self.infeasible[k], self.engine_on[k])
        none = np.zeros(self.n_controls, dtype=bool)
        if shifted is None or self.shift is None or not np.any(shifted):
            return (*base, none)
        names = ("fuel_g", "bus_power_W", "infeasible", "engine_on")
        use = shifted & (self.quick[k] if forced else none)
        return (*(np.where(shifted & ~use, self.shift[n][k], b) for n, b in zip(names, base)), use)


def _electric_request(problem, out: dict) -> dict:
    """``out`` with the controls the driver's electric-mode button forbids flagged
    :data:`ems.electric.ELECTRIC_REQUEST` in the steps where it is pressed
    (:func:`ems.electric.forbidden` at the battery's table limits)."""
    steps = problem.electric_steps
    if steps is None or problem.vehicle.battery is None or not np.any(steps):
        return out
    from .electric import ELECTRIC_REQUEST, forbidden, table_limits

    k = np.flatnonzero(steps)
    ban = forbidden(out["engine_on"][k], out["infeasible"][k], out["bus_power_W"][k],
                    *table_limits(problem.vehicle.battery))
    out["infeasible"][k] = np.where(ban, out["infeasible"][k] | ELECTRIC_REQUEST, out["infeasible"][k])
    return out


def _rule_shifts(pt, demand, out, grid, point):
    """The open share per (step, control) (:attr:`ControlTable.open_share`; None where no
    interval starts with a shift of the shift rule's gear), with the rows ``out`` of
    ``grid`` at those intervals replaced, in place, by the shift's (:func:`models.shift.evaluate`
    into the interval's gear; where the shift cannot be put off, its own row where only that is
    feasible, :func:`models.shift.quick`): what the trajectory books there."""
    rule = demand.rule_shifts
    if rule is None or not np.any(rule):
        return None
    k = np.flatnonzero(rule)
    n_u = next(iter(grid.values())).size if grid else 1
    rows = _evaluate_rows(lambda s, c: shift.evaluate(pt, s, {**c, "gear": s.gear}), demand, k, grid, n_u, point)
    use = (rule[k] == shift.FORCED)[:, None] & shift.keeps_traction(rows["infeasible"], out["infeasible"][k])
    for name, v in rows.items():
        out[name][k] = np.where(use, out[name][k], v)
    share = np.zeros(out["fuel_g"].shape)
    share[k] = np.where(use, 0.0, shift.open_fraction(np.asarray(demand.steps.dt_s, dtype=float)[k])[:, None])
    return share


def _with_brake_shares(evaluate, demand, steps, base, grid, full, point) -> dict:
    """The rows ``base`` of ``grid`` at ``steps`` tiled over the brake shares of ``full``
    (:func:`models.topologies.base.with_brake_shares`), each share's columns evaluated (by
    ``evaluate``) where the wheels brake."""
    n_b = next(iter(grid.values())).size
    reps = full[BRAKE_SHARE].size // n_b
    out = {k: np.tile(v, (1, reps)) for k, v in base.items()}
    braking = np.flatnonzero(np.asarray(demand.steps.wheel_torque_Nm, dtype=float)[steps] < 0)
    for r in range(1, reps):
        cols = slice(r * n_b, (r + 1) * n_b)
        part = _evaluate_rows(evaluate, demand, steps[braking], {k: v[cols] for k, v in full.items()}, n_b, point)
        for k, v in part.items():
            out[k][braking, cols] = v
    return out


def _evaluate_rows(evaluate, demand, steps, grid, n_u, engine_point=False) -> dict:
    """Fuel [g], bus power, flags and engine state of every control of ``grid`` (``n_u``
    columns) at the steps ``steps`` of ``demand``, by ``evaluate`` (``Powertrain.evaluate``
    or a shift's, :func:`models.shift.evaluate`): arrays ``(len(steps), n_u)``; with
    ``engine_point``, the engine's speed and torque too."""
    names = (("fuel_g", float), ("bus_power_W", float), ("infeasible", np.int64), ("engine_on", bool))
    if engine_point:
        names += (("engine_speed_rad_s", float), ("engine_torque_Nm", float))
    out = {k: np.empty((steps.size, n_u), dtype=t) for k, t in names}
    rows = max(1, CHUNK_PAIRS // n_u)
    dt = np.asarray(demand.steps.dt_s, dtype=float)
    for a in range(0, steps.size, rows):
        pos = np.arange(a, min(steps.size, a + rows))
        idx = steps[pos]
        s = demand[idx]
        s = StepDemand(**{f.name: np.asarray(getattr(s, f.name))[:, None] for f in fields(StepDemand)})
        op = evaluate(s, {k: v[None, :] for k, v in grid.items()})
        shape = (idx.size, n_u)
        out["fuel_g"][pos] = np.broadcast_to(op.fuel_rate_g_s, shape) * dt[idx, None]
        out["bus_power_W"][pos] = np.broadcast_to(op.bus_power_W, shape)
        out["infeasible"][pos] = np.broadcast_to(op.infeasible, shape)
        out["engine_on"][pos] = np.broadcast_to(op.engine_on, shape)
        if engine_point:
            out["engine_speed_rad_s"][pos] = np.broadcast_to(op.engine_speed_rad_s, shape)
            out["engine_torque_Nm"][pos] = np.broadcast_to(op.engine_torque_Nm, shape)
    return out
