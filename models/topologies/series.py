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
to the motor's generating limit and ``max_regen_power`` less what the genset puts on the bus
net of the auxiliaries (``P_gen - P_aux`` when positive), so that the bus stays within what
the battery accepts; the friction brakes take the rest.
Bus: ``P_bus = P_el,m(w_m, T_m) - P_gen + P_aux``.
"""
from __future__ import annotations

import functools

import numpy as np

from ..components.engine import optimal_line
from ..jit import run_threaded
from ..physics.limits import ENGINE_TORQUE_ATOL
from ..physics.point import N_OUT
from ..physics.series import SeriesRecord, genset_table, genset_torque_loop, points_tabled
from ..physics.vector import apply, flat, record_array
from .base import Powertrain


class Series(Powertrain):
    """Genset + traction motor."""

    kind = "series"
    power_control = "genset_power_W"
    engine_decoupled = True
    engine_drives_wheels = False
    control_names = ("genset_power_W", "engine_speed_rad_s", "engine_torque_Nm")

    def __init__(self, vehicle):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.generator = vehicle.generator
        self.reduction = d["reduction"]
        self.max_regen_power_W = self.regen_power_limit(float(d.get("max_regen_power_W", np.inf)))
        self.aux_elec_W = vehicle.aux_electrical_W
        self._line = None
        self._line = self.genset_operating_line()

    def genset_output(self, speed_rad_s, engine_torque_Nm) -> np.ndarray:
        """Electrical power the genset delivers to the bus [W] at an engine point."""
        return -self.generator.electric_power(speed_rad_s, -np.asarray(engine_torque_Nm))

    def genset_operating_line(self, n_power: int = 300, n_speed: int = 200):
        """Least-fuel engine point for each genset electrical output power.

        Returns ``(power_W, speed_rad_s, torque_Nm, fuel_g_s)``, from 0 to the largest
        output the engine and generator limits allow (read-only: computed once per grid).
        """
        if (n_power, n_speed) == (300, 200) and getattr(self, "_line", None) is not None:
            return self._line
        e, g = self.engine, self.generator
        w_lo = max(e.min_speed_rad_s, g.min_speed_rad_s)
        w_hi = min(e.max_speed_rad_s, g.max_speed_rad_s)
        speeds = np.linspace(w_lo, w_hi, n_speed)
        t_max = np.minimum(e.max_torque(speeds), -g.min_torque(speeds))
        p_max = float(np.max(self.genset_output(speeds, t_max)))

        def point(w, p):
            t = apply(genset_torque_loop, g.record, w, p, p / w)  # P_out = T w - loss(w, -T)
            ok = (t <= e.max_torque(w) + ENGINE_TORQUE_ATOL) & (-t >= g.min_torque(w) - ENGINE_TORQUE_ATOL)
            return t, e.fuel_rate(w, t), ok

        line = optimal_line(np.linspace(0.0, p_max, n_power), speeds, point)
        for a in line:
            a.flags.writeable = False
        return line

    @property
    def traction_stage(self):
        return self.reduction

    def engine_target(self, power_W: float) -> tuple[float, float]:
        """On the genset operating line: the command is the genset's electrical output."""
        r = self.record
        w = float(np.interp(power_W, r.line_power, r.line_speed))
        return w, float(np.interp(power_W, r.line_power, r.line_torque)) * w

    def engine_point_controls(self, power_W: float, speed_rad_s: float, mechanical_W: float) -> dict:
        """The genset command is electrical: the engine keeps its point's mechanical power."""
        return {"engine_speed_rad_s": speed_rad_s, "engine_torque_Nm": mechanical_W / speed_rad_s}

    @property
    def max_genset_power_W(self) -> float:
        p, w, _, _ = self._line
        return float(p[np.isfinite(w)][-1])

    def control_grid(self, n: int = 21) -> dict:
        return {"genset_power_W": np.linspace(0.0, self.max_genset_power_W, n)}

    @functools.cached_property
    def record(self) -> SeriesRecord:
        pl, wl, tl, _ = self._line
        ok = np.isfinite(wl)
        f = record_array
        red = self.reduction
        return SeriesRecord(engine=self.engine.record, motor=self.motor.record, generator=self.generator.record,
                            red_ratio=float(red.ratio), red_eta=float(red.efficiency),
                            max_regen=float(self.max_regen_power_W), aux=float(self.aux_elec_W), line_power=f(pl[ok]),
                            line_speed=f(wl[ok]), line_torque=f(tl[ok]), line_max_power=float(pl[ok][-1]),
                            j_motor=float(self.motor.inertia_kgm2), j_final=self.final_drive_inertia_kgm2)

    def control_args(self, controls, gear):
        if "engine_speed_rad_s" in controls or "engine_torque_Nm" in controls:
            if not ("engine_speed_rad_s" in controls and "engine_torque_Nm" in controls):
                raise KeyError("series powertrain: give engine_speed_rad_s and engine_torque_Nm together")
            return 1, controls["engine_speed_rad_s"], controls["engine_torque_Nm"], 0
        return 0, controls.get("genset_power_W", 0.0), 0.0, 0

    def _evaluate_rows(self, step, controls):
        """:meth:`Powertrain._evaluate_rows`; on the genset's operating line, the genset is
        evaluated once per distinct power of the grid (it does not depend on the step)."""
        mode, w, t, dw, p, _, _ = self._point_args(step, controls)
        if mode == 1:
            return super()._evaluate_rows(step, controls)
        w, t, dw, p = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (w, t, dw, p)))
        powers, index = np.unique(flat(p), return_inverse=True)
        n = powers.size
        table = (np.empty(n, np.bool_), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n, np.int64))
        genset_table(self.record, powers, *table)
        rows = np.empty((w.size, N_OUT))
        run_threaded(points_tabled, (self.record, flat(w), flat(t), flat(dw), flat(index, np.int64), *table, rows),
                     per_point=(1, 2, 3, 4, 11))
        return rows, w.shape
