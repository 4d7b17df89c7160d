"""Parallel hybrid: engine and motor on one input shaft, then a CVT or a manual gearbox,
final drive, wheels (thesis chapter 6: the CVT parallel; the Honda Insight: IMA motor on
the crankshaft before a 5-speed manual gearbox).

Controls
--------
``engine_power_W`` : brake power of the engine [W], >= 0. ``0`` means unfuelled: the engine
    is declutched and stopped where the vehicle has an engine clutch (``engine_clutch``),
    otherwise it is dragged at closed throttle, with fuel cut-off at and above the engine's
    ``fuel_cutoff_speed`` (below it the injection stays on and the engine burns the fuel of
    its closed-throttle point, as in the conventional car), or stopped below idle speed, when
    the driveline clutch is open.
``engine_load`` (manual, in place of ``engine_power_W``) : fraction 0..1 of the engine's
    full-load torque at its speed (``P_e = u T_max(w_e) w_e``; 0 unfuelled). Dynamic
    programming and ECMS decide on it and on the gear (:meth:`Parallel.decision_grid`), so
    that full load is on their grid at every step, whatever the gear and speed.
``gear`` (manual, optional) : gear 1..n; the cycle's schedule or the shift rule otherwise
    (:func:`models.topologies.conventional.shift_gears`, counting the motor torque the
    battery can feed, :meth:`Parallel.boost_torque`).
``cvt_ratio`` (CVT, optional) : input / output speed ratio. Otherwise, with the engine
    fuelled, the ratio puts the engine at the least-fuel speed for its power (its optimal
    operating line, within the ratio range), and with the engine off it is the ratio, of
    nine spread over the range, that draws the least electrical power.
``speed_equivalence`` (CVT, optional, in place of ``cvt_ratio``) : equivalence factor ``s``
    [-] of the ratio's choice: fuelled, of the operating line's ratio and the nine spread
    ones, the feasible one of least ``fuel + (s / LHV) P_bus`` (the ratio sets the speed of
    the engine and of the motor on its shaft, so it trades fuel against the motor's losses);
    dynamic programming decides on it where its setting ``speed_equivalences`` asks
    (:meth:`Parallel.decision_grid`).

Equations (speeds [rad/s], torques [N m])
-----------------------------------------
``w_out = w_wheel r_fd``, ``T_out = stage(T_wheel, r_fd, eta_fd)``;
shaft speed ``w_s = r w_out`` (clutch slips to ``w_s = max(w_s, launch speed)`` when the
engine is fuelled or must turn; at standstill the driveline clutch is open and the engine
may charge through the motor); shaft torque ``T_s = stage(T_out, r, eta_tx)``;
``T_e = P_e / w_s``; motor (speed ratio ``r_m`` to the shaft) ``w_m = r_m w_s``,
``T_m = (T_s - T_e) / r_m``. A slipping clutch (``w_s > r w_out``) transmits torque from the
engine side only, ``T_s >= 0``: braking while it slips is done by the friction brakes (the
clutch loss ``T_s (w_s - r w_out)`` is never negative). When braking with the engine unfuelled the motor regenerates
down to its generating limit and ``max_regen_power``, the friction brakes take the rest.
A CVT with an input torque rating flags ``|T_s| > rating`` (``TRANSMISSION_TORQUE``).
Bus power ``P_bus = P_el,m(w_m, T_m) + P_aux``.
"""
from __future__ import annotations

import functools

import numpy as np

from ..components.transmission import CVT
from ..physics.parallel import ParallelRecord
from ..physics.point import MODE_EQUIVALENT
from ..physics.vector import record_array
from .base import Powertrain, speed_equivalence_grid
from .conventional import schedule_gears, shift_gears, shift_speed

#: CVT ratios, spread over the range, tried for the least bus power with the engine off
CVT_OFF_RATIOS = 9


class Parallel(Powertrain):
    """Engine and motor on one shaft before a CVT or manual gearbox."""

    kind = "parallel"
    power_control = "engine_power_W"

    def __init__(self, vehicle):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.transmission = d["cvt"] if d.get("cvt") is not None else d["gearbox"]
        self.is_cvt = isinstance(self.transmission, CVT)
        self.final_drive = d["final_drive"]
        self.engine_clutch = bool(d["engine_clutch"])
        self.motor_ratio = float(d.get("motor_ratio", 1.0))
        self.shift_speed_rad_s = shift_speed(d, self.engine)
        self.max_regen_power_W = self.regen_power_limit(float(d.get("max_regen_power_W", np.inf)))
        self.aux_elec_W = vehicle.aux_electrical_W
        self.control_names = (("engine_power_W", "cvt_ratio", "speed_equivalence") if self.is_cvt
                              else ("engine_power_W", "engine_load", "gear"))
        e = self.engine
        self._ool = e.optimal_operating_line(n_power=300, n_speed=300)

    @property
    def manual_gearbox(self) -> bool:
        return not self.is_cvt

    @property
    def gear_ratios(self) -> np.ndarray:
        return np.zeros(0) if self.is_cvt else np.asarray(self.transmission.ratios, dtype=float)

    def gears(self, cycle, steps):
        if self.is_cvt:
            return np.full(np.size(steps.time_s), -1)
        if cycle.gear is not None:
            return schedule_gears(cycle.gear, steps.wheel_torque_Nm, steps.speed_mps)
        return shift_gears(self.engine, self.transmission, self.final_drive, self.shift_speed_rad_s, steps,
                           extra_torque=self.boost_torque)

    def boost_torque(self, shaft_speed_rad_s) -> np.ndarray:
        """Largest motor torque on the shaft [N m] at a shaft speed [rad/s] that the battery can
        feed anywhere in its SOC window: the motor's full-load torque, or less where its
        electrical power (plus the auxiliaries) would exceed the battery's discharge power at
        the lowest SOC of the window (``max_discharge_power(soc_min)``, current and voltage
        limits). The shift rule counts this torque, not the motor's map torque (the Insight's
        motor, 47.8 N m on its map at 1500 rpm, gets 27.0 N m from its 20 modules there)."""
        w = np.asarray(shaft_speed_rad_s, dtype=float)
        w_m = w * self.motor_ratio
        t_max = np.asarray(self.motor.max_torque(w_m), dtype=float)
        if self.battery is None:
            return t_max * self.motor_ratio
        p_batt = float(self.battery.max_discharge_power(self.battery.soc_min)) - self.aux_elec_W
        lo, hi = np.zeros_like(t_max), t_max.copy()
        ok = np.asarray(self.motor.electric_power(w_m, hi)) <= p_batt
        for _ in range(40):  # electrical power rises with torque: bisection
            mid = 0.5 * (lo + hi)
            below = np.asarray(self.motor.electric_power(w_m, mid)) <= p_batt
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        return np.where(ok, t_max, lo) * self.motor_ratio

    def control_grid(self, n: int = 21) -> dict:
        return {"engine_power_W": np.linspace(0.0, self.engine.max_power_W, n)}

    def decision_grid(self, n: int = 21, choose_gear: bool = True, equivalences=None) -> dict:
        """Manual gearbox: ``n`` engine loads from 0 (unfuelled) to 1 (full load), in every
        gear where ``choose_gear`` (``n x n_gears`` columns), else in the step's gear; a CVT:
        the ``n`` engine powers of :meth:`control_grid` at the operating line's ratio, and
        every fuelled one again at the ratio chosen on equivalent fuel at each factor of
        ``equivalences`` (None: :attr:`speed_equivalences`, none by default: with the motor on
        the engine's shaft the line's ratio is already the best, DP's fuel of the parallel
        HEV moves by less than 0.01 % on the NEDC and UDDS with the factor 2.5, measured)."""
        if self.is_cvt:
            eq = self.speed_equivalences if equivalences is None else equivalences
            return speed_equivalence_grid(self.control_grid(n)["engine_power_W"], eq)
        if not choose_gear:
            return {"engine_load": np.linspace(0.0, 1.0, n)}
        gears = np.arange(1, self.transmission.n_gears + 1, dtype=float)
        return {"engine_load": np.tile(np.linspace(0.0, 1.0, n), gears.size), "gear": np.repeat(gears, n)}

    def ool_speed(self, power_W) -> np.ndarray:
        """Least-fuel engine speed [rad/s] for a brake power [W] (optimal operating line)."""
        p, w, _, _ = self._ool
        ok = np.isfinite(w)
        return np.interp(power_W, p[ok], w[ok])

    @functools.cached_property
    def record(self) -> ParallelRecord:
        tx, fd = self.transmission, self.final_drive
        p, w, _, _ = self._ool
        ok = np.isfinite(w)
        f = record_array
        cvt = self.is_cvt
        return ParallelRecord(
            engine=self.engine.record, motor=self.motor.record, is_cvt=cvt,
            ratio_min=float(tx.ratio_min) if cvt else 0.0, ratio_max=float(tx.ratio_max) if cvt else 0.0,
            gear_ratios=f([np.nan] if cvt else tx.ratios), n_gears=0 if cvt else int(tx.n_gears),
            tx_eta=f([tx.efficiency] if cvt else tx.efficiencies), tx_drag=f([0.0] if cvt else tx.drag_torques_Nm),
            tx_max=float(tx.max_input_torque_Nm) if cvt else np.inf,
            fd_ratio=float(fd.ratio), fd_eta=float(fd.efficiency),
            engine_clutch=self.engine_clutch, motor_ratio=self.motor_ratio, max_regen=float(self.max_regen_power_W),
            aux=float(self.aux_elec_W), ool_power=f(p[ok]), ool_speed=f(w[ok]),
            off_ratios=f(np.linspace(tx.ratio_min, tx.ratio_max, CVT_OFF_RATIOS) if cvt else [np.nan]),
            min_drive=f([np.nan] if cvt else self.min_drive_speeds), j_engine=float(self.engine.inertia_kgm2),
            j_motor=float(self.motor.inertia_kgm2), j_final=self.final_drive_inertia_kgm2)

    def power_controls(self, controls, w_wheel, t_wheel, gear) -> dict:
        """``engine_load`` as ``engine_power_W``: the brake power of that load at the engine
        speed of this point (0 unfuelled); the gear kept as given (or the step's)."""
        out = dict(controls)
        if "engine_load" not in out:
            return out
        op = self.point(w_wheel, t_wheel, gear, out)
        out["engine_power_W"] = op.engine_torque_Nm * op.engine_speed_rad_s if op.engine_on > 0 else 0.0
        del out["engine_load"]
        return out

    def control_args(self, controls, gear):
        relative = "engine_load" in controls
        if relative and "engine_power_W" in controls:
            raise KeyError(f"{self.kind} powertrain: give engine_power_W or engine_load, not both")
        p = controls["engine_load"] if relative else controls.get("engine_power_W", 0.0)
        if "speed_equivalence" in controls:
            if "cvt_ratio" in controls:
                raise KeyError(f"{self.kind} powertrain: give cvt_ratio or speed_equivalence, not both")
            return MODE_EQUIVALENT, p, controls["speed_equivalence"], 0
        for name in ("cvt_ratio", "gear"):
            if name in controls:
                return 1 + 2 * relative, p, controls[name], 0
        return 2 * relative, p, 0.0, gear
