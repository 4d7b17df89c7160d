"""Supercapacitor (electric double-layer capacitor) energy storage, in place of the battery.

Equivalent circuit: an ideal capacitor ``C`` [F] behind its equivalent series resistance
``R`` [ohm] (the datasheet's DC ESR), with a leakage (self-discharge) current ``I_leak`` [A]:

    V_oc = q / C                     (the capacitor's voltage; q its charge [C])
    U = V_oc - R I,  P = U I         (terminal voltage and power; I > 0 discharging)
    dq/dt = -(I + I_leak)
    E = C V_oc^2 / 2                 (stored energy)

This is the battery's Rint model (:mod:`models.physics.battery`) with an open-circuit voltage
linear in the state of charge, coulombic efficiency 1 and a leakage current, so every path
(DP, ECMS, the rules, the forward model) runs it unchanged: the state of charge is the charge
over the charge at rated voltage, ``SOC = q / (C V_rated) = V_oc / V_rated``, the capacity
``Q = C V_rated / 3600`` [Ah], and ``V_oc(SOC) = SOC V_rated`` exactly (two table points;
linear interpolation of a line is the line). The stored energy between two SOC values is
``C V_rated^2 (SOC_1^2 - SOC_0^2) / 2``, which the books' ``stored power`` gives, since
``-3600 Q V_oc dSOC = -C V_oc dV_oc``. The usable window is given as SOC (voltage) bounds:
from half the rated voltage up, 75 % of the energy at rated voltage is usable.

A pack is ``n_series x n_parallel`` identical modules: ``C = n_p C_m / n_s``, ``V_rated =
n_s V_m``, ``R = n_s R_m / n_p``, ``I_leak = n_p I_leak,m`` (each string loses its modules'
leakage), the terminal voltage window ``[0, n_s V_max,m]`` (``V_max,m`` the module's
absolute maximum voltage: charging at rated voltage the terminal voltage is above it by
``R I``). Data: one ``kind = "supercapacitor_module"`` file per module in
``models/data/components`` (capacitance, ESR, rated and maximum voltage, leakage current,
absolute maximum current, mass, with their source).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import VehicleDataError
from .battery import Battery


@dataclass(frozen=True)
class SupercapModule:
    """Datasheet values of one supercapacitor module.

    ``capacitance_F`` [F], ``esr_ohm`` [ohm] (DC), ``rated_voltage_V`` [V] (the SOC's 1),
    ``max_voltage_V`` [V] (absolute maximum), ``leakage_current_A`` [A] (at rated voltage,
    25 C), ``max_current_A`` [A] (absolute maximum), ``mass_kg`` [kg]."""

    name: str
    capacitance_F: float
    esr_ohm: float
    rated_voltage_V: float
    max_voltage_V: float
    leakage_current_A: float
    max_current_A: float
    mass_kg: float = 0.0
    source: str = ""

    def __post_init__(self):
        for f in ("capacitance_F", "esr_ohm", "rated_voltage_V", "max_voltage_V", "max_current_A"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise VehicleDataError(f"supercapacitor module {self.name}: {f} = {v!r} must be a number > 0")
        if not (np.isfinite(self.leakage_current_A) and self.leakage_current_A >= 0):
            raise VehicleDataError(f"supercapacitor module {self.name}: leakage_current_A = "
                                   f"{self.leakage_current_A!r} must be a number >= 0")
        if self.max_voltage_V < self.rated_voltage_V:
            raise VehicleDataError(f"supercapacitor module {self.name}: max_voltage_V = {self.max_voltage_V} must "
                                   f"be at least rated_voltage_V = {self.rated_voltage_V}")

    @property
    def energy_Wh(self) -> float:
        """Stored energy at rated voltage ``C V_rated^2 / 2`` [Wh]."""
        return 0.5 * self.capacitance_F * self.rated_voltage_V ** 2 / 3600.0


@dataclass(frozen=True)
class Supercapacitor(Battery):
    """A pack of ``n_series x n_parallel`` supercapacitor modules (module docstring); the
    current limits [A] and the SOC (= voltage fraction) window are the pack's."""

    module: SupercapModule
    n_series: int
    n_parallel: int = 1
    max_discharge_current_A: float = 100.0
    max_charge_current_A: float = 100.0
    soc_min: float = 0.5
    soc_max: float = 1.0

    def __post_init__(self):
        for f in ("n_series", "n_parallel"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise VehicleDataError(f"supercapacitor pack of {self.module.name}: {f} = {v!r} must be a whole "
                                       f"number >= 1")
        for f in ("max_discharge_current_A", "max_charge_current_A"):
            v = getattr(self, f)
            if v > self.module.max_current_A * self.n_parallel:
                raise VehicleDataError(f"supercapacitor pack of {self.module.name}: {f} = {v:g} A is above the "
                                       f"modules' absolute maximum, {self.module.max_current_A:g} A per string x "
                                       f"{self.n_parallel}")
        if not self.soc_min > 0:
            raise VehicleDataError(f"supercapacitor pack of {self.module.name}: soc_min = {self.soc_min} must be "
                                   f"> 0 (the SOC is the voltage over the rated voltage)")
        self._check()

    @property
    def name(self) -> str:
        return f"{self.n_series}s{self.n_parallel}p {self.module.name}"

    @property
    def capacitance_F(self) -> float:
        return self.module.capacitance_F * self.n_parallel / self.n_series

    @property
    def rated_voltage_V(self) -> float:
        return self.module.rated_voltage_V * self.n_series

    @property
    def esr_ohm(self) -> float:
        return self.module.esr_ohm * self.n_series / self.n_parallel

    @property
    def capacity_Ah(self) -> float:
        return self.capacitance_F * self.rated_voltage_V / 3600.0

    @property
    def coulombic_efficiency(self) -> float:
        return 1.0

    @property
    def leakage_current_A(self) -> float:
        return self.module.leakage_current_A * self.n_parallel

    @property
    def mass_kg(self) -> float:
        return self.module.mass_kg * self.n_series * self.n_parallel

    @property
    def min_voltage_V(self) -> float:
        return 0.0

    @property
    def max_voltage_V(self) -> float:
        return self.module.max_voltage_V * self.n_series

    @property
    def usable_energy_Wh(self) -> float:
        """Energy between the SOC window's ends ``C V_rated^2 (SOC_max^2 - SOC_min^2) / 2`` [Wh]."""
        return 0.5 * self.capacitance_F * self.rated_voltage_V ** 2 * (self.soc_max ** 2 - self.soc_min ** 2) / 3600

    @property
    def summary(self) -> str:
        """One line for a reader: name, rated voltage, capacitance, usable energy."""
        return (f"supercapacitor {self.name}, {self.rated_voltage_V:.0f} V rated, {self.capacitance_F:.1f} F, "
                f"{self.usable_energy_Wh:.0f} Wh usable")

    def soc_tables(self):
        soc = np.array([0.5 * self.soc_min, 1.0])  # a line: two points (below the window: never reached)
        r = np.full(2, self.esr_ohm)
        return soc, soc * self.rated_voltage_V, r, r
