"""The engine restart restriction: how often the engine may start (the 2004 thesis's open
question, chapter 8.2: "a restriction of how often the ICE is allowed to turn on and off. Is
it a better strategy to allow the engine to turn on (if required) after a certain time after
the latest turn off?"; issue 19).

``Problem(engine_restart={...})`` (:func:`parse`) restricts the engine's **starts from rest**
(:meth:`models.topologies.Powertrain.starts_from_rest`, what ``Result.engine_starts`` counts;
refuelling an engine that already turns, the Insight's after a fuel cut while it moves, is
no start and is never restricted):

* ``"min_off_s"``: a start only once the engine has been off for at least this time [s]
  since it was last turned off (before the cycle it is off for long: the first start is free);
* ``"starts_per_km"``: at most this many starts per km of the cycle [1/km].

How each strategy keeps it:

* **DP** (:mod:`ems.dp.hev`): the minimum off-time exactly, as engine modes (off for
  ``1 .. n_off - 1`` steps, from which no start is allowed; ``n_off = ceil(min_off_s / dt)``);
  the starts per km, a constraint on the sum over the cycle, by Lagrangian relaxation: a
  price per start [g] added to the start penalty, raised by bisection until the optimal
  trajectory's starts are within ``starts_per_km * distance`` (exact for the budgets on the
  lower convex hull of fuel against starts; at any other budget the answer has fewer starts
  than allowed and may cost up to the gap to that hull more: the price's search reports it).
* **the causal strategies** (ECMS, A-ECMS, thermostat, rules; backward runs and closed-loop
  controllers alike): as a hold (:func:`held`): while the engine is off, a start from rest is
  held back (the engine-off controls only, as under the electric-mode button) while the
  engine has been off for less than ``min_off_s`` or one more start would exceed the budget
  ``1 + starts_per_km * d`` at the travelled distance ``d`` [km] (one start's allowance, so
  that the engine may start at all: a causal controller cannot know the cycle's length, so
  it may end one start above ``starts_per_km * distance``). A hold gives way where the engine-off controls cannot
  give the demand (the motor's or the battery's limits) and below the battery's reserve SOC
  (``"soc_reserve"``, default as the electric-mode button's: :data:`ems.electric.RESERVE` of
  the SOC window above its bottom), as a car's controller starts the engine to protect its
  battery whatever its comfort rules say.
"""
from __future__ import annotations

import math

import numpy as np

from models.jit import noalloc

from .errors import ProblemError

KEYS = ("min_off_s", "starts_per_km", "soc_reserve")
#: starts a causal controller may make before the budget ``starts_per_km * d`` allows one
ALLOWANCE = 1.0
#: the longest minimum off-time accepted [s]
MAX_MIN_OFF_S = 600.0


def parse(spec) -> dict:
    """``spec`` of ``Problem(engine_restart=...)`` checked: ``{"min_off_s": float,
    "starts_per_km": float (inf: no limit), "soc_reserve": float or None}``; a bad key or
    value raises :class:`ems.ProblemError` naming it, its value and what is allowed."""
    if not isinstance(spec, dict) or not spec or set(spec) - set(KEYS) or not set(spec) - {"soc_reserve"}:
        raise ProblemError(f"engine_restart = {spec!r}: give min_off_s [s] and/or starts_per_km [1/km] "
                           f"(and optionally soc_reserve), e.g. {{'min_off_s': 10}} or {{'starts_per_km': 1.0}}")
    out = {"min_off_s": 0.0, "starts_per_km": math.inf, "soc_reserve": spec.get("soc_reserve")}
    for key, low, high in (("min_off_s", 0.0, MAX_MIN_OFF_S), ("starts_per_km", 0.0, 1e3)):
        if key not in spec:
            continue
        v = spec[key]
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and low <= v <= high
        if not ok or (key == "starts_per_km" and v <= 0):
            bound = f"{low} to {high} s" if key == "min_off_s" else f"> 0 and <= {high:g} per km"
            raise ProblemError(f"engine_restart {key} = {v!r} must be a number {bound}")
        out[key] = float(v)
    return out


def parameters(problem) -> np.ndarray:
    """The causal hold's parameters ``[min_off_s, starts_per_km (inf: none), allowance,
    reserve SOC]`` of ``problem`` (a hold that never holds without a restriction)."""
    r = problem.restart
    if r is None or problem.vehicle.battery is None:
        return np.array([0.0, np.inf, ALLOWANCE, np.inf])
    return np.array([r["min_off_s"], r["starts_per_km"], ALLOWANCE, problem.restart_reserve_soc])


@noalloc
def held(par, off_s, starts, distance_km, soc):
    """Whether a causal controller holds back a start from rest now (module docstring): the
    engine off for ``off_s`` [s], ``starts`` starts so far at the travelled distance
    ``distance_km`` [km], the measured ``soc`` [-]; ``par``: :func:`parameters`."""
    if soc < par[3]:
        return False
    return off_s < par[0] - 1e-9 or starts + 1.0 > par[2] + par[1] * distance_km + 1e-9


@noalloc
def advance(st, on, was_on, from_rest, dt):
    """The hold's state ``st = [off time [s], starts [-]]`` after a step of ``dt`` [s] in which
    the engine ran (``on``) or not, from ``was_on``; ``from_rest``: turning it on there is a
    start. Before the cycle: :func:`initial_state`."""
    if on:
        if not was_on and from_rest:
            st[1] += 1.0
        st[0] = 0.0
    else:
        st[0] += dt


def initial_state() -> np.ndarray:
    """The hold's state before the cycle: off for long, no start yet."""
    return np.array([np.inf, 0.0])


def distance_km(problem) -> np.ndarray:
    """Travelled distance [km] at the start of each interval of ``problem``'s cycle."""
    steps = problem.demand.steps
    d = np.asarray(steps.speed_mps, float) * np.asarray(steps.dt_s, float)
    return np.ascontiguousarray(np.concatenate([[0.0], np.cumsum(d)[:-1]]) / 1e3)


def off_steps(problem) -> int:
    """DP's ``n_off``: the steps the engine must stay off before a start from rest, 1 without
    a minimum off-time (a start in the next step is allowed); counted in the cycle's shortest
    step, so that ``n_off`` steps last at least ``min_off_s``."""
    r = problem.restart
    if r is None or r["min_off_s"] <= 0:
        return 1
    dt = float(np.min(problem.demand.steps.dt_s))
    return max(1, math.ceil(r["min_off_s"] / dt - 1e-9))


def start_budget(problem) -> float:
    """The most starts over the cycle DP allows: ``starts_per_km`` x the cycle's distance
    (``inf`` without that limit)."""
    r = problem.restart
    if r is None or not math.isfinite(r["starts_per_km"]):
        return math.inf
    return r["starts_per_km"] * float(problem.cycle.distance_km)


class Hold:
    """A causal controller's restart hold in closed loop (:func:`held`): :meth:`__call__`
    before and :meth:`record` after each decision, in time order, from the controller's own
    commands (the engine on or off as decided, not as measured: a forward model's engine
    still cranking is no second start); a decision again at the same time (the forward
    model's re-decision after an infeasible step) replaces the one recorded there.
    :meth:`reset` starts afresh (the engine off for long, no start yet)."""

    def __init__(self, problem):
        self.active = problem.restart is not None and problem.vehicle.battery is not None
        self.par = parameters(problem)
        if self.active:
            self._t = np.asarray(problem.demand.steps.time_s, float)
            self._d = distance_km(problem)
        self.reset()

    def reset(self) -> None:
        self.on, self.off_since, self.starts, self.t_last = False, -np.inf, 0.0, None
        self._before = (self.on, self.off_since, self.starts)

    def __call__(self, t: float, soc: float, from_rest: bool) -> bool:
        """Whether a start from rest is held back in the interval from time ``t`` [s] at the
        measured ``soc`` (``from_rest``: turning the engine on there is a start)."""
        if not self.active:
            return False
        if self.t_last is not None and abs(t - self.t_last) < 1e-9:  # the same decision again
            self.on, self.off_since, self.starts = self._before
        if self.on or not from_rest:
            return False
        d = float(np.interp(t, self._t, self._d))
        return bool(held(self.par, t - self.off_since, self.starts, d, float(soc)))

    def record(self, t: float, on: bool, from_rest: bool) -> None:
        """The decision at time ``t`` [s]: the engine on (``on``) or off."""
        if not self.active:
            return
        if self.t_last is None or abs(t - self.t_last) >= 1e-9:
            self._before = (self.on, self.off_since, self.starts)
        if on and not self.on and from_rest:
            self.starts += 1.0
        if self.on and not on:
            self.off_since = float(t)
        self.on, self.t_last = bool(on), float(t)


def count_starts(engine_on, from_rest) -> int:
    """Engine starts from rest of the per-interval ``engine_on`` (off before the cycle) where
    ``from_rest`` (:attr:`ems.Problem.starts_from_rest`): what ``Result.engine_starts`` reports
    and the start budget counts."""
    on = np.asarray(engine_on, bool)
    return int(np.count_nonzero(on & ~np.concatenate([[False], on[:-1]]) & np.asarray(from_rest, bool)))


def off_before_starts(engine_on, from_rest, dt_s) -> np.ndarray:
    """The time [s] the engine had been off before each of its starts from rest (``inf`` for a
    start with the engine off since before the cycle), from the per-interval ``engine_on``,
    ``from_rest`` and ``dt_s``: what the minimum off-time bounds from below."""
    on = np.asarray(engine_on, bool)
    rest = np.asarray(from_rest, bool)
    dt = np.broadcast_to(np.asarray(dt_s, float), on.shape)
    out, off = [], np.inf
    for k in range(on.size):
        if on[k]:
            if (k == 0 or not on[k - 1]) and rest[k]:
                out.append(off)
            off = 0.0
        else:
            off += dt[k]
    return np.array(out)
