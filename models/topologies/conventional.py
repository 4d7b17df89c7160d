"""Conventional car: engine, clutch, manual gearbox, final drive, wheels.

Backward evaluation of one interval (speeds [rad/s], torques [N m]):

* gear ``g``: the ``gear`` control if given, else the cycle's gear schedule (R83 for the
  NEDC; a gear-change or clutch-open sample while the car needs traction keeps the last
  engaged gear), else a speed-based shift rule (:func:`shift_gears`): the highest gear that
  keeps the engine at or above ``shift_speed`` and below 90 % of full-load torque (else the
  gear whose full load exceeds the asked torque by the largest factor). ``shift_speed``
  defaults to the WLTP's lowest engine speed in motion for gears above 2 (:func:`shift_speed`).
* ``w_gb = w_wheel r_fd r_g``; ``T_gb = stage(stage(T_wheel, r_fd, eta_fd), r_g, eta_gb)``.
* standstill, neutral, or below idle speed while not driving: the clutch is open, the
  engine idles at ``idle_speed`` and gives only the auxiliary torque; the friction brakes
  hold the car (a traction ask with the driveline open is infeasible).
* launch: below ``idle_speed`` while driving, the clutch slips: the engine runs at idle
  speed and the clutch loses ``T_gb (w_idle - w_gb)``.
* engine torque ``T_e = T_gb + P_aux / w_e``. If ``T_e`` is below the closed-throttle
  torque, the engine is dragged unfuelled (fuel cut-off above ``fuel_cutoff_speed``) and the
  friction brakes take the rest.

Controls: ``gear`` (optional; int, 1..n).
"""
from __future__ import annotations

import functools

import numpy as np

from ..components.transmission import stage_input_torque
from ..physics.conventional import ConventionalRecord
from ..physics.vector import record_array
from .base import Powertrain


def schedule_gears(cycle_gear, wheel_torque_Nm, speed_mps) -> np.ndarray:
    """Per-interval gear from a sampled gear schedule (sample k holds [t_k, t_k+1)).

    Where the schedule has the clutch open (0) while the car is moving and needs traction
    (R83 gear changes), the last engaged gear (or the next one at the start) is kept.
    """
    g = np.asarray(cycle_gear[:-1], dtype=int).copy()
    engaged = g > 0
    idx = np.where(engaged, np.arange(g.size), -1)
    last = np.maximum.accumulate(idx)
    nxt = np.where(engaged, np.arange(g.size), g.size)
    nxt = np.minimum.accumulate(nxt[::-1])[::-1]
    fill = np.where(last >= 0, g[np.clip(last, 0, None)], g[np.clip(nxt, None, g.size - 1)])
    need = (g == 0) & (np.asarray(speed_mps) > 0) & (np.asarray(wheel_torque_Nm) > 0)
    return np.where(need, fill, g)


def wltp_min_drive_speed(engine) -> float:
    """Lowest engine speed [rad/s] in motion of the WLTP gear-shift procedure for gears above
    the second: ``n_min_drive = n_idle + 0.125 (s - n_idle)`` with ``s`` the rated speed, the
    lowest speed of the full-load curve's maximum power (UNECE GTR No. 15, Annex 2,
    paragraph 2(k) (c) of the 2014 text; WLTP-08-14e). The shift rule's default upshift speed:
    the speed a type-approval test driver of a manual car holds at least."""
    w = np.linspace(engine.idle_speed_rad_s, engine.max_speed_rad_s, 2001)
    p = w * np.asarray(engine.max_torque(w))
    s = float(w[np.flatnonzero(p >= p.max() * (1 - 1e-9))[0]])
    return engine.idle_speed_rad_s + 0.125 * (s - engine.idle_speed_rad_s)


def shift_speed(drivetrain: dict, engine) -> float:
    """The shift rule's upshift speed [rad/s]: the vehicle file's ``shift_speed_rpm`` where it
    gives one, else :func:`wltp_min_drive_speed` of the engine."""
    given = drivetrain.get("shift_speed_rad_s")
    return float(given) if given else wltp_min_drive_speed(engine)


#: the shift rule's torque reserve: the highest gear whose asked torque is at most this
#: fraction of what the engine (and the machine on its shaft) can give
SHIFT_TORQUE_FRACTION = 0.9


def shift_gears(engine, gearbox, final_drive, shift_speed_rad_s, steps, aux_W=0.0, extra_torque=None) -> np.ndarray:
    """Gear per interval for cycles without a schedule (an economy-minded driver).

    The highest gear that keeps the engine between ``shift_speed_rad_s`` and its top speed
    with the torque asked at most :data:`SHIFT_TORQUE_FRACTION` of what is available; where
    no gear does, the gear within the speed range where the available torque exceeds the
    asked torque by the largest factor (so that a gear that can follow the step is taken
    wherever one exists; first gear if none is within the range).
    ``extra_torque(w)`` adds a machine's torque on the same shaft (parallel hybrids: what the
    battery can feed it, :meth:`models.topologies.parallel.Parallel.boost_torque`).
    Neutral (0) at standstill.
    """
    e, fd = engine, final_drive
    ratios = np.asarray(gearbox.ratios)
    w = np.asarray(steps.wheel_speed_rad_s)[:, None] * fd.ratio * ratios[None, :]
    t_fd = stage_input_torque(steps.wheel_torque_Nm, fd.ratio, fd.efficiency)[:, None]
    t = (stage_input_torque(t_fd, ratios[None, :], gearbox.efficiencies[None, :]) + gearbox.drag_torques_Nm[None, :]
         + aux_W / np.maximum(w, 1.0))
    t_avail = e.max_torque(w) + (0.0 if extra_torque is None else extra_torque(w))
    in_range = w <= e.max_speed_rad_s
    ok = (w >= shift_speed_rad_s) & in_range & (t <= SHIFT_TORQUE_FRACTION * t_avail)
    highest = ratios.size - np.argmax(ok[:, ::-1], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.where(in_range, np.where(t > 0, t_avail / t, np.inf), -np.inf)
    fallback = np.argmax(margin, axis=1) + 1
    gear = np.where(ok.any(axis=1), highest, fallback)
    gear = np.where(np.asarray(steps.speed_mps) > 0, gear, 0)
    return no_short_upshifts(gear, np.asarray(steps.dt_s, dtype=float) * np.ones(gear.size))


#: a gear used this long [s] or shorter between two uses of the same lower gear is replaced by it
SHORT_GEAR_S = 5.0


def no_short_upshifts(gear, dt_s) -> np.ndarray:
    """The WLTP's correction against gear hunting (UNECE GTR No. 15, Annex 2, paragraph 4(f)):
    a gear used for 1 to :data:`SHORT_GEAR_S` seconds, with the same lower gear before and
    after it, is replaced by that lower gear (``3, 4, 4, 3`` becomes ``3, 3, 3, 3``); applied
    twice, as the GTR checks the sequence twice. The lower gear was used on both sides, so it
    is within its speed range and gives more wheel torque than the gear it replaces.
    ``gear`` per interval, ``dt_s`` the intervals' lengths [s]."""
    g = np.array(gear, dtype=np.int64)
    for _ in range(2):
        change = np.flatnonzero(np.diff(g) != 0) + 1
        starts = np.concatenate(([0], change))
        ends = np.concatenate((change, [g.size]))
        for r in range(1, starts.size - 1):
            a, b = starts[r], ends[r]
            before, here, after = g[starts[r] - 1], g[a], g[b]
            if 0 < before == after < here and float(np.sum(dt_s[a:b])) <= SHORT_GEAR_S:
                g[a:b] = before
    return g


class Conventional(Powertrain):
    """Engine + manual gearbox (see the module docstring)."""

    kind = "conventional"
    control_names = ("gear",)

    def __init__(self, vehicle):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.gearbox = d["gearbox"]
        self.final_drive = d["final_drive"]
        self.shift_speed_rad_s = shift_speed(d, self.engine)
        self.aux_mech_W = vehicle.aux_mechanical_W

    manual_gearbox = True

    @property
    def gear_ratios(self) -> np.ndarray:
        return np.asarray(self.gearbox.ratios, dtype=float)

    def gears(self, cycle, steps):
        if cycle.gear is not None:
            return schedule_gears(cycle.gear, steps.wheel_torque_Nm, steps.speed_mps)
        return self.shift_rule(steps)

    def shift_rule(self, steps) -> np.ndarray:
        """Speed-based gear choice per interval (see :func:`shift_gears`)."""
        return shift_gears(self.engine, self.gearbox, self.final_drive, self.shift_speed_rad_s, steps, self.aux_mech_W)

    def control_grid(self, n: int = 21) -> dict:
        return {}

    @functools.cached_property
    def record(self) -> ConventionalRecord:
        gb, fd = self.gearbox, self.final_drive
        return ConventionalRecord(engine=self.engine.record, gear_ratios=record_array(gb.ratios),
                                  n_gears=int(gb.n_gears), fd_ratio=float(fd.ratio), fd_eta=float(fd.efficiency),
                                  gb_eta=record_array(gb.efficiencies), gb_drag=record_array(gb.drag_torques_Nm),
                                  aux=float(self.aux_mech_W), j_engine=float(self.engine.inertia_kgm2),
                                  j_final=self.final_drive_inertia_kgm2)

    def control_args(self, controls, gear):
        return 0, 0.0, 0.0, controls.get("gear", gear)
