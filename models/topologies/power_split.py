"""Power-split hybrid (Toyota Prius, THS): engine on the planet carrier, generator MG1 on
the sun, motor MG2 and the final drive on the ring of one planetary gear.

Controls
--------
``engine_power_W`` : engine brake power [W], >= 0; 0 = engine unfuelled: the carrier at
    rest and MG1 turning freely at ``w_s = -(Nr/Ns) w_r``, or, where that would overspeed
    MG1, the engine spun by MG1 without fuel at the lowest speed that keeps MG1 in range
    (dragging with its closed-throttle torque), as the Prius does at high speed.
``engine_speed_rad_s`` (optional) : engine speed; with ``engine_power_W = 0`` the unfuelled
    engine held at that speed by MG1 against its closed-throttle drag (the forward model's
    braked stop). Without it the engine runs at the speed
    of least fuel for its power among ``n_speed`` candidates in its speed range that keep
    MG1 and the engine within their limits (the optimal operating line where the planetary
    allows it); ties go to the least battery power. Precisely: the candidate of least
    ``fuel + 1e-12 g/(s W) * P_bus`` among the feasible ones (the first on equal cost), or
    the first candidate where none is feasible (see :mod:`models.physics.power_split` for
    how this is found without evaluating every candidate).
``speed_equivalence`` (optional, in place of ``engine_speed_rad_s``) : equivalence factor
    ``s`` [-] of the engine speed's choice: the candidate of least
    ``fuel + (s / LHV) P_bus`` instead (``s = 0``: the least-fuel speed). For a given engine
    power, speed trades fuel against the electrical path's losses (MG1's speed and torque
    move with it); dynamic programming and ECMS decide on it (:meth:`PowerSplit.decision_grid`).

Equations (speeds [rad/s], torques [N m]; ``rho = Ns / Nr``)
-------------------------------------------------------------
``w_r = r_fd w_wheel``, ``T_r,req = stage(T_wheel, r_fd, eta_fd)``;
``w_g = ((Ns + Nr) w_e - Nr w_r) / Ns`` (Willis);
``T_g = -T_e Ns / (Ns + Nr)`` (MG1 holds the sun), ``T_m = T_r,req - T_e Nr / (Ns + Nr)``
(MG2 makes up the ring torque); with the engine off and braking, MG2 regenerates down to
its limit and ``max_regen_power`` less what MG1 and the auxiliaries put on the bus net
(``P_g + P_aux`` when negative: MG1 holding a spun, unfuelled engine at high speed
generates), so that the bus stays within what the battery accepts; the friction brakes take
the rest.
Bus: ``P_bus = P_el,g(w_g, T_g) + P_el,m(w_r, T_m) + P_aux``.
"""
from __future__ import annotations

import functools

import numpy as np

from ..jit import run_threaded
from ..physics import power_split as physics
from ..physics.point import MODE_EQUIVALENT, N_OUT
from ..physics.power_split import PowerSplitRecord
from ..physics.vector import flat, record_array
from .base import Powertrain, speed_equivalence_grid


class PowerSplit(Powertrain):
    """Planetary power-split device with two machines."""

    kind = "power_split"
    power_control = "engine_power_W"
    engine_decoupled = True
    holds_unfuelled_engine = True
    control_names = ("engine_power_W", "engine_speed_rad_s", "speed_equivalence")
    #: one factor beside the least-fuel speed: DP's NEDC fuel of the Prius falls 0.35 % with
    #: it, and not further with (2.0, 3.5) or (1.0, 2.0, 3.0, 4.0, 6.0) (measured)
    speed_equivalences = (2.5,)

    def __init__(self, vehicle, n_speed: int = 25):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.generator = vehicle.generator
        self.planetary = d["planetary"]
        self.final_drive = d["final_drive"]
        self.max_regen_power_W = self.regen_power_limit(float(d.get("max_regen_power_W", np.inf)))
        self.aux_elec_W = vehicle.aux_electrical_W
        e = self.engine
        self.speed_candidates = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, n_speed)
        # no feasible operating point draws less than this from the bus [W]
        self._bus_floor_W = self.aux_elec_W - _shaft_power_bound_W(self.generator) - _shaft_power_bound_W(self.motor)
        self._tables = None  # least-fuel candidate tables of the last row's powers
        self._n_speed = n_speed

    def with_speed_candidates(self, n: int) -> PowerSplit:
        return self if n == self._n_speed else PowerSplit(self.vehicle, n_speed=n)

    @functools.cached_property
    def _ool(self):
        p, w, _, _ = self.engine.optimal_operating_line(300, 300)
        ok = np.isfinite(w)
        return p[ok], w[ok]

    def engine_target(self, power_W: float) -> tuple[float, float]:
        """On the engine's optimal operating line (the command is its brake power)."""
        p, w = self._ool
        return float(np.interp(power_W, p, w)), power_W

    def engine_point_controls(self, power_W: float, speed_rad_s: float, mechanical_W: float) -> dict:
        return {"engine_power_W": power_W, "engine_speed_rad_s": speed_rad_s}

    def control_grid(self, n: int = 21) -> dict:
        return {"engine_power_W": np.linspace(0.0, self.engine.max_power_W, n)}

    def decision_grid(self, n: int = 21, choose_gear: bool = True, equivalences=None) -> dict:
        """``n`` engine powers at the least-fuel speed, and every fuelled one again at the
        speed chosen on equivalent fuel at each factor of ``equivalences`` (None:
        :attr:`speed_equivalences`; :func:`models.topologies.base.speed_equivalence_grid`):
        dynamic programming chooses the engine speed too, among the speeds that are best for
        some weighting of fuel against bus energy."""
        eq = self.speed_equivalences if equivalences is None else equivalences
        return speed_equivalence_grid(self.control_grid(n)["engine_power_W"], eq)

    @functools.cached_property
    def record(self) -> PowerSplitRecord:
        pg, fd = self.planetary, self.final_drive
        return PowerSplitRecord(engine=self.engine.record, motor=self.motor.record, generator=self.generator.record,
                                sun=float(pg.sun_teeth), ring=float(pg.ring_teeth), fd_ratio=float(fd.ratio),
                                fd_eta=float(fd.efficiency), max_regen=float(self.max_regen_power_W),
                                aux=float(self.aux_elec_W), bus_floor=float(self._bus_floor_W),
                                speed_candidates=record_array(self.speed_candidates),
                                j_motor=float(self.motor.inertia_kgm2), j_final=self.final_drive_inertia_kgm2)

    def control_args(self, controls, gear):
        p = controls.get("engine_power_W", 0.0)
        if "engine_speed_rad_s" in controls:
            if "speed_equivalence" in controls:
                raise KeyError(f"{self.kind} powertrain: give engine_speed_rad_s or speed_equivalence, not both")
            return 1, p, controls["engine_speed_rad_s"], 0
        if "speed_equivalence" in controls:
            _check_equivalence(controls["speed_equivalence"])
            return MODE_EQUIVALENT, p, controls["speed_equivalence"], 0
        return 0, p, 0.0, 0

    def _point_args(self, step, controls):
        """The step's wheel speed and torque with a trailing axis where the controls have more
        axes than the step (:func:`_wheel_arrays`): the candidate-speed convention."""
        mode, p, b, _ = self.control_args(controls, 0)
        p = np.asarray(p, dtype=float)
        if mode == 1:
            w_wheel, t_wheel, dw_wheel = _wheel_arrays(step, np.ndim(p))
            return 1, w_wheel, t_wheel, dw_wheel, p, b, 0
        w_wheel, t_wheel, dw_wheel = _wheel_arrays(step, np.ndim(p) + 1)
        shape = np.broadcast_shapes(np.shape(w_wheel), np.shape(p) + (1,))
        if shape[-1] != 1:
            raise ValueError(f"power split: step fields of shape {np.shape(w_wheel)} do not broadcast "
                             f"with engine powers of shape {np.shape(p)} and the speed candidates")
        drop = lambda a: a[..., 0] if np.ndim(a) == len(shape) else a
        return mode, drop(w_wheel), drop(t_wheel), drop(dw_wheel), p, b, 0

    def _evaluate_rows(self, step, controls):
        """:meth:`Powertrain._evaluate_rows`; without an engine speed, the candidate tables are
        built once per distinct engine power of the grid."""
        mode, w, t, dw, p, b, _ = self._point_args(step, controls)
        if mode == 1:
            return super()._evaluate_rows(step, controls)
        s = np.asarray(b, dtype=float) if mode == MODE_EQUIVALENT else np.zeros(())
        w, t, dw, p, s = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (w, t, dw, p, s)))
        powers, index = np.unique(flat(p), return_inverse=True)
        tabs = self._candidate_tables(powers)
        rows = np.empty((w.size, N_OUT))
        run_threaded(physics.points_tabled, (self.record, flat(w), flat(t), flat(dw), flat(index, np.int64), powers,
                                             flat(s), *tabs, rows),
                     per_point=(1, 2, 3, 4, 6, 10))
        return rows, w.shape

    def _candidate_tables(self, powers):
        n_k = self.speed_candidates.size
        tabs = (np.zeros((powers.size, n_k)), np.zeros((powers.size, n_k), np.int64),
                np.zeros((powers.size, n_k), np.bool_))
        physics.candidate_tables(self.record, powers, *tabs)
        return tabs

    def row(self, w_wheel: float, t_wheel: float, gear: int, powers, dw_wheel: float = 0.0) -> np.ndarray:
        """:meth:`Powertrain.row`, with the least-fuel candidate tables of the powers kept for
        the next call with the same array of powers (a strategy's fixed control grid)."""
        powers = flat(powers)
        if self._tables is None or not (self._tables[0] is powers or np.array_equal(self._tables[0], powers)):
            self._tables = (powers.copy(),) + self._candidate_tables(powers)
        out = np.empty((powers.size, N_OUT))
        physics.row(self.record, float(w_wheel), float(t_wheel), float(dw_wheel), powers, *self._tables[1:], out)
        return out


def _check_equivalence(s) -> None:
    if isinstance(s, float):  # (the forward model's one point: no array round trip)
        if not s >= 0:
            raise ValueError(f"power split: speed_equivalence must be >= 0, got {s:g}")
        return
    s = np.asarray(s, dtype=float)
    if np.any(~(s >= 0)):
        raise ValueError(f"power split: speed_equivalence must be >= 0, got {float(s[~(s >= 0)].ravel()[0]):g}")


def _wheel_arrays(step, control_ndim):
    """Wheel speed, torque and angular acceleration of ``step``, with a trailing axis added
    where the controls have more axes (``control_ndim``) than the step fields (and these are
    not scalars)."""
    fields = tuple(np.asarray(x, dtype=float) for x in (step.wheel_speed_rad_s, step.wheel_torque_Nm,
                                                           step.wheel_acceleration_rad_s2))
    if fields[0].ndim and control_ndim > fields[0].ndim:
        return tuple(x[..., None] for x in fields)
    return fields


def _shaft_power_bound_W(machine) -> float:
    """Bound on ``|T w|`` [W] over a machine's speed range and torque limits (twice the
    largest torque limit, sampled over the range, times the largest speed; the machine's
    loss is >= 0, so ``P_el >= -bound`` wherever it is within its limits)."""
    w_abs = max(abs(machine.min_speed_rad_s), abs(machine.max_speed_rad_s)) * (1 + 1e-9) + 1e-9
    w = np.linspace(machine.min_speed_rad_s, machine.max_speed_rad_s, 2001)
    t_abs = float(np.max(np.maximum(np.abs(machine.max_torque(w)), np.abs(machine.min_torque(w))))) + 1e-6
    return 2.0 * t_abs * w_abs
