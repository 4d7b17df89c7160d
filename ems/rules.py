"""Rule-based mode logic: the thesis's intended strategies for the parallel and power-split
HEVs, and a power follower for the series HEV.

Parallel (CVT parallel_hev, Insight) and power split (Prius)
-------------------------------------------------------------
Thesis sections 4.1.2 (mixed strategy: electric below about 6 kW, engine alone from 6 to
50 kW, motor assist above 50 kW), 6.1 (electric below about 30 km/h, engine above, the
motor as a generator when braking or when the engine has power to spare) and 7.1 (Prius:
electric at start-up and light load, engine off when braking, charging while driving).

``P_alone`` is the engine brake power that drives the step alone, i.e. with the battery
idle (``P_bus = 0``; the motor then generates the auxiliary load). It is found on the
step's row of the control grid: the first crossing of ``P_bus(P_e) = 0`` in increasing
``P_e`` among the powertrain-feasible grid points, interpolated linearly between the two
grid points around it and refined by one secant step on the exact model (``P_bus`` falls
monotonically with ``P_e`` over most rows; the first crossing is used where it does not).
Where no feasible engine power reaches ``P_bus <= 0``, ``P_alone = inf`` (the engine
cannot drive the step alone). ``P_max`` is the engine's maximum power.

Charge state ``c`` (hysteresis on SOC ``s``)::

    c_k = True if s_k < soc_charge_on;  False if s_k > soc_charge_off;  c_{k-1} otherwise

Rules, first match (mode in ``mode_rule``)::

    wheel power < 0                                   "regen"       P_e = 0 (the motor regenerates)
    speed = 0                                         "standstill"  P_e = 0
    c_k                                               "charge"      P_e = min(P_alone + f_ch P_max, P_max)
    v < electric_speed or P_alone < f_el P_max        "electric"    P_e = 0
    P_alone > f_as P_max                              "assist"      P_e = f_as P_max, the motor adds the rest
    otherwise                                         "engine"      P_e = P_alone (battery idle)

("SOC allows" electric drive and assist when the charge state is off.) The engine runs on
its optimal operating line through the CVT / planetary (Insight: at the speed of the
prescribed gear).

Scaling of the thesis's thresholds. Its 6 kW / 50 kW band is quoted for a car the size of
its conventional reference car (about 110 kW, thesis chapter 3); expressed as fractions of
the engine's maximum power it scales with the vehicle: ``f_el = 0.055`` (6/110) and
``f_as = 0.455`` (50/110). For the Prius engine (42.7 kW) that is 2.3 kW and 19.4 kW, the
upper end close to the engine's best-efficiency power (21.4 kW).

Series HEV: power follower
--------------------------
The genset follows the electrical demand ``P_dem`` (bus power with the genset off: motor
plus auxiliaries, < 0 when regenerating), corrected towards a target SOC::

    P_req = P_dem + k_soc (soc_target - s_k)
    genset on when P_req >= f_min P_g,max, off when P_req < f_off P_g,max (hysteresis)
    P_gen = clip(P_req, f_min P_g,max, f_max P_g,max)  when on, else 0

``P_g,max`` is the genset's largest electrical output. Modes: ``"follow"``, ``"follow_min"`` /
``"follow_max"`` (clipped to the band), and with the genset off ``"electric"``, ``"regen"``,
``"standstill"``. The default band [0.35, 1.0] P_g,max is where the genset efficiency (fuel
to bus) is within 10 % of its best (``docs/defaults.md``). Default
``soc_target``: the problem's target SOC; default ``k_soc``: ``P_g,max`` over a quarter
of the SOC window (full genset power 0.15 below the target for series_hev).

Every topology: feasibility and the conventional car
----------------------------------------------------
Each request is checked on the backward model of the step at the current SOC (component
limits, the battery's power and current limits, its SOC window); where it fails, the
feasible grid power nearest to the request is used: mode ``"forced"`` where the rule asked
for the engine off (engine on forced: the battery alone cannot supply the demand, or, in
the Insight, the motor cannot turn the clutchless engine below idle speed), ``"limited"``
where it asked for another engine power (e.g. a charge power the motor cannot take); where
nothing is feasible, the one with the least battery-limit violation (``"infeasible"``), as
in :mod:`ems.thermostat`.
The conventional car has nothing to decide (mode ``"engine"``).

Signs: battery power > 0 discharging. Columns: ``mode_rule``, ``mode_requested`` (the
rule's request before the feasibility check), ``charge_state [-]`` and
``engine_alone_power [W]`` (parallel, power split; found only where the rule reads it, in
traction when charging or at or above the electric speed, or for the fallback of an
infeasible request; NaN elsewhere) or ``genset_state [-]`` and ``genset_request [W]``
(series). Info: every threshold in SI units. The rules and their feasibility check run as
one compiled step (:mod:`ems.rule_kernels`).

Examples
--------
>>> import ems
>>> from ems.rules import RuleBased
>>> res = RuleBased().solve(ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.65))
>>> res.success, res.info["electric_speed [km/h]"]
(True, 30.0)
>>> sorted(set(res.columns["mode_rule"]))
['electric', 'engine', 'regen', 'standstill']
"""
from __future__ import annotations

import numpy as np

from .base import check_setting
from .errors import SettingsError
from .registry import register
from .rule_based import DEFAULT_SOC_INSET, RulePolicy, RuleStrategy, check_control_points, check_soc_pair, soc_band
from .rule_kernels import FOLLOWER, MODES, crossing


def engine_alone_power(power, bus, infeasible, target_W: float = 0.0) -> np.ndarray:
    """Per row, the power where ``bus`` first falls to ``target_W`` among feasible points
    (:func:`ems.rule_kernels.crossing`, what the mode rules start from at each step).

    ``power`` (increasing along the last axis), ``bus`` [W] and ``infeasible`` are
    ``(n, m)``; the crossing is interpolated linearly between the last feasible point above
    the target and the first at or below it. Returns ``inf`` where no feasible point
    reaches the target, and the first such point where none lies above it.

    Examples
    --------
    >>> engine_alone_power(np.array([[0.0, 10.0, 20.0]]), np.array([[8.0, 3.0, -2.0]]), np.zeros((1, 3)))
    array([16.])
    """
    bus = np.asarray(bus, dtype=float) - target_W
    p = np.broadcast_to(np.asarray(power, dtype=float), bus.shape)
    f = np.broadcast_to(np.asarray(infeasible, dtype=float), bus.shape)
    return np.array([crossing(np.ascontiguousarray(p[i]), np.ascontiguousarray(bus[i]), np.ascontiguousarray(f[i]),
                              bus.shape[1])[0] for i in range(bus.shape[0])])


class _ModePolicy(RulePolicy):
    """Parallel and power split: the thesis's mode rules."""

    rule = MODES

    def setup(self):
        s, e, b = self.s, self.engine, self.battery
        width = b.soc_max - b.soc_min
        self.soc_charge_on, self.soc_charge_off = soc_band(
            b, "soc_charge_on", s["soc_charge_on"], "soc_charge_off", s["soc_charge_off"],
            b.soc_min + DEFAULT_SOC_INSET * width, b.soc_min + 0.5 * width)
        self.p_max = float(e.max_power_W)
        self.v_el = float(s["electric_speed_kmh"]) / 3.6
        self.p_el = float(s["electric_power_fraction"]) * self.p_max
        self.p_as = float(s["assist_power_fraction"]) * self.p_max
        self.p_ch = float(s["charge_power_fraction"]) * self.p_max

    def parameters(self):
        return [self.soc_charge_on, self.soc_charge_off, self.v_el, self.p_el, self.p_as, self.p_ch, self.p_max]

    def own_candidates(self):  # engine alone and charge: set at each step; assist
        p = np.array([0.0, 0.0, self.p_as])
        return p, np.zeros(3), p

    def state_columns(self, state):
        return {"charge_state [-]": state[:, 0] > 0}

    def extra_columns(self, state):
        return {"engine_alone_power [W]": state[:, 1].copy()}

    def info(self):
        return {"electric_speed [km/h]": float(self.s["electric_speed_kmh"]), "electric_power [W]": self.p_el,
                "assist_power [W]": self.p_as, "charge_power [W]": self.p_ch, "engine_max_power [W]": self.p_max,
                "soc_charge_on [-]": self.soc_charge_on, "soc_charge_off [-]": self.soc_charge_off}


class _FollowerPolicy(RulePolicy):
    """Series HEV: genset power follower with SOC correction."""

    rule = FOLLOWER

    def setup(self):
        s, b = self.s, self.battery
        self.pg_max = float(self.pt.max_genset_power_W)
        self.p_lo = float(s["follow_min_fraction"]) * self.pg_max
        self.p_hi = float(s["follow_max_fraction"]) * self.pg_max
        self.p_off = float(s["follow_off_fraction"]) * self.pg_max
        if s["soc_target"] is None:
            tgt = round(min(max(self.problem.target_soc, b.soc_min), b.soc_max), 12)
        else:
            tgt = float(s["soc_target"])
        if not b.soc_min <= tgt <= b.soc_max:
            raise SettingsError(f"setting soc_target = {tgt!r} lies outside the SOC window [{b.soc_min}, {b.soc_max}] "
                                f"of battery {b.name}")
        self.soc_target = tgt
        self.k_soc = (self.pg_max / (DEFAULT_SOC_INSET * (b.soc_max - b.soc_min)) if s["soc_gain_W"] is None
                      else float(s["soc_gain_W"]))

    def parameters(self):
        return [self.soc_target, self.k_soc, self.p_lo, self.p_hi, self.p_off]

    def state_columns(self, state):
        return {"genset_state [-]": state[:, 0] > 0, "genset_request [W]": state[:, 1].copy()}

    def info(self):
        return {"genset_max_power [W]": self.pg_max, "follow_min_power [W]": self.p_lo,
                "follow_max_power [W]": self.p_hi, "follow_off_power [W]": self.p_off,
                "soc_target [-]": self.soc_target, "soc_gain [W]": self.k_soc}


@register
class RuleBased(RuleStrategy):
    """Rule-based mode logic per topology (see the module docstring for the rules).

    The settings of the other topology are ignored (series vs parallel / power split).

    Settings
    --------
    electric_speed_kmh : float
        Electric drive below this speed [km/h] (thesis section 6.1: 30 km/h).
    electric_power_fraction : float
        Electric drive below ``P_alone`` = this fraction of the engine's maximum power (thesis
        section 4.1.2: 6 kW of about 110 kW, 0.055).
    assist_power_fraction : float
        Motor assist above ``P_alone`` = this fraction of the engine's maximum power; the
        engine then gives this power (thesis 50 kW of about 110 kW, 0.455).
    charge_power_fraction : float
        Extra engine power when charging, fraction of the engine's maximum power (0.2).
    soc_charge_on, soc_charge_off : float or None
        Charge mode below ``soc_charge_on``, until above ``soc_charge_off`` [-]. None:
        ``soc_min`` + 0.25 and + 0.5 of the SOC window (prius: 0.50 / 0.60).
    follow_min_fraction, follow_max_fraction, follow_off_fraction : float
        Series HEV: the genset's band and its switch-off level, fractions of its largest
        output (0.35, 1.0, 0.2).
    soc_target : float or None
        Series HEV: SOC the follower steers to (None: the problem's target SOC).
    soc_gain_W : float or None
        Series HEV: SOC correction [W per unit SOC] (None: largest genset output over a
        quarter of the SOC window).
    control_points : int
        Values of the control grid (for ``P_alone`` and the feasibility fallback; 21).
    """

    name = "rules"
    defaults = {"electric_speed_kmh": 30.0, "electric_power_fraction": 0.055, "assist_power_fraction": 0.455,
                "charge_power_fraction": 0.2, "soc_charge_on": None, "soc_charge_off": None,
                "follow_min_fraction": 0.35, "follow_max_fraction": 1.0, "follow_off_fraction": 0.2,
                "soc_target": None, "soc_gain_W": None, "control_points": 21}

    def _policy(self, problem):
        pt = problem.vehicle.powertrain
        if pt.power_control is None:
            return None
        return (_ModePolicy if pt.engine_drives_wheels else _FollowerPolicy)(problem, self._settings)

    def _check_settings(self, s):
        for name in ("electric_speed_kmh", "electric_power_fraction", "assist_power_fraction",
                     "charge_power_fraction", "follow_min_fraction", "follow_max_fraction", "follow_off_fraction"):
            if s[name] is None:
                raise SettingsError(f"setting {name} = None must be a number")
        check_setting(s, "electric_speed_kmh", 0.0, 400.0)
        for name in ("electric_power_fraction", "assist_power_fraction", "charge_power_fraction",
                     "follow_min_fraction", "follow_off_fraction"):
            check_setting(s, name, 0.0, 1.0)
        check_setting(s, "follow_max_fraction", 0.0, 1.0)
        if s["follow_max_fraction"] <= 0:
            raise SettingsError(f"setting follow_max_fraction = {s['follow_max_fraction']!r} must be > 0")
        if s["electric_power_fraction"] > s["assist_power_fraction"]:
            raise SettingsError(f"setting electric_power_fraction = {s['electric_power_fraction']!r} must not exceed "
                                f"assist_power_fraction = {s['assist_power_fraction']!r}")
        if s["follow_min_fraction"] > s["follow_max_fraction"]:
            raise SettingsError(f"setting follow_min_fraction = {s['follow_min_fraction']!r} must not exceed "
                                f"follow_max_fraction = {s['follow_max_fraction']!r}")
        if s["follow_off_fraction"] > s["follow_min_fraction"]:
            raise SettingsError(f"setting follow_off_fraction = {s['follow_off_fraction']!r} must not exceed "
                                f"follow_min_fraction = {s['follow_min_fraction']!r}")
        check_soc_pair(s, "soc_charge_on", "soc_charge_off")
        check_setting(s, "soc_target", 0.0, 1.0)
        check_setting(s, "soc_gain_W", 0.0)
        check_control_points(s)


__all__ = ["RuleBased", "engine_alone_power"]
