"""Chassis and wheels: the road load a drive cycle asks for (backward, quasi-static).

Over each interval ``[t_k, t_k+1]`` of the cycle the model uses the mean speed
``v = (v_k + v_k+1) / 2`` and the forward-difference acceleration
``a = (v_k+1 - v_k) / (t_k+1 - t_k)``. The wheel force (> 0 propelling) is

    F = F_inertia + F_aero + F_roll + F_grade
    F_inertia = (m + J_w / r^2) a                        (wheel inertia J_w, all wheels)
    F_aero    = 1/2 rho c_d A (v + v_wind) |v + v_wind|    (v_wind > 0: head wind)
    F_roll    = m g cos(theta) (c_r + c_r1 v)  for v > 0, else 0
    F_grade   = m g sin(theta),  theta = atan(grade)

wheel speed ``w = v / r``, wheel torque ``T = F r`` and wheel power ``P = F v``.
The thesis settled on the constant rolling resistance (``c_r1 = 0``); the speed-dependent
term is available for other data.

Energy identity over a cycle (exact for this discretisation):
``traction - braking = aero + rolling + grade + inertia``, where ``inertia`` is the change of
kinetic energy ``1/2 (m + J_w/r^2) (v_end^2 - v_0^2)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import VehicleDataError

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class Chassis:
    """Vehicle body, tyres and wheels.

    Parameters
    ----------
    mass_kg : float
        Test mass of the vehicle [kg].
    drag_coefficient : float
        Aerodynamic drag coefficient ``c_d`` [-].
    frontal_area_m2 : float
        Frontal area ``A`` [m^2].
    rolling_coefficient : float
        Constant rolling-resistance coefficient ``c_r`` [-].
    wheel_radius_m : float
        Dynamic rolling radius ``r`` [m].
    wheel_inertia_kgm2 : float
        Rotating inertia of all wheels together ``J_w`` [kg m^2].
    air_density_kgpm3 : float, optional
        Air density ``rho`` [kg/m^3], default 1.2.
    rolling_speed_coefficient_spm : float, optional
        Speed-dependent rolling-resistance term ``c_r1`` [s/m], default 0.
    head_wind_mps : float, optional
        Wind speed against the direction of travel [m/s], default 0.
    gravity_mps2 : float, optional
        Gravitational acceleration [m/s^2], default 9.81.

    Examples
    --------
    >>> import cycles, models
    >>> ch = models.Chassis(mass_kg=1635.0, drag_coefficient=0.306, frontal_area_m2=2.22,
    ...                     rolling_coefficient=0.0064, wheel_radius_m=0.3175,
    ...                     wheel_inertia_kgm2=3.26, air_density_kgpm3=1.2)
    >>> e = models.road_load(ch, cycles.load("NEDC")).energy_breakdown()
    >>> round(e["traction_J"] / 3.6e6, 2)   # kWh at the wheels
    1.23
    """

    mass_kg: float
    drag_coefficient: float
    frontal_area_m2: float
    rolling_coefficient: float
    wheel_radius_m: float
    wheel_inertia_kgm2: float = 0.0
    air_density_kgpm3: float = 1.2
    rolling_speed_coefficient_spm: float = 0.0
    head_wind_mps: float = 0.0
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self):
        positive = ("mass_kg", "frontal_area_m2", "wheel_radius_m", "air_density_kgpm3", "gravity_mps2")
        non_negative = ("drag_coefficient", "rolling_coefficient", "wheel_inertia_kgm2",
                        "rolling_speed_coefficient_spm")
        for f in positive + non_negative:
            v = getattr(self, f)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
                raise VehicleDataError(f"chassis.{f} = {v!r} must be a finite number")
        for f in positive:
            if getattr(self, f) <= 0:
                raise VehicleDataError(f"chassis.{f} = {getattr(self, f)} must be > 0")
        for f in non_negative:
            if getattr(self, f) < 0:
                raise VehicleDataError(f"chassis.{f} = {getattr(self, f)} must be >= 0")
        if self.drag_coefficient > 2.0:
            raise VehicleDataError(f"chassis.drag_coefficient = {self.drag_coefficient} is beyond 2 (no road vehicle)")
        if self.rolling_coefficient > 0.1:
            raise VehicleDataError(f"chassis.rolling_coefficient = {self.rolling_coefficient} "
                                   f"is beyond 0.1 (not a road tyre)")

    @property
    def equivalent_mass_kg(self) -> float:
        """Mass plus wheel inertia ``m + J_w / r^2`` [kg]."""
        return self.mass_kg + self.wheel_inertia_kgm2 / self.wheel_radius_m ** 2

    def forces(self, speed_mps, acceleration_mps2, grade=0.0):
        """Force components [N] at mean speed [m/s], acceleration [m/s^2] and grade [-].

        Returns
        -------
        inertia, aero, rolling, grade_force : numpy.ndarray
        """
        v = np.asarray(speed_mps, dtype=float)
        theta = np.arctan(np.asarray(grade, dtype=float))
        g = self.gravity_mps2
        inertia = self.equivalent_mass_kg * np.asarray(acceleration_mps2, dtype=float)
        vr = v + self.head_wind_mps
        aero = 0.5 * self.air_density_kgpm3 * self.drag_coefficient * self.frontal_area_m2 * vr * np.abs(vr)
        aero = np.where(v > 0, aero, 0.0)
        rolling = np.where(v > 0, self.mass_kg * g * np.cos(theta)
                           * (self.rolling_coefficient + self.rolling_speed_coefficient_spm * v), 0.0)
        grade_force = self.mass_kg * g * np.sin(theta)
        return inertia, aero, rolling, grade_force


@dataclass(frozen=True)
class RoadLoad:
    """Per-interval road load of a chassis on a cycle (arrays of length ``n_steps``).

    Attributes
    ----------
    time_s : start of each interval [s].
    dt_s : interval length [s].
    speed_mps : mean speed [m/s].
    acceleration_mps2 : forward-difference acceleration [m/s^2].
    force_N : wheel force, > 0 propelling [N]; also its parts ``inertia_N``, ``aero_N``,
        ``rolling_N``, ``grade_N``.
    wheel_speed_rad_s, wheel_torque_Nm, power_W : at the wheels (power > 0 propelling).
    """

    time_s: np.ndarray
    dt_s: np.ndarray
    speed_mps: np.ndarray
    acceleration_mps2: np.ndarray
    grade: np.ndarray
    inertia_N: np.ndarray
    aero_N: np.ndarray
    rolling_N: np.ndarray
    grade_N: np.ndarray
    wheel_radius_m: float

    @property
    def force_N(self) -> np.ndarray:
        return self.inertia_N + self.aero_N + self.rolling_N + self.grade_N

    @property
    def wheel_speed_rad_s(self) -> np.ndarray:
        return self.speed_mps / self.wheel_radius_m

    @property
    def wheel_torque_Nm(self) -> np.ndarray:
        return self.force_N * self.wheel_radius_m

    @property
    def power_W(self) -> np.ndarray:
        return self.force_N * self.speed_mps

    def energy_breakdown(self) -> dict:
        """Energies over the cycle [J].

        Returns
        -------
        dict
            ``traction_J`` (positive wheel energy), ``braking_J`` (energy to absorb at the
            wheels, >= 0), ``aero_J``, ``rolling_J``, ``grade_J`` (dissipated or stored
            against each force) and ``inertia_J`` (change of kinetic energy). They satisfy
            ``traction_J - braking_J = aero_J + rolling_J + grade_J + inertia_J``.
        """
        p = self.power_W
        w = self.speed_mps * self.dt_s
        return {
            "traction_J": float(np.sum(np.maximum(p, 0.0) * self.dt_s)),
            "braking_J": float(np.sum(np.maximum(-p, 0.0) * self.dt_s)),
            "aero_J": float(np.sum(self.aero_N * w)),
            "rolling_J": float(np.sum(self.rolling_N * w)),
            "grade_J": float(np.sum(self.grade_N * w)),
            "inertia_J": float(np.sum(self.inertia_N * w)),
        }


def road_load(chassis: Chassis, cycle) -> RoadLoad:
    """Road load of ``chassis`` on ``cycle`` (see the module docstring for the equations).

    Parameters
    ----------
    chassis : Chassis
    cycle : cycles.Cycle

    Returns
    -------
    RoadLoad
    """
    t = np.asarray(cycle.time_s, dtype=float)
    v = np.asarray(cycle.speed_mps, dtype=float)
    dt = np.diff(t)
    vm = 0.5 * (v[1:] + v[:-1])
    a = np.diff(v) / dt
    grade = (np.zeros_like(vm) if cycle.grade is None
             else 0.5 * (np.asarray(cycle.grade)[1:] + np.asarray(cycle.grade)[:-1]))
    inertia, aero, rolling, grade_force = chassis.forces(vm, a, grade)
    return RoadLoad(time_s=t[:-1], dt_s=dt, speed_mps=vm, acceleration_mps2=a, grade=grade, inertia_N=inertia,
                    aero_N=aero, rolling_N=rolling, grade_N=grade_force, wheel_radius_m=chassis.wheel_radius_m)
