"""Series hybrid: engine-generator set on the DC bus, traction motor, single reduction
and final drive to the wheels. There is no mechanical path from the engine to the wheels.

Controls
--------
``genset_power_W`` : electrical power the genset delivers to the bus [W], >= 0; 0 = engine
    off. The engine then runs at the least-fuel point for that electrical output (the genset
    optimal operating line, engine and generator losses together).
``engine_speed_rad_s``, ``engine_torque_Nm`` (optional, together) : an explicit engine
    working point instead (e.g. the thesis's 105 N m at 1250 rpm); the genset power follows.

Equations (speeds [rad/s], torques [N m])
-----------------------------------------
Genset on one shaft: ``w_g = w_e``, ``T_g = -T_e`` (the generator holds the engine),
``P_gen = -P_el,g(w_e, -T_e) > 0``. Traction: ``w_m = w_wheel r``,
``T_m = stage(T_wheel, r, eta)`` with ``r`` the overall reduction; braking regenerates down
to the motor's generating limit and ``max_regen_power``, the friction brakes take the rest.
Bus: ``P_bus = P_el,m(w_m, T_m) - P_gen + P_aux``.
"""
from __future__ import annotations

import numpy as np

from ..components.engine import optimal_line
from ..components.transmission import stage_input_torque
from .base import Infeasible, Powertrain, make_operation, regen_clamp, regen_limit


class Series(Powertrain):
    """Genset + traction motor."""

    kind = "series"
    control_names = ("genset_power_W", "engine_speed_rad_s", "engine_torque_Nm")

    def __init__(self, vehicle):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.generator = vehicle.generator
        self.reduction = d["reduction"]
        self.max_regen_power_W = self.regen_power_limit(float(d.get("max_regen_power_W", np.inf)))
        self.aux_elec_W = vehicle.aux_electrical_W
        self._line = self.genset_operating_line()

    def genset_output(self, speed_rad_s, engine_torque_Nm) -> np.ndarray:
        """Electrical power the genset delivers to the bus [W] at an engine point."""
        return -self.generator.electric_power(speed_rad_s, -np.asarray(engine_torque_Nm))

    def genset_operating_line(self, n_power: int = 300, n_speed: int = 200):
        """Least-fuel engine point for each genset electrical output power.

        Returns ``(power_W, speed_rad_s, torque_Nm, fuel_g_s)``, from 0 to the largest
        output the engine and generator limits allow.
        """
        e, g = self.engine, self.generator
        w_lo = max(e.min_speed_rad_s, g.min_speed_rad_s)
        w_hi = min(e.max_speed_rad_s, g.max_speed_rad_s)
        speeds = np.linspace(w_lo, w_hi, n_speed)
        t_max = np.minimum(e.max_torque(speeds), -g.min_torque(speeds))
        p_max = float(np.max(self.genset_output(speeds, t_max)))

        def point(w, p):
            t = p / w
            for _ in range(6):  # P_out = T w - loss(w, -T): fixed point on T
                t = (p + g.loss(w, -t)) / w
            ok = (t <= e.max_torque(w) + 1e-9) & (-t >= g.min_torque(w) - 1e-9)
            return t, e.fuel_rate(w, t), ok

        return optimal_line(np.linspace(0.0, p_max, n_power), speeds, point)

    @property
    def max_genset_power_W(self) -> float:
        p, w, _, _ = self._line
        return float(p[np.isfinite(w)][-1])

    def control_grid(self, n: int = 21) -> dict:
        return {"genset_power_W": np.linspace(0.0, self.max_genset_power_W, n)}

    def _evaluate(self, step, controls):
        e, g, m, red = self.engine, self.generator, self.motor, self.reduction
        w_wheel = np.asarray(step.wheel_speed_rad_s, dtype=float)
        t_wheel = np.asarray(step.wheel_torque_Nm, dtype=float)
        flags = 0
        if "engine_speed_rad_s" in controls or "engine_torque_Nm" in controls:
            if not ("engine_speed_rad_s" in controls and "engine_torque_Nm" in controls):
                raise KeyError("series powertrain: give engine_speed_rad_s and engine_torque_Nm together")
            w_e = np.asarray(controls["engine_speed_rad_s"], dtype=float)
            t_e = np.asarray(controls["engine_torque_Nm"], dtype=float)
            on = (w_e > 0) & (t_e > 0)
            w_e = np.where(on, w_e, 0.0)
            t_e = np.where(on, t_e, 0.0)
        else:
            p = np.asarray(controls.get("genset_power_W", 0.0), dtype=float)
            pl, wl, tl, _ = self._line
            ok = np.isfinite(wl)
            on = p > 0
            flags = np.where((p < 0) | (p > pl[ok][-1] * (1 + 1e-9)), Infeasible.CONTROL_RANGE.value, 0)
            w_e = np.where(on, np.interp(p, pl[ok], wl[ok]), 0.0)
            # torque that gives exactly p at that speed (fixed point, as on the line)
            t_e = np.where(on, np.interp(p, pl[ok], tl[ok]), 0.0)
            ws = np.where(on, w_e, 1.0)
            for _ in range(6):
                t_e = np.where(on, (p + g.loss(ws, -t_e)) / ws, 0.0)
        fuel = np.where(on, e.fuel_rate(w_e, t_e), 0.0)
        p_gen = np.where(on, self.genset_output(w_e, t_e), 0.0)

        w_m = w_wheel * red.ratio
        t_m_req = stage_input_torque(t_wheel, red.ratio, red.efficiency)
        lim = regen_limit(m, w_m, self.max_regen_power_W)
        t_m, _ = regen_clamp(t_m_req, lim)
        t_m = np.where(w_m > 0, t_m, np.where(t_m_req > 0, t_m_req, 0.0))
        p_m = m.electric_power(w_m, t_m)
        p_bus = p_m - p_gen + self.aux_elec_W

        t_wh_eff = red.output_torque(t_m)
        p_wheel = t_wheel * w_wheel
        p_brake = (t_wh_eff - t_wheel) * w_wheel
        p_fuel = fuel * e.lhv_J_per_g
        p_e = t_e * w_e

        shape = np.broadcast_shapes(np.shape(p_bus), np.shape(fuel))
        bad_es, bad_et = e.limit_violations(w_e, t_e)
        bad_gs, bad_gt = g.limit_violations(w_e, -t_e)
        bad_ms, bad_mt = m.limit_violations(w_m, t_m)
        flags = (np.asarray(flags) | np.where(on & bad_es, Infeasible.ENGINE_SPEED.value, 0)
                 | np.where(on & bad_et, Infeasible.ENGINE_TORQUE.value, 0)
                 | np.where(on & bad_gs, Infeasible.GENERATOR_SPEED.value, 0)
                 | np.where(on & bad_gt, Infeasible.GENERATOR_TORQUE.value, 0)
                 | np.where(bad_ms, Infeasible.MOTOR_SPEED.value, 0) | np.where(bad_mt, Infeasible.MOTOR_TORQUE.value, 0))
        return make_operation(
            shape, fuel_rate_g_s=fuel, engine_on=on, engine_speed_rad_s=w_e, engine_torque_Nm=t_e,
            motor_speed_rad_s=w_m, motor_torque_Nm=t_m, motor_electric_power_W=p_m,
            generator_speed_rad_s=w_e, generator_torque_Nm=-t_e, generator_electric_power_W=-p_gen,
            bus_power_W=p_bus, ratio=red.ratio, wheel_power_W=p_wheel, friction_brake_power_W=p_brake,
            engine_loss_W=p_fuel - p_e, motor_loss_W=p_m - t_m * w_m, generator_loss_W=p_e - p_gen,
            transmission_loss_W=t_m * w_m - t_wh_eff * w_wheel, aux_power_W=self.aux_elec_W + 0.0 * p_e,
            fuel_power_W=p_fuel, infeasible=np.broadcast_to(flags, shape).astype(np.int64))
