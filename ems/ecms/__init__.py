"""Equivalent consumption minimisation (ECMS): tuned and adaptive.

ECMS (Paganelli et al. 2002) replaces the whole-cycle fuel minimisation by an
instantaneous one. At every interval ``k`` it picks, from the topology's control grid
(``Powertrain.control_grid(n)``; its value 0 is the engine-off option), the control ``u``
that minimises the equivalent fuel of the interval

    m_eq(u) = m_f(u) dt + s p(SOC) P_b(u) dt / LHV  [+ m_start]            [g]

``m_f`` fuel rate [g/s], ``dt`` interval [s], ``LHV`` the fuel's lower heating value
[J/g], ``s`` the equivalence factor [-] and ``P_b`` the battery power [W], > 0
discharging (the toolbox's sign convention), from the battery's Rint model at the
measured SOC for the control's terminal (bus) power. A discharging control is charged
``s p P_b dt / LHV`` grams of future fuel, a charging one (``P_b < 0``) credited as much.
With the setting ``start_fuel`` (a fraction ``f`` in [0, 1]) a control that starts the
engine from rest (off in the previous interval and not turning:
:meth:`models.topologies.Powertrain.starts_from_rest`) also pays ``f`` times the engine's
``start_fuel_g``, the fuel the result books per start. It is a hysteresis against on/off chatter.
The full charge (f = 1) is too greedy: ECMS cannot see that the engine then stays on and
amortises its start; the default is f = 0.25 (measured: ``docs/defaults.md``).

Battery power. ``P_b`` is by default the **stored power** ``eta V_oc I`` (``eta`` the
coulombic efficiency on charge, 1 on discharge), setting ``battery_power="stored"``;
``"chemical"`` gives the chemical power ``V_oc I``. Why not the terminal power: the
chemical power contains the battery's ``R I^2`` losses, so a high-current discharge costs
more and a high-current charge stores less than its terminal power says, which the
terminal power would hide from the minimisation. Why stored rather than chemical: the
stored power is exactly the SOC rate in watts, ``eta V_oc I = -3600 Q V_oc dSOC/dt``;
Pontryagin's principle for the fuel-optimal problem with the SOC as state has the
Hamiltonian ``m_f + lambda dSOC/dt``, so ECMS with the stored power *is* the PMP
minimisation with ``s = -lambda LHV / (3600 Q V_oc)`` (``V_oc`` nearly constant over the
window), whereas ``V_oc I`` over-credits every charging joule by ``1 / eta_c`` (10 % for
the NiMH packs).

SOC penalty (Onori, Serrao and Rizzoni 2016; setting ``soc_penalty`` = k_p):

    p(SOC) = max(0, 1 - k_p ((SOC - SOC_target) / h)^3),   h = (SOC_max - SOC_min) / 2

It makes electric energy dearer below the target and cheaper above, odd-symmetrically; near
the target it is ~1 (a deviation of 10 % of ``h`` moves it by ``k_p / 1000``), so ``s``
alone sets the charge balance and the penalty only keeps the SOC off the window's edges
(k_p = 1: ``p`` = 2 at the lower edge and 0 at the upper edge of a centred window; clipped
at 0 beyond). ``k_p = 0`` switches it off.

Feasibility. Controls that the powertrain (table mask) or the battery step declares
infeasible (power beyond ``V_oc^2/4R``, current limits, SOC window) are excluded. Where
nothing is feasible the least-infeasible control is taken: a feasible powertrain first,
then the smallest battery violation (relative current excess plus the SOC excess over the
window in units of ``h``; power beyond ``V_oc^2/4R`` worst), then the least equivalent
fuel. The evaluated result reports the violated limit (``status = "infeasible"``) and
``info["infeasible_steps"]`` counts such steps.

One decision function. :func:`~ems.ecms.decision.decide_lane` (compiled, the battery
arithmetic of :mod:`models.physics.battery`) makes every choice: the backward runs on the
precomputed control table (:func:`run_table`) and the causal controllers, which evaluate
the powertrain at the measured demand and SOC (:class:`EcmsPolicy`).

The package: :mod:`.decision` (the decision), :mod:`.policy` (the causal policy and the
backward runs), :mod:`.tuning` (the constant factor's nominal value and tuning),
:mod:`.strategy` (:class:`ECMS`), :mod:`.adaptive` (:class:`AdaptiveECMS` and its PI
design).

Strategies
----------
:class:`ECMS` (``"ecms"``): constant ``s``, given or tuned on the backward model by a
bracketing root search on the final SOC (:func:`tune`).

:class:`AdaptiveECMS` (``"aecms"``): the causal A-ECMS (Onori, Serrao, Rizzoni 2016):
``s`` from a PI law on the SOC error, designed with python-control
(:func:`design_pi`), against a speed-dependent SOC reference (Ambuehl and Guzzella 2009);
it needs no knowledge of the cycle ahead.

References
----------
G. Paganelli, S. Delprat, T. M. Guerra, J. Rimaux, J. J. Santin, "Equivalent consumption
minimization strategy for parallel hybrid powertrains", IEEE VTC Spring 2002.
S. Onori, L. Serrao, G. Rizzoni, "Hybrid Electric Vehicles: Energy Management
Strategies", Springer Briefs, 2016.
D. Ambuehl, L. Guzzella, "Predictive reference signal generator for hybrid electric
vehicles", IEEE Trans. Vehicular Technology 58(9), 2009.

Examples
--------
>>> import ems
>>> from ems.ecms import ECMS, AdaptiveECMS
>>> p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6, soc_tolerance=0.005)
>>> res = ECMS(control_points=41).solve(p)
>>> res.status, abs(res.soc_final - 0.6) < 0.005
('ok', True)
>>> 1.0 < res.info["equivalence_factor"] < 5.0
True
>>> AdaptiveECMS(control_points=41).solve(p).success
True
"""
from .adaptive import REFERENCE_DECELERATION_MPS2, AdaptiveECMS, PIDesign, design_pi, regen_soc
from .decision import BATTERY_POWERS, Decision, EcmsModel, decide, decide_lane, penalty
from .policy import BackwardRun, EcmsPolicy, run_table
from .strategy import ECMS
from .tuning import TUNE_LANES, TUNE_SPREAD, Tuning, nominal_equivalence_factor, plant_gain, tune

__all__ = ["ECMS", "AdaptiveECMS", "EcmsModel", "Decision", "decide", "decide_lane", "penalty", "EcmsPolicy",
           "BackwardRun", "run_table", "Tuning", "tune", "nominal_equivalence_factor", "plant_gain", "PIDesign",
           "design_pi", "regen_soc", "BATTERY_POWERS", "TUNE_LANES", "TUNE_SPREAD", "REFERENCE_DECELERATION_MPS2"]
