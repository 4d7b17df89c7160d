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

with ``Q`` the capacity [Ah]. Limits: discharge and charge current, SOC window.

:class:`TableBattery` takes pack-level tables of ``V_oc``, ``R_dis`` and ``R_chg`` over SOC;
:class:`ModulePack` builds a pack of ``n_series x n_parallel`` identical modules
(``V_oc = n_s v_oc``, ``R = n_s r / n_p``, ``Q = n_p q``). Both derive from :class:`Battery`
and can replace each other anywhere.

Data: ADVISOR ``ESS_NIMH6`` (Panasonic NiMH module, 6 cells, 7.2 V, 6.0 Ah, NREL HPPC test).
"""
from __future__ import annotations

import abc
import math

from dataclasses import dataclass

import numpy as np

from ..errors import VehicleDataError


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
    power_infeasible, current_infeasible, soc_infeasible : bool masks.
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
    soc_infeasible: np.ndarray


class Battery(abc.ABC):
    """Interface of every battery model (see the module docstring for the equations).

    Subclasses provide ``ocv(soc)``, ``resistance(soc, discharging)`` and the attributes
    ``capacity_Ah``, ``coulombic_efficiency``, ``max_discharge_current_A``,
    ``max_charge_current_A``, ``soc_min``, ``soc_max``.
    """

    name: str
    capacity_Ah: float
    coulombic_efficiency: float
    max_discharge_current_A: float
    max_charge_current_A: float
    soc_min: float
    soc_max: float

    @abc.abstractmethod
    def ocv(self, soc) -> np.ndarray:
        """Open-circuit voltage [V] at state of charge ``soc`` [-]."""
        ...

    @abc.abstractmethod
    def resistance(self, soc, discharging) -> np.ndarray:
        """Internal resistance [ohm]; ``discharging`` selects the discharge or charge table."""

    def _check(self):
        for f in ("capacity_Ah", "max_discharge_current_A", "max_charge_current_A"):
            v = getattr(self, f)
            if not np.isfinite(v) or v <= 0:
                raise VehicleDataError(f"battery {self.name}: {f} = {v} must be > 0")
        if not 0 < self.coulombic_efficiency <= 1:
            raise VehicleDataError(f"battery {self.name}: coulombic_efficiency = {self.coulombic_efficiency} must lie in (0, 1]")
        if not 0 <= self.soc_min < self.soc_max <= 1:
            raise VehicleDataError(f"battery {self.name}: SOC window [{self.soc_min}, {self.soc_max}] must satisfy 0 <= soc_min < soc_max <= 1")

    @property
    def nominal_voltage_V(self) -> float:
        """Open-circuit voltage at 50 % SOC [V]."""
        return float(self.ocv(0.5))

    @property
    def energy_capacity_Wh(self) -> float:
        """Nominal stored energy ``Q * V_oc(0.5)`` [Wh]."""
        return self.capacity_Ah * self.nominal_voltage_V

    def current(self, soc, power_W) -> tuple[np.ndarray, np.ndarray]:
        """Discharge current [A] for terminal power ``power_W`` [W] and a mask of
        powers beyond what the battery can deliver (there the current is NaN)."""
        soc, p = np.broadcast_arrays(np.asarray(soc, dtype=float), np.asarray(power_W, dtype=float))
        v = self.ocv(soc)
        r = self.resistance(soc, p > 0)
        disc = v * v - 4.0 * r * p
        bad = disc < 0
        root = np.sqrt(np.where(bad, 0.0, disc))
        i = 2.0 * p / (v + root)
        return np.where(bad, np.nan, i), bad

    def step(self, soc, power_W, dt_s) -> BatteryStep:
        """Apply terminal power ``power_W`` [W] (> 0 discharging) for ``dt_s`` [s]."""
        soc = np.asarray(soc, dtype=float)
        i, bad_p = self.current(soc, power_W)
        soc = np.broadcast_to(soc, i.shape)
        v = self.ocv(soc)
        r = self.resistance(soc, i > 0)
        eff = np.where(i < 0, self.coulombic_efficiency, 1.0)
        soc_next = soc - eff * i * dt_s / (3600.0 * self.capacity_Ah)
        bad_i = (i > self.max_discharge_current_A * (1 + 1e-9)) | (i < -self.max_charge_current_A * (1 + 1e-9))
        bad_soc = (soc_next < self.soc_min - 1e-12) | (soc_next > self.soc_max + 1e-12)
        return BatteryStep(current_A=i, voltage_V=v - r * i, ocv_V=v, soc_next=soc_next, loss_W=r * i * i,
                           chemical_power_W=v * i, stored_power_W=eff * v * i, coulombic_loss_W=(eff - 1.0) * v * i,
                           power_infeasible=bad_p, current_infeasible=bad_i,
                           soc_infeasible=bad_soc | bad_p)

    def step_scalar(self, soc: float, power_W: float, dt_s: float) -> tuple:
        """:meth:`step` for one SOC and one power, in plain floats (the sequential loop of a
        trajectory): ``(current_A, voltage_V, soc_next, loss_W, chemical_power_W,
        stored_power_W, coulombic_loss_W, power_infeasible, current_infeasible,
        soc_infeasible)``, the same equations and limits as :meth:`step`."""
        soc, p = float(soc), float(power_W)
        v = float(self.ocv(soc))
        r = float(self.resistance(soc, p > 0))
        disc = v * v - 4.0 * r * p
        if disc < 0:
            nan = float("nan")
            return nan, nan, nan, nan, nan, nan, nan, True, False, True
        i = 2.0 * p / (v + math.sqrt(disc))
        r = float(self.resistance(soc, i > 0))
        eff = self.coulombic_efficiency if i < 0 else 1.0
        soc_next = soc - eff * i * dt_s / (3600.0 * self.capacity_Ah)
        bad_i = i > self.max_discharge_current_A * (1 + 1e-9) or i < -self.max_charge_current_A * (1 + 1e-9)
        bad_soc = soc_next < self.soc_min - 1e-12 or soc_next > self.soc_max + 1e-12
        return (i, v - r * i, soc_next, r * i * i, v * i, eff * v * i, (eff - 1.0) * v * i, False, bad_i, bad_soc)

    def soc_tables(self):
        """Pack-level piecewise-linear tables ``(soc, ocv_V, r_discharge_ohm, r_charge_ohm)``
        that reproduce :meth:`ocv` and :meth:`resistance` exactly with ``np.interp``, for
        compiled kernels; None when the model is not such a table."""
        return None

    def max_discharge_power(self, soc) -> np.ndarray:
        """Largest terminal power [W] within the current limit and ``V_oc^2 / 4R``."""
        v = self.ocv(soc)
        r = self.resistance(soc, True)
        i = np.minimum(self.max_discharge_current_A, v / (2 * r))
        return (v - r * i) * i

    def max_charge_power(self, soc) -> np.ndarray:
        """Largest charging terminal power as a negative number [W] (current limit)."""
        v = self.ocv(soc)
        r = self.resistance(soc, False)
        i = -self.max_charge_current_A
        return (v - r * i) * i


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

    def ocv(self, soc) -> np.ndarray:
        return np.interp(soc, self.soc, self.ocv_V)

    def soc_tables(self):
        return self.soc, self.ocv_V, self.r_discharge_ohm, self.r_charge_ohm

    def resistance(self, soc, discharging) -> np.ndarray:
        return np.where(discharging, np.interp(soc, self.soc, self.r_discharge_ohm),
                        np.interp(soc, self.soc, self.r_charge_ohm))


@dataclass(frozen=True)
class BatteryModule:
    """Test data of one battery module (per-module tables over SOC).

    Parameters mirror :class:`TableBattery` per module; ``mass_kg`` per module.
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

    def ocv(self, soc) -> np.ndarray:
        return np.interp(soc, self.module.soc, self.module.ocv_V * self.n_series)

    def resistance(self, soc, discharging) -> np.ndarray:
        m = self.module
        s = self.n_series / self.n_parallel
        return np.where(discharging, np.interp(soc, m.soc, m.r_discharge_ohm * s), np.interp(soc, m.soc, m.r_charge_ohm * s))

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
                            source=m.source)
