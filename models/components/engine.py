"""Internal combustion engine: quasi-static fuel-rate map with torque limits.

Equations
---------
Fuel rate ``mdot_f = F(w, T)`` [g/s] is interpolated bilinearly in the ADVISOR fuel map
(rows: speed ``w`` [rad/s], columns: brake torque ``T`` [N m]). Below the lowest torque
breakpoint the map is extended with the Willans line (fuel linear in torque at each
speed, through the first two columns), clipped at zero fuel.

Past the full-load curve a map holds no measurement: ADVISOR's files fill those cells by
repeating the last value of the row (FC_PRIUS_JPN at 1750 rpm gives 0.9659 g/s from 85 to
102 N m) or with values that give an efficiency above the data's own (FC_INSIGHT at
5500 rpm: 3.8801 g/s at 83.2 N m, 3.883 g/s at 90.8 N m). Interpolating between such a cell
and the last measured one makes fuel nearly flat in torque just below full load, i.e. a
marginal efficiency ``w dT / (LHV dmdot_f)`` above 1, which pulls every optimiser onto the
full-load curve. So each row keeps only its *measured* columns, those at or below
``T_max(w_i)``, and the columns above them are rebuilt from the last measured point
``(T_m, F_m)`` along

    F(w_i, T) = F_m + s (T - T_m),    s = max(s_W, F_m / T_m)

with ``s_W`` the Willans slope through the last two measured columns. ``s >= F_m / T_m``
keeps the efficiency from rising past the last measurement (enrichment near full load
lowers it in the data), so no point of the map is more efficient than the best measured one
(:func:`extend_past_full_load`).

* ``T_ct(w) <= T <= T_max(w)``: closed-throttle (motoring, < 0) and full-load torque curves.
* Fuel cut-off: when the engine is dragged at ``T_ct`` above ``fuel_cutoff_speed`` no fuel
  is injected (``mdot_f = 0``).
* Idle: the engine turns at ``idle_speed`` and gives the torque its auxiliaries ask for.
* Start penalty: ``start_fuel_g`` per start, for strategies that count starts.
* Start energy: a start from rest spins the engine up to idle speed in ``crank_time_s``
  (a linear speed ramp) against its closed-throttle drag, drawn from the electrical bus:

      E_start = |T_ct(w_idle)| w_idle t_crank / 2 + J_e w_idle^2 / 2    [J]

  (the drag work at the ramp's mean speed, plus the rotational energy at idle;
  :meth:`Engine.start_energy_J`). The backward model, DP, ECMS, the rules and the forward
  model all book this one figure.
* Efficiency ``eta = T w / (mdot_f * LHV)``, BSFC ``= 3.6e6 mdot_f / (T w)`` [g/kWh].
* Optimal operating line: for each brake power, the speed (and torque) with the least fuel.

Sign convention: torque > 0 drives the shaft; ``T_ct`` < 0 is the drag of an unfuelled engine.

Scaling (ADVISOR ``fc_trq_scale``): a map scaled by ``s`` has torques, fuel rates,
displacement and inertia multiplied by ``s`` at the same speeds (same BMEP and BSFC, a
larger engine of the same design).

Data: ADVISOR 2002/2003 fuel-converter files (see ``models/data/PROVENANCE.md``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import VehicleDataError
from ..maps import Map2D
from ..physics import engine as physics
from ..physics.limits import ENGINE_TORQUE_ATOL
from ..physics.vector import apply, record_array

RPM = np.pi / 30.0  # rad/s per rpm


@dataclass(frozen=True)
class Engine:
    """A spark-ignition engine described by its fuel map.

    Parameters
    ----------
    name : str
        Identifier of the data set (e.g. ``"FC_PRIUS_JPN"``).
    fuel_map : Map2D
        Fuel rate [g/s] over speed [rad/s] (rows) and brake torque [N m] (columns).
    curve_speed_rad_s, max_torque_Nm, closed_throttle_torque_Nm : numpy.ndarray
        Full-load and closed-throttle torque curves over speed.
    idle_speed_rad_s, min_speed_rad_s, max_speed_rad_s : float
        Idle speed, lowest speed of fuelled operation and highest speed [rad/s].
    fuel_cutoff_speed_rad_s : float
        Above this speed an engine dragged at closed throttle gets no fuel [rad/s].
    start_fuel_g : float
        Fuel spent per engine start [g] (used by strategies that count starts).
    crank_time_s : float
        Time to crank the engine from rest to ignition speed [s] (the start energy's ramp).
    displacement_L, inertia_kgm2 : float
        Swept volume [L] and rotating inertia [kg m^2].
    lhv_J_per_g, fuel_density_g_per_L : float
        Fuel lower heating value [J/g] and density [g/L].
    """

    name: str
    fuel_map: Map2D
    curve_speed_rad_s: np.ndarray
    max_torque_Nm: np.ndarray
    closed_throttle_torque_Nm: np.ndarray
    idle_speed_rad_s: float
    min_speed_rad_s: float
    max_speed_rad_s: float
    fuel_cutoff_speed_rad_s: float = 0.0
    start_fuel_g: float = 0.0
    crank_time_s: float = 0.3
    displacement_L: float = 0.0
    inertia_kgm2: float = 0.0
    lhv_J_per_g: float = 42600.0
    fuel_density_g_per_L: float = 749.0
    source: str = ""
    _ext_map: Map2D = field(init=False, repr=False, compare=False)
    record: physics.EngineRecord = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for f in ("idle_speed_rad_s", "min_speed_rad_s", "max_speed_rad_s", "lhv_J_per_g", "fuel_density_g_per_L"):
            v = getattr(self, f)
            if not np.isfinite(v) or v <= 0:
                raise VehicleDataError(f"engine {self.name}: {f} = {v} must be > 0")
        if not self.min_speed_rad_s < self.max_speed_rad_s:
            raise VehicleDataError(
                f"engine {self.name}: min_speed_rad_s = {self.min_speed_rad_s:.1f} must be below "
                f"max_speed_rad_s = {self.max_speed_rad_s:.1f}")
        m = self.fuel_map
        if self.max_speed_rad_s > m.x[-1] * 1.0001 or self.min_speed_rad_s < m.x[0] * 0.9999:
            raise VehicleDataError(
                f"engine {self.name}: speed range {self.min_speed_rad_s / RPM:.0f}-{self.max_speed_rad_s / RPM:.0f} "
                f"rpm lies outside its map ({m.x[0] / RPM:.0f}-{m.x[-1] / RPM:.0f} rpm)")
        if self.start_fuel_g < 0:
            raise VehicleDataError(f"engine {self.name}: start_fuel_g = {self.start_fuel_g} must be >= 0")
        if not (np.isfinite(self.crank_time_s) and 0 <= self.crank_time_s <= 10):
            raise VehicleDataError(f"engine {self.name}: crank_time_s = {self.crank_time_s} must lie in [0, 10] s")
        # past full load: rebuilt from the last measured column (full load at the rows' speeds
        # linear in the curve and clamped, as physics.max_torque)
        y, z = extend_past_full_load(m.x, m.y, m.z, np.interp(m.x, self.curve_speed_rad_s, self.max_torque_Nm),
                                     self.name)
        # Willans extension below the first torque column, down to the closed-throttle torque.
        t_low = min(float(np.min(self.closed_throttle_torque_Nm)), 0.0) - 1.0
        if t_low < y[0]:
            slope = (z[:, 1] - z[:, 0]) / (y[1] - y[0])
            extra_t = np.array([t_low, 0.0]) if y[0] > 0 else np.array([t_low])
            # unclipped here (so the line stays straight between the added columns); the
            # clip at zero fuel is applied after interpolation in fuel_rate
            extra = z[:, [0]] + slope[:, None] * (extra_t[None, :] - y[0])
            y = np.concatenate([extra_t, y])
            z = np.concatenate([extra, z], axis=1)
        object.__setattr__(self, "_ext_map", Map2D(m.x, y, z))
        f = record_array
        object.__setattr__(self, "record", physics.EngineRecord(
            fuel_map=self._ext_map.record, curve_speed=f(self.curve_speed_rad_s), max_torque=f(self.max_torque_Nm),
            ct_torque=f(self.closed_throttle_torque_Nm), idle=float(self.idle_speed_rad_s),
            min_speed=float(self.min_speed_rad_s), max_speed=float(self.max_speed_rad_s),
            cutoff_speed=float(self.fuel_cutoff_speed_rad_s), lhv=float(self.lhv_J_per_g)))

    # -- limits ------------------------------------------------------------------------
    def max_torque(self, speed_rad_s) -> np.ndarray:
        """Full-load torque [N m] at speed [rad/s] (linear in the curve, clamped)."""
        return apply(physics.max_torque_loop, self.record, speed_rad_s)

    def closed_throttle_torque(self, speed_rad_s) -> np.ndarray:
        """Drag torque of the unfuelled engine [N m] (<= 0) at speed [rad/s]."""
        return apply(physics.closed_throttle_torque_loop, self.record, speed_rad_s)

    @property
    def max_power_W(self) -> float:
        """Largest brake power on the full-load curve within the speed range [W]."""
        w = np.linspace(self.min_speed_rad_s, self.max_speed_rad_s, 400)
        return float(np.max(w * self.max_torque(w)))

    def start_energy_J(self, crank_time_s: float | None = None) -> float:
        """Energy a start from rest draws from the bus [J] (module docstring):
        ``|T_ct(w_idle)| w_idle t_crank / 2 + J_e w_idle^2 / 2``, with ``t_crank`` the
        engine's ``crank_time_s`` unless given."""
        t = self.crank_time_s if crank_time_s is None else float(crank_time_s)
        w = float(self.idle_speed_rad_s)
        return abs(float(self.closed_throttle_torque(w))) * w * t / 2 + self.idle_rotational_energy_J

    @property
    def idle_rotational_energy_J(self) -> float:
        """Rotational energy at idle speed ``J_e w_idle^2 / 2`` [J] (the start energy's second term)."""
        return self.inertia_kgm2 * float(self.idle_speed_rad_s) ** 2 / 2

    # -- fuel --------------------------------------------------------------------------
    def fuel_rate(self, speed_rad_s, torque_Nm) -> np.ndarray:
        """Fuel rate [g/s] of the fuelled engine at speed [rad/s] and brake torque [N m].

        Torques below the first map column follow the Willans line (clipped at 0 g/s).
        The caller checks the torque limits (see :meth:`limit_violations`).
        """
        return apply(physics.fuel_rate_loop, self.record, speed_rad_s, torque_Nm)

    def idle_fuel_rate(self, torque_Nm=0.0) -> np.ndarray:
        """Fuel rate at idle speed [g/s] while giving ``torque_Nm`` to auxiliaries."""
        return self.fuel_rate(self.idle_speed_rad_s, torque_Nm)

    def efficiency(self, speed_rad_s, torque_Nm) -> np.ndarray:
        """Brake efficiency ``T w / (mdot_f LHV)`` [-] (NaN where the fuel rate is 0)."""
        fuel = self.fuel_rate(speed_rad_s, torque_Nm)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(fuel > 0, torque_Nm * speed_rad_s / (fuel * self.lhv_J_per_g), np.nan)

    def bsfc(self, speed_rad_s, torque_Nm) -> np.ndarray:
        """Brake-specific fuel consumption [g/kWh] (NaN where the power is <= 0)."""
        p = np.asarray(torque_Nm) * np.asarray(speed_rad_s)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p > 0, 3.6e6 * self.fuel_rate(speed_rad_s, torque_Nm) / p, np.nan)

    def limit_violations(self, speed_rad_s, torque_Nm) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks (speed outside range, torque above full load) for fuelled operation."""
        return apply(physics.violations_loop, self.record, speed_rad_s, torque_Nm, out_dtypes=(bool, bool))

    def optimal_operating_line(self, n_power: int = 200, n_speed: int = 200):
        """Least-fuel operating point for each brake power.

        Returns
        -------
        power_W, speed_rad_s, torque_Nm, fuel_g_s : numpy.ndarray
            ``n_power`` powers from 0 to :attr:`max_power_W` and, for each, the speed and
            torque of least fuel rate on a grid of ``n_speed`` speeds, and that fuel rate
            (read-only: computed once per engine and grid, then shared).
        """
        memo = self.__dict__.setdefault("_optimal_lines", {})  # the engine is immutable
        key = (int(n_power), int(n_speed))
        if key not in memo:
            speeds = np.linspace(self.min_speed_rad_s, self.max_speed_rad_s, n_speed)
            power = np.linspace(0.0, self.max_power_W, n_power)

            def point(w, p):
                t = p / w
                return t, self.fuel_rate(w, t), t <= self.max_torque(w) + ENGINE_TORQUE_ATOL

            line = optimal_line(power, speeds, point)
            for a in line:
                a.flags.writeable = False
            memo[key] = line
        return memo[key]

    # -- scaling -----------------------------------------------------------------------
    def scaled(self, factor: float) -> Engine:
        """Return this engine scaled by ``factor`` in torque, fuel, displacement and inertia."""
        if not np.isfinite(factor) or factor <= 0:
            raise VehicleDataError(f"engine {self.name}: power_scale = {factor} must be > 0")
        m = self.fuel_map
        return replace(
            self,
            name=f"{self.name} x{factor:.3f}",
            fuel_map=Map2D(m.x, m.y * factor, m.z * factor),
            max_torque_Nm=self.max_torque_Nm * factor,
            closed_throttle_torque_Nm=self.closed_throttle_torque_Nm * factor,
            displacement_L=self.displacement_L * factor,
            inertia_kgm2=self.inertia_kgm2 * factor,
        )


def measured_columns(y, t_max) -> int:
    """Number of leading columns ``y`` [N m] of one map row that can hold measurements: those
    at or below the row's full-load torque ``t_max`` [N m]."""
    return int(np.searchsorted(y, t_max + ENGINE_TORQUE_ATOL, side="right"))


def extend_past_full_load(x, y, z, t_max, name: str = "engine") -> tuple[np.ndarray, np.ndarray]:
    """The fuel map ``z`` [g/s] (rows: speeds ``x``, columns: torques ``y``) with every column
    past each row's measured ones (:func:`measured_columns`, full-load torques ``t_max`` at the
    rows' speeds) rebuilt along ``F_m + s (T - T_m)``, ``s = max(s_W, F_m / T_m)`` (module
    docstring). Where full load lies above the last column, a column at the highest full-load
    torque is added (else the clamped interpolation would hold the fuel flat there).

    Returns the columns and the values; raises VehicleDataError for a row with fewer than two
    measured columns.
    """
    y = np.asarray(y, dtype=float)
    z = np.array(z, dtype=float)
    n_data = y.size
    top = float(np.max(t_max))
    if top > y[-1] + ENGINE_TORQUE_ATOL:
        y = np.append(y, top)
        z = np.concatenate([z, z[:, -1:]], axis=1)  # no data: rebuilt below
    for i in range(x.size):
        n = min(measured_columns(y, float(t_max[i])), n_data)
        if n < 2:
            raise VehicleDataError(
                f"engine {name}: the fuel map row at {x[i] / RPM:.0f} rpm has {n} column(s) at or below full "
                f"load ({t_max[i]:.1f} N m); at least 2 are needed")
        if n == y.size:
            continue
        tm, fm = y[n - 1], z[i, n - 1]
        s = max((fm - z[i, n - 2]) / (tm - y[n - 2]), fm / tm if tm > 0 else 0.0)
        z[i, n:] = fm + s * (y[n:] - tm)
    return y, z


def optimal_line(power, speeds, point):
    """Least-fuel speed for each power, by exhaustive search over a speed grid.

    Parameters
    ----------
    power : numpy.ndarray
        Powers at which to find the best point [W].
    speeds : numpy.ndarray
        Candidate speeds [rad/s].
    point : callable
        ``point(speed, power) -> (torque, fuel_rate, feasible)`` on broadcast arrays.

    Returns
    -------
    power, speed, torque, fuel : numpy.ndarray
        The best point per power (NaN where no speed is feasible).
    """
    w = speeds[None, :]
    p = power[:, None]
    torque, fuel, ok = point(w, p)
    torque, fuel, ok = np.broadcast_arrays(torque, fuel, ok)
    cost = np.where(ok, fuel, np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(power.size)
    feasible = np.isfinite(cost[rows, best])
    sel = lambda a: np.where(feasible, np.broadcast_to(a, cost.shape)[rows, best], np.nan)
    return power, sel(np.broadcast_to(w, cost.shape)), sel(torque), sel(fuel)
