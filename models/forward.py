"""Forward dynamic model: the vehicle driven by a driver, with a strategy's controller in the loop.

The backward model assumes the cycle is followed exactly; this model checks that claim
causally. At every time step ``h`` (default 0.1 s):

1. **Driver** (PI on the speed error with feed-forward from the cycle). Pedal
   ``u = clip(u_ff + Kp e + Ki int(e) dt, -1, 1)``, ``e = v_ref - v`` [m/s]; ``u = +1`` is full
   throttle, the powertrain's largest wheel force at the current speed ``F_max(v)``
   (precomputed on a speed grid from the backward model's limits, best SOC); ``u = -1`` is full
   braking ``F_brake = m_eq * brake_deceleration``. Feed-forward ``u_ff = F_ff / F_max(v_ref)``
   (``/ F_brake`` when negative) with ``F_ff = m_eq a_ref + F_aero(v_ref) + F_roll(v_ref) +
   F_grade``. Anti-windup: the integrator stops while the pedal is saturated. Thesis gains
   Kp = 0.3 /(m/s), Ki = 0.1 /m, analysed with python-control in
   :func:`models.driver_analysis.driver_loop_analysis` (phase margin 61-73 deg, bandwidth
   0.8-1.3 rad/s on the shipped vehicles at 15 m/s; the feed-forward keeps the ramp error
   inside the band, PI alone leaves 2.6-4.5 km/h on the ECE's ramps). A driver more like a
   person (options ``driver_delay_s``, ``driver_preview_s``): the PI acts on the error seen a
   reaction delay ago, the feed-forward is planned then for the cycle read a preview ahead.
2. **Strategy** (``policy(t, state, demand) -> controls``) every ``decision_interval_s`` on
   the measured state (SOC, engine on, speed) and the actual demand (the driver's wheel torque
   at the measured speed), and again whenever its held control is infeasible. Its controls
   hold for the steps between decisions, the friction brakes' share of a braking
   (``friction_brake_share``, DP's and ECMS's decision) among them.
3. **Components** between decisions: the engine's power follows a rising command through a
   first-order lag ``tau_e`` (manifold filling) and a falling one at once (throttle, spark and
   injection cut); a start from off cranks the engine for the engine's ``crank_time_s``
   (setting ``engine_start_time_s`` overrides it; an engine already spun at idle speed or
   faster, the power split's held by MG1 at speed, is fuelled at once) (no engine power; the
   cranking machine draws the engine's start energy over the ramp,
   :meth:`~models.components.engine.Engine.start_energy_J` / ``t_start`` =
   ``|T_ct(w_idle)| w_idle / 2 + J_e w_idle^2 / (2 t_start)``, from the battery, the first
   term booked as ``engine_start_loss``, the second as engine kinetic energy where the engine
   is decoupled, else as start loss too; the backward model books the same energy), then
   ignites (the engine data's ``start_fuel_g``, charged only to a start from rest: an engine
   that already turns, with the wheels or spun by MG1, is refuelled for nothing, as
   :meth:`models.topologies.Powertrain.starts_from_rest` has it); where the engine is decoupled from the wheels
   (series genset, power split) its speed is a state following the operating point's speed
   with ``tau_w`` from idle (the command's operating point while the engine's power is held
   under its command, by its full load at its speed or by the battery's limits: heading for the
   held power's speed, an engine at its full load near idle would never speed up), the inertia
   power ``J_e w dw/dt`` being supplied through the
   generator (booked on the bus and as engine kinetic energy; a falling speed falls at most as
   fast as the battery takes the energy returned). A fuel cut stops a decoupled
   engine by its generator (state ``stopping``): unfuelled, braked at the constant
   deceleration that stops it in ``engine_stop_time_s`` (slower where the battery cannot take
   the energy) to rest, or in the power split to the speed the planetary gear gives the
   unfuelled engine (0 at low vehicle speed, MG1's speed limit above), its rotational energy
   returned to the bus less the engine's closed-throttle drag ``|T_ct(w)| w`` (the series
   genset: booked as ``engine_stop_loss``; the power split: MG1 holds the engine at each
   step's speed against its drag, an engine loss of the operating point). A start asked
   meanwhile waits until the stop has ended. The rotational energy an unfuelled power-split
   engine keeps at high vehicle speed is dissipated when it is off (``engine_stop_loss``: its
   speed is not a state while off); a geared engine's rotational energy is not a state at all
   (its cranking is a start loss in full). Battery current and power limits are enforced by
   reducing the delivered wheel torque (bisection) where the requested torque cannot be
   given; a manual gearbox opens the clutch for ``shift_time_s`` at every gear change (no
   traction, a braking on the friction brakes; a hybrid's engine has its throttle closed, the
   driver's foot off it, and keeps turning at the speed of the gear being engaged, held there
   against its drag by the machine on its shaft, as the backward model books the open clutch,
   :func:`models.shift.open_controls`; where that machine or the battery cannot carry the drag
   the engine is let go, declutched; its power rises again through its lag once the clutch
   closes) and idles the engine at standstill. The gears are the
   shift rule's, or the strategy's where it decides the gear (DP and ECMS on the Insight):
   changed only at a decision, one shift at a time, lower where the gear would lug the
   engine below its lowest speed in that gear by the shift's end, higher where it would pass
   the engine's top speed; the strategy decides on the driver's torque, also while the clutch
   is open.
4. **Vehicle**: ``m_eq dv/dt = T_wheel / r - F_aero(v) - F_roll(v) - F_grade``, integrated
   by the explicit midpoint rule (the powertrain and the road load at the step's predicted
   mean speed, the backward model's convention; second order: a coast-down's error falls 4x
   when the step halves), the speed clamped at 0 when braking to rest;
   SOC by the exact battery step of the backward model over ``h``.

Option ``dc_inductance`` (series vehicles whose traction motor is the thesis's
:class:`~models.components.electric_machine.DCMachine`): the armature current is a state,
``L di/dt = u - R i - k w``, the converter voltage ``u`` from a proportional current
controller tracking ``i_ref = T_ref / k`` (closed-loop pole ``dc_current_bandwidth_rad_s``,
default 100 rad/s, ten times the machine's ``R / L``; ``|u|`` limited to the machine's supply
voltage), integrated exactly over the step (:func:`dc_current_step`); the machine gives the
step's mean torque ``k i_mean`` and the magnetic energy ``L i^2 / 2`` is a stored term of the
books (``motor_magnetic_J``); the run's data then has ``motor_current [A]`` and
``motor_current_command [A]``. Off (default), and for every other machine, machines follow
their torque command within the step.

Driveline options (:mod:`models.physics.axle` states the equations): ``rotating_inertia``
(on by default, as in the backward model) adds the inertia of the engine and machines geared
to the wheels (the operating point's ``geared_inertia_kgm2``,
:func:`models.physics.driveline.geared_torque`: the engine in an engaged gear with the clutch
closed, MG2, a series or parallel motor) and the final drive's to the vehicle's equivalent
mass, step by step; off by default, ``flexible_shaft`` puts the drive shafts' stiffness
and damping between that inertia and the driven wheels; ``wheel_slip`` makes the driven
wheels' speed a state and the tyre force a Magic Formula function of the slip on
``road_surface``. With either of the last two, the powertrain is evaluated at its own speed
(the shafts' input), its torque and the brakes' held over the step while the axle is
integrated in sub-steps (TR-BDF2), and the books gain the geared parts' kinetic work, the
shafts' spring energy and damping loss and the tyres' slip loss (``wheel_residual`` closes
over them); the run's data gain ``shaft_torque``, ``wheel_speed``, ``powertrain_speed`` and
``wheel_slip`` (and ``geared_inertia`` with any of the three). A stiff shaft gives the rigid
driveline with the same inertia (a test); the backward model has none of them (its rigid
driveline has the same geared inertia).

Engine option ``engine_model = "mvem"``: the mean-value engine
(:class:`~models.components.mvem.MeanValueEngine`, :mod:`models.physics.mvem`) gives the
engine's torque and fuel in place of the power lag and the map: a hybrid's power command
becomes a torque request at the engine's speed (a decoupled engine's speed heading for the
command's operating point, as fast as the battery gives the inertia power), the conventional
car's wheel torque request the engine torque its operating point needs (the wheels then get
what the engine gives, through the driveline's affine torque relation), a declutched engine is
under idle-speed control, and the step's fuel is the injected fuel (the difference to the
operating point's map fuel booked as engine loss).

The powertrain's operating points at each step come from the same component equations as
the backward model (:meth:`models.topologies.Powertrain.evaluate` at the measured speed and
the delivered wheel torque), so planetary kinematics, machine limits and losses are the same.

Speed: at every step the powertrain is evaluated at one operating point by the compiled
kernels of :mod:`models.physics` (:meth:`~models.topologies.Powertrain.point`, the battery
by :meth:`~models.Battery.step_point`), the driver and vehicle arithmetic runs on plain
floats, the lag factors ``exp(-h / tau)`` are computed once, and the strategy's
:class:`~models.topologies.base.StepDemand` is built only at its decisions.
``benchmarks/forward_speed.py`` measures it.

Energy books of a run (J): fuel + battery stored energy = wheel work + friction brakes + aux
+ component losses + battery losses + engine start and stop losses + engine kinetic-energy
change (exactly ``J_e w^2 / 2`` of the decoupled engine's last speed; + the DC machine's
magnetic-energy change with ``dc_inductance``);
the wheel work equals the vehicle's kinetic-energy change plus the road-load work up to the
integration error (checked by :meth:`ForwardRun.energy`).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field, fields
from functools import cache

import numpy as np
import pandas as pd

from .components.axle import SURFACES
from .components.electric_machine import DCMachine
from .physics import axle as axle_kernel
from .physics import mvem as mvem_kernel
from .physics.battery import BatteryPoint
from .settings import SettingsError, check_value, checked_keywords
from .shift import ENGINE_TIME_CONSTANT_S, SHIFT_TIME_S, open_controls
from .topologies.base import BRAKE_SHARE, Infeasible, StepDemand, reasons

#: the battery limits a charging step can hit (current and terminal voltage)
_CHARGE_LIMITS = int(Infeasible.BATTERY_CURRENT | Infeasible.BATTERY_VOLTAGE)


@checked_keywords
@dataclass(frozen=True)
class ForwardSettings:
    """Settings of the forward model (see the module docstring for their role).

    Attributes
    ----------
    dt_s : integration step [s].
    decision_interval_s : how often the strategy decides [s].
    decision_horizon_s : the interval length the strategy is told it decides for (``demand.dt_s``;
        the backward model's step, to which strategies are tuned) [s].
    kp : driver proportional gain [pedal per m/s].
    ki : driver integral gain [pedal per m].
    feedforward : use the cycle's feed-forward (True) or PI alone.
    engine_time_constant_s : engine power response [s] (:data:`models.shift.ENGINE_TIME_CONSTANT_S`).
    engine_start_time_s : cranking time from off to ignition [s]; None: the engine data's ``crank_time_s``.
    engine_stop_time_s : time in which the generator brakes a decoupled engine after its fuel
        is cut, to rest (series genset) or to its unfuelled speed (power split), returning its
        kinetic energy to the bus [s]; 0: it stops within the step, its kinetic energy dissipated.
    engine_speed_time_constant_s : speed response of a decoupled engine [s].
    shift_time_s : clutch-open time of a manual gear change [s] (:data:`models.shift.SHIFT_TIME_S`,
        with which the backward model books the shifts of a gear the strategy chooses).
    brake_deceleration_mps2 : deceleration of full braking (pedal -1) [m/s^2].
    dc_inductance : the traction DC machine's armature current as a state (``L di/dt``, see
        :func:`dc_current_step`; series vehicles with a :class:`~models.components.electric_machine.DCMachine`
        motor only); off: the machine follows its torque command within the step.
    dc_current_bandwidth_rad_s : bandwidth of the DC machine's current controller [rad/s]
        (above the electrical pole ``R / L``).
    rotating_inertia : the engine and machines geared to the wheels add their inertia to the
        vehicle's (the operating point's ``geared_inertia_kgm2``, as in the backward model,
        the final drive's included where the vehicle has ``[driveline]`` data); off: the
        equivalent mass ``m + J_w / r^2`` alone.
    flexible_shaft : the drive shafts as a spring-damper between the powertrain side (the
        geared inertia and the final drive) and the driven wheels (:mod:`models.physics.axle`;
        needs the vehicle's ``[driveline]``); implies ``rotating_inertia``.
    wheel_slip : the driven wheels' speed as a state, the tyre force from the Magic Formula's
        slip curve on ``road_surface`` (:mod:`models.physics.axle`; needs ``[driveline]``);
        implies ``rotating_inertia``.
    road_surface : ``"dry"``, ``"wet"``, ``"snow"`` or ``"ice"`` (:data:`models.components.axle.SURFACES`).
    axle_substep_s : the longest sub-step of the axle's implicit integration [s].
    cold_start : the engine starts at ``start_temperature_C`` and warms up
        (:class:`~models.components.engine_thermal.EngineThermal`, the vehicle's
        ``[engine_thermal]``): a fuelled step burns the map's fuel at the brake torque plus the
        cold oil's extra friction, enriched, and heats the engine (:meth:`ForwardModel._warm_up`);
        off: a warm engine (a hot start), as the backward model has it.
    ambient_C : the air's (and the cold engine's) temperature [deg C].
    start_temperature_C : the engine's temperature at key-on [deg C]; None: ``ambient_C``.
    starter_motor : a conventional car with ``[starter]`` data cranks at key-on from its 12 V
        battery, which the alternator then recharges (:class:`~models.components.starter.Starter`,
        :meth:`ForwardModel._key_on`); off: the engine is running at key-on, at no cost.
    driver_delay_s : the driver's reaction delay [s]: the pedal at ``t`` answers the speed
        error seen at ``t - driver_delay_s`` (0: none, the thesis's driver).
    engine_model : ``"map"``: the engine's torque follows its command through the power lag
        ``engine_time_constant_s`` and burns the fuel map's fuel; ``"mvem"``: the mean-value
        engine (:class:`~models.components.mvem.MeanValueEngine`, the vehicle's ``[mvem]``):
        throttle, manifold filling, wall film and lambda control give the torque and the fuel,
        the idle-speed controller holds a declutched engine's speed (:meth:`ForwardModel._mvem_step`).
    driver_preview_s : how far ahead the driver reads the cycle [s]: the feed-forward at
        ``t`` is planned, at ``t - driver_delay_s``, for the cycle at ``t - driver_delay_s +
        driver_preview_s`` (0: the cycle's present; with a delay, a preview as long as the
        delay makes the feed-forward on time again).
    """

    dt_s: float = 0.1
    decision_interval_s: float = 1.0
    decision_horizon_s: float = 1.0
    kp: float = 0.3
    ki: float = 0.1
    feedforward: bool = True
    engine_time_constant_s: float = ENGINE_TIME_CONSTANT_S
    engine_start_time_s: float | None = None
    engine_stop_time_s: float = 0.3
    engine_speed_time_constant_s: float = 0.3
    shift_time_s: float = SHIFT_TIME_S
    brake_deceleration_mps2: float = 8.0
    dc_inductance: bool = False
    dc_current_bandwidth_rad_s: float = 100.0
    rotating_inertia: bool = True
    flexible_shaft: bool = False
    wheel_slip: bool = False
    road_surface: str = "dry"
    axle_substep_s: float = 0.002
    cold_start: bool = False
    ambient_C: float = 23.0
    start_temperature_C: float | None = None
    starter_motor: bool = False
    driver_delay_s: float = 0.0
    driver_preview_s: float = 0.0
    engine_model: str = "map"

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "road_surface":
                check_value(f.name, v, "forward setting", choices=sorted(SURFACES))
            elif f.name == "engine_model":
                check_value(f.name, v, "forward setting", choices=("map", "mvem"))
            elif f.name in ("ambient_C", "start_temperature_C"):  # deg C: below 0 allowed
                check_value(f.name, v, "forward setting", low=-40.0, high=120.0, optional=True)
            elif f.type in (bool, "bool"):
                check_value(f.name, v, "forward setting", choices=(True, False))
            else:
                check_value(f.name, v, "forward setting", low=0.0, positive=f.name in _POSITIVE,
                            optional=f.name in _OPTIONAL)
        if self.decision_interval_s < self.dt_s - 1e-12:
            raise SettingsError(f"forward setting: decision_interval_s = {self.decision_interval_s} is below its "
                                f"lower limit dt_s = {self.dt_s}")


#: forward settings that may be None (then the vehicle data's value)
_OPTIONAL = ("engine_start_time_s",)

#: forward settings that must be > 0 (the others >= 0: time constants and gains)
_POSITIVE = ("dt_s", "decision_interval_s", "decision_horizon_s", "brake_deceleration_mps2",
             "dc_current_bandwidth_rad_s", "axle_substep_s")


COLUMNS = ("time [s]", "speed [m/s]", "reference_speed [m/s]", "pedal [-]", "wheel_torque_request [N m]",
           "wheel_torque [N m]", "engine_on [-]", "engine_state", "engine_power_command [W]", "engine_speed [rad/s]",
           "engine_torque [N m]", "motor_speed [rad/s]", "motor_torque [N m]", "generator_speed [rad/s]",
           "generator_torque [N m]", "battery_discharge_power [W]", "battery_current [A]", "soc [-]",
           "fuel_rate [g/s]", "gear [-]", "friction_brake_power [W]")


@dataclass
class ForwardRun:
    """Time series and books of one forward simulation (arrays at the integration step)."""

    vehicle_name: str
    cycle_name: str
    settings: ForwardSettings
    data: dict
    soc: np.ndarray
    books: dict
    fuel_g: float
    engine_starts: int
    gear_changes: int
    distance_km: float
    decisions: int
    redecisions: int
    torque_limited_steps: int
    infeasible_steps: int
    violations: list = field(default_factory=list)

    @property
    def time_s(self) -> np.ndarray:
        return self.data["time [s]"]

    @property
    def speed_mps(self) -> np.ndarray:
        return self.data["speed [m/s]"]

    @property
    def reference_mps(self) -> np.ndarray:
        return self.data["reference_speed [m/s]"]

    @property
    def soc_final(self) -> float:
        return float(self.soc[-1])

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame({k: self.data[k] for k in COLUMNS})

    def speed_error_kmh(self) -> np.ndarray:
        return (self.speed_mps - self.reference_mps) * 3.6

    def tolerance_band_violation_s(self, speed_tol_kmh: float = 2.0, time_tol_s: float = 1.0) -> float:
        """Time outside the regulatory band: at each sample the speed must lie within
        ``[min v_ref - 2 km/h, max v_ref + 2 km/h]`` over ``[t - 1 s, t + 1 s]``."""
        v, vr = self.speed_mps * 3.6, self.reference_mps * 3.6
        h = self.settings.dt_s
        w = int(round(time_tol_s / h))
        pad_lo = np.concatenate([np.full(w, vr[0]), vr, np.full(w, vr[-1])])
        win = np.lib.stride_tricks.sliding_window_view(pad_lo, 2 * w + 1)
        lo, hi = win.min(axis=1) - speed_tol_kmh, win.max(axis=1) + speed_tol_kmh
        return float(np.sum(((v < lo - 1e-9) | (v > hi + 1e-9)) * h))

    def energy(self) -> dict:
        """Energy books [J] and two checks: ``relative_residual`` (fuel + battery stored =
        wheel + brakes + aux + losses + start and stop losses + engine kinetic energy) and
        ``wheel_residual`` (wheel work - vehicle kinetic-energy change - road-load work - the
        driveline options' geared kinetic work, spring energy, damping and slip losses,
        relative to the positive wheel work: the integration error). ``driveline_coupling_J``
        is the geared parts' own kinetic energy that came (+) or went (-) with a clutch closing
        or opening at their speed: not a work of the wheels."""
        return dict(self.books)


@cache
def _decay(h, tau) -> float:
    """``exp(-h / tau)`` of a lag (computed once per step size and time constant)."""
    return float(np.exp(-h / tau))


def _lag(x, target, h, tau):
    """Exact first-order lag step."""
    if tau <= 0:
        return target
    return target + (x - target) * _decay(h, tau)


class ForwardModel:
    """Forward simulation of one vehicle on one cycle (see the module docstring).

    Parameters
    ----------
    vehicle : models.Vehicle
    cycle : cycles.Cycle
    settings : ForwardSettings, optional
    demand : models.topologies.Demand, optional
        The backward model's demand of ``cycle`` on ``vehicle`` where the caller has it
        (an :class:`ems.Problem`'s), else built here.
    """

    def __init__(self, vehicle, cycle, settings: ForwardSettings | None = None, demand=None):
        self.vehicle, self.cycle = vehicle, cycle
        self.s = settings or ForwardSettings()
        self.pt = vehicle.powertrain
        self.ch = vehicle.chassis
        self.m_eq = float(self.ch.equivalent_mass_kg)
        self.r = float(self.ch.wheel_radius_m)
        self.backward_demand = self.pt.demand(cycle) if demand is None else demand
        self.control_names = tuple(self.pt.accepted_controls)  # (the friction-brake share among them)
        self.decoupled = self.pt.engine_decoupled
        self.manual = self.pt.manual_gearbox
        # the lowest engine speed in motion per gear where the strategy chooses it (a manual parallel hybrid)
        self._w_drive = [float(x) for x in getattr(self.pt, "min_drive_speeds", ())] if self.manual else []
        # the engine's lowest speed in every gear, for the shift rule's gears
        self._w_lug = [float(vehicle.engine.min_speed_rad_s)] * len(self.pt.gear_ratios) if self.manual else []
        self.no_clutch = not self.pt.engine_clutch
        # without an engine clutch, the wheel speed from which they turn the engine fast enough to
        # fire (the backward model's starts from rest below it, Powertrain.starts_from_rest)
        self._w_turn = float(self.pt.turning_wheel_speed_rad_s) if self.no_clutch else np.inf
        # a hybrid's engine keeps turning through a shift, at the speed of the gear being engaged,
        # unfuelled, the machine on its shaft carrying its drag (the backward model's open part,
        # :func:`models.shift.open_controls`); the conventional car's idles declutched
        self.synchronised = self.manual and self.pt.power_control is not None
        if self.synchronised:  # (held by the machine, not by the wheels: the clutch-open inertia at the wheels)
            self._j_open = float(self.pt.point(1.0, 0.0, 0, {self.pt.power_control: 0.0}).geared_inertia_kgm2)
        self._fmax_v, self._fmax = self._max_force_table()
        self.max_force_speed_mps = float(self._fmax_v[-1])  # the force table's top speed
        self._w_idle = float(vehicle.engine.idle_speed_rad_s)
        self._w_min = float(vehicle.engine.min_speed_rad_s)
        self._w_max = float(vehicle.engine.max_speed_rad_s)
        f = self.ch
        self._aero = 0.5 * f.air_density_kgpm3 * f.drag_coefficient * f.frontal_area_m2
        self._roll = f.mass_kg * f.gravity_mps2
        e = vehicle.engine
        self.start_time_s = e.crank_time_s if self.s.engine_start_time_s is None else self.s.engine_start_time_s
        t_start = max(self.start_time_s, 1e-9)
        crank_kinetic_W = e.idle_rotational_energy_J / t_start
        self.crank_power_W = e.start_energy_J(self.start_time_s) / t_start  # (Engine.start_energy_J over the ramp)
        # a decoupled engine's rotational energy is a state of the books (returned or dissipated
        # at its stop); a geared engine's spin-up is dissipated when it stops, a start loss
        self.crank_kinetic_W = crank_kinetic_W if self.decoupled else 0.0
        # a decoupled engine is braked to rest (or to the power split's unfuelled speed) by its generator
        self.braked_stop = self.decoupled and self.s.engine_stop_time_s > 0
        self._dc = None
        if self.s.dc_inductance:
            m = getattr(self.pt, "motor", None)
            if self.pt.traction_stage is None or not isinstance(m, DCMachine):
                raise ValueError(f"dc_inductance: the traction machine of {vehicle.name} ({self.pt.kind}) is not a "
                                 "DC machine that alone drives the wheels (a series powertrain)")
            if not m.inductance_H > 0 or not self.s.dc_current_bandwidth_rad_s > m.resistance_ohm / m.inductance_H:
                raise ValueError(f"dc_current_bandwidth_rad_s = {self.s.dc_current_bandwidth_rad_s} must be above the "
                                 f"electrical pole R / L = {m.resistance_ohm / max(m.inductance_H, 1e-300):g} rad/s "
                                 "(and L > 0)")
            self._dc = (float(m.k_Vs_per_rad), float(m.resistance_ohm), float(m.inductance_H),
                        float(self.s.dc_current_bandwidth_rad_s), float(m.max_voltage_V))
        self._axle_mode, self._axle_p, self._n_sub = self._axle_setup()
        if self.s.cold_start and vehicle.thermal is None:
            raise ValueError(f"cold_start: vehicle {vehicle.name} has no [engine_thermal] section (the engine's "
                             f"heat capacity, coolant heat share, thermostat and heat loss, "
                             f"models.components.engine_thermal.EngineThermal)")
        self._inertia = self.s.rotating_inertia or self._axle_mode != 0
        self._mv = None
        if self.s.engine_model == "mvem":
            self._mv = vehicle.mean_value_engine
            if self._mv is None:
                raise ValueError(f"engine_model = 'mvem': vehicle {vehicle.name} has no [mvem] section (manifold "
                                 f"volume, throttle, wall film and full-load lambda, models.components.mvem.MvemData)")
            self._mv_rec, self._mv_n = self._mv.record, self._mv.substeps(self.s.dt_s)
            self._t_max = vehicle.engine.max_torque

    def _axle_setup(self):
        """The axle kernel's mode, parameter vector and sub-steps per step (``flexible_shaft``,
        ``wheel_slip``): the driven wheels carry half of the wheels' inertia."""
        s = self.s
        mode = (axle_kernel.SHAFT if s.flexible_shaft else 0) | (axle_kernel.SLIP if s.wheel_slip else 0)
        if not mode:
            return 0, None, 0
        ax = self.vehicle.axle
        if ax is None:
            opts = [n for n in ("flexible_shaft", "wheel_slip") if getattr(s, n)]
            raise ValueError(f"{' and '.join(opts)}: vehicle {self.vehicle.name} has no [driveline] section "
                             f"(the drive shafts' stiffness and damping and the driven axle's load, "
                             f"models.components.axle.DrivenAxle)")
        ch, k = self.ch, axle_kernel
        p = np.zeros(k.N_PARAMS)
        j_w = 0.5 * float(ch.wheel_inertia_kgm2)  # the driven wheels (two of four)
        r = self.r
        p[k.P_MV] = float(ch.mass_kg) + j_w / r ** 2
        p[k.P_JW] = max(j_w, 1e-3)
        p[k.P_K], p[k.P_C], p[k.P_R] = ax.shaft_stiffness_Nm_per_rad, ax.shaft_damping_Nms_per_rad, r
        p[k.P_B], p[k.P_C_MF], p[k.P_D], p[k.P_E] = SURFACES[s.road_surface]
        p[k.P_SHARE], p[k.P_HCG], p[k.P_L] = ax.driven_axle_load_share, ax.cg_height_m, ax.wheelbase_m
        p[k.P_G], p[k.P_AERO], p[k.P_WIND] = ch.gravity_mps2, self._aero, ch.head_wind_mps
        p[k.P_CR], p[k.P_CR1], p[k.P_M] = ch.rolling_coefficient, ch.rolling_speed_coefficient_spm, ch.mass_kg
        return mode, p, max(1, int(math.ceil(s.dt_s / s.axle_substep_s - 1e-9)))

    def axle_parameters(self, powertrain_inertia_kgm2: float) -> np.ndarray:
        """A copy of the parameter vector :func:`models.physics.axle.step` integrates with
        (``flexible_shaft`` or ``wheel_slip`` set), the powertrain side's inertia
        ``powertrain_inertia_kgm2`` [kg m^2, at the wheel axle] in it."""
        if self._axle_p is None:
            raise ValueError("axle_parameters: neither flexible_shaft nor wheel_slip is set")
        p = self._axle_p.copy()
        p[axle_kernel.P_JP] = powertrain_inertia_kgm2
        return p

    # -- limits ------------------------------------------------------------------------
    def _max_force_table(self):
        """Largest wheel force [N] the powertrain delivers at each speed of a grid (bisection
        on the wheel torque with the backward model's limits, battery at its best SOC); kept
        in the powertrain's memo per top speed, mass and wheel radius."""
        vmax = float(np.max(self.cycle.speed_mps)) * 1.2 + 5.0
        key = ("forward_force_table", vmax, self.m_eq, self.r)
        if key not in self.pt.memo:
            self.pt.memo[key] = self._force_table(vmax)
        return self.pt.memo[key]

    def _force_table(self, vmax):
        """:meth:`_max_force_table` computed: 41 speeds from 0 to ``vmax`` [m/s]."""
        v = np.linspace(0.0, vmax, 41)
        n = v.size
        gear = self._gear_for_speed(v)
        lo, hi = np.zeros(n), np.full(n, self.m_eq * 6.0 * self.r)
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            step = StepDemand(time_s=np.zeros(n), dt_s=np.ones(n), speed_mps=np.maximum(v, 0.1),
                              acceleration_mps2=np.zeros(n), wheel_speed_rad_s=np.maximum(v, 0.1) / self.r,
                              wheel_torque_Nm=mid, gear=gear, wheel_acceleration_rad_s2=np.zeros(n))
            ok = self.pt.can_deliver(step, 21)
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        f = np.maximum(lo / self.r, 100.0)
        v.flags.writeable = f.flags.writeable = False
        return v, f

    def _gear_for_speed(self, v):
        """Gear for the force table: the backward model's shift rule (no schedule) at a
        moderate load of 0.3 g; first gear at rest."""
        if not self.manual:
            return np.full(v.size, -1)
        step = StepDemand(time_s=np.zeros(v.size), dt_s=np.ones(v.size), speed_mps=np.maximum(v, 0.1),
                          acceleration_mps2=np.zeros(v.size), wheel_speed_rad_s=np.maximum(v, 0.1) / self.r,
                          wheel_torque_Nm=np.full(v.size, 0.3 * 9.81 * self.m_eq * self.r), gear=np.full(v.size, -1),
                          wheel_acceleration_rad_s2=np.zeros(v.size))
        g = np.asarray(self.pt.gears(_NoSchedule(), step))
        return np.where(g > 0, g, 1)

    def _no_lugging(self, gear: int, v: float, chosen: bool = False, v_high: float = 0.0) -> int:
        """The scheduled gear, or a lower one where the engine would turn below its minimum
        speed at the actual speed ``v`` (a driver behind the cycle does not lug the engine); a
        gear the strategy ``chosen``: below the lowest speed at which the powertrain lets it be
        chosen (``min_drive_speeds``), and a higher one where the engine would pass its top
        speed at ``v_high`` (the driver shifts up at the limiter; the schedule's gears stay)."""
        if gear < 1 or v <= 0:
            return gear
        ratios = self.pt.gear_ratios
        w_in = v / self.r * self.pt.final_drive.ratio
        w_min = self._w_drive if chosen else self._w_lug
        while gear > 1 and w_in * float(ratios[gear - 1]) < w_min[gear - 1]:
            gear -= 1
        w_top = v_high / self.r * self.pt.final_drive.ratio
        while chosen and gear < len(ratios) and w_top * float(ratios[gear - 1]) > self._w_max:
            gear += 1
        return gear


    def turned(self, v: float) -> bool:
        """Whether the wheels at vehicle speed ``v`` [m/s] turn an engine without a clutch fast
        enough to fire it (refuelled, not started): at least its cranking speed in the gear of
        the highest ratio (:attr:`~models.topologies.Powertrain.turning_wheel_speed_rad_s`)."""
        return v > 0 and v / self.r >= self._w_turn

    def max_force(self, v) -> float:
        return float(np.interp(v, self._fmax_v, self._fmax))

    def road_force(self, v) -> float:
        """Aerodynamic and rolling resistance [N] at speed ``v`` (flat road, as
        :meth:`models.Chassis.forces`)."""
        if v <= 0:
            return 0.0
        ch = self.ch
        vr = v + ch.head_wind_mps
        return self._aero * vr * abs(vr) + self._roll * (ch.rolling_coefficient + ch.rolling_speed_coefficient_spm * v)

    # -- the loop ----------------------------------------------------------------------
    def simulate(self, policy, soc_init: float = 0.6) -> ForwardRun:
        """Simulate the cycle from ``soc_init`` with ``policy(t, state, demand) -> controls``
        in the loop (``state``: soc, engine_on, speed_mps, time_s; ``demand``: the driver's
        wheel torque at the measured speed, ``dt_s`` = ``decision_horizon_s``).

        Each integration step, in order: the driver's pedal (:meth:`_driver`), the gear
        (:meth:`_shift`), the step's conditions at the asked torque (:meth:`_conditions`),
        the strategy's decision when one is due and the engine's start sequence, the
        operating point with the fallbacks where it is infeasible (:meth:`_operate`), the
        energy books (:meth:`_book`) and the vehicle's speed (:meth:`_move`)."""
        if hasattr(policy, "reset"):  # a stateful policy starts afresh
            policy.reset()
        s, pt, cyc = self.s, self.pt, self.cycle
        h = s.dt_s
        t0 = float(cyc.time_s[0])
        n = int(round((float(cyc.time_s[-1]) - t0) / h))
        times = t0 + np.arange(n) * h
        L = _Loop(self, n, float(soc_init), float(cyc.speed_mps[0]))
        L.times = times.tolist()
        L.vref = np.interp(times, cyc.time_s, cyc.speed_mps).tolist()
        L.vref_next = np.interp(times + h, cyc.time_s, cyc.speed_mps).tolist()
        L.n_delay = int(round(s.driver_delay_s / h))
        if L.n_delay or s.driver_preview_s:  # what the driver plans for: the cycle read ahead, seen late
            lead = times - L.n_delay * h + s.driver_preview_s
            L.vplan = np.interp(lead, cyc.time_s, cyc.speed_mps).tolist()
            L.vplan_next = np.interp(lead + h, cyc.time_s, cyc.speed_mps).tolist()
            L.vseen = np.interp(times - L.n_delay * h, cyc.time_s, cyc.speed_mps).tolist()
        else:
            L.vplan, L.vplan_next, L.vseen = L.vref, L.vref_next, L.vref
        eng = L.eng
        conventional, horizon = pt.power_control is None, s.decision_horizon_s
        if conventional:  # key on: the engine starts before the cycle and idles
            eng._ignite(L.count, L.books)
            self._key_on(L)
        count = L.count
        for i in range(n):
            L.i = i
            t = L.times[i]
            u, t_req, moving = self._driver(L, i)
            if self.manual:
                self._shift(L, t)
            step = self._conditions(L, t, t_req)
            # what the strategy decides on: the driver's torque in the gear engaged (also while the
            # clutch is open for a shift)
            L.asked = self._make_step(L, t, t_req, L.gear) if L.shift_left > 1e-12 else step
            state = {"soc": L.soc_i, "engine_on": eng.state == "on", "speed_mps": L.v, "time_s": t,
                     "gear": L.gear if self.manual else None}
            # strategy: every decision interval, on the measured state and the actual demand
            if L.controls is None or t >= L.next_decision - 1e-9:
                a = L.asked
                L.controls = self.pt.power_controls(policy(t, state, a.demand(horizon)), a.w_wheel, a.t_wheel, a.gear)
                L.next_decision = t + s.decision_interval_s
                count["decisions"] += 1
                if self.manual and "gear" in L.controls:  # the strategy's gear: a change opens the clutch now
                    L.gear_wanted = int(round(float(L.controls["gear"])))
                    if self._shift(L, t):
                        step = self._conditions(L, t, t_req)
            held = L.controls
            if L.shift_left > 1e-12 and "engine_power_W" in held:  # the throttle lifted while the clutch is
                held = {**held, "engine_power_W": 0.0}  # open: the engine's fuel cut, its power to rise again
            start_W = eng.advance(held, h, L.v, count, L.books)
            if step.clutch_open and not self._attempt(step, L.controls, eng, L.soc_i, h, start_W).ok:
                # the machine cannot hold the engine at the gear's speed: it is let go, declutched
                step = self._conditions(L, t, t_req, hold=False)
            out = self._operate(L, step, policy, state, start_W)
            self._book(L, out, start_W)
            t_wheel = self._move(L, i, step, out, moving)
            op, b = out.op, out.battery
            row = (t, L.v, L.vref[i], u, t_req, t_wheel, float(op.engine_on), eng.state, eng.command,
                   float(op.engine_speed_rad_s), float(op.engine_torque_Nm), float(op.motor_speed_rad_s),
                   float(op.motor_torque_Nm), float(op.generator_speed_rad_s), float(op.generator_torque_Nm), out.bus_W,
                   b.current, L.soc_i, float(op.fuel_rate_g_s), 0.0 if step.clutch_open else float(op.gear),
                   float(op.friction_brake_power_W))
            for c, x in zip(L.col, row):
                c[i] = x
            L.soc_i = float(L.soc[i + 1])
            L.shift_left = max(0.0, L.shift_left - h)
            L.v = L.v_new
        return self._run(L)

    # -- the steps of the loop -----------------------------------------------------------
    def _driver(self, L, i):
        """The driver: PI on the speed error with the cycle's feed-forward, anti-windup, the
        brakes holding the car at rest. Returns ``(pedal [-1, 1], wheel torque asked [N m],
        moving)``."""
        s, h, v = self.s, self.s.dt_s, L.v
        vr, vrn = L.vplan[i], L.vplan_next[i]  # (the present reference without delay and preview)
        a_ref = (vrn - vr) / h
        moving = vr > 0 or a_ref > 0
        f_ff = self._mass(L) * a_ref + self.road_force(vr) if moving else 0.0
        fmax = self.max_force(max(v, vr))
        fbrk = self.m_eq * s.brake_deceleration_mps2
        u_ff = (f_ff / fmax if f_ff > 0 else f_ff / fbrk) if s.feedforward else 0.0
        j = i - L.n_delay  # the error as seen driver_delay_s ago
        err = L.vseen[i] - ((L.data["speed [m/s]"][j] if j >= 0 else L.v0) if L.n_delay else v)
        u_raw = u_ff + s.kp * err + s.ki * L.integ
        u = min(max(u_raw, -1.0), 1.0)
        if u == u_raw or (u_raw > 1 and err < 0) or (u_raw < -1 and err > 0):
            L.integ += err * h  # anti-windup: no integration into the saturation
        f_req = u * fmax if u > 0 else u * fbrk
        if not moving and v < 0.05 and u <= 0:  # at rest and meant to stay: hold with the brakes
            f_req, L.integ = 0.0, min(L.integ, 0.0)
        L.moving_next = not moving and vrn == 0
        return u, f_req * self.r, moving

    def _shift(self, L, t) -> bool:
        """Manual gearbox: the gear the strategy decided on (a ``gear`` control, the Insight's
        under DP and ECMS), else the backward model's gear of this interval, no lugging below
        the engine's speed range; the clutch is open for ``shift_time_s`` after a change.
        Returns whether the gear changed."""
        if L.gear_wanted is not None:
            if L.shift_left > 1e-12:  # a shift under way is finished first
                return False
            # a gear that holds over the whole step, and one shifted into that holds at the shift's end:
            # at the speeds the car reaches at the driver's acceleration (slowing at least as it
            # coasts while the clutch is open)
            h, a = self.s.dt_s, (L.asked.a_est if L.asked is not None else 0.0)
            t_low = h if L.gear_wanted == L.gear else h + self.s.shift_time_s
            coast = -self.road_force(L.v) / self._mass(L)
            g_new = self._no_lugging(L.gear_wanted, L.v + t_low * min(a, coast, 0.0), True, L.v + h * max(a, 0.0))
        else:
            k = min(bisect_right(L.cyc_t, t + 1e-9) - 1, L.n_gear_k - 1)
            g_new = self._no_lugging(int(L.gear_k[k]), L.v)
        if g_new == L.gear:
            return False
        if g_new > 0 and L.gear > 0:  # (from neutral, a schedule's clutch-open sample, the clutch was open already)
            L.count["gears"] += 1
            L.shift_left = self.s.shift_time_s
        L.gear = g_new
        return True

    def _conditions(self, L, t, t_req, hold: bool = True) -> _Step:
        """The step at the asked wheel torque: none while the clutch is open (a hybrid's engine
        then held at the speed of the gear being engaged, ``clutch_open``, :meth:`_attempt`;
        ``hold=False``: let go, declutched), the engine's torque lag (conventional car), the
        mean speed over the step (the backward model's convention) from the asked force (the
        mean-value engine: :meth:`_mvem_conventional`)."""
        s, h = self.s, self.s.dt_s
        in_shift = L.shift_left > 1e-12
        t_deliver = 0.0 if in_shift and t_req > 0 else t_req
        if in_shift and self.synchronised and hold:  # the engine turns with the gear being engaged (:meth:`_attempt`)
            return self._make_step(L, t, t_deliver, L.gear, clutch_open=True)
        gear = 0 if in_shift else L.gear
        if self.pt.power_control is None:
            if self._mv is not None:  # the mean-value engine gives the torque
                return self._mvem_conventional(L, t, t_deliver, gear)
            # the engine's torque lag, seen at the wheels
            L.t_lag = _lag(L.t_lag, max(t_deliver, 0.0), h, s.engine_time_constant_s)
            t_deliver = L.t_lag if t_deliver > 0 else t_deliver
        return self._make_step(L, t, t_deliver, gear)

    def _make_step(self, L, t, t_deliver, gear, clutch_open: bool = False) -> _Step:
        """The step delivering ``t_deliver`` [N m] at the wheels in ``gear`` (``clutch_open``:
        the gear being engaged in a shift): the mean speed over the step from the force (the
        backward model's convention)."""
        h, r_w, v = self.s.dt_s, self.r, L.v
        a_est = (t_deliver / r_w - (self.road_force(v) if v > 0 else 0.0)) / self._mass(L)
        if self._axle_mode:  # the powertrain turns with its own speed, the shafts' input
            v_p = L.w_p * r_w
            v_eval = max(v_p + 0.5 * h * a_est, 0.0) if (t_deliver > 0 or v_p > 0) else 0.0
        else:
            v_eval = max(v + 0.5 * h * a_est, 0.0) if (t_deliver > 0 or v > 0) else 0.0
        return _Step(t, h, v_eval, a_est, v_eval / r_w, t_deliver, gear, clutch_open)

    def _mvem_conventional(self, L, t, t_req, gear) -> _Step:
        """The conventional car's step with the mean-value engine (``engine_model = "mvem"``):
        the engine's torque at the asked wheel torque is the torque controller's request (the
        pedal, drive-by-wire); the wheels get what the engine gives, through the driveline's
        affine torque relation (the operating points at the asked and at zero wheel torque).
        A declutched engine (at rest, in a shift) is under idle-speed control with its
        auxiliaries' load; on overrun the fuel is cut above the cut-off speed."""
        eng, k = L.eng, mvem_kernel
        step = self._make_step(L, t, t_req, gear)
        op = self._evaluate(step, {})
        w_e, t_e = float(op.engine_speed_rad_s), float(op.engine_torque_Nm)
        if int(op.gear) == 0:  # the clutch is open
            self._mvem_step(eng, k.IDLE, w_e, 0.0, t_e, 1)
            return step
        e = self.vehicle.engine
        if t_e <= float(e.closed_throttle_torque(w_e)) + 1e-9:  # overrun: fuel cut above the cut-off speed
            self._mvem_step(eng, k.DRIVE, w_e, t_e, 0.0, 0 if w_e >= e.fuel_cutoff_speed_rad_s else 1)
            return step
        t_mv = min(self._mvem_step(eng, k.DRIVE, w_e, t_e, 0.0, 1), float(self._t_max(w_e)))
        if abs(t_mv - t_e) <= 1e-9 * (1.0 + abs(t_e)):
            return step
        t_0 = float(self._evaluate(step.with_torque(0.0), {}).engine_torque_Nm)
        t_w = t_req * (t_mv - t_0) / (t_e - t_0) if t_e - t_0 > 1e-9 else t_req
        return self._make_step(L, t, t_w, gear)

    def _mvem_step(self, eng, mode, w, t_req, t_load, fuel_on) -> float:
        """One forward step of the mean-value engine (:func:`models.physics.mvem.step`):
        ``mode`` DRIVE at speed ``w`` [rad/s] following ``t_req`` [N m], or IDLE under
        idle-speed control against ``t_load`` [N m] (entered at the engine's last speed);
        ``fuel_on`` 0 cuts the fuel. Returns the step's mean brake torque [N m]; its fuel [g]
        is booked in place of the operating point's (:meth:`_book`)."""
        k, x = mvem_kernel, eng.mv_x
        if mode == k.IDLE and not eng.mv_idle:
            x[k.X_W], x[k.X_INT_W] = max(eng.w_op, w), 0.0
        k.step(self._mv_rec, x, mode, w, t_req, t_load, fuel_on, self.s.dt_s, self._mv_n, eng.mv_out)
        eng.mv_idle = mode == k.IDLE
        eng.mv_w = float(x[k.X_W]) if eng.mv_idle else w
        eng.mv_fuel_g = float(eng.mv_out[k.O_FUEL_G])
        return float(eng.mv_out[k.O_TORQUE])

    def _mvem_power(self, eng) -> float:
        """A running hybrid engine's power command [W] in the step with the mean-value engine:
        the strategy's command as a torque request at the engine's speed (within its full
        load; a decoupled engine's mechanical power on its operating line,
        :meth:`~models.topologies.Powertrain.engine_target`), the torque the engine then
        gives, as a command of the same kind."""
        w = eng.w if eng.w > 0 else (eng.w_op if eng.w_op > 0 else self._w_idle)
        t_max = float(self._t_max(w))
        p_mech = self.pt.engine_target(eng.command)[1] if self.decoupled else eng.command
        t_req = min(max(p_mech / w, 0.0), t_max)
        p_out = max(min(self._mvem_step(eng, mvem_kernel.DRIVE, w, t_req, 0.0, 1), t_max), 0.0) * w
        # (a series genset's command is its electrical power: scaled as the mechanical power)
        return p_out * eng.command / p_mech if p_mech > 0 else 0.0

    def _mvem_unfuelled(self, eng, w) -> None:
        """The mean-value engine unfuelled in the step (off, cranking, stopping) at ``w``."""
        self._mvem_step(eng, mvem_kernel.DRIVE, w, 0.0, 0.0, 0)

    def _mass(self, L) -> float:
        """The vehicle's equivalent mass [kg]: ``m + J_w / r^2``, plus the geared inertia of the
        last step ``J_p / r^2`` (``rotating_inertia``)."""
        return self.m_eq + L.j_p / self.r ** 2 if self._inertia else self.m_eq

    def _operate(self, L, step, policy, state, start_W) -> _Outcome:
        """The operating point with the held controls, and where it is infeasible, in order:
        decide again now, slow a decoupled engine down more gently, cut the engine to its
        full load (or less), fuel an unfuelled engine the wheels turn (:meth:`_refuel`),
        deliver less wheel torque; still infeasible, it is counted and the violated limits
        recorded. The DC machine's current lag last (``dc_inductance``)."""
        eng, h, soc_i, count = L.eng, self.s.dt_s, L.soc_i, L.count
        conventional = self.pt.power_control is None
        out = self._attempt(step, L.controls, eng, soc_i, h, start_W)
        if not out.ok and not conventional:  # the held control fails: decide again here
            a = L.asked
            c = policy(step.t, state, a.demand(self.s.decision_horizon_s))
            if L.gear_wanted is not None and "gear" in c:  # the gear changes only at a decision, once a
                c = {**c, "gear": float(L.gear_wanted)}  # decision interval at most (a driver, not a hunt)
            L.controls = self.pt.power_controls(c, a.w_wheel, a.t_wheel, a.gear)
            count["redecisions"] += 1
            eng.stop_if_off(L.controls)
            out = self._attempt(step, L.controls, eng, soc_i, h, start_W)
        controls = L.controls
        rising = self._mv is not None and out.inertia_W > 0 and eng.state == "on"
        if not out.ok and (eng.state == "stopping" or out.inertia_W < 0 or rising):
            out = self._limit_spin_down(step, controls, eng, soc_i, h, start_W, rising)  # the battery cannot take it
        if not out.ok and eng.power > 0 and int(out.op.infeasible) & Infeasible.ENGINE_TORQUE:
            # the engine cannot give its power at this speed: it gives its full load ...
            out = self._full_load(step, controls, eng, soc_i, h, start_W, out)
            if not out.ok:  # ... or less, where the rest of the powertrain cannot take it
                out = self._limit_engine(step, controls, eng, soc_i, h, start_W)
        if not out.ok and eng.power > 0 and out.battery.current < 0 and out.battery.flags & _CHARGE_LIMITS:
            # the battery cannot take the engine's power on top of the regeneration: less of it
            out = self._limit_engine(step, controls, eng, soc_i, h, start_W)
        if not out.ok and self.no_clutch and not self.decoupled and eng.state == "off" and self.turned(L.v):
            # an unfuelled engine the wheels turn, whose drag the battery cannot carry: fuel it
            out = self._refuel(step, controls, eng, soc_i, h, start_W, out, L)
        if not out.ok:  # still not: deliver less wheel torque
            out = self._limit_torque(step, controls, eng, soc_i, h, start_W)
            count["limited"] += 1
        if not out.ok:
            count["bad"] += 1
            if len(L.violations) < 20:
                why = reasons(int(out.op.infeasible) | out.battery.flags)
                L.violations.append(f"t = {step.t:.1f} s: {', '.join(why)}")
        if self._dc is not None:
            i = L.i
            L.data["motor_current [A]"][i] = L.i_arm
            L.data["motor_current_command [A]"][i] = float(out.op.motor_torque_Nm) / self._dc[0]
            out, L.i_arm = self._dc_step(out, step, soc_i, h, L.i_arm)
            if not out.ok:
                count["bad"] += 1
                if len(L.violations) < 20:
                    L.violations.append(f"t = {step.t:.1f} s: battery limit with the DC machine's current lag")
        return out

    def _warm_up(self, L, op) -> None:
        """The cold engine's step (``cold_start``): the fuel of a fuelled step at the brake
        torque plus the extra friction of the cold oil, times the enrichment (the engine's map,
        :class:`~models.components.engine_thermal.EngineThermal`), the extra booked as engine
        loss; then the engine's temperature after the step with the fuel's heat."""
        th, e, h, b = self.vehicle.thermal, self.vehicle.engine, self.s.dt_s, L.books
        fuel = float(op.fuel_rate_g_s)
        if fuel > 0:
            cold = th.cold_fuel_rate(e, float(op.engine_speed_rad_s), float(op.engine_torque_Nm), fuel, L.temp)
            extra = (cold - fuel) * h
            self._extra_fuel(L, extra, 0.0)
            b["cold_start_fuel_J"] += extra * e.lhv_J_per_g
            fuel += extra / h
        L.data["engine_temperature [C]"][L.i] = L.temp
        L.temp = th.step_C(L.temp, fuel * e.lhv_J_per_g, self.s.ambient_C, h)

    def _extra_fuel(self, L, grams: float, work_J: float) -> None:
        """Book ``grams`` of fuel beyond the operating point's in the step, of which the engine
        turns ``work_J`` [J] into work at its crankshaft (the rest is engine loss)."""
        lhv = self.vehicle.engine.lhv_J_per_g
        L.count["fuel"] += grams
        L.books["fuel_power_J"] += grams * lhv
        L.books["engine_loss_J"] += grams * lhv - work_J

    def _key_on(self, L) -> None:
        """The starter's crank at key-on from the 12 V battery (a vehicle with ``[starter]``,
        :class:`~models.components.starter.Starter`): the crank's energy a start loss, the
        starter's loss; the recharge that follows is :meth:`_recharge_12V`'s."""
        st = self.vehicle.starter
        if st is None or not self.s.starter_motor:
            return
        k = st.key_on(self.vehicle.engine)
        L.books["engine_start_loss_J"] += k["crank_J"]
        L.books["starter_loss_J"] += k["starter_loss_J"]
        L.books["battery_12V_J"] -= k["battery_12V_J"]
        L.recharge_left, L.recharge = k["recharge_s"], k

    def _recharge_12V(self, L, op) -> None:
        """The alternator recharging the 12 V battery after the key-on crank: its load on the
        crankshaft at the step's engine point, the fuel it costs by the engine's map, and the
        alternator's and battery's losses."""
        h = min(self.s.dt_s, L.recharge_left)
        w, t_e = float(op.engine_speed_rad_s), float(op.engine_torque_Nm)
        if not (h > 0 and w > 0 and float(op.fuel_rate_g_s) > 0):  # (recharged while the engine burns fuel)
            return
        e, st, b = self.vehicle.engine, self.vehicle.starter, L.books
        p_alt = L.recharge["alternator_W"]
        self._extra_fuel(L, float(e.fuel_rate(w, t_e + p_alt / w) - e.fuel_rate(w, t_e)) * h, p_alt * h)
        b["alternator_loss_J"] += (p_alt - st.recharge_power_W) * h
        b["battery_12V_loss_J"] += st.recharge_power_W * (1 - st.battery_efficiency) * h
        b["battery_12V_J"] += st.recharge_power_W * st.battery_efficiency * h
        L.recharge_left -= h

    def _book(self, L, out, start_W) -> None:
        """The engine's speed state and rotational energy, the next SOC, the fuel and the
        energy books of the step."""
        eng, h, books = L.eng, self.s.dt_s, L.books
        op, b = out.op, out.battery
        eng.w, eng.at_rest = out.w_engine, out.at_rest
        if eng.state == "off" and eng.kinetic_J != 0.0:  # stopped within the step: its spin is dissipated
            books["engine_kinetic_J"] -= eng.kinetic_J
            books["engine_stop_loss_J"] += eng.kinetic_J
            eng.kinetic_J = 0.0
        crank_kin_W = self.crank_kinetic_W if start_W > 0 else 0.0
        eng.kinetic_J += (out.inertia_W + crank_kin_W) * h
        L.soc_next = b.soc_next if math.isfinite(b.soc_next) else L.soc_i
        L.count["fuel"] += float(op.fuel_rate_g_s) * h
        if L.recharge_left > 0:
            self._recharge_12V(L, op)
        if self._mv is not None:  # the mean-value engine's fuel in place of the map's
            self._extra_fuel(L, eng.mv_fuel_g - float(op.fuel_rate_g_s) * h, 0.0)
            d, k = L.data, mvem_kernel
            d["manifold_pressure [Pa]"][L.i] = eng.mv_out[k.O_P]
            d["lambda [-]"][L.i] = eng.mv_out[k.O_LAMBDA]
            d["mvem_engine_speed [rad/s]"][L.i] = eng.mv_w
            d["mvem_fuel_rate [g/s]"][L.i] = eng.mv_fuel_g / h
            eng.mv_fuel_g = 0.0
        eng.w_op = float(op.engine_speed_rad_s)
        if self.s.cold_start:
            self._warm_up(L, op)
        for key, jkey in L.op_books:
            books[jkey] += float(getattr(op, key)) * h
        for key, val in (("battery_stored_power_J", b.stored_power), ("battery_loss_J", b.loss),
                         ("battery_coulombic_loss_J", b.coulombic_loss),
                         ("engine_start_loss_J", start_W - crank_kin_W),
                         ("engine_kinetic_J", out.inertia_W + crank_kin_W), ("engine_stop_loss_J", out.drag_W),
                         ("motor_magnetic_J", out.magnetic_W)):
            books[key] += (val if math.isfinite(val) else 0.0) * h

    def _move(self, L, i, step, out, moving) -> float:
        """The vehicle, ``m_eq dv/dt = T / r - road load`` at the step's mean speed (at rest
        where it stops within the step), with the geared inertia (``rotating_inertia``) or
        the axle's dynamics (``flexible_shaft``, ``wheel_slip``: :meth:`_move_axle`);
        returns the wheel torque delivered [N m]."""
        h, r_w, v, v_eval = self.s.dt_s, self.r, L.v, step.v_eval
        L.soc[i + 1] = L.soc_next
        w_eval = v_eval / r_w
        p_wheel = float(out.op.wheel_power_W)
        t_wheel = p_wheel / w_eval if w_eval > 1e-9 else out.torque
        L.pos_wheel += max(p_wheel, 0.0) * h
        if self._inertia:
            j_p = self._j_open if step.clutch_open else float(out.op.geared_inertia_kgm2)
            w0 = L.w_p if self._axle_mode else v / r_w
            # parts coupled (+) or let go (-) at their speed: their own energy, not the wheels' work
            L.books["driveline_coupling_J"] += 0.5 * (j_p - L.j_p) * w0 ** 2
            L.j_p = j_p
            L.data["geared_inertia [kg m^2]"][i] = j_p
            if self._axle_mode:
                return self._move_axle(L, i, step, out, t_wheel, w_eval)
        f_road = self.road_force(v_eval) if v_eval > 0 else 0.0
        v_new = v + h * (t_wheel / r_w - f_road) / self._mass(L)
        stops = v > 0 and v_eval == 0.0 and t_wheel <= 0  # comes to rest within the step
        if v_new < 0 or stops or (L.moving_next and v_new < 0.05 and t_wheel <= 0):
            v_new = 0.0
        if self._inertia:
            L.books["driveline_kinetic_J"] += 0.5 * L.j_p * (v_new ** 2 - v ** 2) / r_w ** 2
        L.road_work += f_road * v_eval * h
        L.v_new = v_new
        return t_wheel

    def _move_axle(self, L, i, step, out, t_wheel, w_eval) -> float:
        """The axle's dynamics over the step (:func:`models.physics.axle.step`): the
        powertrain's torque at the shafts' input and the brakes' at the wheels held; the
        works and the stored energies into the books."""
        k, h, p, books = axle_kernel, self.s.dt_s, self._axle_p, L.books
        p_brake = float(out.op.friction_brake_power_W)
        if w_eval > 1e-9:
            t_b = max(p_brake / w_eval, 0.0)
        else:  # at rest and asked to stay (the step's conditions): the brakes hold it
            t_wheel, t_b = 0.0, max(-t_wheel, 0.0)
        t_pt = t_wheel + t_b if w_eval > 1e-9 else 0.0
        p[k.P_JP] = max(L.j_p, 1e-3)
        x0 = L.axle_x
        x0[0], x0[1], x0[2], x0[3] = L.v, L.w_w, L.w_p, L.theta
        e0 = self._axle_energy(L)
        res = L.axle_out
        k.step(p, self._axle_mode, x0, t_pt, t_b, L.a_prev, h, self._n_sub, res)
        v_new, w_w, w_p, th = float(res[0]), float(res[1]), float(res[2]), float(res[3])
        if L.moving_next and v_new < 0.05 and t_wheel <= 0:  # brought to rest (as the rigid model)
            v_new, w_w, w_p, th = 0.0, 0.0, 0.0, 0.0
        L.v, L.w_w, L.w_p, L.theta = v_new, w_w, w_p, th
        L.a_prev = (v_new - x0[0]) / h
        e1 = self._axle_energy(L)
        L.v = x0[0]  # (the loop moves on to v_new)
        books["driveline_kinetic_J"] += e1[0] - e0[0]
        books["shaft_spring_J"] += e1[1] - e0[1]
        books["shaft_damping_loss_J"] += float(res[k.W_DAMPER])
        books["tyre_slip_loss_J"] += float(res[k.W_SLIP])
        L.road_work += float(res[k.W_ROAD])
        L.data["shaft_torque [N m]"][i] = p[k.P_K] * th + p[k.P_C] * (w_p - w_w) if self._axle_mode & k.SHAFT else t_pt
        L.data["wheel_speed [rad/s]"][i] = w_w
        L.data["powertrain_speed [rad/s]"][i] = w_p
        L.data["wheel_slip [-]"][i] = float(res[k.SLIP_MEAN]) if self._axle_mode & k.SLIP else 0.0
        L.v_new = v_new
        return t_wheel

    def _axle_energy(self, L) -> tuple[float, float]:
        """Kinetic energy of the powertrain side and of the driven wheels' spin beyond rolling
        (``J_p w_p^2 / 2 + J_wd (w_w^2 - (v / r)^2) / 2``), and the shafts' spring energy [J]."""
        p, k = self._axle_p, axle_kernel
        kin = 0.5 * L.j_p * L.w_p ** 2 + 0.5 * p[k.P_JW] * (L.w_w ** 2 - (L.v / self.r) ** 2)
        return kin, 0.5 * p[k.P_K] * L.theta ** 2 if self._axle_mode & k.SHAFT else 0.0

    def _run(self, L) -> ForwardRun:
        """The books closed (kinetic energy, road work, residuals) and the run."""
        books, count, h = L.books, L.count, self.s.dt_s
        books["fuel_power_J"] += books["start_fuel_J"]
        kin = 0.5 * self.m_eq * (L.v ** 2 - L.v0 ** 2)
        books["vehicle_kinetic_J"], books["road_work_J"] = kin, L.road_work
        mech = sum(books[k] for k in ("driveline_kinetic_J", "shaft_spring_J", "shaft_damping_loss_J",
                                      "tyre_slip_loss_J"))
        books["wheel_residual"] = (books["wheel_power_J"] - kin - L.road_work - mech) / max(L.pos_wheel, 1.0)
        inputs = books["fuel_power_J"] + books["battery_stored_power_J"]
        outputs = sum(books[k] for k in OUT_BOOKS)
        books["residual_J"] = inputs - outputs
        books["relative_residual"] = books["residual_J"] / max(abs(inputs) + L.pos_wheel, 1.0)
        dist = float(np.sum(L.data["speed [m/s]"]) * h) / 1e3
        return ForwardRun(vehicle_name=self.vehicle.name, cycle_name=self.cycle.name, settings=self.s, data=L.data,
                          soc=L.soc, books=books, fuel_g=count["fuel"], engine_starts=count["starts"],
                          gear_changes=count["gears"], distance_km=dist, decisions=count["decisions"],
                          redecisions=count["redecisions"], torque_limited_steps=count["limited"],
                          infeasible_steps=count["bad"], violations=L.violations)

    # -- helpers -----------------------------------------------------------------------
    def _attempt(self, step, controls, eng, soc, h, start_W) -> _Outcome:
        """Operating point at the step's wheel torque with the engine's actual power (and, where
        decoupled, its speed state), then the battery step with everything on the bus."""
        pt = self.pt
        names = self.control_names
        ctrl = {k: v for k, v in controls.items() if k in names and k not in ("engine_speed_rad_s", "engine_torque_Nm")}
        if "gear" in ctrl:  # the gear engaged: the strategy's, neutral while the clutch is open for a
            ctrl["gear"] = float(step.gear)  # shift, lower where it would lug the engine (:meth:`_shift`)
        for name in ("engine_power_W", "genset_power_W"):
            if name in names:
                ctrl[name] = eng.power
        if step.clutch_open:  # a shift: the open part of :func:`models.shift.open_controls` (the engine
            ctrl = open_controls(ctrl, BRAKE_SHARE in names)  # unfuelled, a braking on the friction brakes)
        # the strategy's friction-brake share of a braking, also where the engine's point is set here
        share = {BRAKE_SHARE: ctrl[BRAKE_SHARE]} if ctrl.get(BRAKE_SHARE, 0.0) else {}
        w_new, inertia_W, drag_W = 0.0, 0.0, 0.0
        at_rest = False
        if eng.state == "stopping":  # unfuelled, braked by the generator at a constant rate
            op = self._static(step, ctrl)  # unfuelled: the speed it comes to (rest; the power split's w_spin)
            e, w_off = self.vehicle.engine, float(op.engine_speed_rad_s)
            w_new = max(eng.w - eng.release * eng.w_stop * h / max(self.s.engine_stop_time_s, h), w_off)
            at_rest = w_new <= w_off
            inertia_W = e.inertia_kgm2 * 0.5 * (w_new ** 2 - eng.w ** 2) / h  # < 0: released
            if pt.holds_unfuelled_engine:  # MG1 holds it at w_new: its drag is in the operating point
                if not at_rest:
                    op = self._evaluate(step, {"engine_power_W": 0.0, "engine_speed_rad_s": w_new, **share})
            else:  # the genset's own friction brakes it too
                w_mean = 0.5 * (eng.w + w_new)
                drag_W = max(min(abs(float(e.closed_throttle_torque(w_mean))) * w_mean, -inertia_W), 0.0)
                op = op._replace(engine_speed_rad_s=w_new, generator_speed_rad_s=w_new)
        elif self.decoupled and eng.state == "on" and eng.power > 0:
            w_star, p_mech = pt.engine_target(eng.power)
            if self._mv is not None or eng.held:  # the speed heads for the command's (the torque follows
                w_star = pt.engine_target(eng.command)[0]  # at each speed)
            if ctrl.get("speed_equivalence", 0.0) > 0:  # the speed chosen on equivalent fuel, where feasible
                op_s = self._static(step, ctrl)
                w_star = float(op_s.engine_speed_rad_s) if int(op_s.infeasible) == 0 else w_star
            w_prev = eng.w if eng.w > 0 else self._w_idle  # (ignited at once from rest: at idle at once)
            w_new = max(_lag(w_prev, w_star, h, self.s.engine_speed_time_constant_s), self._w_min)
            if w_new < w_prev or self._mv is not None:  # slowing down: as fast as the battery takes the
                w_new = w_prev - eng.release * (w_prev - w_new)  # returned energy (the mean-value engine's
                # speed rises towards the command's: as fast as the battery gives the inertia power)
            op = self._evaluate(step, {**pt.engine_point_controls(eng.power, w_new, p_mech), **share})
            if int(op.infeasible) != 0:  # off the line's reach (planetary limits): the static operating point
                op = self._static(step, ctrl)
                w_new = float(op.engine_speed_rad_s)
        else:
            op = self._static(step, ctrl)
            if self.decoupled:
                # cranking: spun up to idle by the cranking power; off: where the planetary puts it
                w_new = self._w_idle if eng.state == "cranking" else float(op.engine_speed_rad_s)
        if self.decoupled and eng.state == "on":  # the generator holds the speed: it supplies the inertia power
            e = self.vehicle.engine  # (from the step's start: idle after cranking, rest where ignited at once)
            inertia_W = e.inertia_kgm2 * 0.5 * (w_new ** 2 - eng.w ** 2) / h
        bus = float(op.bus_power_W) + start_W + inertia_W + drag_W
        batt = self._battery_step(soc, bus, h)
        ok = int(op.infeasible) == 0 and batt.flags == 0
        return _Outcome(op=op, battery=batt, bus_W=bus, ok=ok, w_engine=w_new, inertia_W=inertia_W,
                        torque=step.t_wheel, drag_W=drag_W, at_rest=at_rest)

    def _evaluate(self, step, ctrl):
        """The powertrain's operating point at the step (:meth:`Powertrain.point`)."""
        return self.pt.point(step.w_wheel, step.t_wheel, step.gear, ctrl)

    _static = _evaluate

    def _battery_step(self, soc, bus, h) -> BatteryPoint:
        """The battery's step with ``bus`` [W] on its terminals for ``h`` [s] (without a
        battery: the bus power is the chemical and stored power, no SOC)."""
        if self.vehicle.battery is None:
            nan = float("nan")
            return BatteryPoint(0.0, 0.0, nan, nan, 0.0, bus, bus, 0.0, 0)
        return self.vehicle.battery.step_point(soc, bus, h)

    def _limit_spin_down(self, step, controls, eng, soc, h, start_W, rising=False) -> _Outcome:
        """A decoupled engine slowing down (a braked stop, or its speed state falling towards
        a lower power's speed) faster than the battery can take the rotational energy the
        generator returns: the largest fraction of the step's speed decrease that keeps the
        battery within its limits (bisection); the engine then slows down later. ``rising``
        (the mean-value engine's speed heading up for its command): the same for the speed
        increase, whose inertia power the battery gives; where no fraction helps, the speed
        holds (and the wheel torque gives way)."""
        lo, hi, best = 0.0, 1.0, None
        for _ in range(10):
            eng.release = 0.5 * (lo + hi)
            out = self._attempt(step, controls, eng, soc, h, start_W)
            if out.ok:
                lo, best = eng.release, out
            else:
                hi = eng.release
        if best is None:  # no fraction helps (the battery's trouble is not the returned energy, or it
            eng.release = 0.0 if rising else 1.0  # lacks energy): slow down at the full rate, so that a stop
            # always ends
            return self._attempt(step, controls, eng, soc, h, start_W)
        eng.release = lo
        return best

    def _limit_engine(self, step, controls, eng, soc, h, start_W) -> _Outcome:
        """Largest engine power between 0 and its actual power that makes the step feasible
        (bisection; the engine's power is then that): the engine at its full-load torque, or
        a motor that cannot absorb a held engine power when the driver lifts off."""
        p0, lo, hi, best = eng.power, 0.0, 1.0, None
        for _ in range(10):
            mid = 0.5 * (lo + hi)
            eng.power = p0 * mid
            out = self._attempt(step, controls, eng, soc, h, start_W)
            if out.ok:
                lo, best = mid, out
            else:
                hi = mid
        if best is None:  # no fraction helps: the engine keeps its power, the torque limiter takes over
            eng.power = p0
            return self._attempt(step, controls, eng, soc, h, start_W)
        eng.power = p0 * lo
        eng.held = eng.held or lo < 1.0
        return best

    def _limit_torque(self, step, controls, eng, soc, h, start_W) -> _Outcome:
        """Largest wheel torque between 0 and the request that can be delivered (bisection).
        With the engine's power held (the strategy's, or its full load,
        :meth:`_full_load`) first; where no torque is feasible with it (a motor that cannot
        absorb the engine's power at low torque), with the engine at the largest feasible
        fraction of its power at each trial torque (:meth:`_limit_engine`)."""
        t_req, p0 = step.t_wheel, eng.power
        for nested in (False, True) if p0 > 0 else (False,):
            lo, hi, best, p_best = 0.0, 1.0, None, p0
            for _ in range(12):
                mid = 0.5 * (lo + hi)
                eng.power = p0
                trial = step.with_torque(t_req * mid)
                out = self._attempt(trial, controls, eng, soc, h, start_W)
                if nested and not out.ok:
                    out = self._limit_engine(trial, controls, eng, soc, h, start_W)
                if out.ok:
                    lo, best, p_best = mid, out, eng.power
                else:
                    hi = mid
            if best is not None:
                eng.power = p_best
                return best
        eng.power = p0
        best = self._attempt(step.with_torque(0.0), controls, eng, soc, h, start_W)
        if not best.ok and p0 > 0:
            best = self._limit_engine(step.with_torque(0.0), controls, eng, soc, h, start_W)
        return best

    def _refuel(self, step, controls, eng, soc, h, start_W, out, L) -> _Outcome:
        """An engine without a clutch (the Insight's), unfuelled but turned by the wheels,
        where the battery cannot give the motor's power with the engine's drag on top: the
        engine is fuelled at once, towards its full load at its speed (only a refuelling,
        no start from rest), and held below that where the battery cannot take the rest
        (:meth:`_limit_engine`); where that does not suffice, the wheel torque is reduced
        with the engine fuelled (:meth:`_limit_torque`, next in :meth:`_operate`)."""
        w_e = float(out.op.engine_speed_rad_s)
        if not w_e > 0:
            return out
        eng.command = float(self.vehicle.engine.max_torque(w_e)) * w_e
        eng._ignite(L.count, L.books, h, from_rest=False)
        fuelled = self._attempt(step, controls, eng, soc, h, start_W)
        if not fuelled.ok:
            fuelled = self._limit_engine(step, controls, eng, soc, h, start_W)
        return fuelled

    def _full_load(self, step, controls, eng, soc, h, start_W, out) -> _Outcome:
        """The engine at most at its full-load torque at its speed: a held power the engine
        cannot give there (its speed dropped under it: an upshift, a driver behind the
        cycle) is cut to what it gives at full throttle, ``T_max(w_e) w_e``, where the
        engine's speed does not depend on its power (a geared parallel, the power split's
        speed state), otherwise to the largest fraction of it within the full load
        (bisection on the engine-torque limit alone)."""
        p0, w_e = eng.power, float(out.op.engine_speed_rad_s)
        if w_e > 0:
            eng.power = min(p0, float(self.vehicle.engine.max_torque(w_e)) * w_e)
            cut = self._attempt(step, controls, eng, soc, h, start_W)
            if not int(cut.op.infeasible) & Infeasible.ENGINE_TORQUE:
                eng.held = eng.held or eng.power < p0
                return cut
        lo, hi, best = 0.0, 1.0, None
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            eng.power = p0 * mid
            trial = self._attempt(step, controls, eng, soc, h, start_W)
            if int(trial.op.infeasible) & Infeasible.ENGINE_TORQUE:
                hi = mid
            else:
                lo, best = mid, trial
        if best is None:
            eng.power = p0
            return out
        eng.power = p0 * lo
        eng.held = eng.held or lo < 1.0
        return best


    def _dc_step(self, out, step, soc, h, i0):
        """The DC machine's armature current over the step (:func:`dc_current_step`) from
        ``i0`` towards the command ``i_ref = T_ref / k`` of the quasi-static point ``out``:
        the machine gives the step's mean torque ``k i_mean`` (through the reduction to the
        wheels; a braking ask the machine does not meet is completed by the friction
        brakes), draws ``int u i dt / h = R mean(i^2) + k w i_mean + L (i_1^2 - i_0^2) / (2 h)``
        from the bus (the first term its copper loss, the last the magnetic energy it
        stores), and the battery is stepped with that bus power. Returns the outcome and the
        current at the step's end."""
        k, R, L, wc, u_max = self._dc
        op = out.op
        t_ref, w_m = float(op.motor_torque_Nm), float(op.motor_speed_rad_s)
        i1, si, si2 = dc_current_step(i0, t_ref / k, w_m, h, k, R, L, wc, u_max)
        i_mean = si / h
        t_act = k * i_mean
        loss_W, mag_W = R * si2 / h, 0.5 * L * (i1 * i1 - i0 * i0) / h
        p_el = loss_W + k * w_m * i_mean + mag_W
        t_w_motor = float(self.pt.traction_stage.output_torque(t_act))
        t_req, w_wh = step.t_wheel, step.w_wheel
        delivered = t_req if (t_req < 0 and t_w_motor > t_req) else t_w_motor
        bus = out.bus_W - float(op.motor_electric_power_W) + p_el
        op = op._replace(motor_torque_Nm=t_act, motor_electric_power_W=p_el,
                      bus_power_W=float(op.bus_power_W) - float(op.motor_electric_power_W) + p_el, motor_loss_W=loss_W,
                      transmission_loss_W=t_act * w_m - t_w_motor * w_wh, wheel_power_W=delivered * w_wh,
                      friction_brake_power_W=(t_w_motor - delivered) * w_wh)
        batt = self._battery_step(soc, bus, h)
        ok = int(op.infeasible) == 0 and batt.flags == 0
        return _Outcome(op=op, battery=batt, bus_W=bus, ok=ok, w_engine=out.w_engine, inertia_W=out.inertia_W,
                        torque=delivered, magnetic_W=mag_W, drag_W=out.drag_W, at_rest=out.at_rest), i1


def _exp_phase(a, b, tau, T):
    """Integrals over ``[0, T]`` of ``i(t) = a + b exp(-t / tau)``: ``(i(T), int i, int i^2)``."""
    e1 = np.exp(-T / tau)
    e2 = e1 * e1
    return (a + b * e1, a * T + b * tau * (1.0 - e1),
            a * a * T + 2.0 * a * b * tau * (1.0 - e1) + b * b * 0.5 * tau * (1.0 - e2))


def dc_current_step(i0, i_ref, w, h, k, R, L, wc, u_max):
    """Exact step of the DC machine's armature current over ``h`` at the speed ``w``.

    Armature ``L di/dt = u - R i - k w``; current controller (proportional, with the
    back-EMF and resistive feed-forward) ``u = clip(k w + R i_ref + K_p (i_ref - i), -u_max,
    u_max)``, ``K_p = wc L - R``, so that unsaturated the current follows the command as
    ``L di/dt = wc L (i_ref - i)``: ``i(t) = i_ref + (i0 - i_ref) exp(-wc t)`` (the closed
    loop's pole at ``wc``, above the machine's own ``R / L``). Saturated at ``+-u_max`` the
    current heads for ``(+-u_max - k w) / R`` with the electrical time constant ``L / R``
    until ``|u|`` falls back to ``u_max`` (it decreases monotonically, as ``i`` approaches
    ``i_ref``, the steady voltage ``k w + R i_ref`` being within the limit at a feasible
    point); the switching time is solved exactly. Returns ``(i(h), int_0^h i dt,
    int_0^h i^2 dt)``; the source's energy is ``R int i^2 + k w int i + L (i(h)^2 - i0^2) / 2``.
    """
    kp = wc * L - R
    u_ss = k * w + R * i_ref

    def u_of(i):
        return u_ss + kp * (i_ref - i)

    u0 = u_of(i0)
    if -u_max <= u0 <= u_max or not (-u_max <= u_ss <= u_max):
        if not (-u_max <= u_ss <= u_max):  # a command beyond the voltage: saturated throughout
            u_lim = u_max if u0 > 0 else -u_max
            i_s = (u_lim - k * w) / R
            return _exp_phase(i_s, i0 - i_s, L / R, h)
        return _exp_phase(i_ref, i0 - i_ref, 1.0 / wc, h)
    u_lim = u_max if u0 > u_max else -u_max
    i_s = (u_lim - k * w) / R  # where the saturated current heads
    i_sw = i_ref - (u_lim - u_ss) / kp  # where the controller leaves the saturation
    ratio = (i_s - i0) / (i_s - i_sw)
    t_sw = L / R * np.log(ratio) if ratio > 0 else np.inf
    if t_sw >= h:
        return _exp_phase(i_s, i0 - i_s, L / R, h)
    i_a, si_a, si2_a = _exp_phase(i_s, i0 - i_s, L / R, t_sw)
    i_b, si_b, si2_b = _exp_phase(i_ref, i_a - i_ref, 1.0 / wc, h - t_sw)
    return i_b, si_a + si_b, si2_a + si2_b


class _Step:
    """One integration step's operating conditions (floats): time, step, mean speed, estimated
    acceleration, wheel speed and torque, gear; :meth:`demand` gives the
    :class:`~models.topologies.base.StepDemand` the reference evaluation and the strategy see."""

    __slots__ = ("t", "h", "v_eval", "a_est", "w_wheel", "t_wheel", "gear", "clutch_open")

    def __init__(self, t, h, v_eval, a_est, w_wheel, t_wheel, gear, clutch_open=False):
        self.t, self.h, self.v_eval, self.a_est = t, h, v_eval, a_est
        self.w_wheel, self.t_wheel, self.gear, self.clutch_open = w_wheel, t_wheel, gear, clutch_open

    def demand(self, dt_s=None) -> StepDemand:
        """The step as a backward step: its wheel torque already holds the geared parts'
        inertia (``rotating_inertia``: the vehicle's equivalent mass), so the wheels' angular
        acceleration given to the operating point is 0."""
        return StepDemand(time_s=np.asarray(self.t), dt_s=np.asarray(self.h if dt_s is None else dt_s),
                          speed_mps=np.asarray(self.v_eval), acceleration_mps2=np.asarray(self.a_est),
                          wheel_speed_rad_s=np.asarray(self.w_wheel), wheel_torque_Nm=np.asarray(self.t_wheel),
                          gear=np.asarray(self.gear), wheel_acceleration_rad_s2=np.zeros(()))

    def with_torque(self, t_wheel) -> _Step:
        return _Step(self.t, self.h, self.v_eval, self.a_est, self.w_wheel, t_wheel, self.gear, self.clutch_open)


class _NoSchedule:
    """A stand-in cycle without a gear schedule (the shift rule decides)."""

    gear = None


@dataclass
class _Outcome:
    op: object
    battery: tuple
    bus_W: float
    ok: bool
    w_engine: float
    inertia_W: float
    torque: float
    magnetic_W: float = 0.0
    drag_W: float = 0.0  # the series engine's friction while its generator brakes it
    at_rest: bool = False  # a braked stop ends with this step


class _Loop:
    """The state of one forward simulation, carried from step to step (:meth:`ForwardModel.simulate`)."""

    def __init__(self, model: ForwardModel, n: int, soc_init: float, v0: float):
        self.n = n
        self.data = {c: np.zeros(n) for c in COLUMNS if c != "engine_state"}
        self.data["engine_state"] = np.empty(n, dtype=object)
        if model._dc is not None:
            self.data["motor_current [A]"] = np.zeros(n)  # at the step's start
            self.data["motor_current_command [A]"] = np.zeros(n)  # T_ref / k of the step
        self.col = [self.data[c] for c in COLUMNS]
        self.soc = np.empty(n + 1)
        self.soc[0] = soc_init
        self.soc_i = self.soc_next = soc_init
        self.v = self.v_new = self.v0 = v0
        self.integ = 0.0  # the driver's integrator [m]
        self.moving_next = False  # the cycle asks to stay at rest
        self.eng = _Engine(model, "off")
        self.controls, self.next_decision, self.t_lag = None, 0.0, 0.0
        self.gear, self.shift_left = -1, 0.0
        self.asked = None  # the step the strategy decides on (:meth:`ForwardModel.simulate`)
        self.gear_wanted = None  # the gear the strategy decided on (a gear control), None: the schedule's
        self.gear_k = np.asarray(model.backward_demand.steps.gear).tolist()
        self.cyc_t = np.asarray(model.backward_demand.steps.time_s).tolist()
        self.n_gear_k = len(self.gear_k)
        self.count = dict(fuel=0.0, starts=0, gears=0, decisions=0, redecisions=0, limited=0, bad=0)
        self.books = {k: 0.0 for k in BOOK_KEYS}
        self.op_books = [(key, key.replace("_W", "_J")) for key in OP_BOOKS]
        self.violations = []
        self.i_arm = 0.0  # the DC machine's armature current [A] (dc_inductance)
        self.j_p = 0.0  # geared inertia at the wheel axle [kg m^2] (rotating_inertia)
        self.recharge_left, self.recharge = 0.0, None  # the 12 V recharge after key-on [s] (a [starter])
        s = model.s
        # the engine's temperature [deg C] (cold_start; None: a warm engine, not a state)
        self.temp = (s.ambient_C if s.start_temperature_C is None else s.start_temperature_C) if s.cold_start else None
        if s.cold_start:
            self.data["engine_temperature [C]"] = np.zeros(n)
        if model._inertia:
            self.data["geared_inertia [kg m^2]"] = np.zeros(n)
        if model._mv is not None:
            for c in MVEM_COLUMNS:
                self.data[c] = np.zeros(n)
        # the axle's states (flexible_shaft, wheel_slip): wheel and powertrain-side speed, twist
        self.w_w = self.w_p = v0 / model.r
        self.theta, self.a_prev = 0.0, 0.0
        self.axle_x, self.axle_out = np.zeros(4), np.zeros(axle_kernel.N_OUT)
        if model._axle_mode:
            for c in AXLE_COLUMNS:
                self.data[c] = np.zeros(n)
        self.road_work, self.pos_wheel = 0.0, 0.0
        self.times, self.vref, self.vref_next = [], [], []
        self.i = 0  # the step


class _Engine:
    """Engine on/off state, start sequence and power lag (module docstring, step 3)."""

    def __init__(self, model: ForwardModel, state: str):
        self.m, self.state, self.power, self.crank_left, self.w, self.command = model, state, 0.0, 0.0, 0.0, 0.0
        # braked stop: speed at the fuel cut [rad/s]; fraction of the step's speed decrease the
        # battery takes (stop or spin-down, :meth:`ForwardModel._limit_spin_down`); the stop's end reached
        self.w_stop, self.release, self.at_rest = 0.0, 1.0, False
        self.kinetic_J = 0.0  # rotational energy booked into a decoupled engine since it was last at rest [J]
        # its power was held under the command to make a step feasible (full load at its speed,
        # or the battery's limits: :meth:`ForwardModel._full_load`, :meth:`ForwardModel._limit_engine`);
        # a decoupled engine's speed then heads for the command's speed, not its held power's, until
        # its power is back at the command
        self.held = False
        self.w_op = 0.0  # the engine's speed in the last step's operating point [rad/s]
        # the mean-value engine (engine_model = "mvem"): its states, last outputs, the step's fuel
        # [g], its speed [rad/s] and whether it is under idle-speed control
        self.mv_x = mvem_kernel.new_state(model._mv.record.p_amb) if model._mv is not None else None
        self.mv_out = np.zeros(mvem_kernel.N_OUT)
        self.mv_fuel_g, self.mv_w, self.mv_idle = 0.0, 0.0, False

    def advance(self, controls, h, v, count, books) -> float:
        """One step with the strategy's command; returns the cranking power drawn [W]."""
        m, s = self.m, self.m.s
        if m.pt.power_control is None:
            return 0.0
        cmd = float(controls.get("engine_power_W", controls.get("genset_power_W", 0.0)))
        self.command = cmd if math.isfinite(cmd) else 0.0
        self.release = 1.0
        mv = m._mv is not None
        if self.state == "stopping":
            if not self.at_rest:  # still braking; a start waits until the stop has ended
                if mv:
                    m._mvem_unfuelled(self, self.w)
                return 0.0
            self.state = "off"
        if not self.command > 0:
            self._cut()
            if mv:
                m._mvem_unfuelled(self, self.w if self.state == "stopping" else self.w_op)
            return 0.0
        start_W = 0.0
        if self.state == "off":
            spun = self.w >= m.vehicle.engine.idle_speed_rad_s  # (the power split's, held by MG1 at speed)
            turning = m.turned(v) or spun
            if turning or m.start_time_s <= 0:
                self._ignite(count, books, h, from_rest=not turning)  # already turning: only fuel it
                return 0.0
            self.state, self.crank_left = "cranking", m.start_time_s
        if self.state == "cranking":
            start_W = m.crank_power_W  # (from rest: the Insight's only at standstill)
            self.crank_left -= h
            self.power = 0.0
            if self.crank_left <= 1e-9:
                self._ignite(count, books, h)
            elif mv:  # cranked at the ramp's mean speed, unfuelled
                m._mvem_unfuelled(self, 0.5 * m._w_idle)
            return start_W
        if mv:
            self.power = m._mvem_power(self)
        else:  # torque rises with the manifold lag; it falls at once (throttle, spark and injection cut)
            self.power = self.command if self.command < self.power else _lag(self.power, self.command, h,
                                                                              s.engine_time_constant_s)
        self.held = self.held and self.power < self.command
        return 0.0

    def _ignite(self, count, books, h=None, from_rest=True):
        """Ignition: on, power rising through the lag from 0 (so a decoupled engine runs from
        idle speed in this very step); for a start from rest (not an engine that already
        turns, with the wheels or spun by MG1: it is only refuelled) one start counted and
        its start fuel booked."""
        e = self.m.vehicle.engine
        self.state = "on"
        if h is not None and self.m._mv is not None:
            self.power = self.m._mvem_power(self)
        else:
            self.power = 0.0 if h is None else _lag(0.0, self.command, h, self.m.s.engine_time_constant_s)
        if from_rest:
            count["starts"] += 1
            count["fuel"] += e.start_fuel_g
            books["start_fuel_J"] += e.start_fuel_g * e.lhv_J_per_g

    def stop_if_off(self, controls):
        """A re-decision may cut the engine's fuel at once (a start waits for the next step)."""
        cmd = float(controls.get("engine_power_W", controls.get("genset_power_W", 0.0)))
        if not cmd > 0:
            self.command = 0.0
            self.mv_fuel_g = 0.0  # (the mean-value engine's injection of this step is cut too)
            if self.state != "stopping":
                self._cut()

    def _cut(self):
        """Fuel cut: a running decoupled engine is braked by its generator (state ``stopping``,
        at the constant deceleration that stops it in ``engine_stop_time_s``, slower where the
        battery cannot take the energy) to rest or, in the power split, to the speed the
        planetary gear gives the unfuelled engine; any other engine is off at once."""
        self.held = False
        if self.state == "on" and self.m.braked_stop and self.w > 0:
            self.state, self.w_stop, self.at_rest = "stopping", self.w, False
        else:
            self.state = "off"
        self.power, self.crank_left = 0.0, 0.0


#: the time series of the mean-value engine (engine_model = "mvem")
MVEM_COLUMNS = ("manifold_pressure [Pa]", "lambda [-]", "mvem_engine_speed [rad/s]", "mvem_fuel_rate [g/s]")

#: the time series of the axle's options (flexible_shaft, wheel_slip)
AXLE_COLUMNS = ("shaft_torque [N m]", "wheel_speed [rad/s]", "powertrain_speed [rad/s]", "wheel_slip [-]")

OP_BOOKS = ("fuel_power_W", "wheel_power_W", "friction_brake_power_W", "aux_power_W", "engine_loss_W", "motor_loss_W",
            "generator_loss_W", "transmission_loss_W", "clutch_loss_W")
BOOK_KEYS = ("fuel_power_J", "battery_stored_power_J", "wheel_power_J", "friction_brake_power_J", "aux_power_J",
             "engine_loss_J", "motor_loss_J", "generator_loss_J", "transmission_loss_J", "clutch_loss_J",
             "battery_loss_J", "battery_coulombic_loss_J", "engine_start_loss_J", "engine_kinetic_J", "start_fuel_J",
             "motor_magnetic_J", "engine_stop_loss_J", "driveline_kinetic_J", "driveline_coupling_J", "shaft_spring_J",
             "shaft_damping_loss_J", "tyre_slip_loss_J", "starter_loss_J", "alternator_loss_J", "battery_12V_loss_J",
             "battery_12V_J", "cold_start_fuel_J")
OUT_BOOKS = ("wheel_power_J", "friction_brake_power_J", "aux_power_J", "engine_loss_J", "motor_loss_J",
             "generator_loss_J", "transmission_loss_J", "clutch_loss_J", "battery_loss_J", "battery_coulombic_loss_J",
             "engine_start_loss_J", "engine_kinetic_J", "start_fuel_J", "motor_magnetic_J", "engine_stop_loss_J",
             "starter_loss_J", "alternator_loss_J", "battery_12V_loss_J", "battery_12V_J")
