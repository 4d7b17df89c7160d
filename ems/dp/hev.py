"""Dynamic programming for the HEV problem: ``ems.DynamicProgramming`` (registry ``"dp"``).

State: the battery SOC on a uniform grid over the battery's SOC window (``soc_points``),
plus, where engine starts cost fuel or energy, a minimum on-time is set or the engine's
restarts are restricted, the engine mode (off, on for 1..n_on steps, or held off after a stop
for 1..n_off - 1 steps: :mod:`ems.dp.kernels`). Controls: the topology's decision grid (``control_points``
values per control, :meth:`models.topologies.Powertrain.decision_grid`, with the friction
brakes' share: :class:`ems.table.ControlTable`). Stage cost: fuel [g]
over the step, plus ``start_penalty_g`` per engine start from rest (where the unfuelled
engine already turns, turning it on only refuels it: :attr:`ems.Problem.starts_from_rest`);
a start also draws the engine's start energy from the battery in its step
(:meth:`models.topologies.Powertrain.start_power_W`), as the result's books have both.
The engine restart restriction (:mod:`ems.restart`): its minimum off-time as the held
modes; its starts per km by Lagrangian relaxation, a price per start from rest added to the
start penalty and raised by bisection (:meth:`DynamicProgramming._optimal`) until the
trajectory's starts are within the budget (``info["start_price [g]"]``), with the dual bound
on the optimum under the budget and the gap to it (``info["start_budget_gap [%]"]``).
Final constraint: the problem's final SOC window, treated with boundary lines
(:mod:`ems.dp.core`), one pair per engine mode: from the off mode the
extreme move that starts the engine pays the start energy, from an on mode it does not, and
a mode that may not switch off (the minimum on-time) has only the engine's controls.

Fast path (the HEV structure): fuel and battery terminal power depend on the (step,
control) pair only, not on the SOC, so the powertrain is evaluated once per pair
(:class:`ems.table.ControlTable`); the recursion then only steps the battery (the exact
:meth:`models.Battery.step` equations) for every (SOC, control) pair, in a compiled kernel
(:mod:`ems.dp.kernels`). ``backend="numpy"`` runs the same problem through the generic
numpy core (:func:`ems.dp.solve`) instead: the reference the kernel is tested against and
the baseline of ``benchmarks/dp_throughput.py``.

The forward pass simulates the optimal policy on the exact SOC: at every step the exact
battery step for all controls and a one-step look-ahead on the interpolated cost-to-go;
:meth:`DynamicProgramming.controller` does the same on a measured state and demand.

The gear as a state (:mod:`ems.dp.gears`): for a manual gearbox whose gear DP chooses (the
Insight), where a gear change costs its shift (:mod:`models.shift`), the modes are the
engine modes times the gear engaged before (0 at rest, 1..n), ``info["gear_states"]``.

Grid cells: ``Result.summary()["grid_cells_nominal"]`` = steps x SOC points x engine modes
x gear states x controls; ``"grid_cells"`` = the (state, control) pairs the backward pass really evaluated
(the compiled path skips SOC points outside the boundary lines, from which the final window
cannot be reached, controls the powertrain table marks infeasible and controls that repeat
an earlier control of the step exactly (:attr:`ems.table.ControlTable.distinct`); the numpy
path evaluates every pair).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numba
import numpy as np

from models import shift
from models.physics.battery import soc_next_row
from models.physics.point import O_BUS, O_FLAGS, O_FUEL, O_ON
from models.settings import check_value

from ..base import Plan, Strategy, check_setting, fixed_policy, no_control
from ..electric import bans, forbidden
from ..errors import SettingsError
from ..registry import register
from ..restart import count_starts, off_steps, start_budget
from . import core, gears


@functools.lru_cache(maxsize=64)
def _transitions(n_on: int, n_off: int, free: bool):
    from .kernels import transitions

    return transitions(n_on, n_off, free)


@dataclass
class DPTables:
    """Everything a solved HEV DP carries: grids, cost-to-go, boundary lines."""

    table: object
    soc_grid: np.ndarray
    cost_to_go: np.ndarray  # (n_steps + 1, n_modes, n_soc), +inf where infeasible
    boundary: core.Boundary | None
    n_on: int
    start_penalty_g: np.ndarray  # fuel per start in each step [g] (0 where the engine already turns)
    cells: int
    extended: np.ndarray | None = None  # compiled path: J_k extended by the boundary lines, BIG for inf
    start_power_W: np.ndarray | None = None  # bus power of a start per step [W] (None: no engine state)
    n_off: int = 1  # steps the engine stays off before a start from rest (ems.restart.off_steps)
    free: np.ndarray | None = None  # per step: a start is unrestricted there (not from rest)
    @property
    def n_gears(self) -> int:
        """The gear as a state (:mod:`ems.dp.gears`): gears 1..n_gears and 0 (at rest), the
        modes ``gear * n_engine_modes + engine mode``; 0: no gear state."""
        return gears.n_gears(self.table)

    @functools.cached_property
    def gear_of(self) -> np.ndarray:
        """Per control, its gear (the gear state)."""
        return gears.gear_columns(self.table)

    @property
    def moving(self) -> np.ndarray:
        """Per step, whether the wheels turn (a gear engages)."""
        return self.table.shift["moving"]

    @property
    def forced(self) -> np.ndarray:
        """Per step and gear before, whether a shift out of it is forced (:func:`models.shift.forced`)."""
        return self.table.shift["forced"]

    @property
    def n_engine_modes(self) -> int:
        return self.n_modes // (self.n_gears + 1)

    def counts_starts(self, mode: int) -> bool:
        """Whether a control that runs the engine starts it from mode ``mode`` (and draws the
        start energy): the engine's off mode of a DP with an engine state."""
        return self.n_engine_modes > 1 and mode % self.n_engine_modes == 0 and self.start_power_W is not None

    def targets(self, k: int) -> np.ndarray:
        """Per control of step ``k``, the gear state it leads to: its gear, 0 at rest (all
        zeros without a gear state)."""
        if not self.n_gears:
            return np.zeros(self.table.n_controls, int)
        return self.gear_of if self.moving[k] else np.zeros(self.table.n_controls, int)

    def shifted(self, k: int, mode: int) -> np.ndarray | None:
        """Per control of step ``k``, whether it shifts from the gear of mode ``mode`` (its
        rows those of :attr:`ems.table.ControlTable.shift`); None without a gear state."""
        if not self.n_gears:
            return None
        g = mode // self.n_engine_modes
        return (self.gear_of != g) & (g > 0) & bool(self.moving[k])

    def start_bus(self, mode: int, bus, on, start_W: float):
        """Bus power of each control from engine mode ``mode``: ``bus`` plus the start power
        ``start_W`` [W] where the control starts the engine."""
        if not self.counts_starts(mode) or start_W == 0:
            return bus
        return np.asarray(bus, float) + start_W * np.asarray(on, bool)

    @property
    def n_modes(self) -> int:
        return self.cost_to_go.shape[1]

    def next_mode(self, k: int, mode: int, on: np.ndarray):
        """Next mode for each control of step ``k`` (-1 where not allowed) and the start
        flags (:func:`ems.dp.kernels.transitions`; the gear state: :meth:`targets`)."""
        on = np.asarray(on, bool)
        n_e = self.n_engine_modes
        offset = self.targets(k) * n_e if self.n_gears else 0  # (the gear state's block of modes)
        if n_e == 1:
            return np.zeros(on.shape, int) + offset, np.zeros(on.shape, bool)
        free = bool(self.free[k]) if self.free is not None else False
        nxt, started = _transitions(max(self.n_on, 1), self.n_off, free)
        e = mode % n_e
        to = np.where(on, nxt[e, 1], nxt[e, 0])
        return np.where(to >= 0, to + offset, -1), np.where(on, started[e, 1], started[e, 0])

    def recovery(self, k: int, mode: int, soc_next, fuel_g, feasible, on) -> np.ndarray:
        """Cost of each control at step ``k`` for a state the cost-to-go has no finite value
        for (a closed loop that has drifted off the plan): the distance [-] of its next SOC
        from the SOC range where ``J_{k+1}`` of its next mode is finite, then its fuel
        (``+inf`` where infeasible or not allowed)."""
        nxt, _ = self.next_mode(k, mode, on)
        x = np.asarray(soc_next, float)
        cost = np.full(np.shape(fuel_g), np.inf)
        for m in np.unique(nxt[nxt >= 0]):
            finite = np.flatnonzero(np.isfinite(self.cost_to_go[k + 1, m]))
            sel = (nxt == m) & np.asarray(feasible, bool)
            if finite.size == 0 or not np.any(sel):
                continue
            lo, hi = self.soc_grid[finite[0]], self.soc_grid[finite[-1]]
            dist = np.maximum(lo - x[sel], 0.0) + np.maximum(x[sel] - hi, 0.0)
            cost[sel] = dist * 1e6 + np.asarray(fuel_g, float)[sel]
        return cost

    def lookahead(self, k: int, mode: int, soc_next, fuel_g, feasible, on) -> np.ndarray:
        """Cost of each candidate control at step ``k``: its fuel (+ start penalty) plus the
        interpolated cost-to-go at its exact next SOC (``+inf`` where infeasible); compiled
        (:func:`ems.dp.kernels.lookahead_row`, the forward pass's) where the backward pass was,
        per gear state led to where there is one."""
        if self.extended is None:
            return self._lookahead_numpy(k, mode, soc_next, fuel_g, feasible, on)
        if not self.n_gears:
            return self._lookahead_compiled(k, mode, soc_next, fuel_g, feasible, on)
        n_e, to = self.n_engine_modes, self.targets(k)
        cost = np.full(np.shape(fuel_g), np.inf)
        for g in np.unique(to):
            sel = to == g
            c = self._lookahead_compiled(k, mode % n_e, soc_next, fuel_g, np.asarray(feasible, bool) & sel, on,
                                         slice(g * n_e, (g + 1) * n_e))
            cost[sel] = c[sel]
        return cost

    def _lookahead_numpy(self, k, mode, soc_next, fuel_g, feasible, on) -> np.ndarray:
        """:meth:`lookahead` on the cost-to-go and the boundary lines (:func:`ems.dp.core.interp_boundary`)."""
        nxt, started = self.next_mode(k, mode, on)
        cost = np.full(np.shape(fuel_g), np.inf)
        b = self.boundary
        for m in np.unique(nxt[nxt >= 0]):
            sel = (nxt == m) & feasible
            if not np.any(sel):
                continue
            if b is not None:
                jn = core.interp_boundary(soc_next[sel], self.soc_grid, self.cost_to_go[k + 1, m], b.lo[k + 1, m],
                                          b.cost_lo[k + 1, m], b.hi[k + 1, m], b.cost_hi[k + 1, m])
            else:
                jn = core.interp_inf(soc_next[sel], self.soc_grid, self.cost_to_go[k + 1, m])
            cost[sel] = fuel_g[sel] + np.where(started[sel], self.start_penalty_g[k], 0.0) + jn
        return cost


    def _lookahead_compiled(self, k, mode, soc_next, fuel_g, feasible, on, block=slice(None)) -> np.ndarray:
        """:meth:`lookahead` by the compiled row, into the modes ``block`` (one gear state's
        engine modes; ``mode`` the engine mode)."""
        from .kernels import BIG_LIMIT, lookahead_row

        g, b, n_m = self.soc_grid, self.boundary, self.n_engine_modes
        lo = np.maximum(b.lo[k + 1, block], -1e300) if b is not None else np.full(n_m, -1e300)
        hi = np.minimum(b.hi[k + 1, block], 1e300) if b is not None else np.full(n_m, 1e300)
        free = bool(self.free[k]) if self.free is not None else False
        row = np.ascontiguousarray
        c = lookahead_row(row(soc_next, dtype=float), row(feasible, dtype=np.bool_), int(mode),
                          row(fuel_g, dtype=float), row(on, dtype=np.bool_), self.extended[k + 1, block], lo, hi,
                          float(g[0]), float((g.size - 1) / (g[-1] - g[0])), max(self.n_on, 1), self.n_off, free,
                          float(self.start_penalty_g[k]))
        return np.where(c >= BIG_LIMIT, np.inf, c)


@register
class DynamicProgramming(Strategy):
    """Globally optimal energy management by dynamic programming (see the module docstring).

    Settings
    --------
    soc_points : int
        SOC grid points over the battery's SOC window (default 401).
    control_points : int
        Values per control dimension (default 101).
    engine_state : {"auto", True, False}
        Carry the engine on/off mode as a second state; "auto": when the start penalty, the
        start energy (the engine data's, :meth:`models.components.engine.Engine.start_energy_J`)
        or the minimum on-time is non-zero. Without it DP does not see what a start costs
        (the result's books still have it).
    start_penalty_g : float or None
        Fuel per engine start from rest [g]; None: the engine data's ``start_fuel_g``.
    min_on_time_s : float
        Minimum time the engine stays on once started [s] (default 0). The engine must then
        be able to run at every step that follows a start: a topology whose control grid has
        no "on at low load" option at standstill (the power split: engine power 0 means off)
        may find no feasible trajectory; the series genset can always run.
    boundary : {"line", "none"}
        Final-constraint treatment (:mod:`ems.dp.core`).
    backend : {"numba", "numpy"}
        Compiled kernel, or the generic numpy core (reference; slow).
    decide_gear : bool
        Decide on the topology's decision grid (True, default:
        :meth:`models.topologies.Powertrain.decision_grid`; for a manual gearbox, the Insight,
        the gear and the engine load, the fraction of full load; every hybrid also the
        friction brakes' share), or on the engine power alone (False: in the shift rule's
        gears, the least-fuel engine speed, regeneration to its limit; the OCP's engine
        pattern).
    speed_equivalences : list of float or None
        Equivalence factors [-] at which DP may also choose the engine speed on equivalent
        fuel (``fuel + s P_bus / LHV``) beside the least-fuel speed: the power split's engine
        speed, the CVT's ratio (:meth:`models.topologies.Powertrain.decision_grid`); None:
        the topology's ``speed_equivalences`` (the power split (2.5,), the CVT none); ``[]``:
        the least-fuel speed alone. Every hybrid also decides the friction-brake share
        (:class:`ems.table.ControlTable`).

    Examples
    --------
    >>> import ems
    >>> problem = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    >>> res = ems.DynamicProgramming(soc_points=201, control_points=41).solve(problem)
    >>> res.success, abs(res.soc_final - 0.6) <= 0.001
    (True, True)
    >>> s = res.summary()
    >>> n_u = (41 + 40) * 2  # 41 powers, the 40 fuelled again at s = 2.5; each at brake share 0 and 1
    >>> s["grid_cells_nominal"] == 195 * 201 * 2 * n_u, s["grid_cells"] <= s["grid_cells_nominal"]
    (True, True)
    """

    name = "dp"
    defaults = {"soc_points": 401, "control_points": 101, "engine_state": "auto", "start_penalty_g": None,
                "min_on_time_s": 0.0, "boundary": "line", "backend": "numba", "decide_gear": True,
                "speed_equivalences": None}

    def _check_settings(self, s):
        check_setting(s, "soc_points", low=11, high=100_001, integer=True)
        check_setting(s, "control_points", low=2, high=10_001, integer=True)
        check_setting(s, "engine_state", choices=("auto", True, False))
        check_setting(s, "start_penalty_g", low=0.0)
        check_setting(s, "min_on_time_s", low=0.0, high=600.0)
        check_setting(s, "boundary", choices=("line", "none"))
        check_setting(s, "backend", choices=("numba", "numpy"))
        check_setting(s, "decide_gear", choices=(True, False))
        eq = s["speed_equivalences"]
        if eq is not None:
            if isinstance(eq, (str, bytes)) or not hasattr(eq, "__iter__"):
                raise SettingsError(f"setting speed_equivalences = {eq!r} must be None or a list of "
                                    "equivalence factors >= 0")
            for i, x in enumerate(eq):
                check_value(f"setting speed_equivalences[{i}]", x, low=0.0, high=100.0, error=SettingsError)

    # -- the algorithm -----------------------------------------------------------------
    def _start_penalty(self, problem) -> float:
        p = self._settings["start_penalty_g"]
        return float(problem.vehicle.engine.start_fuel_g if p is None else p)

    def _n_on(self, problem) -> int:
        """Engine modes: 0 (no engine state) or the number of on-modes."""
        es = self._settings["engine_state"]
        pen, t_on = self._start_penalty(problem), self._settings["min_on_time_s"]
        energy = problem.vehicle.battery is not None and bool(np.any(problem.start_power_W))
        if problem.restart is not None:
            if es is False:
                raise SettingsError(f"setting engine_state = False: the engine restart restriction "
                                    f"{problem.engine_restart} needs the engine state (True or 'auto')")
        elif es is False or (es == "auto" and pen == 0 and t_on == 0 and not energy):
            return 0
        dt = float(np.min(problem.demand.steps.dt_s))
        return max(1, math.ceil(t_on / dt - 1e-9))

    def _table(self, problem):
        """The control table DP decides on: the topology's decision grid (the brake share
        and, at ``speed_equivalences``, the engine speed included), or with ``decide_gear``
        False the engine power alone (in the shift rule's gears for a manual gearbox)."""
        s = self._settings
        eq = s["speed_equivalences"]
        return problem.table(s["control_points"], bool(s["decide_gear"]), None if eq is None else tuple(eq))

    def backward(self, problem, start_price_g: float = 0.0) -> DPTables:
        """Backward recursion: cost-to-go and boundary lines for ``problem``, each start from
        rest priced ``start_price_g`` [g] above its start penalty (the restart restriction's
        multiplier, :meth:`_solve`)."""
        s = self._settings
        table = self._table(problem)
        b = problem.vehicle.battery
        if b is None:
            raise SettingsError(f"vehicle '{problem.vehicle.name}' has no battery: there is no SOC to optimise")
        grid = np.linspace(b.soc_min, b.soc_max, s["soc_points"])
        n_on = self._n_on(problem)
        n_off = off_steps(problem) if n_on else 1
        pen = ((self._start_penalty(problem) + start_price_g) * problem.starts_from_rest if n_on
               else np.zeros(problem.n_steps))
        start = problem.start_power_W if n_on else None
        free = np.ascontiguousarray(~problem.starts_from_rest)
        if s["backend"] == "numpy":
            tabs = _backward_numpy(problem, table, grid, n_on, n_off, free, pen, s["boundary"], start)
        else:
            tabs = _backward_numba(problem, table, grid, n_on, n_off, free, pen, s["boundary"], start)
        return replace(tabs, start_power_W=start, n_off=n_off, free=free)

    def _plan(self, problem, start_price_g: float = 0.0):
        """``(tables, control indices or None, SOC, DP cost, message)`` of the backward and
        forward passes at the price per start ``start_price_g`` [g] (the cost without the price)."""
        tabs = self.backward(problem, start_price_g)
        j, soc, cost, msg = _forward(problem, tabs)
        if j is not None and start_price_g:
            cost -= start_price_g * _starts(problem, tabs.table, j)
        return tabs, j, soc, cost, msg

    def _optimal(self, problem):
        """:meth:`_plan` within the restart restriction's start budget
        (:func:`ems.restart.start_budget`), and ``{"price": [g], "solves": n, "bound": [g]}``:
        where the plan without a price starts the engine more often, the price per start is
        raised (doubling from 1 g) until it does not, then bisected (:data:`PRICE_STEPS` times,
        or to :data:`PRICE_TOL` of the price) down to the least price found within the budget;
        the plan at that price is returned. Where even a price of :data:`PRICE_MAX` leaves too
        many starts, there is no solution (the message says how few starts the cycle allows).

        The price search is a Lagrangian relaxation: a plan it returns keeps the budget, but
        where the plans at neighbouring prices jump over the budget (say from 3 starts to 1
        with a budget of 2) it need not be the optimum under it. ``bound`` is the Lagrangian
        dual bound, the most of ``cost(price) + price * (starts(price) - B)`` over the prices
        tried (``B`` the whole starts the budget allows): no plan within the budget costs less
        (up to DP's grid), so ``cost - bound`` bounds how far the plan may be from it."""
        budget = start_budget(problem)
        whole = math.floor(budget + 1e-9) if math.isfinite(budget) else math.inf
        out = self._plan(problem)
        solves, bound = 1, -np.inf

        def within(trial, price):
            nonlocal bound
            if trial[1] is None:
                return False
            n = _starts(problem, trial[0].table, trial[1])
            bound = max(bound, trial[3] + (price * (n - whole) if price else 0.0))
            return n <= whole

        if out[1] is None or within(out, 0.0):  # (no price makes an infeasible plan feasible)
            return (*out, {"price": 0.0, "solves": solves, "bound": out[3]})
        lo, hi, best = 0.0, 1.0, None
        while best is None:
            trial = self._plan(problem, hi)
            solves += 1
            if within(trial, hi):
                best = trial
            elif hi >= PRICE_MAX:
                n = _starts(problem, trial[0].table, trial[1]) if trial[1] is not None else None
                tabs, _, soc, _, msg = trial
                why = (f"even at a price of {hi:g} g per start the optimal trajectory starts the engine {n} times"
                       if n is not None else msg)
                return (tabs, None, soc, np.inf,
                        f"the engine restart restriction {problem.engine_restart} allows {budget:.3g} starts over "
                        f"{problem.cycle.distance_km:.3g} km: {why}", {"price": hi, "solves": solves, "bound": bound})
            else:
                lo, hi = hi, min(2 * hi, PRICE_MAX)
        for _ in range(PRICE_STEPS):
            if hi - lo <= PRICE_TOL * hi:
                break
            mid = 0.5 * (lo + hi)
            trial = self._plan(problem, mid)
            solves += 1
            if within(trial, mid):
                hi, best = mid, trial
            else:
                lo = mid
        return (*best, {"price": hi, "solves": solves, "bound": bound})

    def _solve(self, problem) -> Plan:
        s = self._settings
        if problem.vehicle.battery is None:  # nothing to split: the single control column
            table = self._table(problem)
            return Plan(controls={k: v[np.zeros(problem.n_steps, int)] for k, v in table.controls.items()},
                        info={"grid_cells": int(problem.n_steps * table.n_controls)},
                        policy=functools.partial(fixed_policy, no_control))
        tabs, j, soc, cost, msg, price = self._optimal(problem)
        if problem.restart is not None and np.isfinite(start_budget(problem)):
            problem._tables[self._budget_key()] = tabs  # for controller()
        info = {"grid_cells": int(tabs.cells),
                "grid_cells_nominal": int(problem.n_steps * s["soc_points"] * tabs.n_modes * tabs.table.n_controls),
                "soc_points": s["soc_points"], "control_points": s["control_points"],
                "engine_modes": tabs.n_engine_modes, "gear_states": tabs.n_gears + 1, "dp_cost [g]": cost}
        if problem.restart is not None:
            gap = max(0.0, 100 * (cost - price["bound"]) / cost) if np.isfinite(cost) else np.nan
            info.update({"start_budget [-]": start_budget(problem), "start_price [g]": price["price"],
                         "start_price_solves [-]": price["solves"]})
            if np.isfinite(start_budget(problem)):
                info.update({"start_budget_bound [g]": price["bound"], "start_budget_gap [%]": gap})
            if gap > GAP_NOTE_PCT:
                msg = ((msg + "; ") if msg else "") + (
                    f"the plan keeps the start budget ({_starts(problem, tabs.table, j)} of "
                    f"{start_budget(problem):.3g} starts) but may cost up to {gap:.1f} % more than the optimum "
                    f"under it: the price per start jumps over the budget (info['start_budget_bound [g]'], "
                    f"ems.dp.hev.DynamicProgramming._optimal)")
        policy = functools.partial(DPPolicy, problem, tabs)
        if j is None:
            return Plan(None, status="no_solution", message=msg, info=info, policy=policy)
        controls = {k: np.asarray(v)[j] for k, v in tabs.table.controls.items()}
        return Plan(controls=controls, message=msg, info=info, policy=policy)

    def controller(self, problem):
        """Policy from the cost-to-go: at the measured SOC and the actual demand, evaluate
        every control on the exact model and take the best one-step look-ahead."""
        if problem.vehicle.battery is None:
            return no_control
        if start_budget(problem) < np.inf:  # the tables at the price that keeps the start budget
            return DPPolicy(problem, self._priced_tables(problem))
        return DPPolicy(problem, self.backward(problem))

    def _budget_key(self) -> tuple:
        return ("dp_start_budget_tables", repr(sorted(self._settings.items())))

    def _priced_tables(self, problem) -> DPTables:
        """The tables of :meth:`_optimal` (found by a price search of many solves), kept in the
        problem's caches per DP setting so that ``solve`` then ``controller`` search once."""
        key = self._budget_key()
        if key not in problem._tables:
            problem._tables[key] = self._optimal(problem)[0]
        return problem._tables[key]


class DPPolicy:
    """Causal DP feedback policy ``u = policy(t, state, demand)`` (see
    :meth:`DynamicProgramming.controller`); tracks the engine mode for the minimum on-time."""

    def __init__(self, problem, tabs: DPTables):
        self.problem, self.tabs = problem, tabs
        self.pt = problem.vehicle.powertrain
        self.times = np.asarray(problem.demand.steps.time_s)
        self.grid = {k: np.asarray(v) for k, v in tabs.table.controls.items()}
        self._grid_flat = {k: np.ascontiguousarray(v, dtype=float).ravel() for k, v in self.grid.items()}
        #: evaluate the grid at a scalar demand by the compiled decision row (False: through
        #: Powertrain.evaluate, the reference)
        self.compiled = problem.vehicle.battery is not None and bool(self.grid) and all(
            v.ndim == 1 for v in self.grid.values())
        self.reset()

    def reset(self):
        self.mode = 0

    def _start_bus(self, demand, bus, on):
        """``bus`` plus the actual demand's start power for the controls that start the engine."""
        if not self.tabs.counts_starts(self.mode):
            return bus
        return self.tabs.start_bus(self.mode, bus, on, float(np.ravel(self.pt.start_power_W(demand))[0]))

    def _evaluate(self, state, demand):
        """Fuel [g] over the decision interval, next SOC, feasibility, engine on and bus power of
        every control of the grid at the measured SOC and the actual demand (a start's energy
        on the bus where the control starts the engine)."""
        scalar = np.size(demand.wheel_speed_rad_s) == 1 and np.size(demand.wheel_torque_Nm) == 1
        shifted = self._shifted(demand)
        forced = shifted is not None and bool(np.all(shift.forced(self.pt, demand.wheel_speed_rad_s,
                                                                  self.mode // self.tabs.n_engine_modes)))
        if not (self.compiled and scalar):
            op = self.pt.evaluate(demand, self.grid)
            if shifted is not None and np.any(shifted):  # the controls that shift: their rows as shifts
                op = shift.choose(shifted, shift.evaluate(self.pt, demand, self.grid, forced), op)
            op = self.pt.step_battery(replace(op, bus_power_W=self._start_bus(demand, op.bus_power_W, op.engine_on)),
                                      state["soc"], demand.dt_s)
            return (np.asarray(op.fuel_rate_g_s * demand.dt_s, float), np.asarray(op.soc_next, float),
                    np.asarray(op.infeasible == 0), op.engine_on, op.bus_power_W)
        dt = float(demand.dt_s)
        args = (float(demand.wheel_speed_rad_s), float(demand.wheel_torque_Nm))
        rows = self.pt.decision_row(*args, int(demand.gear), self._grid_flat, float(demand.wheel_acceleration_rad_s2))
        if shifted is not None and np.any(shifted):
            rows = np.where(shifted[:, None], shift.decision_rows(self.pt, *args, self._grid_flat,
                                                                float(demand.wheel_acceleration_rad_s2), dt,
                                                                rows if forced else None), rows)
        bus = np.ascontiguousarray(self._start_bus(demand, rows[:, O_BUS], rows[:, O_ON] > 0), dtype=float)
        soc_next, flags = np.empty(rows.shape[0]), np.empty(rows.shape[0], dtype=np.int64)
        soc_next_row(self.problem.vehicle.battery.record, float(state["soc"]), bus, dt, soc_next, flags)
        feasible = (rows[:, O_FLAGS] == 0) & (flags == 0)
        return rows[:, O_FUEL] * dt, soc_next, feasible, rows[:, O_ON] > 0, bus

    def _shifted(self, demand):
        """Per control, whether it shifts from the gear of the policy's mode at ``demand``
        (None without a gear state)."""
        if not self.tabs.n_gears:
            return None
        g = self.mode // self.tabs.n_engine_modes
        return (self.tabs.gear_of != g) & (g > 0) & bool(np.all(np.asarray(demand.wheel_speed_rad_s) > 0))

    def __call__(self, t, state, demand):
        k = int(np.clip(np.searchsorted(self.times, t + 1e-9, side="right") - 1, 0, self.times.size - 1))
        if self.tabs.n_gears and state.get("gear") is not None:  # the gear engaged (the forward model's)
            n_e, g = self.tabs.n_engine_modes, int(state["gear"])
            moving = bool(np.all(np.asarray(demand.wheel_speed_rad_s) > 0))
            self.mode = (min(max(g, 0), self.tabs.n_gears) if moving else 0) * n_e + self.mode % n_e
        fuel, soc_next, feasible, engine_on, bus = self._evaluate(state, demand)
        if self.problem.electric_requested_at(t, float(state["soc"])):  # the electric-mode button (at this SOC)
            feasible = feasible & ~forbidden(engine_on, ~np.asarray(feasible), bus, np.inf, -np.inf)
        cost = self.tabs.lookahead(k, self.mode, soc_next, fuel, feasible, engine_on)
        if not np.any(np.isfinite(cost)):  # outside what the cost-to-go knows: back towards it
            cost = self.tabs.recovery(k, self.mode, soc_next, fuel, feasible, engine_on)
            if not np.any(np.isfinite(cost)):  # nothing feasible: the least-infeasible control
                cost = np.asarray(bus, float) ** 2
        j = int(np.argmin(cost))
        nxt, _ = self.tabs.next_mode(k, self.mode, np.asarray(engine_on))
        self.mode = max(0, int(nxt[j]))
        return {n: float(v[j]) for n, v in self.grid.items()}


#: the restart restriction's price search (:meth:`DynamicProgramming._optimal`): bisection
#: steps, relative tolerance, and the highest price per start tried [g]
PRICE_STEPS, PRICE_TOL, PRICE_MAX = 10, 0.02, 1e4
#: the Lagrangian gap [%] above which a start budget's result says so in its message
GAP_NOTE_PCT = 0.5


def _starts(problem, table, j) -> int:
    """Engine starts from rest of the control sequence ``j`` over ``table``
    (:func:`ems.restart.count_starts`)."""
    return count_starts(np.asarray(table.engine_on)[np.arange(len(j)), j], problem.starts_from_rest)


# -- backward passes -------------------------------------------------------------------
def _boundary_model_numpy(problem, table):
    """The same model with :meth:`models.Battery.step` (reference); the electric-mode button's
    bans hold from its reserve SOC up (:func:`_allowed_at`)."""
    b = problem.vehicle.battery
    allowed, banned, reserve = _button(problem, table)

    def model(x, U, k):
        st = b.step(x, table.bus_power_W[k], table.dt_s[k])
        bad = ~_allowed_at(k, x, allowed, banned, reserve) | ~st.feasible
        return st.soc_next, np.broadcast_to(table.fuel_g[k], bad.shape), bad

    return model


def _final_boundary(grid, window):
    """Boundary lines at the final sample: the window's ends, inactive where they are the grid's."""
    lo, hi = window
    return (lo if lo > grid[0] + 1e-15 else -np.inf), (hi if hi < grid[-1] - 1e-15 else np.inf)


def _button(problem, table):
    """``(allowed, banned, reserve)``: the table's controls allowed by the powertrain (the
    electric-mode button's bans aside), those the button bans, and the SOC from which it
    holds (:func:`ems.electric.bans`)."""
    relaxed, banned, reserve = bans(problem, table.infeasible)
    return relaxed == 0, banned, reserve


def _allowed_at(k, soc, allowed, banned, reserve):
    """The controls of step ``k`` allowed at the SOC ``soc`` (a scalar, or an array that
    broadcasts against a row of controls): the button's bans hold from ``reserve`` up."""
    return allowed[k] & ~(banned[k] & (np.asarray(soc) >= reserve))


def _backward_numba(problem, table, grid, n_on, n_off, free, pen, boundary, start) -> DPTables:
    from .kernels import PARALLEL_STAGE_CELLS, backward

    b = problem.vehicle.battery
    n, n_x = problem.n_steps, grid.size
    n_e = n_on + n_off if n_on else 1  # off, the on modes, the held modes
    n_g = gears.n_gears(table)  # the gear a state (ems.dp.gears): gears 0 (at rest) .. n_g
    n_m = (n_g + 1) * n_e
    allowed, banned, reserve = _button(problem, table)
    feasible = np.ascontiguousarray(allowed & table.distinct)  # duplicates skipped
    banned = np.ascontiguousarray(banned & feasible)
    power = np.ascontiguousarray(table.bus_power_W)
    fuel = np.ascontiguousarray(table.fuel_g)
    on = np.ascontiguousarray(table.engine_on)
    ocv = np.asarray(b.ocv(grid), float)
    rd = np.asarray(b.resistance(grid, True), float)
    rc = np.asarray(b.resistance(grid, False), float)
    lo, hi = problem.final_window
    J = np.full((n + 1, n_m, n_x), np.inf)
    tol = 1e-12 * (1 + np.abs(grid))
    J[n, :, :] = np.where((grid >= lo - tol) & (grid <= hi + tol), 0.0, np.inf)
    bnd = None
    if boundary == "line":  # one pair of lines per engine mode
        bnd = core.Boundary(np.full((n + 1, n_m), -np.inf), np.full((n + 1, n_m), np.inf),
                            np.full((n + 1, n_m), np.nan), np.full((n + 1, n_m), np.nan))
        bnd.lo[n], bnd.hi[n] = _final_boundary(grid, (lo, hi))
        bnd.cost_lo[n] = bnd.cost_hi[n] = 0.0
    ext = np.empty((n + 1, n_m, n_x))
    if n_g:
        cells = gears.backward(problem, table, grid, J, ext, bnd, (ocv, rd, rc), n_on, n_off, free, pen, start,
                               allowed, banned, reserve)
        return DPTables(table=table, soc_grid=grid, cost_to_go=J, boundary=bnd, n_on=n_on, start_penalty_g=pen,
                        cells=int(cells), extended=ext)
    n_blocks = 4 * max(1, numba.get_num_threads())  # a few blocks per thread: the work per SOC point varies
    threads = numba.get_num_threads() > 1 and n_x * table.n_controls * n_m >= PARALLEL_STAGE_CELLS
    no_lines = np.zeros((1, n_m))
    lines = (bnd.lo, bnd.hi, bnd.cost_lo, bnd.cost_hi) if bnd is not None else (no_lines,) * 4
    cells = backward(J, ext, *lines, bnd is not None, grid, ocv, rd, rc, power, fuel, feasible, on, banned, reserve,
                     np.ascontiguousarray(table.dt_s, dtype=float), b.record, max(n_on, 1), n_off, free,
                     np.ascontiguousarray(pen, dtype=float),
                     np.zeros(n) if start is None else np.ascontiguousarray(start, dtype=float), threads, n_blocks)
    return DPTables(table=table, soc_grid=grid, cost_to_go=J, boundary=bnd, n_on=n_on, start_penalty_g=pen,
                    cells=int(cells), extended=ext)


def _backward_numpy(problem, table, grid, n_on, n_off, free, pen, boundary, start=None) -> DPTables:
    """The same recursion through the generic numpy core (:func:`ems.dp.solve`)."""
    if table.shift is not None:
        raise SettingsError(f"backend='numpy' has no gear state: vehicle '{problem.vehicle.name}' chooses its gear, "
                            "whose shifts cost (models.shift); use backend='numba' or decide_gear=False")
    n, n_u = problem.n_steps, table.n_controls
    step_model = _boundary_model_numpy(problem, table)
    window = problem.final_window
    if not n_on:
        def model(x, u, k):
            xn, cost, bad = step_model(x, None, k)
            return xn, cost, bad

        sol = core.solve(model, grid, {"j": np.arange(n_u)}, n, problem.soc_init, window, boundary=boundary)
        b = sol.boundary
        bnd = None if b is None else core.Boundary(b.lo[:, None], b.hi[:, None], b.cost_lo[:, None],
                                                   b.cost_hi[:, None])
        return DPTables(table=table, soc_grid=grid, cost_to_go=sol.cost_to_go[:, None, :], boundary=bnd,
                        n_on=0, start_penalty_g=np.zeros(n), cells=sol.cells)
    if boundary != "none":
        raise SettingsError("backend='numpy' carries the engine state only with boundary='none' "
                            "(the generic two-state core has no boundary lines)")
    on = table.engine_on
    b = problem.vehicle.battery
    button = _button(problem, table)
    trans = {f: _transitions(n_on, n_off, f) for f in (False, True)}

    def model2(x, u, k):
        soc, mode = x
        xn, cost, bad = step_model(soc, None, k)
        on_k = np.broadcast_to(on[k], xn.shape)
        m = np.rint(np.broadcast_to(mode, xn.shape)).astype(int)
        nxt_t, started_t = trans[bool(free[k])]
        nxt, started = nxt_t[m, on_k.astype(int)], started_t[m, on_k.astype(int)]
        if start is not None and start[k] != 0:  # a start steps the battery with its energy on the bus
            st = b.step(soc, table.bus_power_W[k] + start[k], table.dt_s[k])
            s_bad = ~_allowed_at(k, soc, *button) | ~st.feasible
            xn = np.where(started, st.soc_next, xn)
            bad = np.where(started, s_bad, bad)
        cost = cost + np.where(started, pen[k], 0.0)
        return (xn, np.maximum(nxt, 0).astype(float)), cost, bad | (nxt < 0)

    n_m = n_on + n_off
    modes = np.arange(n_m, dtype=float)
    sol = core.solve(model2, (grid, modes), {"j": np.arange(n_u)}, n, (problem.soc_init, 0.0),
                     (window, (0.0, float(n_m - 1))), boundary="none")
    return DPTables(table=table, soc_grid=grid, cost_to_go=np.transpose(sol.cost_to_go, (0, 2, 1)), boundary=None,
                    n_on=n_on, start_penalty_g=pen, cells=sol.cells)


# -- forward pass ----------------------------------------------------------------------
def _forward(problem, tabs: DPTables):
    """Simulate the optimal policy on the exact SOC. Returns (control indices, SOC, DP cost,
    message); indices None when no feasible trajectory exists."""
    table, b = tabs.table, problem.vehicle.battery
    n = problem.n_steps
    soc = np.empty(n + 1)
    soc[0] = problem.soc_init
    j_traj = np.zeros(n, int)
    mode, total = 0, 0.0
    lo, hi = problem.final_window
    step_costs = _compiled_lookahead(problem, tabs) if tabs.extended is not None else None
    button = _button(problem, table)
    if tabs.n_gears:  # the gear a state: each control's rows from the gear before
        from .gears import shift_allowed

        step_costs, s_allowed = None, shift_allowed(problem, table)
    for k in range(n):
        if tabs.n_gears:
            sh = tabs.shifted(k, mode)
            fuel_k, bus_k, _, on_k, quick = table.rows(k, sh, bool(tabs.forced[k, mode // tabs.n_engine_modes]))
            start_k = tabs.start_power_W[k] if tabs.start_power_W is not None else 0.0
            st = b.step(soc[k], tabs.start_bus(mode, bus_k, on_k, start_k), table.dt_s[k])
            ok = np.where(sh & ~quick, _allowed_at(k, soc[k], *s_allowed), _allowed_at(k, soc[k], *button))
            feasible = ok & st.feasible
            cost = tabs.lookahead(k, mode, st.soc_next, fuel_k, feasible, on_k)
            soc_next = st.soc_next
        elif step_costs is not None:
            cost, soc_next = step_costs(k, mode, soc[k])
        else:
            start_k = tabs.start_power_W[k] if tabs.start_power_W is not None else 0.0
            st = b.step(soc[k], tabs.start_bus(mode, table.bus_power_W[k], table.engine_on[k], start_k), table.dt_s[k])
            feasible = _allowed_at(k, soc[k], *button) & st.feasible
            cost = tabs.lookahead(k, mode, st.soc_next, table.fuel_g[k], feasible, table.engine_on[k])
            soc_next = st.soc_next
        j = int(np.argmin(cost))
        if not np.isfinite(cost[j]):
            bl = tabs.boundary
            reach = ""
            if bl is not None and k == 0:
                lo0, hi0 = bl.lo[0, 0], bl.hi[0, 0]  # (the engine is off before the cycle)
                if np.isnan(lo0) or np.isnan(hi0):
                    dead = np.flatnonzero(~np.any(np.isfinite(tabs.cost_to_go[:-1]), axis=(1, 2)))
                    at = (f"; from t = {float(problem.demand.steps.time_s[dead[-1]]):g} s on, no SOC of the grid "
                          f"reaches it (that step is infeasible from every SOC within the limits, or what follows "
                          f"cannot bring the SOC back)" if dead.size else "")
                    reach = "; no initial SOC in the battery window reaches it over this cycle" + at
                else:
                    reach = (f"; the window is reachable only from an initial SOC in "
                             f"[{max(lo0, tabs.soc_grid[0]):.4f}, {min(hi0, tabs.soc_grid[-1]):.4f}]")
                    if problem.electric_request is not None:
                        reach += (" if the electric-mode button's bans are left aside (its window may leave too "
                                  "little time to put the charge back; a finer SOC grid resolves a tight one)")
            return None, soc, np.inf, (f"no feasible control at t = {float(problem.demand.steps.time_s[k]):g} s "
                                       f"(SOC {soc[k]:.4f}) that reaches the final SOC window [{lo:.4f}, {hi:.4f}]"
                                       f"{reach}")
        on_row = on_k if tabs.n_gears else table.engine_on[k]
        nxt, started = tabs.next_mode(k, mode, on_row)
        total += float(fuel_k[j] if tabs.n_gears else table.fuel_g[k, j]) + (tabs.start_penalty_g[k] if started[j]
                                                                            else 0.0)
        mode = int(nxt[j])
        j_traj[k] = j
        soc[k + 1] = float(soc_next[j])
    return j_traj, soc, total, ""


def _compiled_lookahead(problem, tabs: DPTables):
    """``(k, mode, soc) -> (cost per control, next SOC per control)`` with the compiled
    :func:`ems.dp.kernels.point_costs` (the same look-ahead as :meth:`DPTables.lookahead`)."""
    from .kernels import BIG_LIMIT, point_costs

    b, table = problem.vehicle.battery, tabs.table
    allowed, banned, reserve = _button(problem, table)
    grid = tabs.soc_grid
    x0, inv_dx = float(grid[0]), float((grid.size - 1) / (grid[-1] - grid[0]))
    bnd = tabs.boundary
    n_on = max(tabs.n_on, 1)
    start = tabs.start_power_W
    free = tabs.free if tabs.free is not None else np.zeros(problem.n_steps, bool)

    n_m = tabs.n_modes
    no_lo, no_hi = np.full(n_m, -1e300), np.full(n_m, 1e300)

    def costs(k, mode, soc):
        lo = np.maximum(bnd.lo[k + 1], -1e300) if bnd is not None else no_lo
        hi = np.minimum(bnd.hi[k + 1], 1e300) if bnd is not None else no_hi
        ok = np.ascontiguousarray(_allowed_at(k, float(soc), allowed, banned, reserve))
        c, xn = point_costs(float(soc), b.record, int(mode), table.bus_power_W[k], table.fuel_g[k], ok,
                            table.engine_on[k], tabs.extended[k + 1], float(table.dt_s[k]), lo, hi, x0, inv_dx, n_on,
                            tabs.n_off, bool(free[k]), float(tabs.start_penalty_g[k]),
                            0.0 if start is None else float(start[k]))
        return np.where(c >= BIG_LIMIT, np.inf, c), xn

    return costs
