"""Conventional car: engine, clutch, manual gearbox, final drive, wheels.

Backward evaluation of one interval (speeds [rad/s], torques [N m]):

* gear ``g``: the ``gear`` control if given, else the cycle's gear schedule (R83 for the
  NEDC; a gear-change or clutch-open sample while the car needs traction keeps the last
  engaged gear), else a speed-based shift rule: the highest gear that keeps the engine at or
  above ``shift_speed`` and below 90 % of full-load torque (first gear otherwise).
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

import numpy as np

from ..components.transmission import stage_input_torque, stage_output_torque
from .base import Infeasible, Powertrain, make_operation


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


def shift_gears(engine, gearbox, final_drive, shift_speed_rad_s, steps, aux_W=0.0, extra_torque=None) -> np.ndarray:
    """Gear per interval for cycles without a schedule (an economy-minded driver).

    The highest gear that keeps the engine between ``shift_speed_rad_s`` and its top speed
    with the torque asked below 90 % of full load; where no gear does, the gear with the
    largest torque reserve among those within the speed range (first gear if none).
    ``extra_torque(w)`` adds a machine's torque on the same shaft (parallel hybrids).
    Neutral (0) at standstill.
    """
    e, fd = engine, final_drive
    ratios = np.asarray(gearbox.ratios)
    w = np.asarray(steps.wheel_speed_rad_s)[:, None] * fd.ratio * ratios[None, :]
    t_fd = stage_input_torque(steps.wheel_torque_Nm, fd.ratio, fd.efficiency)[:, None]
    t = stage_input_torque(t_fd, ratios[None, :], gearbox.efficiency) + aux_W / np.maximum(w, 1.0)
    t_avail = e.max_torque(w) + (0.0 if extra_torque is None else extra_torque(w))
    in_range = w <= e.max_speed_rad_s
    ok = (w >= shift_speed_rad_s) & in_range & (t <= 0.9 * t_avail)
    highest = ratios.size - np.argmax(ok[:, ::-1], axis=1)
    reserve = np.where(in_range, t_avail - t, -np.inf)
    fallback = np.argmax(reserve, axis=1) + 1
    gear = np.where(ok.any(axis=1), highest, fallback)
    return np.where(np.asarray(steps.speed_mps) > 0, gear, 0)


class Conventional(Powertrain):
    """Engine + manual gearbox (see the module docstring)."""

    kind = "conventional"
    control_names = ("gear",)

    def __init__(self, vehicle):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.gearbox = d["gearbox"]
        self.final_drive = d["final_drive"]
        self.shift_speed_rad_s = d["shift_speed_rad_s"]
        self.aux_mech_W = vehicle.aux_mechanical_W

    def _gears(self, cycle, steps):
        if cycle.gear is not None:
            return schedule_gears(cycle.gear, steps.wheel_torque_Nm, steps.speed_mps)
        return self.shift_rule(steps)

    def shift_rule(self, steps) -> np.ndarray:
        """Speed-based gear choice per interval (see :func:`shift_gears`)."""
        return shift_gears(self.engine, self.gearbox, self.final_drive, self.shift_speed_rad_s, steps, self.aux_mech_W)

    def control_grid(self, n: int = 21) -> dict:
        return {}

    def _evaluate(self, step, controls):
        e, gb, fd = self.engine, self.gearbox, self.final_drive
        gear = np.asarray(controls.get("gear", step.gear))
        gear = np.where(gear < 0, 0, gear)
        w_wheel = np.asarray(step.wheel_speed_rad_s, dtype=float)
        t_wheel = np.asarray(step.wheel_torque_Nm, dtype=float)
        shape = np.broadcast_shapes(gear.shape, w_wheel.shape)
        gear = np.broadcast_to(gear, shape)
        w_wheel = np.broadcast_to(w_wheel, shape)
        t_wheel = np.broadcast_to(t_wheel, shape)

        bad_gear = (gear < 0) | (gear > gb.n_gears)
        g_safe = np.clip(gear, 0, gb.n_gears)
        ratio = np.concatenate([[np.nan], gb.ratios])[g_safe]
        engaged = (g_safe > 0) & (w_wheel > 0)
        r = np.where(engaged, ratio, 1.0)
        w_fd_in = w_wheel * fd.ratio
        t_fd_in = stage_input_torque(t_wheel, fd.ratio, fd.efficiency)
        w_gb = w_fd_in * r
        t_gb = stage_input_torque(t_fd_in, r, gb.efficiency)

        driving = t_gb > 0
        below_idle = w_gb < e.idle_speed_rad_s
        open_clutch = ~engaged | (below_idle & ~driving)
        slip = engaged & below_idle & driving
        w_e = np.where(open_clutch | slip, e.idle_speed_rad_s, w_gb)
        t_gb = np.where(open_clutch, 0.0, t_gb)

        t_aux = self.aux_mech_W / w_e
        t_e_req = t_gb + t_aux
        t_ct = e.closed_throttle_torque(w_e)
        dragged = t_e_req < t_ct
        t_e = np.where(dragged, t_ct, t_e_req)
        fuel = e.fuel_rate(w_e, t_e)
        cut = dragged & (w_e >= e.fuel_cutoff_speed_rad_s)
        fuel = np.where(cut, 0.0, fuel)

        # torque actually delivered into the gearbox input, and back to the wheel
        t_gb_eff = t_e - t_aux
        t_fd_eff = stage_output_torque(t_gb_eff, r, gb.efficiency)
        t_wheel_eff = fd.output_torque(t_fd_eff)
        t_wheel_eff = np.where(open_clutch, 0.0, t_wheel_eff)
        brake_torque = t_wheel - t_wheel_eff  # <= 0 when the brakes work
        p_wheel = t_wheel * w_wheel
        p_brake = -brake_torque * w_wheel

        p_gb_in = np.where(open_clutch, 0.0, t_gb_eff * w_gb)
        p_fd_in = np.where(open_clutch, 0.0, t_fd_eff * w_fd_in)
        p_wheel_drv = t_wheel_eff * w_wheel
        p_clutch = np.where(slip, t_gb_eff * (w_e - w_gb), 0.0)
        p_e = t_e * w_e
        p_fuel = fuel * e.lhv_J_per_g

        bad_speed, bad_torque = e.limit_violations(w_e, t_e)
        flags = (np.where(bad_torque, Infeasible.ENGINE_TORQUE, 0) | np.where(bad_speed, Infeasible.ENGINE_SPEED, 0)
                 | np.where(bad_gear, Infeasible.CONTROL_RANGE, 0)
                 | np.where((t_wheel > 1e-9) & (w_wheel > 0) & ~engaged, Infeasible.DRIVELINE_OPEN, 0)
                 | np.where(brake_torque > 1e-6 * (1 + np.abs(t_wheel)), Infeasible.ENGINE_TORQUE, 0))
        return make_operation(
            shape, fuel_rate_g_s=fuel, engine_on=np.ones(shape, dtype=bool), engine_speed_rad_s=w_e,
            engine_torque_Nm=t_e, bus_power_W=0.0, gear=np.where(engaged, g_safe, 0), ratio=np.where(engaged, ratio, np.nan),
            wheel_power_W=p_wheel, friction_brake_power_W=p_brake, engine_loss_W=p_fuel - p_e,
            transmission_loss_W=(p_gb_in - p_fd_in) + (p_fd_in - p_wheel_drv), clutch_loss_W=p_clutch,
            aux_power_W=self.aux_mech_W + 0.0 * p_e, fuel_power_W=p_fuel, infeasible=flags.astype(np.int64))
