"""What every topology shares: the per-step demand, the operating point, feasibility flags,
the battery step, the energy balance and the check that a cycle can be followed.

A topology is a :class:`Powertrain`. Its :meth:`Powertrain.evaluate` takes one interval of
the cycle (a :class:`StepDemand`, also a whole cycle at once since all fields broadcast)
and a mapping of control arrays, and returns an :class:`Operation`: the operating points of
every component, the fuel rate, the DC-bus (battery terminal) power and a bit mask of what
is infeasible. With ``soc`` given, the battery is stepped as well (``soc_next``, current,
losses, window and current limits). All arrays broadcast, so one call evaluates a whole
grid of controls and SOC values, which is what dynamic programming and ECMS need.

Energy balance of one interval (every term in W; checked by :func:`balance_residual`):

    fuel power + battery stored power (eta V_oc I, eta = eta_c when charging, else 1)
        = wheel power (F v, < 0 when braking) + friction-brake power + aux power
          + losses of engine, machines, transmission, clutch and battery
            (resistive R I^2 and coulombic (1 - eta_c) V_oc |I| on charge)
"""
from __future__ import annotations

import abc
import functools
from collections import namedtuple
from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import CycleInfeasibleError
from ..jit import entry_point, run_threaded
from ..physics import driveline
from ..physics import evaluate as kernels
from ..physics.limits import Infeasible
from ..physics.point import N_OUT, POINT_FIELDS
from ..physics.vector import flat


def reasons(mask) -> list[str]:
    """Names of the reasons set in an infeasibility bit mask (scalar)."""
    m = int(mask)
    return [f.name.lower() for f in Infeasible if m & f.value]


@dataclass(frozen=True)
class StepDemand:
    """What the cycle asks of the powertrain in one interval (or in many, as arrays).

    Attributes
    ----------
    time_s, dt_s : start and length of the interval [s].
    speed_mps, acceleration_mps2 : mean speed and forward-difference acceleration.
    wheel_speed_rad_s, wheel_torque_Nm : at the driven wheels (torque > 0 propelling): the
        vehicle's (body and wheels, :func:`models.components.chassis.road_load`).
    gear : prescribed gear (0 = neutral / clutch open, -1 = none prescribed).
    wheel_acceleration_rad_s2 : the wheels' angular acceleration ``a / r`` [rad/s^2]: the
        powertrain accelerates its parts geared to the wheels too
        (:func:`models.physics.driveline.geared_torque`).
    """

    time_s: np.ndarray
    dt_s: np.ndarray
    speed_mps: np.ndarray
    acceleration_mps2: np.ndarray
    wheel_speed_rad_s: np.ndarray
    wheel_torque_Nm: np.ndarray
    gear: np.ndarray
    wheel_acceleration_rad_s2: np.ndarray

    @property
    def wheel_power_W(self) -> np.ndarray:
        return self.wheel_torque_Nm * self.wheel_speed_rad_s

    def scaled(self, factor) -> StepDemand:
        """The same interval with the wheel torque and the wheels' angular acceleration
        multiplied by ``factor``."""
        return replace(self, wheel_torque_Nm=self.wheel_torque_Nm * factor,
                       wheel_acceleration_rad_s2=self.wheel_acceleration_rad_s2 * factor)


@dataclass(frozen=True)
class Demand:
    """The whole cycle's demand on one vehicle (arrays of length ``n_steps``)."""

    cycle_name: str
    steps: StepDemand
    road_load: object
    #: the cycle prescribes the gears (R83 for the NEDC): a manual gearbox follows them
    gear_schedule: bool = False
    #: a manual gearbox in the shift rule's gears: per interval, whether it starts with a
    #: shift of them and of what kind (:func:`models.shift.put_off`); None otherwise
    rule_shifts: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return int(np.size(self.steps.time_s))

    def __len__(self) -> int:
        return self.n_steps

    def __getitem__(self, k) -> StepDemand:
        """Interval ``k`` (an int or an index array) as a :class:`StepDemand`."""
        return StepDemand(**{f.name: np.asarray(getattr(self.steps, f.name))[k] for f in fields(StepDemand)})


@dataclass(frozen=True)
class Operation:
    """Operating point of every component for each evaluated control (broadcast arrays).

    Speeds [rad/s], torques [N m] (> 0 driving the shaft), powers [W]. ``bus_power_W`` is
    the battery terminal power (> 0 discharging). Losses are >= 0. Battery fields are NaN
    until the battery is stepped (``soc`` given to :meth:`Powertrain.evaluate`).
    """

    fuel_rate_g_s: np.ndarray
    engine_on: np.ndarray
    engine_speed_rad_s: np.ndarray
    engine_torque_Nm: np.ndarray
    motor_speed_rad_s: np.ndarray
    motor_torque_Nm: np.ndarray
    motor_electric_power_W: np.ndarray
    generator_speed_rad_s: np.ndarray
    generator_torque_Nm: np.ndarray
    generator_electric_power_W: np.ndarray
    bus_power_W: np.ndarray
    gear: np.ndarray
    ratio: np.ndarray
    wheel_power_W: np.ndarray
    friction_brake_power_W: np.ndarray
    engine_loss_W: np.ndarray
    motor_loss_W: np.ndarray
    generator_loss_W: np.ndarray
    transmission_loss_W: np.ndarray
    clutch_loss_W: np.ndarray
    aux_power_W: np.ndarray
    fuel_power_W: np.ndarray
    driveline_kinetic_W: np.ndarray
    geared_inertia_kgm2: np.ndarray
    infeasible: np.ndarray
    soc: np.ndarray | None = None
    soc_next: np.ndarray | None = None
    battery_current_A: np.ndarray | None = None
    battery_voltage_V: np.ndarray | None = None
    battery_loss_W: np.ndarray | None = None
    battery_chemical_power_W: np.ndarray | None = None
    battery_stored_power_W: np.ndarray | None = None
    battery_coulombic_loss_W: np.ndarray | None = None
    #: the start energy drawn in an interval where the engine starts [W] (booked by
    #: :func:`models.evaluate_trajectory` over a whole trajectory; None for single points)
    engine_start_loss_W: np.ndarray | None = None

    @property
    def feasible(self) -> np.ndarray:
        return self.infeasible == 0

    def fuel_g(self, dt_s) -> np.ndarray:
        """Fuel mass over the interval [g]."""
        return self.fuel_rate_g_s * dt_s


_OPERATION_FIELDS = fields(Operation)


def make_operation(shape, **values) -> Operation:
    """Build an :class:`Operation`, broadcasting every given field to ``shape`` and
    filling the ones not given with zeros (``gear``, ``ratio``: -1 / NaN)."""
    out = {}
    for f in _OPERATION_FIELDS:
        if f.name in values and values[f.name] is not None:
            a = np.asarray(values[f.name])
            out[f.name] = a if a.shape == shape else np.broadcast_to(a, shape)
        elif f.default is None and f.name not in values:
            out[f.name] = None
        elif f.name == "gear":
            out[f.name] = np.full(shape, -1)
        elif f.name == "ratio":
            out[f.name] = np.full(shape, np.nan)
        elif f.name == "engine_on":
            out[f.name] = np.zeros(shape, dtype=bool)
        elif f.name == "infeasible":
            out[f.name] = np.zeros(shape, dtype=np.int64)
        else:
            out[f.name] = np.zeros(shape)
    return Operation(**out)


def balance_residual(op: Operation) -> np.ndarray:
    """Energy-balance residual of an operation [W] (0 when the books close).

    ``fuel + battery stored - wheel - geared parts' kinetic power - brakes - aux - all losses`` (battery resistive and
    coulombic losses and the engine start energy included); before the battery is stepped, the terminal power takes
    the place of the battery terms.
    """
    stepped = op.battery_stored_power_W is not None
    elec_in = op.battery_stored_power_W if stepped else op.bus_power_W
    bloss = (op.battery_loss_W + op.battery_coulombic_loss_W) if stepped else 0.0
    start = 0.0 if op.engine_start_loss_W is None else op.engine_start_loss_W
    return (op.fuel_power_W + elec_in - op.wheel_power_W - op.driveline_kinetic_W - op.friction_brake_power_W
            - op.aux_power_W - op.engine_loss_W - op.motor_loss_W - op.generator_loss_W - op.transmission_loss_W
            - op.clutch_loss_W - bloss - start)


#: One operating point in plain floats: the fields of :class:`Operation` before the battery
#: step (``engine_on`` 0/1, ``gear`` and ``infeasible`` whole numbers as floats).
PointOperation = namedtuple("PointOperation", POINT_FIELDS)


def operation_from_rows(rows, shape) -> Operation:
    """An :class:`Operation` of ``shape`` from kernel rows (``prod(shape) x N_OUT``)."""
    cols = {name: rows[:, k].reshape(shape) for k, name in enumerate(POINT_FIELDS)}
    cols["engine_on"] = cols["engine_on"] > 0
    cols["gear"] = cols["gear"].astype(np.int64)
    cols["infeasible"] = cols["infeasible"].astype(np.int64)
    return Operation(**cols)


#: the speed [rad/s] at which a starter cranks an engine, 200 rpm (SI engines crank at about
#: 100-300 rpm and fire from there; judged): an engine the wheels turn slower than this, through a
#: gearbox without an engine clutch (the Insight's), is started, not refuelled
CRANKING_SPEED_RAD_S = 200.0 * np.pi / 30.0
#: the friction-brake shares [-] dynamic programming and ECMS may choose beside 0 (the
#: powertrain takes all braking: regeneration down to its limits): all or nothing per step
#: (adding 0.5 moves DP's fuel by 0.08 % at most on NEDC and UDDS, every hybrid, measured,
#: at a third more time)
BRAKE_SHARES = (1.0,)
#: the control every hybrid topology has: of the braking torque the wheels ask, the share
#: [0, 1] the friction brakes take before the powertrain (:meth:`Powertrain.evaluate`)
BRAKE_SHARE = "friction_brake_share"


def speed_equivalence_grid(powers, factors) -> dict:
    """A decision grid of engine powers ``powers`` [W] at the least-fuel speed
    (``speed_equivalence = 0``), and every fuelled one again at each equivalence factor of
    ``factors`` (``len(powers) + n_fuelled x len(factors)`` columns): the engine speeds that
    are best for some weighting of fuel against bus energy; the powers alone (the default
    speed choice) where ``factors`` is empty."""
    p = np.asarray(powers, dtype=float)
    s = np.asarray(factors, dtype=float)
    if not s.size:
        return {"engine_power_W": p}
    on = p[p > 0]
    return {"engine_power_W": np.concatenate([p, np.tile(on, s.size)]),
            "speed_equivalence": np.concatenate([np.zeros(p.size), np.repeat(s, on.size)])}


def with_brake_shares(grid: dict, shares=BRAKE_SHARES) -> dict:
    """The decision grid ``grid`` (flat arrays of equal length) with the friction-brake share
    as a decision: every column at share 0, then again at each share of ``shares``
    (``len x (1 + len(shares))`` columns). Where the wheels do not brake a share changes
    nothing (dynamic programming skips such duplicate columns)."""
    grid = {k: np.ravel(np.asarray(v, dtype=float)) for k, v in grid.items()}
    n = next(iter(grid.values())).size if grid else 1
    reps = 1 + len(shares)
    out = {k: np.tile(v, reps) for k, v in grid.items()}
    out[BRAKE_SHARE] = np.repeat(np.concatenate([[0.0], np.asarray(shares, dtype=float)]), n)
    return out


def parent_columns(grid: dict, names) -> np.ndarray:
    """Per column of the decision grid ``grid`` (flat arrays of equal length), the column with
    the same controls but the first control of ``names`` that is non-zero in it set to 0
    (itself where none is non-zero, or where no such column exists)."""
    keys = list(grid)
    n = next(iter(grid.values())).size if grid else 1
    vals = np.column_stack([np.asarray(grid[k], dtype=float).ravel() for k in keys]) if keys else np.zeros((n, 0))
    first = {}
    for j, row in enumerate(map(tuple, vals)):
        first.setdefault(row, j)
    out = np.arange(n)
    inner = [keys.index(k) for k in names if k in keys]
    for j, row in enumerate(vals):
        i = next((i for i in inner if row[i] != 0), None)
        if i is not None:
            base = row.copy()
            base[i] = 0.0
            out[j] = first.get(tuple(base), j)
    return out


def brake_split(t_wheel, w_wheel, share):
    """The powertrain's wheel torque [N m] and the friction brakes' extra power [W] when the
    friction brakes take the share ``share`` [0, 1] of a braking wheel torque
    ``t_wheel < 0`` at ``w_wheel`` [rad/s] (:func:`models.physics.driveline.brake_split`, on
    arrays that broadcast). A share outside [0, 1] raises."""
    share = np.asarray(share, dtype=float)
    if np.any(~((share >= 0) & (share <= 1))):
        _bad_share(share[~((share >= 0) & (share <= 1))].ravel()[0])
    t, w, share = np.broadcast_arrays(np.asarray(t_wheel, dtype=float), np.asarray(w_wheel, dtype=float), share)
    t_pt, extra = np.empty(t.shape), np.empty(t.shape)
    driveline.brake_split_loop(flat(t), flat(w), flat(share), t_pt.reshape(-1), extra.reshape(-1))
    if t_pt.ndim == 0:
        return float(t_pt), float(extra)
    return t_pt, extra


def _bad_share(share):
    raise ValueError(f"control {BRAKE_SHARE} = {float(share):g} is outside [0, 1]")


class Powertrain(abc.ABC):
    """Base class of the topologies (see the module docstring).

    Subclasses set ``kind`` and ``control_names``, build :attr:`record` (their parameters
    for the compiled operating point, a record type registered with
    :func:`models.physics.evaluate.register_topology`), map a control mapping onto the
    kernel's arguments (:meth:`control_args`), implement :meth:`control_grid`, and may
    override :meth:`_gears` (the gear prescribed per step).
    """

    kind: str = ""
    control_names: tuple = ()
    #: the continuous control (engine or genset power [W]), None where there is none (the
    #: engine then runs all the time, at the point the driveline gives it)
    power_control: str | None = None
    #: the engine's speed is free of the wheels' (a decoupled engine: series, power split)
    engine_decoupled: bool = False
    #: a mechanical path from the engine to the wheels
    engine_drives_wheels: bool = True
    #: the unfuelled engine is held at a given speed by a machine (its drag in the operating point)
    holds_unfuelled_engine: bool = False
    #: the engine can be declutched from the driveline
    engine_clutch: bool = True
    #: the engine speeds the least-fuel search tries (None: no such search)
    speed_candidates = None

    @property
    def manual_gearbox(self) -> bool:
        """A gearbox with discrete gears the driver (or a shift rule) chooses."""
        return False

    @property
    def traction_stage(self):
        """The gear stage from the traction motor to the wheels where the motor alone drives
        them (series), else None."""
        return None

    def engine_target(self, power_W: float) -> tuple[float, float]:
        """Engine speed [rad/s] and mechanical power [W] a decoupled engine heads for at the
        power command ``power_W`` [W] (on its operating line). Only for a powertrain with
        ``engine_decoupled``: elsewhere the wheels and the gear set the engine speed."""
        raise TypeError(f"{self.kind} powertrain: its engine speed is set by the wheels and the gear, "
                        "there is no engine speed to head for (engine_decoupled is False)")

    def engine_point_controls(self, power_W: float, speed_rad_s: float, mechanical_W: float) -> dict:
        """Controls that run a decoupled engine at ``speed_rad_s`` [rad/s] with the power
        command ``power_W`` [W] (mechanical power ``mechanical_W`` [W]). Only for a
        powertrain with ``engine_decoupled``."""
        raise TypeError(f"{self.kind} powertrain: its engine speed is set by the wheels and the gear, "
                        "it cannot be given (engine_decoupled is False)")

    @property
    def accepted_controls(self) -> tuple:
        """The controls :meth:`evaluate` and :meth:`point` take: the topology's
        (``control_names``) and, with a battery, the friction brakes' share of a braking
        (:data:`BRAKE_SHARE`)."""
        return self.control_names + ((BRAKE_SHARE,) if self.battery is not None else ())

    @property
    def final_drive_inertia_kgm2(self) -> float:
        """The final drive's and differential's inertia at the wheel axle [kg m^2] (the
        vehicle's ``[driveline]`` data; 0 without): it turns with the wheels always."""
        axle = getattr(self.vehicle, "axle", None)
        return float(axle.final_drive_inertia_kgm2) if axle is not None else 0.0

    def with_speed_candidates(self, n: int) -> Powertrain:
        """This powertrain with ``n`` candidate speeds in its least-fuel search (itself where
        it has none)."""
        return self

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.chassis = vehicle.chassis
        self.battery = vehicle.battery
        self.engine = vehicle.engine

    def regen_power_limit(self, max_regen_power_W: float) -> float:
        """Largest regenerative braking power [W] at the machine's shaft: the drivetrain's
        ``max_regen_power_W`` and what the battery accepts at its charge-current limit
        anywhere in its SOC window (``min |max_charge_power|``; the shaft power is above the
        electrical power by the machine's losses, so the bound is safe). The braking split
        of the backward model cannot depend on the SOC, so the friction brakes take the rest.
        (The power split takes from it what MG1, holding the unfuelled engine at high speed,
        generates: :mod:`models.topologies.power_split`.) A hybrid storage whose converter a
        power-split strategy drives (``vehicle.buffer_active``) accepts the converter's rated
        power beside the battery's."""
        if self.battery is None:
            return float(max_regen_power_W)
        socs = np.linspace(self.battery.soc_min, self.battery.soc_max, 21)
        accept = float(np.min(-np.asarray(self.battery.max_charge_power(socs))))
        if getattr(self.vehicle, "buffer_active", False):
            accept += self.vehicle.dcdc.rated_power_W
        return float(min(max_regen_power_W, accept))

    # -- engine starts ---------------------------------------------------------------
    @property
    def turning_wheel_speed_rad_s(self) -> float:
        """Without an engine clutch: the lowest wheel speed [rad/s] at which the wheels turn the
        engine at its cranking speed (:data:`CRANKING_SPEED_RAD_S`) in the gear of the highest
        ratio; slower, a start is cranked from rest (:meth:`starts_from_rest`, the forward
        model's start). 0 without a gearbox's ratios."""
        ratios = self.gear_ratios
        if ratios.size == 0:
            return 0.0
        return float(CRANKING_SPEED_RAD_S / (self.final_drive.ratio * float(np.max(ratios))))

    def starts_from_rest(self, steps) -> np.ndarray:
        """Where an engine that was off before the interval is at rest (bool per interval of
        ``steps``): fuelling it there is a **start**, cranked from rest to idle speed (the
        start energy, :meth:`start_power_W`) with the start's fuel (``engine.start_fuel_g``,
        first firings and the run-up to idle). Elsewhere the unfuelled engine already turns,
        and turning it on only refuels it (no start energy, no start fuel):

        * without an engine clutch (the Insight: the engine turns with the wheels, dragged
          with its fuel cut while the vehicle moves) the engine is at rest where the wheels
          at the interval's start, ``w_k = w_mean - (dw/dt) dt / 2``, turn it slower than its
          cranking speed even in the gear of the highest ratio (:attr:`turning_wheel_speed_rad_s`):
          a start there needs the crank, as the forward model's;
        * in the power split, where MG1 holds the unfuelled engine at idle speed or faster
          (at high vehicle speed);
        * else (an engine clutch that opens and lets the off engine stop: the series HEV,
          the parallel HEV with its CVT) everywhere.
        """
        dt = np.asarray(steps.dt_s, dtype=float)
        if not self.engine_clutch:
            w0 = np.asarray(steps.wheel_speed_rad_s, float) - 0.5 * np.asarray(steps.wheel_acceleration_rad_s2,
                                                                              float) * dt
            return np.reshape((w0 <= 1e-6) | (w0 < self.turning_wheel_speed_rad_s), dt.shape)
        if self.holds_unfuelled_engine and self.power_control is not None:
            if dt.size == 1:  # one step (a causal policy's): the scalar operating point
                w = np.reshape(self.point(float(np.ravel(steps.wheel_speed_rad_s)[0]),
                                          float(np.ravel(steps.wheel_torque_Nm)[0]), int(np.ravel(steps.gear)[0]),
                                          {self.power_control: 0.0}).engine_speed_rad_s, dt.shape)
            else:
                w = self.evaluate(steps, {self.power_control: np.zeros(dt.shape)}).engine_speed_rad_s
            return np.asarray(w) < self.engine.idle_speed_rad_s * (1 - 1e-9)
        return np.ones(dt.shape, bool)

    def start_power_W(self, steps, from_rest=None) -> np.ndarray:
        """Bus power [W] that an engine start in each interval of ``steps`` adds to it: the
        engine's start energy (:meth:`~models.components.engine.Engine.start_energy_J`,
        cranking from rest to idle speed) spread over the interval, ``E_start / dt``, where
        the engine is at rest (:meth:`starts_from_rest`, or ``from_rest`` if given).

        0 where a start cranks nothing from the bus: without a power control (the
        conventional car's engine runs all the time, started before the cycle) and where the
        unfuelled engine already turns (the Insight's while the car moves: it turns with the
        wheels; from standstill its IMA motor on the crankshaft cranks it). Every path books it
        in the interval where the engine goes from off to on: the backward model, DP, ECMS,
        the rules (the forward model draws the same energy over the cranking time)."""
        dt = np.asarray(steps.dt_s, dtype=float)
        if self.power_control is None:
            return np.zeros(dt.shape)
        rest = self.starts_from_rest(steps) if from_rest is None else np.asarray(from_rest, bool)
        return np.where(rest, self.engine.start_energy_J() / dt, 0.0)

    # -- demand ------------------------------------------------------------------------
    def demand(self, cycle, check: bool = False) -> Demand:
        """Precompute the per-interval demand of ``cycle`` on this vehicle.

        With ``check=True``, raise :class:`~models.errors.CycleInfeasibleError` where the
        vehicle cannot follow the cycle (see :meth:`check_cycle`).
        """
        from ..components.chassis import road_load

        rl = road_load(self.chassis, cycle)
        steps = StepDemand(time_s=rl.time_s, dt_s=rl.dt_s, speed_mps=rl.speed_mps,
                           acceleration_mps2=rl.acceleration_mps2, wheel_speed_rad_s=rl.wheel_speed_rad_s,
                           wheel_torque_Nm=rl.wheel_torque_Nm, gear=np.full(rl.time_s.size, -1),
                           wheel_acceleration_rad_s2=rl.acceleration_mps2 / self.chassis.wheel_radius_m)
        steps = replace(steps, gear=self.gears(cycle, steps))
        rule = None
        if self.gear_ratios.size and cycle.gear is None:  # the shift rule's gears, shifted through the clutch
            from .. import shift

            gear, rule = shift.put_off(self, steps)
            steps = replace(steps, gear=gear)
        demand = Demand(cycle_name=cycle.name, steps=steps, road_load=rl, gear_schedule=cycle.gear is not None,
                        rule_shifts=rule)
        if check:
            self.check_cycle(demand)
        return demand

    def gears(self, cycle, steps) -> np.ndarray:
        """The gear of each interval of ``steps`` (the cycle's schedule or the shift rule;
        -1: no gear prescribed)."""
        return np.full(np.size(steps.time_s), -1)

    @property
    def gear_ratios(self) -> np.ndarray:
        """The ratios of gears 1..n of a manual gearbox (empty without one)."""
        return np.zeros(0)

    @property
    def min_drive_speeds(self) -> np.ndarray:
        """Manual gearbox: per gear, the lowest engine speed [rad/s] in motion where the gear is
        a control (dynamic programming, ECMS): none in 1st gear (the clutch slips at launch),
        the idle speed in the others (a gear that would put the engine below idle would need
        a slipping clutch: a driver shifts down). The R83 schedule of the NEDC runs 3rd gear
        at 35 km/h, about 1190 rpm in the Insight, below the WLTP's 1537.5 rpm upshift speed,
        so the shift speed is no bound for a driver's choice."""
        n = self.gear_ratios.size
        return np.array([0.0] + [self.engine.idle_speed_rad_s] * (n - 1)) if n else np.zeros(0)

    # -- evaluation --------------------------------------------------------------------
    def evaluate(self, step: StepDemand, controls=None, soc=None) -> Operation:
        """Evaluate controls (and optionally SOC values) in one interval.

        Parameters
        ----------
        step : StepDemand
            ``demand[k]`` (or several intervals as arrays that broadcast with the controls).
        controls : mapping of str to array_like
            Values of the topology's controls (see ``control_names``); missing optional
            controls take their defaults. Unknown names raise ``KeyError``.
        soc : array_like, optional
            State of charge at the start of the interval; when given the battery is stepped.

        Returns
        -------
        Operation
        """
        controls = dict(controls or {})
        names = self.accepted_controls
        unknown = set(controls) - set(names)
        if unknown:
            raise KeyError(f"{self.kind} powertrain has no control(s) {sorted(unknown)}; "
                           f"its controls are {list(names)}")
        op = self._evaluate_braked(step, controls)
        if soc is None:
            return op
        return self.step_battery(op, soc, step.dt_s)

    @property
    @abc.abstractmethod
    def record(self):
        """The parameters of the compiled operating point (class docstring)."""

    @abc.abstractmethod
    def control_args(self, controls, gear) -> tuple:
        """``(mode, a, b, gear)`` of the compiled operating point (:mod:`models.physics.evaluate`)
        for a control mapping and the step's gear (floats or broadcastable arrays)."""

    def _point_args(self, step, controls) -> tuple:
        """``(mode, w_wheel, t_wheel, dw_wheel, a, b, gear)`` for a step and a control mapping."""
        mode, a, b, gear = self.control_args(controls, step.gear)
        return mode, step.wheel_speed_rad_s, step.wheel_torque_Nm, step.wheel_acceleration_rad_s2, a, b, gear

    def _evaluate_braked(self, step, controls) -> Operation:
        """:meth:`_evaluate` with the friction-brake share taken out of the wheel torque first
        (:func:`brake_split`): the friction brakes take ``beta |T_wheel|`` of a braking
        wheel torque ``T_wheel < 0`` and the same share of the geared parts' ``J dw/dt``, the
        powertrain is evaluated at ``(1 - beta) T_wheel`` and ``(1 - beta) dw/dt``,
        and the operation books the wheel power ``T_wheel w_wheel`` and the friction brakes'
        share in ``friction_brake_power_W``."""
        if BRAKE_SHARE not in controls:
            return self._evaluate(step, controls)
        controls = dict(controls)
        share = controls.pop(BRAKE_SHARE)
        t, w, dw = (np.asarray(x, float) for x in (step.wheel_torque_Nm, step.wheel_speed_rad_s,
                                                    step.wheel_acceleration_rad_s2))
        t_pt, extra = brake_split(t, w, share)
        kept = np.empty(np.shape(t_pt))
        driveline.brake_kept_loop(flat(np.broadcast_to(t, kept.shape)), flat(np.broadcast_to(share, kept.shape)),
                                  kept.reshape(-1))
        rows, shape = self._evaluate_rows(replace(step, wheel_torque_Nm=t_pt, wheel_acceleration_rad_s2=dw * kept),
                                          controls)
        # (the evaluated step carries the share's axes in its torque: its shape holds the split's)
        t, w, dw, extra = (flat(np.broadcast_to(x, shape)) for x in (t, w, dw, extra))
        driveline.book_brake_share_loop(rows, t, w, dw, extra)
        return operation_from_rows(rows, shape)

    def _evaluate(self, step, controls) -> Operation:
        rows, shape = self._evaluate_rows(step, controls)
        return operation_from_rows(rows, shape)

    def _evaluate_rows(self, step, controls) -> tuple:
        """The kernel rows (``prod(shape) x N_OUT``) of ``controls`` at ``step`` and their shape."""
        mode, *args = self._point_args(step, controls)
        w, t, dw, a, b, gear = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in args))
        rows = np.empty((w.size, N_OUT))
        run_threaded(kernels.points, (self.record, int(mode), flat(w), flat(t), flat(dw), flat(a), flat(b),
                                      flat(gear, np.int64), rows), per_point=(2, 3, 4, 5, 6, 7, 8))
        return rows, w.shape

    def point(self, w_wheel: float, t_wheel: float, gear: int, controls, dw_wheel: float = 0.0) -> PointOperation:
        """The operating point at one wheel speed [rad/s], wheel torque [N m] and gear, the
        wheels accelerating at ``dw_wheel`` [rad/s^2] (0: at constant speed), in plain floats
        (what :meth:`evaluate` gives for scalar inputs; the forward model's step, whose wheel
        torque already holds the geared parts' inertia)."""
        extra, t_pt, dw_pt = 0.0, t_wheel, dw_wheel
        if BRAKE_SHARE in controls:
            controls = dict(controls)
            share = float(controls.pop(BRAKE_SHARE))
            if not 0.0 <= share <= 1.0:
                _bad_share(share)
            t_pt, extra = driveline.brake_split(float(t_wheel), float(w_wheel), share)  # (the compiled scalar)
            dw_pt = dw_wheel * driveline.brake_kept(float(t_wheel), share)
        mode, a, b, g = self.control_args(controls, gear)
        kernel, out = self._point_kernel
        kernel(self.record, int(mode), float(w_wheel), float(t_pt), float(dw_pt), float(a), float(b), int(g), out)
        if extra:
            driveline.book_brake_share(out, float(t_wheel), float(w_wheel), float(dw_wheel), float(extra))
        return PointOperation._make(out.tolist())

    def __getstate__(self):  # compiled entry points do not pickle: found again on demand (nor the memo)
        return {k: v for k, v in self.__dict__.items() if not k.endswith("_kernel") and k != "memo"}

    @functools.cached_property
    def memo(self) -> dict:
        """Tables derived from this powertrain alone, by a key that names what else they depend
        on, kept by the code that builds them (the forward model's wheel-force table)."""
        return {}

    @functools.cached_property
    def _point_kernel(self):
        """(compiled one-point kernel for this record type, its output buffer)."""
        out = np.empty(N_OUT)
        return entry_point(kernels.point_into, self.record, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, out), out

    def row(self, w_wheel: float, t_wheel: float, gear: int, powers, dw_wheel: float = 0.0) -> np.ndarray:
        """The default operating point (no optional control) at each engine or genset power
        of ``powers`` (1-D) at one step (the wheels accelerating at ``dw_wheel`` [rad/s^2]):
        kernel rows ``len(powers) x N_OUT``."""
        powers = flat(powers)
        out = np.empty((powers.size, N_OUT))
        kernels.row(self.record, float(w_wheel), float(t_wheel), float(dw_wheel), int(gear), powers, out)
        return out

    def decision_row(self, w_wheel: float, t_wheel: float, gear: int, grid: dict, dw_wheel: float = 0.0,
                     parents=None) -> np.ndarray:
        """Every column of a decision grid (flat arrays of equal length, the friction-brake
        share included: :class:`ems.table.ControlTable`'s controls) at one step, the wheels
        accelerating at ``dw_wheel`` [rad/s^2], compiled: kernel rows ``n_columns x N_OUT``,
        what :meth:`evaluate` gives (the causal policies' step). ``parents``: the grid's
        :meth:`brake_parents` where the caller has them."""
        controls = dict(grid)
        share = controls.pop(BRAKE_SHARE, None)
        n = next(iter(controls.values())).size if controls else 1
        mode, a, b, g = self.control_args(controls, gear)
        share = np.zeros(n) if share is None else share
        a, b, g, share = (np.ascontiguousarray(np.broadcast_to(x, (n,)), dtype=d)
                          for x, d in ((a, float), (b, float), (g, np.int64), (share, float)))
        if np.any(~((share >= 0) & (share <= 1))):
            brake_split(0.0, 0.0, share)  # raises, naming the control
        index, tabs = self._decision_tables(a)
        out = np.empty((n, N_OUT))
        kernels.decision_row(self.record, int(mode), float(w_wheel), float(t_wheel), float(dw_wheel), a, b, g, share,
                             self.brake_parents(grid) if parents is None else parents, index, *tabs, out)
        return out

    def _decision_tables(self, a):
        """Per column, the row of its control ``a`` (flat) in the candidate tables of ``a``'s
        distinct values (:func:`models.physics.evaluate.prepare_rows`), kept for the last
        control values (a policy's fixed decision grid)."""
        kept = self.__dict__.setdefault("_decision_tabs", {})  # (a policy's grid and its shifts' grids)
        key = a.tobytes()
        cached = kept.get(key)
        if cached is None:
            values, index = np.unique(a, return_inverse=True)
            width = kernels.table_width(self.record)
            tabs = (np.zeros((values.size, width)), np.zeros((values.size, width), np.int64),
                    np.zeros((values.size, width), np.bool_))
            kernels.prepare_rows(self.record, values, *tabs)
            cached = (np.ascontiguousarray(index, dtype=np.int64), tabs)
            if len(kept) >= 8:
                kept.pop(next(iter(kept)))
            kept[key] = cached
        return cached

    def brake_parents(self, grid: dict) -> np.ndarray:
        """Per column of a decision grid, its column at brake share 0 (:func:`parent_columns`;
        what a share column repeats where the wheels do not brake), kept for the last grid."""
        cached = getattr(self, "_brake_parents", None)
        p = next(iter(grid.values())) if grid else None
        if cached is None or cached[0] is not p:
            cached = (p, np.ascontiguousarray(parent_columns(grid, (BRAKE_SHARE,)), dtype=np.int64))
            self._brake_parents = cached
        return cached[1]

    def step_battery(self, op: Operation, soc, dt_s) -> Operation:
        """Add the battery step to an operation (terminal power ``op.bus_power_W``)."""
        if self.battery is None:
            shape = np.broadcast_shapes(np.shape(op.bus_power_W), np.shape(soc))
            soc_b = np.broadcast_to(np.asarray(soc, dtype=float), shape)
            z = np.zeros(shape)
            return replace(op, soc=soc_b, soc_next=soc_b, battery_current_A=z, battery_voltage_V=z,
                           battery_loss_W=z, battery_chemical_power_W=np.broadcast_to(op.bus_power_W, shape),
                           battery_stored_power_W=np.broadcast_to(op.bus_power_W, shape), battery_coulombic_loss_W=z)
        b = self.battery.step(soc, op.bus_power_W, dt_s)
        shape = b.current_A.shape
        flags = np.broadcast_to(op.infeasible, shape) | b.flags
        bc = {f.name: np.broadcast_to(getattr(op, f.name), shape) for f in fields(Operation)
              if getattr(op, f.name) is not None}
        bc.update(soc=np.broadcast_to(np.asarray(soc, dtype=float), shape), soc_next=b.soc_next,
                  battery_current_A=b.current_A, battery_voltage_V=b.voltage_V, battery_loss_W=b.loss_W,
                  battery_chemical_power_W=b.chemical_power_W, battery_stored_power_W=b.stored_power_W,
                  battery_coulombic_loss_W=b.coulombic_loss_W, infeasible=flags.astype(np.int64))
        return Operation(**bc)

    @abc.abstractmethod
    def control_grid(self, n: int = 21) -> dict:
        """A default grid of ``n`` values per control (dict of broadcastable arrays)."""

    def power_controls(self, controls, w_wheel: float, t_wheel: float, gear: int) -> dict:
        """``controls`` (a mapping) with the engine's command as a power [W] (what the forward
        model's engine follows): a copy, where a topology has relative controls converted at
        this wheel speed [rad/s], wheel torque [N m] and gear."""
        return dict(controls)

    #: equivalence factors [-] at which dynamic programming and ECMS choose the engine speed
    #: on equivalent fuel beside the least-fuel speed, by default (a topology with such a
    #: choice: the power split's engine speed, the CVT's ratio; :meth:`decision_grid`)
    speed_equivalences: tuple = ()

    def decision_grid(self, n: int = 21, choose_gear: bool = True, equivalences=None) -> dict:
        """The grid dynamic programming and ECMS decide on (:class:`ems.table.ControlTable`):
        flat arrays of equal length, one column per combination; :meth:`control_grid` unless
        a topology decides on more (the manual parallel hybrid: engine load, and the gear
        where ``choose_gear``; the power split and the CVT: the engine speed on equivalent
        fuel at the factors ``equivalences``, None: :attr:`speed_equivalences`)."""
        return self.control_grid(n)

    # -- can the vehicle follow the cycle? ---------------------------------------------
    def can_deliver(self, step: StepDemand, n: int = 21, choose_gear: bool = True) -> np.ndarray:
        """Per interval (first axis): is some control on the decision grid
        (:meth:`decision_grid`: for a manual parallel hybrid full load included, in every gear
        where ``choose_gear``) feasible with the battery at its most powerful SOC (window and
        charge limits ignored)?"""
        grid = {k: np.ravel(np.asarray(v, dtype=float)) for k, v in self.decision_grid(n, choose_gear).items()}
        pmax = np.inf
        if self.battery is not None:
            socs = np.linspace(self.battery.soc_min, self.battery.soc_max, 11)
            pmax = float(np.max(self.battery.max_discharge_power(socs)))

        def any_ok(steps, columns):
            cols = {k: v[columns][None, :] for k, v in grid.items()}
            s = StepDemand(**{f.name: np.asarray(getattr(steps, f.name))[:, None] for f in fields(StepDemand)})
            op = self._evaluate(s, cols)
            ok = (op.infeasible == 0) & (op.bus_power_W <= pmax)
            return np.any(np.broadcast_to(ok, (int(np.size(steps.time_s)), max(1, columns.size))), axis=1)

        if not grid:
            return any_ok(step, np.zeros(0, dtype=np.int64))
        # first the columns with the first control (the engine's power or load) at an end of
        # its range (engine off, full power): most steps are done there; the rest on the grid
        first = next(iter(grid.values()))
        ends = np.flatnonzero((first == first.min()) | (first == first.max()))
        ok = any_ok(step, ends)
        rest = np.flatnonzero(~ok)
        if rest.size and ends.size < first.size:
            sub = StepDemand(**{f.name: np.asarray(getattr(step, f.name))[rest] for f in fields(StepDemand)})
            ok[rest] = any_ok(sub, np.arange(first.size))
        return ok

    def check_cycle(self, demand: Demand, n: int = 41) -> None:
        """Raise :class:`~models.errors.CycleInfeasibleError` if some interval of the cycle
        asks for more than the powertrain can give, naming the time, the power asked and
        the power available."""
        steps = demand.steps
        choose = not demand.gear_schedule
        ok = self.can_deliver(steps, n, choose)
        if np.all(ok):
            return
        bad = np.flatnonzero(~ok)
        sub = demand[bad]
        lo, hi = np.zeros(bad.size), np.ones(bad.size)
        for _ in range(25):
            mid = 0.5 * (lo + hi)
            good = self.can_deliver(sub.scaled(mid), n, choose)
            lo = np.where(good, mid, lo)
            hi = np.where(good, hi, mid)
        k = int(bad[0])
        any_gear = " in any gear" if "gear" in self.decision_grid(2, choose) else ""
        asked = float(steps.wheel_power_W[k])
        avail = float(lo[0] * asked)
        v_kmh = float(steps.speed_mps[k]) * 3.6
        raise CycleInfeasibleError(
            f"vehicle '{self.vehicle.name}' cannot follow cycle '{demand.cycle_name}' "
            f"at t = {float(steps.time_s[k]):g} s: "
            f"the cycle asks {asked / 1e3:.1f} kW at the wheels ({v_kmh:.1f} km/h, "
            f"{float(steps.acceleration_mps2[k]):.2f} m/s^2), the powertrain delivers at most "
            f"{avail / 1e3:.1f} kW there{any_gear}"
            + (f"; {bad.size - 1} more interval(s) fail" if bad.size > 1 else ""),
            time_s=float(steps.time_s[k]), power_asked_W=asked, power_available_W=avail)
