"""The energy-management problem: a vehicle, a drive cycle and the SOC conditions.

A :class:`Problem` is what every strategy solves (``strategy.solve(problem) -> Result``):

    minimise  fuel over the cycle
    subject to  the backward model of ``vehicle`` following ``cycle`` exactly,
                SOC(0) = soc_init,  SOC(t_end) in the final window,
                every component limit and the battery's SOC window at every step.

The final window is ``soc_window`` when given, else ``soc_final +- soc_tolerance`` with
``soc_final`` defaulting to ``soc_init`` (charge-sustaining). A vehicle without a battery
(the conventional reference car) has nothing to sustain; its SOC conditions are ignored.

``electric_request`` is the driver's electric-mode button (:mod:`ems.electric`): where it
is pressed, the engine stays off unless electric drive cannot give the demand. It is a
constraint of the problem, so every strategy keeps it: DP and ECMS through their control
table, the thermostat and the rules in their compiled step, and their controllers in closed
loop. ``engine_restart`` restricts the engine's starts from rest (:mod:`ems.restart`): a
minimum off-time before a start, and starts per km; DP keeps it exactly (engine modes, a
price per start), the causal strategies as a hold.

Examples
--------
>>> import ems
>>> p = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
>>> p.final_window
(0.599, 0.601)
>>> p.n_steps
1180
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .errors import ProblemError


@dataclass(frozen=True, eq=False, repr=False)
class Problem:
    """One vehicle on one cycle with its SOC conditions (see the module docstring).

    Parameters
    ----------
    vehicle : models.Vehicle or str
        The vehicle (a shipped vehicle's name is loaded with ``models.load_vehicle``).
    cycle : cycles.Cycle or str
        The drive cycle (a shipped cycle's name or a CSV path goes through ``cycles.load``).
    soc_init : float
        State of charge at the start [-], inside the battery's SOC window.
    soc_final : float, optional
        Target final SOC [-]; defaults to ``soc_init``.
    soc_window : (float, float), optional
        Final-SOC window [-]; replaces ``soc_final +- soc_tolerance``.
    soc_tolerance : float
        Half width of the final window around ``soc_final`` [-] (default 0.001).
    electric_request : dict, optional
        Where the driver asks for electric drive (:func:`ems.electric.requested_steps`):
        ``{"time_s": [[t0, t1], ...]}``, ``{"distance_km": [[d0, d1], ...]}`` or
        ``{"below_kmh": v}``.
    engine_restart : dict, optional
        The engine restart restriction (:func:`ems.restart.parse`): ``{"min_off_s": t}``
        [s] and/or ``{"starts_per_km": n}`` [1/km], optionally ``"soc_reserve"`` [-].
    warm_up : ems.cold_start.WarmUp, optional
        The engine's warm-up as dynamic programming and ECMS see it: their control table's
        fuel is the cold engine's along a temperature schedule, less the value of its heat
        (:mod:`ems.cold_start`, which iterates it to a fixed point); None: a warm engine.
    """

    vehicle: object
    cycle: object
    soc_init: float = 0.6
    soc_final: float | None = None
    soc_window: tuple | None = None
    soc_tolerance: float = 0.001
    electric_request: dict | None = None
    engine_restart: dict | None = None
    warm_up: object = None
    _tables: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        import cycles
        import models

        if isinstance(self.vehicle, str):
            object.__setattr__(self, "vehicle", models.load_vehicle(self.vehicle))
        if isinstance(self.cycle, str):
            object.__setattr__(self, "cycle", cycles.load(self.cycle))
        object.__setattr__(self, "soc_init", float(self.soc_init))
        if self.soc_final is not None:
            object.__setattr__(self, "soc_final", float(self.soc_final))
        if self.soc_window is not None:
            object.__setattr__(self, "soc_window", tuple(float(s) for s in self.soc_window))
        self._check()
        if self.electric_request is not None:
            from .electric import requested_steps, reserve_soc

            requested_steps(self.electric_request, self.cycle)  # checked before any work
            if self.vehicle.battery is not None:
                reserve_soc(self.electric_request, self.vehicle.battery)
        if self.engine_restart is not None:
            _ = self.restart  # checked before any work
        if self.warm_up is not None:
            self.warm_up.check(self)

    def _check(self):
        b = self.vehicle.battery
        if not np.isfinite(self.soc_tolerance) or self.soc_tolerance < 0:
            raise ProblemError(f"soc_tolerance = {self.soc_tolerance} must be a number >= 0")
        if self.soc_window is not None:
            if len(self.soc_window) != 2 or not self.soc_window[0] <= self.soc_window[1]:
                raise ProblemError(f"soc_window = {self.soc_window} must be (low, high) with low <= high")
            if self.soc_final is not None and not self.soc_window[0] <= self.soc_final <= self.soc_window[1]:
                raise ProblemError(f"soc_final = {self.soc_final} lies outside soc_window = {self.soc_window}")
        if b is None:
            return
        lo, hi = b.soc_min, b.soc_max
        if not lo <= self.soc_init <= hi:
            raise ProblemError(f"soc_init = {self.soc_init} lies outside the SOC window [{lo}, {hi}] of "
                               f"vehicle '{self.vehicle.name}' (battery {b.name})")
        wlo, whi = self._window()
        if whi < lo or wlo > hi:
            raise ProblemError(f"final SOC window [{wlo:.4g}, {whi:.4g}] lies outside the SOC window [{lo}, {hi}] "
                               f"of vehicle '{self.vehicle.name}'")

    def with_final_soc(self, soc_final=None, soc_window=None) -> Problem:
        """The same vehicle and cycle from the same initial SOC with another final-SOC target
        (``soc_final``, or ``soc_window``); it shares this problem's demand and control tables,
        which do not depend on the SOC (a final-SOC sweep builds them once)."""
        p = replace(self, soc_final=soc_final, soc_window=soc_window)
        object.__setattr__(p, "_tables", self._tables)
        if "demand" in self.__dict__:
            p.__dict__["demand"] = self.__dict__["demand"]
        return p

    # -- derived ---------------------------------------------------------------------
    @property
    def has_battery(self) -> bool:
        return self.vehicle.battery is not None

    @property
    def target_soc(self) -> float:
        """The final SOC aimed at: ``soc_final``, the window's middle, or ``soc_init``."""
        if self.soc_final is not None:
            return self.soc_final
        if self.soc_window is not None:
            return 0.5 * (self.soc_window[0] + self.soc_window[1])
        return self.soc_init

    def _window(self) -> tuple:
        if self.soc_window is not None:
            return self.soc_window
        return self.target_soc - self.soc_tolerance, self.target_soc + self.soc_tolerance

    @property
    def final_window(self) -> tuple:
        """Allowed final SOC ``(low, high)``, clipped to the battery's SOC window."""
        lo, hi = self._window()
        b = self.vehicle.battery
        if b is not None:
            lo, hi = max(lo, b.soc_min), min(hi, b.soc_max)
        return (round(lo, 12), round(hi, 12))

    @cached_property
    def demand(self):
        """The cycle's per-interval demand on the vehicle (``models.topologies.Demand``)."""
        return self.vehicle.powertrain.demand(self.cycle)

    @property
    def n_steps(self) -> int:
        return self.demand.n_steps

    @property
    def starts_from_rest(self) -> np.ndarray:
        """Where turning on an engine that was off is a start from rest, per interval (cached;
        see :meth:`models.topologies.Powertrain.starts_from_rest`): only there does a start
        draw the start energy and the start fuel."""
        if "from_rest" not in self._tables:
            self._tables["from_rest"] = np.ascontiguousarray(
                self.vehicle.powertrain.starts_from_rest(self.demand.steps), dtype=np.bool_)
        return self._tables["from_rest"]

    @property
    def start_power_W(self) -> np.ndarray:
        """Bus power an engine start adds in each interval [W] (cached; see
        :meth:`models.topologies.Powertrain.start_power_W`)."""
        if "start_power" not in self._tables:
            self._tables["start_power"] = np.ascontiguousarray(
                self.vehicle.powertrain.start_power_W(self.demand.steps, self.starts_from_rest), dtype=float)
        return self._tables["start_power"]

    @property
    def electric_steps(self) -> np.ndarray | None:
        """Per interval, whether the driver's electric-mode button is pressed (None: never;
        cached), see :func:`ems.electric.requested_steps`."""
        if self.electric_request is None:
            return None
        if "electric" not in self._tables:
            from .electric import requested_steps

            self._tables["electric"] = requested_steps(self.electric_request, self.cycle)
        return self._tables["electric"]

    @property
    def electric_reserve_soc(self) -> float:
        """The SOC [-] below which a causal controller does not honour the button
        (:func:`ems.electric.reserve_soc`; 0 without a request or a battery)."""
        if self.electric_request is None or self.vehicle.battery is None:
            return 0.0
        if "electric_reserve" not in self._tables:  # asked at every step of a closed loop
            from .electric import reserve_soc

            self._tables["electric_reserve"] = reserve_soc(self.electric_request, self.vehicle.battery)
        return self._tables["electric_reserve"]

    @property
    def restart(self) -> dict | None:
        """The engine restart restriction, checked (:func:`ems.restart.parse`; its reserve
        SOC resolved), or None."""
        if self.engine_restart is None:
            return None
        if "restart" not in self._tables:  # (the caches of a copy are rebuilt)
            from .electric import reserve_soc
            from .restart import parse

            r = parse(self.engine_restart)
            if self.vehicle.battery is not None:
                r["soc_reserve"] = reserve_soc(r, self.vehicle.battery, "engine_restart")
            self._tables["restart"] = r
        return self._tables["restart"]

    @property
    def restart_reserve_soc(self) -> float:
        """The SOC [-] below which a causal controller's restart hold gives way (inf without
        a restriction)."""
        r = self.restart
        return np.inf if r is None or r["soc_reserve"] is None else float(r["soc_reserve"])

    def electric_requested_at(self, t: float, soc: float | None = None) -> bool:
        """Whether the button is pressed in the interval that holds time ``t`` [s] (the
        forward model's controllers ask by time) and, given the measured ``soc``, honoured
        (at or above :attr:`electric_reserve_soc`)."""
        steps = self.electric_steps
        if steps is None or (soc is not None and soc < self.electric_reserve_soc):
            return False
        k = int(np.searchsorted(self.cycle.time_s, float(t) + 1e-9, side="right")) - 1
        return bool(steps[min(max(k, 0), steps.size - 1)])

    def check(self) -> None:
        """Raise :class:`models.CycleInfeasibleError` where the vehicle cannot follow the cycle."""
        if "_checked" not in self._tables:
            self.vehicle.powertrain.check_cycle(self.demand)
            self._tables["_checked"] = True

    def table(self, control_points: int, decisions: bool = True, equivalences=None, gears: bool = True):
        """The SOC-independent powertrain part on the grid dynamic programming and ECMS decide
        on (``decisions=False``: the default grid of the engine power alone; ``equivalences``:
        the factors of the engine speed's choice, None: the topology's; ``gears=False``: a
        manual gearbox in the shift rule's gears, not choosing them) (cached), see
        :class:`ems.table.ControlTable`."""
        from .table import ControlTable

        eq = None if equivalences is None else tuple(float(x) for x in equivalences)
        key = ("table", int(control_points), bool(decisions), eq, bool(gears))
        if key not in self._tables:
            table = ControlTable.build(self, int(control_points), bool(decisions), eq, bool(gears))
            self._tables[key] = table if self.warm_up is None else self.warm_up.adjust(table, self)
        return self._tables[key]

    def describe(self) -> str:
        lo, hi = self.final_window
        ev = "" if self.electric_request is None else f", electric request {self.electric_request}"
        if self.engine_restart is not None:
            ev += f", engine restart {self.engine_restart}"
        return (f"{self.vehicle.name} on {self.cycle.name}, SOC {self.soc_init:.3f} -> [{lo:.3f}, {hi:.3f}]{ev}"
                if self.has_battery else f"{self.vehicle.name} on {self.cycle.name}")

    def __repr__(self) -> str:
        return f"Problem({self.describe()})"

    def __getstate__(self):  # the caches are rebuilt on demand
        state = dict(self.__dict__)
        state["_tables"] = {}
        state.pop("demand", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
