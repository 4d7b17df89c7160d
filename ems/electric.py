"""The driver's electric-mode button: where it is pressed, the engine stays off unless
electric drive cannot give the demand (the 2004 thesis's open question, issue 19).

Where the button is pressed (:func:`requested_steps`, from ``Problem(electric_request=...)``):

* a time window of the cycle, ``{"time_s": [[t0, t1], ...]}``: the intervals that start at
  ``t0 <= t_k < t1`` [s];
* a distance window, ``{"distance_km": [[d0, d1], ...]}``: the intervals that start at a
  travelled distance ``d0 <= d_k < d1`` [km];
* a speed limit, ``{"below_kmh": v}``: the intervals whose mean speed is below ``v`` [km/h].

What it does in an interval where it is pressed (:func:`forbidden`): every control that runs
the engine is forbidden, if a control with the engine off can give the demand, i.e. the
powertrain allows it (traction, machine limits) and the battery can deliver its bus power.
Otherwise (more than the motor can give, or more than the battery gives) the engine may run,
as in a real car whose button lets the engine start on a kick-down.

The battery's reserve: a causal controller honours the button only while the measured SOC is
at or above ``soc_reserve`` (default :data:`RESERVE` of the battery's SOC window above its
bottom; the request's key ``"soc_reserve"`` [-] sets another), as a real car cancels its
electric mode when the battery runs low (Toyota's owner's manuals: "EV drive mode may be
cancelled ... if the hybrid battery charge is low"); without it, a causal controller held in
electric drive empties the battery to its window's bottom and cannot follow the cycle after
(the engine alone cannot give a Prius's wheels what the UDDS asks at 30 km/h). DP, which
knows the window in advance, arrives with the charge it needs.

Where the battery's limit depends on the SOC, the control table that DP and ECMS decide on
(which does not know the SOC) judges by the battery's limits at the bottom of its SOC window
(``soc_min``: its discharge power, and its charge power at ``soc_max``), the least it can
always give; a causal controller judges at its measured SOC (the rule strategies' compiled
step tries the engine-off control first and falls back to the nearest feasible one; DP's
and ECMS's closed-loop controllers take :func:`forbidden` at the measured SOC).
"""
from __future__ import annotations

import numpy as np

from .errors import ProblemError

#: the bit a control forbidden by the button carries in a control table's ``infeasible``
#: (beyond every :class:`models.Infeasible` reason and :data:`ems.table.REPEATED`)
ELECTRIC_REQUEST = 1 << 41
KINDS = ("time_s", "distance_km", "below_kmh")
#: the default reserve below which a causal controller does not honour the button: this
#: fraction of the SOC window above its bottom (an assumption: the cars' thresholds are not published)
RESERVE = 0.1


def requested_steps(request: dict, cycle) -> np.ndarray:
    """Per interval of ``cycle``, whether the button is pressed (module docstring); a bad
    ``request`` raises :class:`ems.ProblemError` naming the key, the value and what is allowed."""
    where = {k: v for k, v in request.items() if k != "soc_reserve"} if isinstance(request, dict) else None
    if where is None or len(where) != 1 or next(iter(where)) not in KINDS:
        raise ProblemError(f"electric_request = {request!r}: give one of {list(KINDS)} (and optionally "
                           f"soc_reserve), e.g. {{'time_s': [[0, 589]]}} or {{'below_kmh': 50}}")
    kind, value = next(iter(where.items()))
    t = np.asarray(cycle.time_s, dtype=float)
    v = np.asarray(cycle.speed_mps, dtype=float)
    if kind == "below_kmh":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise ProblemError(f"electric_request below_kmh = {value!r} must be a speed > 0 [km/h]")
        return np.ascontiguousarray(0.5 * (v[:-1] + v[1:]) * 3.6 < float(value))
    try:
        windows = np.asarray(value, dtype=float).reshape(-1, 2)
    except (TypeError, ValueError):
        windows = None
    bad = windows is None or windows.size == 0 or not np.all(np.isfinite(windows))
    if bad or np.any(windows[:, 1] <= windows[:, 0]):
        raise ProblemError(f"electric_request {kind} = {value!r}: give windows [[start, end], ...] with start < end")
    if kind == "time_s":
        at = t[:-1]
        end = t[-1]
    else:
        at = np.concatenate([[0.0], np.cumsum(0.5 * (v[:-1] + v[1:]) * np.diff(t))])[:-1] / 1e3
        end = float(np.sum(0.5 * (v[:-1] + v[1:]) * np.diff(t))) / 1e3
    if np.any(windows[:, 0] >= end) or np.any(windows[:, 0] < 0):
        raise ProblemError(f"electric_request {kind} = {value!r}: every window must start inside the cycle "
                           f"(0 to {end:.4g} {kind.split('_')[1]} on {cycle.name})")
    out = np.zeros(at.size, dtype=bool)
    for lo, hi in windows:
        out |= (at >= lo) & (at < hi)
    return np.ascontiguousarray(out)


def reserve_soc(request: dict, battery, name: str = "electric_request") -> float:
    """The SOC [-] below which a causal controller does not honour the button (module
    docstring), or the engine restart restriction (``name``, :mod:`ems.restart`); a
    ``soc_reserve`` outside the battery's SOC window raises ``ProblemError``."""
    lo, hi = battery.soc_min, battery.soc_max
    r = request.get("soc_reserve")
    r = lo + RESERVE * (hi - lo) if r is None else r
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not lo <= r <= hi:
        raise ProblemError(f"{name} soc_reserve = {r!r} must lie in the SOC window [{lo}, {hi}] of "
                           f"battery {battery.name}")
    return float(r)


def forbidden(engine_on, infeasible, bus_power_W, max_discharge_W, max_charge_W) -> np.ndarray:
    """The controls the pressed button forbids (module docstring), per row of the last axis:
    those that run the engine, in every row where a control with the engine off is allowed
    by the powertrain (``infeasible == 0``) and within the battery's terminal-power limits
    ``max_charge_W <= P_bus <= max_discharge_W`` (charging < 0)."""
    on = np.asarray(engine_on, dtype=bool)
    bus = np.asarray(bus_power_W, dtype=float)
    electric_ok = (~on) & (np.asarray(infeasible) == 0) & (bus <= max_discharge_W) & (bus >= max_charge_W)
    return on & np.any(electric_ok, axis=-1, keepdims=True)


def table_limits(battery) -> tuple[float, float]:
    """The battery's terminal-power limits a control table judges by [W]: its discharge power
    at the bottom of its SOC window and its charge power (< 0) at the top (module docstring)."""
    return (float(np.ravel(battery.max_discharge_power(battery.soc_min))[0]),
            float(np.ravel(battery.max_charge_power(battery.soc_max))[0]))


def electric_button(infeasible, engine_on, bus_power_W, battery, soc: float) -> np.ndarray:
    """A causal controller's row of controls at the measured ``soc`` with the button pressed:
    ``infeasible`` with :data:`ELECTRIC_REQUEST` set on the controls :func:`forbidden` bans at
    the battery's limits at ``soc``."""
    inf = np.asarray(infeasible, dtype=np.int64)
    lim = (float(np.ravel(battery.max_discharge_power(soc))[0]), float(np.ravel(battery.max_charge_power(soc))[0]))
    return np.where(forbidden(engine_on, inf, bus_power_W, *lim), inf | ELECTRIC_REQUEST, inf)


def bans(problem, infeasible) -> tuple:
    """``(relaxed, banned, reserve)`` of a control table's flags ``infeasible`` for the
    compiled loops over it: the flags with the button's bans lifted (what a controller
    decides on below the reserve SOC), where the button bans (bool), and the reserve SOC [-]
    from which the bans hold; without a request, ``infeasible`` itself, nothing banned and a
    reserve never reached (``inf``)."""
    inf = np.asarray(infeasible)
    if problem.electric_steps is None or problem.vehicle.battery is None:
        return inf, np.zeros(inf.shape, np.bool_), np.inf
    bit = np.int64(ELECTRIC_REQUEST)
    return (np.ascontiguousarray(inf & ~bit), np.ascontiguousarray((inf & bit) != 0),
            float(problem.electric_reserve_soc))
