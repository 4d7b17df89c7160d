"""Traction batteries: one interface, one sign convention, two interchangeable models.

Sign convention: battery power ``P`` and current ``I`` are > 0 when **discharging** (power
delivered to the DC bus), < 0 when charging.

Equivalent circuit (internal resistance, "Rint"):

    P = U I = (V_oc(SOC) - R(SOC, sign I) I) I
    I = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P))          (the physical, smaller root)

``V_oc^2 < 4 R P`` means the battery cannot deliver ``P`` at all (flagged, not clipped).
Losses ``R I^2``; chemical (open-circuit) power ``V_oc I``. On charge only ``eta_c`` of the
charge is stored, so the stored power is ``eta_c V_oc I`` and ``(1 - eta_c) V_oc |I|`` is
the coulombic loss (side reactions, heat); on discharge stored = chemical power. The
stored energy is what the SOC measures: ``stored power dt = -3600 Q V_oc dSOC`` exactly.

Charge balance (coulombic efficiency ``eta_c`` applied on charge, as ADVISOR does):

    SOC_{k+1} = SOC_k - I dt / (3600 Q)          for I >= 0
    SOC_{k+1} = SOC_k - eta_c I dt / (3600 Q)    for I < 0

with ``Q`` the capacity [Ah]. Limits: discharge and charge current, the terminal voltage
window ``U_min <= U <= U_max`` where the module data give one (the cells' limits: ESS_NIMH6
allows 6-9 V per 6-cell module, so at 80 A and SOC 0.6 the Prius's 40 modules would sit at
223 V discharging and 372 V charging, outside 240-360 V: the voltage, not the 80 A, limits the
current there), SOC window.

:class:`TableBattery` takes pack-level tables of ``V_oc``, ``R_dis`` and ``R_chg`` over SOC;
:class:`ModulePack` builds a pack of ``n_series x n_parallel`` identical modules
(``V_oc = n_s v_oc``, ``R = n_s r / n_p``, ``Q = n_p q``). Both derive from :class:`Battery`
and can replace each other anywhere.

Data: ADVISOR ``ESS_NIMH6`` (Panasonic NiMH module, 6 cells, 7.2 V, 6.0 Ah, NREL HPPC test).
"""
from __future__ import annotations

import abc
import functools
from dataclasses import dataclass

import numpy as np

from ..errors import VehicleDataError
from ..jit import entry_point
from ..physics import battery as physics
from ..physics.limits import BATTERY_CURRENT, BATTERY_POWER, BATTERY_VOLTAGE, SOC_WINDOW
from ..physics.vector import apply, flat, record_array


@dataclass(frozen=True)
class BatteryStep:
    """Result of one battery step (all arrays broadcast to the same shape).

    Attributes
    ----------
    current_A : discharge current [A] (> 0 discharging).
    voltage_V : terminal voltage [V].
    ocv_V : open-circuit voltage [V].
    soc_next : state of charge at the end of the step [-].
    loss_W : resistive loss ``R I^2`` [W].
    chemical_power_W : ``V_oc I`` [W] (> 0 discharging).
    stored_power_W : power taken from the stored energy, ``eta V_oc I`` [W] (> 0 discharging).
    coulombic_loss_W : ``chemical - stored`` on charge, ``(1 - eta_c) V_oc |I|`` [W] (>= 0).
    power_infeasible, current_infeasible, voltage_infeasible, soc_infeasible : bool masks.
    flags : the infeasibility bits (:class:`models.Infeasible`; 0: within every limit).
    """

    current_A: np.ndarray
    voltage_V: np.ndarray
    ocv_V: np.ndarray
    soc_next: np.ndarray
    loss_W: np.ndarray
    chemical_power_W: np.ndarray
    stored_power_W: np.ndarray
    coulombic_loss_W: np.ndarray
    power_infeasible: np.ndarray
    current_infeasible: np.ndarray
    voltage_infeasible: np.ndarray
    soc_infeasible: np.ndarray
    flags: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        """Within every limit of the battery (no bit set)."""
        return self.flags == 0


class Battery(abc.ABC):
    """Interface of every battery model (see the module docstring for the equations).

    Subclasses provide :meth:`soc_tables` (pack-level tables over SOC) and the attributes
    ``capacity_Ah``, ``coulombic_efficiency``, ``max_discharge_current_A``,
    ``max_charge_current_A``, ``soc_min``, ``soc_max``, ``min_voltage_V``, ``max_voltage_V``
    (terminal voltage window of the pack); every method evaluates the compiled
    functions of :mod:`models.physics.battery` on :attr:`record`.
    """

    name: str
    capacity_Ah: float
    coulombic_efficiency: float
    max_discharge_current_A: float
    max_charge_current_A: float
    soc_min: float
    soc_max: float
    min_voltage_V: float
    max_voltage_V: float

    @abc.abstractmethod
    def soc_tables(self):
        """Pack-level piecewise-linear tables ``(soc, ocv_V, r_discharge_ohm, r_charge_ohm)``."""

    @functools.cached_property
    def record(self) -> physics.RintRecord:
        """The battery's parameters for the compiled functions."""
        f = record_array
        soc, v, rd, rc = (f(a) for a in self.soc_tables())
        return physics.RintRecord(soc=soc, ocv=v, r_discharge=rd, r_charge=rc, capacity_Ah=float(self.capacity_Ah),
                                  coulombic_efficiency=float(self.coulombic_efficiency),
                                  max_discharge_current=float(self.max_discharge_current_A),
                                  max_charge_current=float(self.max_charge_current_A),
                                  soc_min=float(self.soc_min), soc_max=float(self.soc_max),
                                  v_min=float(self.min_voltage_V), v_max=float(self.max_voltage_V),
                                  leakage_current=float(self.leakage_current_A))

    @property
    def leakage_current_A(self) -> float:
        """Self-discharge current [A] (module docstring of :mod:`models.physics.battery`): none
        in the batteries' data; a supercapacitor has one."""
        return 0.0

    def ocv(self, soc) -> np.ndarray:
        """Open-circuit voltage [V] at state of charge ``soc`` [-]."""
        return apply(physics.ocv_loop, self.record, soc)

    def resistance(self, soc, discharging) -> np.ndarray:
        """Internal resistance [ohm]; ``discharging`` selects the discharge or charge table."""
        return apply(physics.resistance_loop, self.record, soc, discharging)

    def _check(self):
        for f in ("capacity_Ah", "max_discharge_current_A", "max_charge_current_A"):
            v = getattr(self, f)
            if not np.isfinite(v) or v <= 0:
                raise VehicleDataError(f"battery {self.name}: {f} = {v} must be > 0")
        if not 0 < self.coulombic_efficiency <= 1:
            raise VehicleDataError(f"battery {self.name}: coulombic_efficiency = {self.coulombic_efficiency} "
                                   f"must lie in (0, 1]")
        if not 0 <= self.soc_min < self.soc_max <= 1:
            raise VehicleDataError(f"battery {self.name}: SOC window [{self.soc_min}, {self.soc_max}] "
                                   f"must satisfy 0 <= soc_min < soc_max <= 1")
        lo, hi = self.min_voltage_V, self.max_voltage_V
        if not 0 <= lo < hi:
            raise VehicleDataError(f"battery {self.name}: voltage window [{lo}, {hi}] V must satisfy "
                                   f"0 <= min_voltage_V < max_voltage_V")
        soc, v = self.soc_tables()[:2]
        inside = np.interp(np.linspace(self.soc_min, self.soc_max, 101), soc, v)
        if np.min(inside) <= lo or np.max(inside) >= hi:
            raise VehicleDataError(
                f"battery {self.name}: open-circuit voltage {np.min(inside):.1f}-{np.max(inside):.1f} V over the SOC "
                f"window [{self.soc_min}, {self.soc_max}] leaves the voltage window [{lo:g}, {hi:g}] V")

    @property
    def nominal_voltage_V(self) -> float:
        """Open-circuit voltage at 50 % SOC [V]."""
        return float(self.ocv(0.5))

    @property
    def energy_capacity_Wh(self) -> float:
        """Nominal stored energy ``Q * V_oc(0.5)`` [Wh]."""
        return self.capacity_Ah * self.nominal_voltage_V

    @property
    def summary(self) -> str:
        """One line for a reader: name, nominal voltage, capacity, energy."""
        return (f"battery {self.name}, {self.nominal_voltage_V:.0f} V, {self.capacity_Ah:.1f} Ah, "
                f"{self.energy_capacity_Wh / 1e3:.2f} kWh")

    def current(self, soc, power_W) -> tuple[np.ndarray, np.ndarray]:
        """Discharge current [A] for terminal power ``power_W`` [W] and a mask of
        powers beyond what the battery can deliver (there the current is NaN)."""
        return apply(physics.current_loop, self.record, soc, power_W, out_dtypes=(float, bool))

    def step(self, soc, power_W, dt_s) -> BatteryStep:
        """Apply terminal power ``power_W`` [W] (> 0 discharging) for ``dt_s`` [s]; the inputs
        broadcast together (the pack tables are looked up once per SOC value given, then the
        step is taken at every point of the broadcast)."""
        soc = np.asarray(soc, dtype=float)
        outs = (float,) * 8 + (np.int64,)
        n = int(np.prod(np.broadcast_shapes(soc.shape, np.shape(power_W), np.shape(dt_s))))
        if soc.size * 4 <= n:  # few SOC values for many powers: the tables once per SOC value
            tables = apply(physics.at_soc_loop, self.record, soc, out_dtypes=(float,) * 3)
            res = apply(physics.step_at_loop, self.record, soc, *tables, power_W, dt_s, out_dtypes=outs)
        else:
            res = apply(physics.step_loop, self.record, soc, power_W, dt_s, out_dtypes=outs)
        (i, u, v, soc_next, loss, chem, stored, coul, flags) = res
        flags = np.asarray(flags)
        return BatteryStep(current_A=np.asarray(i), voltage_V=np.asarray(u), ocv_V=np.asarray(v),
                           soc_next=np.asarray(soc_next), loss_W=np.asarray(loss), chemical_power_W=np.asarray(chem),
                           stored_power_W=np.asarray(stored), coulombic_loss_W=np.asarray(coul),
                           power_infeasible=(flags & BATTERY_POWER) != 0,
                           current_infeasible=(flags & BATTERY_CURRENT) != 0,
                           voltage_infeasible=(flags & BATTERY_VOLTAGE) != 0,
                           soc_infeasible=(flags & SOC_WINDOW) != 0, flags=flags)

    def step_point(self, soc: float, power_W: float, dt_s: float) -> physics.BatteryPoint:
        """:meth:`step` for one SOC and one power in plain floats (a
        :class:`models.physics.battery.BatteryPoint`)."""
        return self._step_kernel(self.record, float(soc), float(power_W), float(dt_s))

    def __getstate__(self):  # compiled entry points do not pickle: found again on demand
        return {k: v for k, v in self.__dict__.items() if not k.endswith("_kernel")}

    @functools.cached_property
    def _step_kernel(self):
        return entry_point(physics.step, self.record, 0.5, 0.0, 1.0)

    def step_row(self, soc: float, power_W, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` from one SOC for each terminal power of ``power_W`` (1-D): the next
        SOC and the infeasibility bits (0: within every limit) of each (a strategy's step)."""
        p = flat(power_W)
        soc_next, flags = np.empty(p.size), np.empty(p.size, np.int64)
        self._row_kernel(self.record, float(soc), p, float(dt_s), soc_next, flags)
        return soc_next, flags

    @functools.cached_property
    def _row_kernel(self):
        z = np.zeros(1)
        return entry_point(physics.soc_next_row, self.record, 0.5, z, 1.0, z, np.zeros(1, np.int64))

    def max_discharge_power(self, soc) -> np.ndarray:
        """Largest terminal power [W] within the current limit, the voltage window and
        ``V_oc^2 / 4R``."""
        return apply(physics.max_discharge_power_loop, self.record, soc)

    def max_charge_power(self, soc) -> np.ndarray:
        """Largest charging terminal power as a negative number [W] (current limit and voltage
        window)."""
        return apply(physics.max_charge_power_loop, self.record, soc)


@dataclass(frozen=True)
class TableBattery(Battery):
    """Pack-level tables of open-circuit voltage and resistances over SOC.

    Parameters
    ----------
    soc : numpy.ndarray
        SOC breakpoints [-], increasing.
    ocv_V, r_discharge_ohm, r_charge_ohm : numpy.ndarray
        Pack open-circuit voltage [V] and internal resistances [ohm] at the breakpoints.
    capacity_Ah : float
        Capacity [Ah].
    coulombic_efficiency : float
        Fraction of the charging current stored [-].
    max_discharge_current_A, max_charge_current_A : float
        Current limits [A], both positive numbers.
    soc_min, soc_max : float
        Allowed SOC window [-].
    min_voltage_V, max_voltage_V : float
        Terminal voltage window [V] (default: none).
    """

    name: str
    soc: np.ndarray
    ocv_V: np.ndarray
    r_discharge_ohm: np.ndarray
    r_charge_ohm: np.ndarray
    capacity_Ah: float
    coulombic_efficiency: float = 1.0
    max_discharge_current_A: float = 100.0
    max_charge_current_A: float = 100.0
    soc_min: float = 0.0
    soc_max: float = 1.0
    source: str = ""
    min_voltage_V: float = 0.0
    max_voltage_V: float = float("inf")

    def __post_init__(self):
        for f in ("soc", "ocv_V", "r_discharge_ohm", "r_charge_ohm"):
            object.__setattr__(self, f, np.asarray(getattr(self, f), dtype=float))
        if np.any(np.diff(self.soc) <= 0) or self.soc.size < 2:
            raise VehicleDataError(f"battery {self.name}: SOC breakpoints must increase strictly: {self.soc}")
        for f in ("ocv_V", "r_discharge_ohm", "r_charge_ohm"):
            a = getattr(self, f)
            if a.shape != self.soc.shape or np.any(a <= 0):
                raise VehicleDataError(f"battery {self.name}: {f} must be positive with one value per SOC breakpoint")
        self._check()

    def soc_tables(self):
        return self.soc, self.ocv_V, self.r_discharge_ohm, self.r_charge_ohm



@dataclass(frozen=True)
class BatteryModule:
    """Test data of one battery module (per-module tables over SOC).

    Parameters mirror :class:`TableBattery` per module; ``mass_kg`` per module;
    ``min_voltage_V``, ``max_voltage_V`` the module's terminal voltage window [V].
    """

    name: str
    soc: np.ndarray
    ocv_V: np.ndarray
    r_discharge_ohm: np.ndarray
    r_charge_ohm: np.ndarray
    capacity_Ah: float
    coulombic_efficiency: float
    mass_kg: float = 0.0
    source: str = ""
    min_voltage_V: float = 0.0
    max_voltage_V: float = float("inf")


@dataclass(frozen=True)
class ModulePack(Battery):
    """A physical pack of ``n_series`` x ``n_parallel`` identical modules (Rint model).

    ``V_oc = n_s v_oc(SOC)``, ``R = r(SOC) n_s / n_p``, ``Q = n_p q``: the same interface
    and equations as :class:`TableBattery` (see :meth:`as_table`).
    """

    module: BatteryModule
    n_series: int
    n_parallel: int = 1
    max_discharge_current_A: float = 100.0
    max_charge_current_A: float = 100.0
    soc_min: float = 0.0
    soc_max: float = 1.0

    def __post_init__(self):
        for f in ("n_series", "n_parallel"):
            v = getattr(self, f)
            if int(v) != v or v < 1:
                raise VehicleDataError(f"battery pack of {self.module.name}: {f} = {v} must be a whole number >= 1")
        self._check()

    @property
    def name(self) -> str:
        return f"{self.n_series}s{self.n_parallel}p {self.module.name}"

    @property
    def capacity_Ah(self) -> float:
        return self.module.capacity_Ah * self.n_parallel

    @property
    def coulombic_efficiency(self) -> float:
        return self.module.coulombic_efficiency

    @property
    def mass_kg(self) -> float:
        return self.module.mass_kg * self.n_series * self.n_parallel

    @property
    def min_voltage_V(self) -> float:
        return self.module.min_voltage_V * self.n_series

    @property
    def max_voltage_V(self) -> float:
        return self.module.max_voltage_V * self.n_series

    def soc_tables(self):
        t = self.as_table()
        return t.soc, t.ocv_V, t.r_discharge_ohm, t.r_charge_ohm

    def as_table(self) -> TableBattery:
        """The equivalent :class:`TableBattery` (pack-level tables)."""
        m = self.module
        s = self.n_series / self.n_parallel
        return TableBattery(name=f"table of {self.name}", soc=m.soc, ocv_V=m.ocv_V * self.n_series,
                            r_discharge_ohm=m.r_discharge_ohm * s, r_charge_ohm=m.r_charge_ohm * s,
                            capacity_Ah=self.capacity_Ah, coulombic_efficiency=self.coulombic_efficiency,
                            max_discharge_current_A=self.max_discharge_current_A,
                            max_charge_current_A=self.max_charge_current_A, soc_min=self.soc_min, soc_max=self.soc_max,
                            source=m.source, min_voltage_V=self.min_voltage_V, max_voltage_V=self.max_voltage_V)
