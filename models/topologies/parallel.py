"""Parallel hybrid: engine and motor on one input shaft, then a CVT or a manual gearbox,
final drive, wheels (thesis chapter 6: the CVT parallel; the Honda Insight: IMA motor on
the crankshaft before a 5-speed manual gearbox).

Controls
--------
``engine_power_W`` : brake power of the engine [W], >= 0. ``0`` means unfuelled: the engine
    is declutched and stopped where the vehicle has an engine clutch (``engine_clutch``),
    otherwise it is dragged at closed throttle with fuel cut-off (or stopped below idle
    speed, when the driveline clutch is open).
``gear`` (manual, optional) : gear 1..n; the cycle's schedule or the shift rule otherwise.
``cvt_ratio`` (CVT, optional) : input / output speed ratio. Otherwise, with the engine
    fuelled, the ratio puts the engine at the least-fuel speed for its power (its optimal
    operating line, within the ratio range), and with the engine off it is the ratio, of
    nine spread over the range, that draws the least electrical power.

Equations (speeds [rad/s], torques [N m])
-----------------------------------------
``w_out = w_wheel r_fd``, ``T_out = stage(T_wheel, r_fd, eta_fd)``;
shaft speed ``w_s = r w_out`` (clutch slips to ``w_s = max(w_s, launch speed)`` when the
engine is fuelled or must turn; at standstill the driveline clutch is open and the engine
may charge through the motor); shaft torque ``T_s = stage(T_out, r, eta_tx)``;
``T_e = P_e / w_s``; motor (speed ratio ``r_m`` to the shaft) ``w_m = r_m w_s``,
``T_m = (T_s - T_e) / r_m``. When braking with the engine unfuelled the motor regenerates
down to its generating limit and ``max_regen_power``, the friction brakes take the rest.
Bus power ``P_bus = P_el,m(w_m, T_m) + P_aux``.
"""
from __future__ import annotations

import numpy as np

from ..components.transmission import CVT, stage_input_torque, stage_output_torque
from .base import Infeasible, Powertrain, make_operation, regen_clamp, regen_limit
from .conventional import schedule_gears, shift_gears


class Parallel(Powertrain):
    """Engine and motor on one shaft before a CVT or manual gearbox."""

    kind = "parallel"

    def __init__(self, vehicle):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.transmission = d["cvt"] if d.get("cvt") is not None else d["gearbox"]
        self.is_cvt = isinstance(self.transmission, CVT)
        self.final_drive = d["final_drive"]
        self.engine_clutch = bool(d["engine_clutch"])
        self.motor_ratio = float(d.get("motor_ratio", 1.0))
        self.shift_speed_rad_s = d.get("shift_speed_rad_s", 2000 * np.pi / 30)
        self.max_regen_power_W = self.regen_power_limit(float(d.get("max_regen_power_W", np.inf)))
        self.aux_elec_W = vehicle.aux_electrical_W
        self.control_names = ("engine_power_W", "cvt_ratio") if self.is_cvt else ("engine_power_W", "gear")
        e = self.engine
        self._ool = e.optimal_operating_line(n_power=300, n_speed=300)

    def _gears(self, cycle, steps):
        if self.is_cvt:
            return np.full(np.size(steps.time_s), -1)
        if cycle.gear is not None:
            return schedule_gears(cycle.gear, steps.wheel_torque_Nm, steps.speed_mps)
        return shift_gears(self.engine, self.transmission, self.final_drive, self.shift_speed_rad_s, steps,
                           extra_torque=lambda w: self.motor.max_torque(w * self.motor_ratio) * self.motor_ratio)

    def control_grid(self, n: int = 21) -> dict:
        return {"engine_power_W": np.linspace(0.0, self.engine.max_power_W, n)}

    def ool_speed(self, power_W) -> np.ndarray:
        """Least-fuel engine speed [rad/s] for a brake power [W] (optimal operating line)."""
        p, w, _, _ = self._ool
        ok = np.isfinite(w)
        return np.interp(power_W, p[ok], w[ok])

    def _evaluate(self, step, controls):
        p = np.asarray(controls.get("engine_power_W", 0.0), dtype=float)
        w_wheel, t_wheel = step.wheel_speed_rad_s, step.wheel_torque_Nm
        if self.is_cvt and "cvt_ratio" not in controls:
            return self._evaluate_at(w_wheel, t_wheel, p, self._default_cvt_ratio(w_wheel, t_wheel, p))
        return self._evaluate_at(w_wheel, t_wheel, p, controls.get("cvt_ratio", controls.get("gear", step.gear)))

    def _default_cvt_ratio(self, w_wheel, t_wheel, p):
        """CVT ratio where none is given (see the module docstring): fuelled, the ratio
        ``r = w_ool(P_e) / w_out`` that puts the engine on its optimal operating line,
        clipped to the range (the largest ratio at standstill); unfuelled, the least-bus-
        power ratio of :meth:`_least_bus_power_ratio`, found for those points only."""
        tx = self.transmission
        w_out = np.asarray(w_wheel) * self.final_drive.ratio
        with np.errstate(divide="ignore", invalid="ignore"):
            r_on = np.clip(self.ool_speed(p) / np.where(w_out > 0, w_out, np.nan), tx.ratio_min, tx.ratio_max)
        r_on = np.where(np.isfinite(r_on), r_on, tx.ratio_max)
        off = p <= 0
        if not np.any(off):
            return r_on
        shape = np.broadcast_shapes(np.shape(r_on), np.shape(w_wheel), np.shape(t_wheel))
        flat = lambda a: np.broadcast_to(a, shape).reshape(-1)
        pts = np.flatnonzero(flat(off))
        ratio = np.array(np.broadcast_to(r_on, shape), dtype=float)
        ratio.reshape(-1)[pts] = self._least_bus_power_ratio(*(flat(a)[pts] for a in (w_wheel, t_wheel, p)))
        return ratio

    def _least_bus_power_ratio(self, w_wheel, t_wheel, p):
        """Of nine ratios spread over the CVT range, the one of least bus power among the
        feasible ones (the first on ties, and where none is feasible), per point (1-D
        arrays of wheel speed [rad/s], wheel torque [N m] and engine power [W])."""
        tx = self.transmission
        ratios = np.linspace(tx.ratio_min, tx.ratio_max, 9)
        w, t, pp = (np.asarray(a, dtype=float)[..., None] for a in (w_wheel, t_wheel, p))
        op = self._evaluate_at(w, t, pp, ratios)  # all nine at once (last axis)
        score = np.where(op.infeasible == 0, op.bus_power_W, np.inf)
        return ratios[np.argmin(score, axis=-1)]  # argmin: the first on ties and where none is feasible

    def _evaluate_at(self, w_wheel, t_wheel, p_e, ratio_or_gear):
        """Operation at wheel speed [rad/s] and torque [N m], engine power [W] and CVT ratio
        or gear (all broadcast together, point by point)."""
        e, m, fd, tx = self.engine, self.motor, self.final_drive, self.transmission
        p_e = np.asarray(p_e, dtype=float)
        w_wheel = np.asarray(w_wheel, dtype=float)
        t_wheel = np.asarray(t_wheel, dtype=float)
        x = np.asarray(ratio_or_gear)
        # inputs keep their own shapes (step-only terms are computed once per step)
        shape = np.broadcast_shapes(p_e.shape, w_wheel.shape, x.shape)
        flags = np.zeros(shape, dtype=np.int64)
        flags |= np.where(p_e < 0, Infeasible.CONTROL_RANGE.value, 0)
        fuelled = p_e > 0

        if self.is_cvt:
            r = x.astype(float)
            flags |= np.where((r < tx.ratio_min * (1 - 1e-9)) | (r > tx.ratio_max * (1 + 1e-9)), Infeasible.CONTROL_RANGE.value, 0)
            gear = np.full(shape, -1)
            eta = tx.efficiency
            engaged = w_wheel > 0
        else:
            gear = np.where(x < 0, 0, x).astype(int)
            flags |= np.where(gear > tx.n_gears, Infeasible.CONTROL_RANGE.value, 0)
            gsafe = np.clip(gear, 0, tx.n_gears)
            r = np.concatenate([[np.nan], tx.ratios])[gsafe]
            eta = tx.efficiency
            engaged = (gsafe > 0) & (w_wheel > 0)
        r_eff = np.where(engaged, r, 1.0)
        w_out = w_wheel * fd.ratio
        t_out = stage_input_torque(t_wheel, fd.ratio, fd.efficiency)
        w_tx_in = w_out * r_eff
        t_s = np.where(engaged, stage_input_torque(t_out, r_eff, eta), 0.0)
        flags |= np.where((t_wheel > 1e-9) & (w_wheel > 0) & ~engaged, Infeasible.DRIVELINE_OPEN.value, 0)

        # shaft speed: geared, or held at launch speed by a slipping / open clutch
        launch = e.idle_speed_rad_s
        if self.is_cvt:
            w_free = np.where(fuelled, np.maximum(self.ool_speed(p_e), launch), launch)
        else:
            w_free = np.full(shape, launch)
        slip = engaged & (w_tx_in < launch) & fuelled
        w_s = np.where(engaged & ~slip, w_tx_in, np.where(fuelled, w_free, w_tx_in))
        w_s = np.where(~engaged, np.where(fuelled, w_free, 0.0), w_s)
        # an engine without its own clutch, unfuelled, is dragged when turning fast enough
        dragged = ~fuelled & ~self.engine_clutch & engaged & (w_tx_in >= launch)
        stopped_no_clutch = ~fuelled & ~self.engine_clutch & ~dragged
        w_e = np.where(fuelled | dragged, w_s, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_e = np.where(fuelled, p_e / np.where(w_e > 0, w_e, np.nan), 0.0)
        t_e = np.where(dragged, e.closed_throttle_torque(w_e), t_e)
        # without an engine clutch the motor cannot turn while the engine is stopped
        w_s = np.where(stopped_no_clutch, np.where(engaged, w_tx_in, 0.0), w_s)
        flags |= np.where(stopped_no_clutch & (w_s > 0) & (np.abs(t_s) > 0) & (t_s > 0), Infeasible.ENGINE_SPEED.value, 0)

        w_m = self.motor_ratio * w_s
        t_m_req = (t_s - t_e) / self.motor_ratio
        regen_lim = regen_limit(m, w_m, self.max_regen_power_W)
        braking = ~fuelled & (t_m_req < 0)
        t_m_clamped, brake_m = regen_clamp(t_m_req, regen_lim)
        t_m = np.where(braking, t_m_clamped, t_m_req)
        brake_m = np.where(braking, brake_m, 0.0)  # at the motor shaft
        t_m = np.where(stopped_no_clutch & ~engaged, 0.0, t_m)

        fuel = np.where(fuelled, e.fuel_rate(w_e, t_e), 0.0)
        p_el = m.electric_power(w_m, t_m)
        p_bus = p_el + self.aux_elec_W

        # torque delivered into the transmission and back to the wheel
        t_s_eff = np.where(engaged, t_e + self.motor_ratio * t_m, 0.0)
        w_tx = np.where(engaged, w_tx_in, 0.0)
        t_out_eff = stage_output_torque(t_s_eff, r_eff, eta)
        t_wh_eff = fd.output_torque(t_out_eff)
        t_wh_eff = np.where(engaged, t_wh_eff, 0.0)
        p_wheel = t_wheel * w_wheel
        p_brake = (t_wh_eff - t_wheel) * w_wheel
        p_tx_in = t_s_eff * w_tx
        p_fd_in = t_out_eff * w_out * np.where(engaged, 1.0, 0.0)
        p_clutch = np.where(engaged, t_s_eff * (w_s - w_tx), 0.0)
        p_clutch = np.where(engaged & ~stopped_no_clutch, p_clutch, 0.0)
        p_e_brake = t_e * w_e
        p_fuel = fuel * e.lhv_J_per_g

        bad_es, bad_et = e.limit_violations(w_e, t_e)
        flags |= np.where(fuelled & bad_et, Infeasible.ENGINE_TORQUE.value, 0)
        flags |= np.where((fuelled | dragged) & bad_es, Infeasible.ENGINE_SPEED.value, 0)
        bad_ms, bad_mt = m.limit_violations(w_m, t_m)
        flags |= np.where(bad_ms, Infeasible.MOTOR_SPEED.value, 0) | np.where(bad_mt, Infeasible.MOTOR_TORQUE.value, 0)
        # friction brakes only ever absorb
        flags |= np.where(p_brake < -1e-6 * (1.0 + np.abs(p_wheel)), Infeasible.MOTOR_TORQUE.value, 0)

        return make_operation(
            shape, fuel_rate_g_s=fuel, engine_on=fuelled, engine_speed_rad_s=w_e, engine_torque_Nm=t_e,
            motor_speed_rad_s=w_m, motor_torque_Nm=t_m, motor_electric_power_W=p_el, bus_power_W=p_bus,
            gear=np.where(engaged, gear, 0) if not self.is_cvt else gear, ratio=np.where(engaged, r, np.nan),
            wheel_power_W=p_wheel, friction_brake_power_W=p_brake, engine_loss_W=p_fuel - p_e_brake,
            motor_loss_W=p_el - t_m * w_m, transmission_loss_W=(p_tx_in - p_fd_in) + (p_fd_in - t_wh_eff * w_wheel),
            clutch_loss_W=p_clutch, aux_power_W=self.aux_elec_W + 0.0 * p_e, fuel_power_W=p_fuel, infeasible=flags)

