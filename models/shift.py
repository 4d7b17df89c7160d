"""A manual gear change in a backward-model interval: what opening the clutch costs.

The forward model shifts a manual gearbox through its clutch (:class:`models.ForwardSettings`:
``shift_time_s``, ``engine_time_constant_s``, whose defaults are the constants here). The
backward model books the same shift in an interval that starts with a change between two
engaged gears: of the gear the strategy chooses (dynamic programming on the Insight, ECMS with
``decide_gear``) or of the shift rule's (:func:`put_off`; a cycle's prescribed gears, R83's
for the NEDC, change with the schedule's own clutch-open samples and are not booked):

* for ``t_s = min(SHIFT_TIME_S, dt)`` the clutch is open: the throttle is lifted (the engine
  unfuelled), neither the engine nor the machine on its shaft reaches the wheels, a braking is
  on the friction brakes alone (the regeneration of that time is lost), and a driving car
  coasts; the engine keeps turning (synchronised to the gear being engaged), its drag
  carried by the machine on its shaft where the engine is not declutched (the Insight's
  IMA motor; without it the engine's kinetic energy would pay the drag and the clutch
  would restore it; the forward model holds it the same way, :func:`open_controls`);
* for the rest, ``t_c = dt - t_s``, the gear is engaged: a driving interval's wheel work is
  delivered in ``t_c`` (wheel torque and the geared parts' acceleration ``dt / t_c`` times
  the interval's), a braking as asked; the engine's power rises again from zero with the time
  constant ``tau = ENGINE_TIME_CONSTANT_S``, on average ``phi = 1 - (tau / t_c)(1 - e^(-t_c / tau))``
  of its command over ``t_c`` (the engine load or power control times ``phi``; the machine
  makes up the rest within its limits, or the shift is infeasible there).

The interval's rates (fuel and every power of :data:`RATES`) are the time-weighted means of
the two parts, so the energy books close as each part's do; the speeds, torques, gear and
engine state reported are the engaged part's, its infeasibility flags those of both parts.
A shift that cannot be put off (the gear before cannot turn the engine at this interval's
speed, :func:`forced`) whose engaged part cannot make up the open time's wheel work is booked
as the interval without the open clutch (:func:`quick`): near full load at a top or bottom
engine speed. (Shifts that could be put off pay in full: allowing the same to every shift
near full load, dynamic programming took 82 of its 171 shifts on the UDDS that way, free, and
the closed loop burnt 6.4 % more than the plan.)

The shift time is judged (a driver's manual shift interrupts the traction for about 0.3-1 s;
the thesis gives none); the engine's time constant is the forward model's power lag.
"""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from .jit import noalloc
from .physics.evaluate import operating_point
from .physics.point import POINT_FIELDS
from .topologies.base import BRAKE_SHARE

#: clutch-open time of a manual gear change [s] (judged, see the module docstring)
SHIFT_TIME_S = 0.4
#: the engine's power response, a first-order lag [s] (the forward model's)
ENGINE_TIME_CONSTANT_S = 0.2
#: the fields that are rates (fuel [g/s], powers [W]): time-weighted over a shift's two parts
RATES = ("fuel_rate_g_s", "motor_electric_power_W", "generator_electric_power_W", "bus_power_W",
         "wheel_power_W", "friction_brake_power_W", "engine_loss_W", "motor_loss_W", "generator_loss_W",
         "transmission_loss_W", "clutch_loss_W", "aux_power_W", "fuel_power_W", "driveline_kinetic_W")
#: the kernel row's columns of :data:`RATES` (:mod:`models.physics.point`)
RATE_COLUMNS = np.array([POINT_FIELDS.index(f) for f in RATES])
_FLAGS = POINT_FIELDS.index("infeasible")
_BUS = POINT_FIELDS.index("bus_power_W")
#: :attr:`models.topologies.Demand.rule_shifts`, per interval: no shift of the shift rule's
#: gear, a shift (booked in full), a shift that cannot be put off (booked as :func:`quick`)
NO_SHIFT, SHIFT, FORCED = 0, 1, 2
#: the power controls the engine's lag scales (the first a topology has)
POWER_CONTROLS = ("engine_load", "engine_power_W")


def open_fraction(dt_s, shift_time_s: float = SHIFT_TIME_S):
    """``t_s / dt`` [-]: the share of an interval of length ``dt_s`` [s] with the clutch open."""
    return np.minimum(shift_time_s, np.asarray(dt_s, dtype=float)) / np.asarray(dt_s, dtype=float)


def lag_factor(t_closed_s, tau_s: float = ENGINE_TIME_CONSTANT_S):
    """``phi`` [-]: the mean of ``1 - exp(-t / tau)`` over ``0 <= t <= t_closed_s`` (1 without a
    lag, 0 with no engaged time)."""
    t = np.asarray(t_closed_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = 1.0 - (tau_s / t) * (1.0 - np.exp(-t / tau_s)) if tau_s > 0 else np.ones(t.shape)
    return np.where(t > 0, phi, 0.0)


def factors(dt_s, wheel_torque_Nm, shift_time_s: float = SHIFT_TIME_S, tau_s: float = ENGINE_TIME_CONSTANT_S):
    """``(f, squeeze, phi)`` of a shift interval: the open share (:func:`open_fraction`), the
    engaged part's factor on the wheel torque and the geared parts' acceleration (``1 / (1 -
    f)`` driving, 1 braking) and on the engine's power control (:func:`lag_factor`)."""
    f = open_fraction(dt_s, shift_time_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        squeeze = np.where(np.asarray(wheel_torque_Nm, dtype=float) > 0, 1.0 / (1.0 - f), 1.0)
    return f, squeeze, lag_factor(np.asarray(dt_s, dtype=float) * (1.0 - f), tau_s)


def decision_rows(pt, w_wheel: float, t_wheel: float, grid: dict, dw_wheel: float, dt_s: float,
                  plain=None) -> np.ndarray:
    """:meth:`Powertrain.decision_row` of the controls ``grid`` (the gear among them) in an
    interval of ``dt_s`` [s] that starts with a shift into each control's gear (module
    docstring): the kernel rows of the engaged and the open parts, mixed (:func:`mix_rows`);
    ``plain``: the interval's own rows, for a forced shift (:func:`quick`)."""
    f, squeeze, phi = (float(x) for x in factors(dt_s, t_wheel))
    drive = t_wheel > 0
    engaged = pt.decision_row(w_wheel, t_wheel * squeeze, 0, engaged_controls(grid, phi), dw_wheel * squeeze,
                              pt.brake_parents(grid))  # (the grid's structure, its power scaled)
    n = np.size(grid["gear"])
    coast = pt.decision_row(w_wheel, min(t_wheel, 0.0), 0, open_controls(grid), 0.0 if drive else dw_wheel,
                            np.arange(n, dtype=np.int64))  # (every column at share 1: its own parent)
    rows = mix_rows(engaged, coast, f)
    if plain is None:
        return rows
    return np.where(keeps_traction(rows[:, _FLAGS], plain[:, _FLAGS])[:, None], plain, rows)


def engaged_controls(controls: dict, phi) -> dict:
    """The engaged part's controls: the engine's power control times ``phi`` (its lag)."""
    out = dict(controls)
    power = next((c for c in POWER_CONTROLS if c in controls), None)
    if power is not None:
        out[power] = np.asarray(controls[power], dtype=float) * phi
    return out


def open_controls(controls: dict, brakes: bool = True) -> dict:
    """The open part's controls: the throttle lifted (the power control 0), every braking on
    the friction brakes (share 1; ``brakes=False``: a powertrain without the brake-share
    control, whose brakes take every braking anyway), the gear the one being engaged (the
    engine turns with it: the machine on its shaft holds its speed against its drag, where it
    is not declutched). The share shaped as the gear, the power as itself (floats for one
    point's controls: the forward model's step in a shift)."""
    out = dict(controls)
    if brakes:
        out[BRAKE_SHARE] = _filled(controls.get("gear", 0.0), 1.0)
    power = next((c for c in POWER_CONTROLS if c in controls), None)
    if power is not None:
        out[power] = _filled(controls[power], 0.0)
    return out


def _filled(like, x: float):
    """``x`` shaped as ``like``: an array, or a float where ``like`` is a scalar."""
    return np.full(np.shape(like), x) if np.ndim(like) else float(x)


def parts(steps, controls: dict, shift_time_s: float = SHIFT_TIME_S, tau_s: float = ENGINE_TIME_CONSTANT_S,
          brakes: bool = True):
    """``(engaged demand, engaged controls, open demand, open controls, f)`` of intervals
    ``steps`` (:class:`models.topologies.StepDemand`) with a gear change at their start, at
    ``controls`` (broadcast against ``steps``; the gear given as a control), ``f`` the open
    share (:func:`open_fraction`; ``brakes`` as :func:`open_controls`); module docstring."""
    f, squeeze, phi = factors(steps.dt_s, steps.wheel_torque_Nm, shift_time_s, tau_s)
    drive = np.asarray(steps.wheel_torque_Nm, dtype=float) > 0
    coast = replace(steps, wheel_torque_Nm=np.minimum(np.asarray(steps.wheel_torque_Nm, dtype=float), 0.0),
                    wheel_acceleration_rad_s2=np.where(drive, 0.0, steps.wheel_acceleration_rad_s2))
    return steps.scaled(squeeze), engaged_controls(controls, phi), coast, open_controls(controls, brakes), f


def evaluate(pt, steps, controls: dict, forced=None, with_share: bool = False, shift_time_s: float = SHIFT_TIME_S,
             tau_s: float = ENGINE_TIME_CONSTANT_S):
    """The :class:`models.Operation` of intervals ``steps`` that start with a shift into the
    gear of ``controls`` on powertrain ``pt`` (module docstring): :meth:`Powertrain.evaluate`
    of each part, time-weighted (:func:`mix`); where the shift is ``forced`` (per interval,
    :func:`forced`), the interval without the open clutch where only that is feasible
    (:func:`quick`). ``with_share``: also each point's open share (``f``, 0 where quick)."""
    engaged, closed, coast, opened, f = parts(steps, controls, shift_time_s, tau_s, BRAKE_SHARE in pt.accepted_controls)
    op = mix(pt.evaluate(engaged, closed), pt.evaluate(coast, opened), f)
    use = np.zeros(np.shape(op.infeasible), dtype=bool)
    if forced is not None and np.any(forced):
        op, use = quick(op, pt.evaluate(steps, controls), forced)
    return (op, np.where(use, 0.0, f)) if with_share else op


def forced(pt, w_wheel, gear) -> np.ndarray:
    """Whether a shift out of ``gear`` cannot be put off at the wheel speed ``w_wheel``
    [rad/s]: the engine would turn below its lowest speed in that gear
    (:attr:`Powertrain.min_drive_speeds`) or above its top speed (never for gear 0 or at rest);
    :func:`out_of_range` at each point (broadcast)."""
    w, g = np.broadcast_arrays(np.asarray(w_wheel, dtype=float), np.asarray(gear, dtype=np.int64))
    out = np.empty(w.shape, dtype=np.bool_)
    _forced_loop(np.ascontiguousarray(w).reshape(-1), np.ascontiguousarray(g).reshape(-1),
                 *_speed_range(pt), out.reshape(-1))
    return out


def _speed_range(pt) -> tuple:
    """``(ratio, w_min, w_max)`` of :func:`out_of_range` for powertrain ``pt``: per gear the
    ratio from the wheels to the engine and the lowest engine speed [rad/s] in motion, and the
    engine's top speed [rad/s]."""
    return (np.ascontiguousarray(pt.final_drive.ratio * pt.gear_ratios, dtype=float),
            np.ascontiguousarray(pt.min_drive_speeds, dtype=float), float(pt.engine.max_speed_rad_s))


@noalloc
def out_of_range(w_wheel, gear, ratio, w_min, w_max):
    """Whether ``gear`` (1..n; 0 none) cannot turn the engine at the wheel speed ``w_wheel``
    [rad/s] in motion: below its lowest speed in that gear ``w_min[gear - 1]`` or above the top
    speed ``w_max`` [rad/s], ``ratio[gear - 1]`` the ratio from the wheels to the engine."""
    if gear <= 0 or w_wheel <= 0:
        return False
    w_e = w_wheel * ratio[gear - 1]
    return w_e < w_min[gear - 1] or w_e > w_max


@noalloc
def _forced_loop(w, g, ratio, w_min, w_max, out):
    for i in range(w.size):
        out[i] = out_of_range(w[i], min(g[i], ratio.size), ratio, w_min, w_max)


def quick(shifted, plain, where=True):
    """``(operation, quick)``: the shift's operation ``shifted``, or, ``where`` it is forced
    (:func:`forced`) and the engaged gear cannot make up the open time's wheel work, the
    interval's own ``plain`` one, feasible: the driver shifts without lifting off. (The real car
    would fall behind the trace for a moment, which a backward model, on the trace at every
    sample, cannot represent; without this a long full-load acceleration that runs the engine
    to its top speed would have no way through.) ``quick`` marks those points."""
    use = np.asarray(where, dtype=bool) & keeps_traction(shifted.infeasible, plain.infeasible)
    return (choose(use, plain, shifted) if np.any(use) else shifted), use


def keeps_traction(shift_flags, plain_flags) -> np.ndarray:
    """Where a forced shift keeps the traction (:func:`quick`): its shift point infeasible
    (``shift_flags``, the :class:`models.Infeasible` mask), its own point feasible."""
    return (np.asarray(shift_flags) != 0) & (np.asarray(plain_flags) == 0)


def choose(mask, a, b):
    """The :class:`models.Operation` that is ``a``'s where ``mask`` is set, ``b``'s elsewhere
    (every field; those ``b`` lacks stay None)."""
    return type(b)(**{fl.name: (None if getattr(b, fl.name) is None else
                                np.where(mask, getattr(a, fl.name), getattr(b, fl.name))) for fl in fields(b)})


def mix(engaged, opened, f):
    """The shift interval's :class:`models.Operation` from its engaged and open parts
    (broadcast), ``f`` the open share: :data:`RATES` time-weighted, the flags of both, the
    rest the engaged part's."""
    values = {}
    f = np.asarray(f, dtype=float)
    shape = np.broadcast_shapes(np.shape(engaged.fuel_rate_g_s), np.shape(opened.fuel_rate_g_s), f.shape)
    for fl in fields(engaged):
        a = getattr(engaged, fl.name)
        if a is None:
            values[fl.name] = None
        elif fl.name in RATES:
            values[fl.name] = (1.0 - f) * np.asarray(a, float) + f * np.asarray(getattr(opened, fl.name), float)
        elif fl.name == "infeasible":
            values[fl.name] = np.asarray(a) | np.asarray(opened.infeasible)
        else:
            values[fl.name] = np.broadcast_to(a, shape)
    return type(engaged)(**values)


def mix_rows(engaged: np.ndarray, opened: np.ndarray, f: float) -> np.ndarray:
    """:func:`mix` on kernel rows (``(..., N_OUT)``, :mod:`models.physics.point`; :func:`mix_into`
    on each)."""
    out = np.array(np.broadcast_to(engaged, np.broadcast_shapes(engaged.shape, opened.shape)), dtype=float)
    flat_out = out.reshape(-1, out.shape[-1])
    flat_open = np.ascontiguousarray(np.broadcast_to(opened, out.shape), dtype=float).reshape(flat_out.shape)
    _mix_loop(flat_out, flat_open, float(f))
    return out


@noalloc
def mix_into(out, opened, f):
    """:func:`mix` on one kernel row: ``out`` (the engaged part's row) becomes the shift's,
    ``opened`` the open part's row, ``f`` the open share."""
    for c in RATE_COLUMNS:
        out[c] = (1.0 - f) * out[c] + f * opened[c]
    out[_FLAGS] = float(int(out[_FLAGS]) | int(opened[_FLAGS]))


@noalloc
def _mix_loop(out, opened, f):
    for i in range(out.shape[0]):
        mix_into(out[i], opened[i], f)


#: the width of :func:`step_columns`'s rows
N_STEP_COLUMNS = 5


def step_columns(steps, kind, brakes: bool) -> np.ndarray:
    """Per interval of ``steps``, what :func:`shift_point` needs, ``(n, 5)``: the kind of its
    shift (``kind``, :func:`put_off`; None: none), the open share, the engaged part's factors on
    the wheel torque and on the engine's power (:func:`factors`), and whether a braking is on the
    friction brakes while the clutch is open (``brakes``, :func:`open_controls`: 1)."""
    n = np.size(steps.dt_s)
    out = np.zeros((n, N_STEP_COLUMNS))
    if kind is not None:
        out[:, 0] = kind
        out[:, 1:4] = np.column_stack(factors(np.asarray(steps.dt_s, dtype=float),
                                              np.asarray(steps.wheel_torque_Nm, dtype=float)))
        out[:, 4] = float(brakes)
    return out


@noalloc
def shift_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, sh, buf, out):
    """The kernel row of one interval into ``out`` (:func:`models.physics.evaluate.operating_point`
    of control ``(a, b)`` in control mode ``mode``), where its row ``sh`` of
    :func:`step_columns` says it starts with a shift into ``gear``: the engaged part at the
    factored torque and engine power (``a``, the engine's power or load in the manual
    gearbox's control modes 0, 2, 3), the open part unfuelled at the coasting (braked) wheel
    torque, mixed (:func:`mix_into`); for a shift that cannot be put off, the interval's own
    row where only that is feasible (:func:`quick`). ``buf``: two row buffers. The compiled
    :func:`evaluate`, for one point of the rule-based strategies' step (:mod:`ems.rule_kernels`)."""
    if sh[0] == NO_SHIFT:
        operating_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out)
        return
    f, squeeze, phi = sh[1], sh[2], sh[3]
    lagged = a * phi if mode == 0 or mode == 2 or mode == 3 else a  # (an engine power or load)
    operating_point(rec, mode, w_wheel, t_wheel * squeeze, dw_wheel * squeeze, lagged, b, gear, out)
    if sh[4] > 0:
        operating_point(rec, mode, w_wheel, 0.0, 0.0, 0.0, b, gear, buf[0])
    else:
        operating_point(rec, mode, w_wheel, min(t_wheel, 0.0), dw_wheel if t_wheel <= 0 else 0.0, 0.0, b, gear,
                        buf[0])
    mix_into(out, buf[0], f)
    if sh[0] == FORCED and out[_FLAGS] != 0:
        operating_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, buf[1])
        if buf[1][_FLAGS] == 0:
            for c in range(out.size):
                out[c] = buf[1][c]


def shifts(gear) -> np.ndarray:
    """Per interval, whether it starts with a gear change: the engaged gear (``gear``, 0 where
    the clutch is open, at rest) differs from the previous interval's, both engaged."""
    g = np.asarray(gear)
    out = np.zeros(g.shape, dtype=bool)
    out[1:] = (g[1:] > 0) & (g[:-1] > 0) & (g[1:] != g[:-1])
    return out


#: engine loads (or powers) per gear on which :func:`put_off` tries an interval: the decision
#: grid without the gear, every tenth of full load
PROBE_POINTS = 11


def put_off(pt, steps) -> tuple:
    """``(gear, kind)``: the shift rule's gears ``steps.gear`` (:class:`models.topologies.StepDemand`
    of a whole cycle) as a driver who shifts through the clutch drives them, and per interval
    the kind of its shift (:data:`NO_SHIFT`, :data:`SHIFT`, :data:`FORCED`).

    A change between two engaged gears at an interval's start is a shift (module docstring).
    Where the gear being engaged cannot make it (no control of the decision grid of
    :data:`PROBE_POINTS` values feasible as a shift with the battery at the bottom of its SOC
    window, as the shift rule's motor torque counts it) and the gear engaged before can still
    drive the interval (at its engine speed from the interval's start to its end, :func:`forced`,
    and feasible there), the shift is put off: the gear before is kept for the interval, and
    the next one tries again. (A driver accelerating hard does not shift up into a gear that
    cannot pull; the forward model follows these gears.) A shift the gear before cannot put off
    is :data:`FORCED`: booked as :func:`quick` where only the interval's own point is feasible.
    One compiled pass (:func:`_put_off_loop`, :func:`shift_point` on each probe)."""
    g = np.array(steps.gear, dtype=np.int64)
    kind = np.zeros(g.size, dtype=np.int64)
    if not np.any(shifts(g)):
        return g, kind
    grid = {n: np.ravel(np.asarray(v, dtype=float)) for n, v in pt.decision_grid(PROBE_POINTS, False).items()}
    n_p = next(iter(grid.values())).size if grid else 1
    ratios = pt.gear_ratios
    probes = [pt.control_args({**grid, "gear": np.full(n_p, float(i + 1))}, i + 1) for i in range(ratios.size)]
    modes = np.array([int(np.ravel(m)[0]) for m, *_ in probes], dtype=np.int64)
    a, b, gear = (np.array([np.broadcast_to(np.asarray(x[i], dtype=float), (n_p,)) for x in probes])
                  for i in (1, 2, 3))
    p_max = np.inf if pt.battery is None else float(pt.battery.max_discharge_power(pt.battery.soc_min))
    f = lambda x: np.ascontiguousarray(np.asarray(x, dtype=float))  # noqa: E731
    cols = step_columns(steps, np.full(g.size, SHIFT), BRAKE_SHARE in pt.accepted_controls)
    _put_off_loop(pt.record, f(steps.wheel_speed_rad_s), f(steps.wheel_torque_Nm), f(steps.wheel_acceleration_rad_s2),
                  f(steps.dt_s), cols, g, kind, modes, a, b, np.rint(gear).astype(np.int64), p_max,
                  *_speed_range(pt), np.empty((2, len(POINT_FIELDS))), np.empty(len(POINT_FIELDS)))
    return g, kind


@noalloc
def _put_off_loop(rec, w, t, dw, dt, cols, gear, kind, modes, a, b, g_arg, p_max, ratio, w_min, w_max, buf, out):
    """:func:`put_off`'s pass over the intervals, ``gear`` changed and ``kind`` set in place: per
    gear ``i`` the probe controls ``(modes[i], a[i, j], b[i, j], g_arg[i, j])`` of the compiled
    point, ``cols`` the intervals' :func:`step_columns` (every one a shift), ``ratio``, ``w_min``,
    ``w_max`` the gears' speed range (:func:`out_of_range`)."""
    for k in range(1, w.size):
        g0, g1 = gear[k - 1], gear[k]
        if g0 <= 0 or g1 <= 0 or g0 == g1:
            continue
        i = g1 - 1
        make = False
        for j in range(a.shape[1]):
            shift_point(rec, modes[i], w[k], t[k], dw[k], a[i, j], b[i, j], g_arg[i, j], cols[k], buf, out)
            if out[_FLAGS] == 0 and out[_BUS] <= p_max:
                make = True
                break
        if make:
            kind[k] = SHIFT
            continue
        i = g0 - 1
        half = 0.5 * dw[k] * dt[k]
        hold = False
        if not (out_of_range(w[k] - half, g0, ratio, w_min, w_max) or out_of_range(w[k] + half, g0, ratio, w_min,
                                                                                    w_max)):
            for j in range(a.shape[1]):
                operating_point(rec, modes[i], w[k], t[k], dw[k], a[i, j], b[i, j], g_arg[i, j], out)
                if out[_FLAGS] == 0 and out[_BUS] <= p_max:
                    hold = True
                    break
        if hold:
            gear[k] = g0
        else:
            kind[k] = FORCED
