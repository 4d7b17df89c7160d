"""The engine's warm-up for the forward model's cold start: one thermal mass, the thermostat,
friction from the oil's viscosity and the cold engine's enrichment.

State: the engine temperature ``T`` [deg C] (coolant, oil and the metal that warms with them,
one lump of heat capacity ``C`` [J/K]). Over a step ``h``::

    C dT/dt = x_c P_fuel - hA (T - T_amb)            (T < T_th; at T_th the thermostat opens and the
                                                     radiator takes the surplus: T stays at T_th)

with ``x_c`` the share of the fuel power that goes into the coolant and oil (Heywood, *Internal
Combustion Engine Fundamentals*, 1988, ch. 12: 17-26 % to the coolant of an SI engine, a few
per cent to the oil) and ``hA`` [W/K] the engine's loss to its surroundings.

Friction. The warm engine's friction mean effective pressure is Heywood's correlation for
four-cylinder SI engines of 0.85-2.0 L (eq. 13.15, after Barnes-Moss)::

    FMEP_warm [bar] = 0.97 + 0.15 (N / 1000) + 0.05 (N / 1000)^2        (N in rpm)

and its hydrodynamic friction scales with the square root of the oil's viscosity (Patton,
Nitschke and Heywood, SAE 890836)::

    dT_f = FMEP_warm V_d / (4 pi) ((nu(T) / nu(T_th))^0.5 - 1)      [N m] of extra friction torque

The oil is an SAE 5W-30 (kinematic viscosity 62 mm^2/s at 40 deg C and 10.5 at 100 deg C,
typical of the grade's data sheets; SAE J300 asks 9.3-12.5 at 100 deg C), its viscosity at
other temperatures by the Walther equation of ASTM D341, ``log10 log10(nu + 0.7) = A - B
log10(T_K)``, through the two points.

Enrichment. A cold port-injected engine runs rich: the fuel is ``1 / lambda`` times the map's,
``lambda = 1 - ENRICHMENT (T_e - T) / (T_e - T_cold)`` between ``T_cold`` and ``T_e``
(:data:`ENRICHMENT` 0.15 at 20 deg C and below, none from 50 deg C: an estimate for the engines of
these cars' time, L).

The forward model (:meth:`models.forward.ForwardModel._warm_up`) charges a fuelled step the
map's fuel at the brake torque plus ``dT_f``, times ``1 / lambda``, and books the extra fuel
as engine loss (heat into the engine).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import VehicleDataError
from ..physics import engine as physics_engine
from ..settings import float_section

#: the oil's kinematic viscosity [mm^2/s] at 40 and 100 deg C (SAE 5W-30, module docstring)
OIL_KV40, OIL_KV100 = 62.0, 10.5
#: exponent of the hydrodynamic friction's dependence on the viscosity (Patton et al. 1989)
VISCOSITY_EXPONENT = 0.5
#: cold enrichment: 1 - lambda at and below ENRICHMENT_COLD_C, none from ENRICHMENT_WARM_C [deg C]
ENRICHMENT, ENRICHMENT_COLD_C, ENRICHMENT_WARM_C = 0.15, 20.0, 50.0


def _walther():
    """``(A, B)`` of the Walther equation through the two viscosity points."""
    y1, y2 = (math.log10(math.log10(v + 0.7)) for v in (OIL_KV40, OIL_KV100))
    x1, x2 = math.log10(313.15), math.log10(373.15)
    b = (y1 - y2) / (x2 - x1)
    return y1 + b * x1, b


_A, _B = _walther()


def oil_viscosity_mm2s(temperature_C):
    """The oil's kinematic viscosity [mm^2/s] at ``temperature_C`` (ASTM D341, module docstring;
    a float for a float)."""
    if isinstance(temperature_C, float):  # (the forward model's step: no numpy)
        return 10.0 ** (10.0 ** (_A - _B * math.log10(temperature_C + 273.15))) - 0.7
    t = np.asarray(temperature_C, dtype=float) + 273.15
    return 10.0 ** (10.0 ** (_A - _B * np.log10(t))) - 0.7


def warm_friction_torque_Nm(speed_rad_s, displacement_L):
    """The warm engine's friction torque [N m] (Heywood's FMEP correlation, module docstring)."""
    n = (speed_rad_s if isinstance(speed_rad_s, float) else np.asarray(speed_rad_s, dtype=float)) * 30.0 / math.pi \
        / 1000.0
    fmep_pa = (0.97 + 0.15 * n + 0.05 * n ** 2) * 1e5
    return fmep_pa * displacement_L * 1e-3 / (4.0 * math.pi)


@dataclass(frozen=True)
class EngineThermal:
    """The engine's thermal data (a vehicle file's ``[engine_thermal]``; module docstring).

    Parameters
    ----------
    heat_capacity_J_per_K : ``C``, the coolant, oil and the metal that warms with them [J/K].
    coolant_heat_share : ``x_c``, the share of the fuel power into coolant and oil [-].
    thermostat_C : ``T_th``, where the thermostat opens [deg C].
    heat_loss_W_per_K : ``hA``, the engine's loss to its surroundings [W/K].
    """

    heat_capacity_J_per_K: float
    coolant_heat_share: float
    thermostat_C: float
    heat_loss_W_per_K: float

    def __post_init__(self):
        checks = {"heat_capacity_J_per_K": (0, np.inf), "coolant_heat_share": (0, 1), "thermostat_C": (40, 120),
                  "heat_loss_W_per_K": (0, np.inf)}
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and lo < v <= hi) and not (
                    name == "heat_loss_W_per_K" and v == 0):
                raise VehicleDataError(f"engine_thermal.{name} = {v!r} must lie in ({lo}, {hi}]")

    @classmethod
    def from_section(cls, sec: dict) -> EngineThermal:
        return float_section(cls, sec, "engine_thermal")

    def step_C(self, temperature_C: float, fuel_power_W: float, ambient_C: float, h: float) -> float:
        """The temperature [deg C] after ``h`` [s] with ``fuel_power_W`` burnt (exact for the
        linear equation over the step; the thermostat caps it)."""
        q = self.coolant_heat_share * fuel_power_W
        ha, c = self.heat_loss_W_per_K, self.heat_capacity_J_per_K
        if ha > 0:
            t_inf = ambient_C + q / ha
            t = t_inf + (temperature_C - t_inf) * math.exp(-ha * h / c)
        else:
            t = temperature_C + q * h / c
        return min(t, self.thermostat_C) if temperature_C <= self.thermostat_C else temperature_C

    def extra_friction_Nm(self, temperature_C, speed_rad_s, displacement_L: float):
        """Friction torque [N m] the engine has at ``temperature_C`` beyond its warm friction
        (arrays broadcast; a float for floats)."""
        if isinstance(temperature_C, float):
            t = min(temperature_C, self.thermostat_C)
        else:
            t = np.minimum(np.asarray(temperature_C, dtype=float), self.thermostat_C)
        ratio = oil_viscosity_mm2s(t) / oil_viscosity_mm2s(float(self.thermostat_C))
        out = warm_friction_torque_Nm(speed_rad_s, displacement_L) * (ratio ** VISCOSITY_EXPONENT - 1.0)
        return float(out) if np.ndim(out) == 0 else out

    @staticmethod
    def enrichment(temperature_C):
        """The fuel factor ``1 / lambda`` [-] of the cold engine (module docstring)."""
        if isinstance(temperature_C, float):
            x = (ENRICHMENT_WARM_C - temperature_C) / (ENRICHMENT_WARM_C - ENRICHMENT_COLD_C)
            return 1.0 / (1.0 - ENRICHMENT * min(max(x, 0.0), 1.0))
        x = (ENRICHMENT_WARM_C - np.asarray(temperature_C, dtype=float)) / (ENRICHMENT_WARM_C - ENRICHMENT_COLD_C)
        out = 1.0 / (1.0 - ENRICHMENT * np.clip(x, 0.0, 1.0))
        return float(out) if np.ndim(out) == 0 else out

    def cold_fuel_rate(self, engine, speed_rad_s, torque_Nm, warm_fuel_g_s, temperature_C, engaged=1.0):
        """The fuel rate [g/s] of ``engine`` at ``temperature_C`` where its warm map gives
        ``warm_fuel_g_s`` at ``speed_rad_s``, ``torque_Nm``: the map at the torque plus the
        extra friction, times the enrichment, where it burns fuel (never below the warm
        rate); elsewhere the warm rate (0 in a fuel cut). The forward model's cold start and
        the backward model's warm-up (:mod:`ems.cold_start`) both call this. ``engaged`` [-]:
        the share of the interval the engine runs at that point (a shift's engaged part,
        :mod:`models.shift`: the warm rate is the interval's mean, ``engaged`` times the point's)."""
        if all(isinstance(x, float) for x in (speed_rad_s, torque_Nm, warm_fuel_g_s, temperature_C)) \
                and engaged == 1.0:
            if not (warm_fuel_g_s > 0 and speed_rad_s > 0):  # (one point: the forward model's step)
                return warm_fuel_g_s
            dt_f = self.extra_friction_Nm(temperature_C, speed_rad_s, engine.displacement_L)
            cold = physics_engine.fuel_rate(engine.record, speed_rad_s, torque_Nm + dt_f) \
                * self.enrichment(temperature_C)  # (the compiled map of Engine.fuel_rate, one point)
            return max(cold, warm_fuel_g_s)
        share = np.asarray(engaged, dtype=float)
        if np.any(share != 1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                point = self.cold_fuel_rate(engine, speed_rad_s, torque_Nm,
                                            np.where(share > 0, np.asarray(warm_fuel_g_s, float) / share, 0.0),
                                            temperature_C)
            out = np.where(share > 0, share * point, warm_fuel_g_s)
            return float(out) if np.ndim(out) == 0 else out
        w = np.asarray(speed_rad_s, dtype=float)
        warm = np.asarray(warm_fuel_g_s, dtype=float)
        burns = (warm > 0) & (w > 0)
        dt_f = self.extra_friction_Nm(temperature_C, w, engine.displacement_L)
        cold = np.asarray(engine.fuel_rate(w, np.asarray(torque_Nm, dtype=float) + dt_f), dtype=float) \
            * self.enrichment(temperature_C)
        out = np.where(burns, np.maximum(cold, warm), warm)
        return float(out) if np.ndim(out) == 0 else out
