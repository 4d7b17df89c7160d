"""Power-split hybrid (Toyota Prius, THS): engine on the planet carrier, generator MG1 on
the sun, motor MG2 and the final drive on the ring of one planetary gear.

Controls
--------
``engine_power_W`` : engine brake power [W], >= 0; 0 = engine unfuelled: the carrier at
    rest and MG1 turning freely at ``w_s = -(Nr/Ns) w_r``, or, where that would overspeed
    MG1, the engine spun by MG1 without fuel at the lowest speed that keeps MG1 in range
    (dragging with its closed-throttle torque), as the Prius does at high speed.
``engine_speed_rad_s`` (optional) : engine speed. Without it the engine runs at the speed
    of least fuel for its power among ``n_speed`` candidates in its speed range that keep
    MG1 and the engine within their limits (the optimal operating line where the planetary
    allows it); ties go to the least battery power.

Equations (speeds [rad/s], torques [N m]; ``rho = Ns / Nr``)
-------------------------------------------------------------
``w_r = r_fd w_wheel``, ``T_r,req = stage(T_wheel, r_fd, eta_fd)``;
``w_g = ((Ns + Nr) w_e - Nr w_r) / Ns`` (Willis);
``T_g = -T_e Ns / (Ns + Nr)`` (MG1 holds the sun), ``T_m = T_r,req - T_e Nr / (Ns + Nr)``
(MG2 makes up the ring torque); with the engine off and braking, MG2 regenerates down to
its limit and ``max_regen_power``, the friction brakes take the rest.
Bus: ``P_bus = P_el,g(w_g, T_g) + P_el,m(w_r, T_m) + P_aux``.
"""
from __future__ import annotations

import numpy as np

from ..components.transmission import stage_input_torque
from .base import Infeasible, Operation, Powertrain, make_operation, regen_clamp, regen_limit


class PowerSplit(Powertrain):
    """Planetary power-split device with two machines."""

    kind = "power_split"
    control_names = ("engine_power_W", "engine_speed_rad_s")

    def __init__(self, vehicle, n_speed: int = 25):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.generator = vehicle.generator
        self.planetary = d["planetary"]
        self.final_drive = d["final_drive"]
        self.max_regen_power_W = float(d.get("max_regen_power_W", np.inf))
        self.aux_elec_W = vehicle.aux_electrical_W
        e = self.engine
        self.speed_candidates = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, n_speed)

    def control_grid(self, n: int = 21) -> dict:
        return {"engine_power_W": np.linspace(0.0, self.engine.max_power_W, n)}

    def _evaluate(self, step, controls):
        p = np.asarray(controls.get("engine_power_W", 0.0), dtype=float)
        if "engine_speed_rad_s" in controls:
            return self._evaluate_at(step, p, np.asarray(controls["engine_speed_rad_s"], dtype=float))
        # least fuel over candidate speeds (last axis), ties to the least bus power
        op = self._evaluate_at(step, p[..., None], self.speed_candidates)
        cost = np.where(op.infeasible == 0, op.fuel_rate_g_s + 1e-12 * op.bus_power_W, np.inf)
        best = np.argmin(cost, axis=-1)[..., None]
        none_ok = ~np.isfinite(np.take_along_axis(cost, best, axis=-1))
        # where no speed is feasible, report the candidate nearest to the OOL-free middle
        pick = lambda a: np.take_along_axis(np.broadcast_to(a, cost.shape), best, axis=-1)[..., 0]
        fields = {f: pick(getattr(op, f)) for f in op.__dataclass_fields__ if getattr(op, f) is not None}
        fields["infeasible"] = np.where(none_ok[..., 0], fields["infeasible"], 0)
        return Operation(**fields)

    def _evaluate_at(self, step, p_e, w_e_on):
        e, g, m, pg, fd = self.engine, self.generator, self.motor, self.planetary, self.final_drive
        w_wheel = np.asarray(step.wheel_speed_rad_s, dtype=float)
        t_wheel = np.asarray(step.wheel_torque_Nm, dtype=float)
        if w_wheel.ndim and np.ndim(p_e) > w_wheel.ndim:
            w_wheel = w_wheel[..., None]
            t_wheel = t_wheel[..., None]
        on = p_e > 0
        w_r = w_wheel * fd.ratio
        # unfuelled: carrier at rest, or spun by MG1 (fuel cut, closed-throttle drag) just
        # fast enough to keep MG1 within its speed range at high vehicle speed
        ns, nr = pg.sun_teeth, pg.ring_teeth
        w_spin = np.maximum(0.0, (nr * w_r + ns * g.min_speed_rad_s) / (ns + nr))
        spun = ~on & (w_spin > 0)
        w_e = np.where(on, w_e_on, w_spin)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_e = np.where(on, p_e / np.where(w_e > 0, w_e, np.nan), np.where(spun, e.closed_throttle_torque(w_spin), 0.0))
        t_r_req = stage_input_torque(t_wheel, fd.ratio, fd.efficiency)
        t_sun, t_ring = pg.carrier_torque_split(t_e)
        t_g = -t_sun
        w_g = pg.sun_speed(w_e, w_r)
        t_m_req = t_r_req - t_ring
        lim = regen_limit(m, w_r, self.max_regen_power_W)
        braking = ~on & (t_m_req < 0)
        t_m_cl, _ = regen_clamp(t_m_req, lim)
        t_m = np.where(braking, t_m_cl, t_m_req)
        t_m = np.where((w_r <= 0) & (t_m < 0), 0.0, t_m)

        fuel = np.where(on, e.fuel_rate(w_e, t_e), 0.0)
        p_g = g.electric_power(w_g, t_g)
        p_m = m.electric_power(w_r, t_m)
        p_bus = p_g + p_m + self.aux_elec_W
        t_r_eff = t_ring + t_m
        t_wh_eff = fd.output_torque(t_r_eff)
        p_wheel = t_wheel * w_wheel
        p_brake = (t_wh_eff - t_wheel) * w_wheel
        p_fuel = fuel * e.lhv_J_per_g
        p_e_b = t_e * w_e

        bad_es, bad_et = e.limit_violations(w_e, t_e)
        bad_gs, bad_gt = g.limit_violations(w_g, t_g)
        bad_ms, bad_mt = m.limit_violations(w_r, t_m)
        flags = (np.where(p_e < 0, Infeasible.CONTROL_RANGE.value, 0)
                 | np.where((on & bad_es) | (spun & (w_e > e.max_speed_rad_s)), Infeasible.ENGINE_SPEED.value, 0) | np.where(on & bad_et, Infeasible.ENGINE_TORQUE.value, 0)
                 | np.where(bad_gs, Infeasible.GENERATOR_SPEED.value, 0) | np.where(bad_gt, Infeasible.GENERATOR_TORQUE.value, 0)
                 | np.where(bad_ms, Infeasible.MOTOR_SPEED.value, 0) | np.where(bad_mt, Infeasible.MOTOR_TORQUE.value, 0)
                 | np.where(p_brake < -1e-6 * (1.0 + np.abs(p_wheel)), Infeasible.MOTOR_TORQUE.value, 0))
        shape = np.broadcast_shapes(np.shape(p_bus), np.shape(fuel), np.shape(flags))
        return make_operation(
            shape, fuel_rate_g_s=fuel, engine_on=on, engine_speed_rad_s=w_e, engine_torque_Nm=t_e,
            motor_speed_rad_s=w_r, motor_torque_Nm=t_m, motor_electric_power_W=p_m, generator_speed_rad_s=w_g,
            generator_torque_Nm=t_g, generator_electric_power_W=p_g, bus_power_W=p_bus, ratio=np.nan,
            wheel_power_W=p_wheel, friction_brake_power_W=p_brake, engine_loss_W=p_fuel - p_e_b,
            motor_loss_W=p_m - t_m * w_r, generator_loss_W=p_g - t_g * w_g,
            transmission_loss_W=t_r_eff * w_r - t_wh_eff * w_wheel, aux_power_W=self.aux_elec_W + 0.0 * p_e,
            fuel_power_W=p_fuel, infeasible=np.broadcast_to(flags, shape).astype(np.int64))
