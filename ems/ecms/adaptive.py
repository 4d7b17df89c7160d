"""Adaptive ECMS (``"aecms"``): the equivalence factor from a PI law on the SOC error,
against a speed-dependent SOC reference; its PI design (python-control)."""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..base import Plan, Strategy, check_setting, no_control
from ..errors import SettingsError
from ..registry import register
from .decision import EcmsModel
from .policy import EcmsPolicy, run_table
from .strategy import _check_common, _columns, _controls, _model, _no_battery_plan
from .tuning import nominal_equivalence_factor, plant_gain

#: Deceleration of the braking manoeuvre behind the A-ECMS SOC reference [m/s^2] (the
#: regulatory cycles brake at 0.7 to 1.5 m/s^2).
REFERENCE_DECELERATION_MPS2 = 1.0


def regen_soc(vehicle, soc: float, v_max_mps: float = 60.0, deceleration_mps2: float = REFERENCE_DECELERATION_MPS2):
    """SOC that braking to rest regenerates, as a function of the initial speed: ``R(v)``.

    A synthetic deceleration at ``deceleration_mps2`` from ``v_max_mps`` to rest (flat road,
    the topology's own gear choice) through the vehicle's backward model with the engine off
    (value 0 of every control), the battery stepped from ``soc`` in each interval
    (auxiliaries included; infeasible intervals count zero). ``R(v)`` sums the SOC gains of
    the intervals below ``v``, so it follows the machines' and the regeneration power
    limits (the Insight's 10 kW motor recovers a far smaller share from 120 km/h than from
    50 km/h). It depends on the vehicle alone, not on the cycle: a causal controller may
    use it.

    Returns ``(speed_mps, soc_gain)``: increasing speeds from 0, ``soc_gain[0] = 0``.
    """
    from cycles.cycle import Cycle

    n = int(np.ceil(v_max_mps / deceleration_mps2))
    t = np.arange(n + 1, dtype=float)
    v = np.maximum(v_max_mps - deceleration_mps2 * t, 0.0)
    pt = vehicle.powertrain
    dem = pt.demand(Cycle(name="reference deceleration", time_s=t, speed_mps=v))
    op = pt.evaluate(dem.steps, {k: np.zeros(dem.n_steps) for k in pt.control_grid(2)})
    st = vehicle.battery.step(soc, op.bus_power_W, dem.steps.dt_s)
    ok = (op.infeasible == 0) & st.feasible
    gain = np.where(ok, st.soc_next - soc, 0.0)
    # interval k brakes from v[k] to v[k+1]: R(v[k]) = the gains from k to rest
    r = np.concatenate([np.cumsum(gain[::-1])[::-1], [0.0]])
    return v[::-1].copy(), np.maximum(r[::-1], 0.0)


@dataclass(frozen=True)
class PIDesign:
    """Outcome of :func:`design_pi` (SOC [-], time [s], equivalence factor [-]).

    Attributes
    ----------
    kp : float
        Proportional gain ``K_p`` [1 per unit SOC error].
    ki : float
        Integral gain ``K_i`` [1/s per unit SOC error].
    s0 : float
        Equivalence factor of the operating point.
    power_gain_W : float
        ``-dP_b/ds`` [W]: the cycle-mean battery power falls by this much per unit of ``s``.
    plant_gain : float
        ``b = d(dSOC/dt)/ds`` [1/s]; the plant is ``G(z) = b / z`` (``z`` the Laplace variable).
    time_constant_s, damping : float
        The design targets ``tau`` and ``zeta``.
    plant, loop, closed_loop : control.TransferFunction
        ``G``; the loop ``L = C G D`` with the one-interval measurement delay ``D`` (first-order
        Padé); the closed loop from the SOC reference to the SOC, ``C G / (1 + C G)``.
    phase_margin_deg, gain_margin, crossover_rad_s : float
        From ``control.stability_margins(L)`` (the gain margin is set by the delay).
    bandwidth_rad_s : float
        ``control.bandwidth`` of the closed loop (-3 dB).
    step : dict
        ``control.step_info`` of the closed loop (``RiseTime``, ``SettlingTime`` [s],
        ``Overshoot`` [%], ...).
    stable : bool
        All poles of ``L / (1 + L)`` in the left half plane.
    """

    kp: float
    ki: float
    s0: float
    power_gain_W: float
    plant_gain: float
    time_constant_s: float
    damping: float
    plant: object
    loop: object
    closed_loop: object
    phase_margin_deg: float
    gain_margin: float
    crossover_rad_s: float
    bandwidth_rad_s: float
    step: dict
    stable: bool


def design_pi(problem, time_constant_s: float = 100.0, damping: float = 0.7, s0: float | None = None,
              control_points: int = 101, soc_penalty: float = 1.0, battery_power: str = "stored",
              decide_gear: bool = False) -> PIDesign:
    """Design the A-ECMS PI law for ``problem`` and analyse the loop with python-control.

    Plant. With ``s`` the input and the SOC the output, the SOC integrates its rate
    ``dSOC/dt = -eta I / (3600 Q)``, whose cycle mean responds to ``s`` with the gain
    ``b = d(dSOC/dt)/ds > 0`` (:func:`plant_gain`, around ``s0``; ``b`` is about
    ``-(dP_b/ds) / (3600 Q V_oc)``). Linearised: ``G(z) = b / z``.

    Controller. ``C(z) = K_p + K_i / z`` on ``e = SOC_ref - SOC``. The closed loop
    ``b (K_p z + K_i) / (z^2 + b K_p z + b K_i)`` has ``w_n^2 = b K_i`` and
    ``2 zeta w_n = b K_p``; for the damping ``zeta`` and the envelope time constant
    ``tau = 1 / (zeta w_n)`` of the closed-loop poles:

        w_n = 1 / (zeta tau),   K_p = 2 zeta w_n / b,   K_i = w_n^2 / b.

    Why ``tau`` = 100 s and ``zeta`` = 0.7 (the defaults): accelerations and stops last
    5 to 30 s and swing the SOC by tenths of a percent, which ``s`` should ride through
    (the speed-dependent reference takes the kinetic-energy part out of the error), while
    the SOC must come back within one phase of a cycle (the NEDC's EUDC lasts 400 s; the
    high-speed phases of the WLTC 300 to 450 s); the final SOC and fuel against ``tau`` are
    measured in ``docs/defaults.md``. ``zeta = 0.7`` places the
    poles well damped (the PI zero at ``K_i / K_p = w_n / (2 zeta)`` still gives the
    reference step a 21 % overshoot, rise time 0.6 ``tau``); the loop has a phase margin of
    64 degrees (the 1 s measurement delay costs under 2 degrees at the crossover of
    0.022 rad/s for ``tau`` = 100 s) and a gain margin of about 100, set by the delay alone.
    The gains scale as ``1 / b``: the same loop shape for every vehicle.

    Returns
    -------
    PIDesign
    """
    import control

    if not problem.has_battery:
        raise ValueError(f"design_pi: vehicle '{problem.vehicle.name}' has no battery, so there is no SOC loop")
    if not (np.isfinite(time_constant_s) and time_constant_s > 0):
        raise ValueError(f"design_pi: time_constant_s = {time_constant_s} must be > 0")
    if not (np.isfinite(damping) and damping > 0):
        raise ValueError(f"design_pi: damping = {damping} must be > 0")
    model = EcmsModel.of(problem, soc_penalty, battery_power)
    table = problem.table(control_points, gears=decide_gear)
    s0 = nominal_equivalence_factor(problem.vehicle) if s0 is None else float(s0)
    dp, b = plant_gain(problem, table, model, s0)
    if not b > 0:
        raise ValueError(f"design_pi: the SOC rate of '{problem.vehicle.name}' on '{problem.cycle.name}' does not rise "
                         f"with the equivalence factor around s0 = {s0:.3g} (d(dSOC/dt)/ds = {b:.3g} 1/s)")
    wn = 1.0 / (damping * time_constant_s)
    kp, ki = 2.0 * damping * wn / b, wn * wn / b
    dt = float(np.median(table.dt_s))
    plant = control.tf([b], [1.0, 0.0])
    pi = control.tf([kp, ki], [1.0, 0.0])
    loop = control.series(pi, plant, control.tf(*control.pade(dt, 1)))
    closed = control.feedback(control.series(pi, plant), 1)
    gm, pm, _, _, wgc, _ = control.stability_margins(loop)
    info = control.step_info(closed, T=np.linspace(0.0, 20.0 * time_constant_s, 4001))
    poles = control.poles(control.feedback(loop, 1))
    return PIDesign(kp=float(kp), ki=float(ki), s0=s0, power_gain_W=-dp, plant_gain=b,
                    time_constant_s=float(time_constant_s), damping=float(damping), plant=plant, loop=loop,
                    closed_loop=closed, phase_margin_deg=float(pm), gain_margin=float(gm), crossover_rad_s=float(wgc),
                    bandwidth_rad_s=float(control.bandwidth(closed)), step={k: float(v) for k, v in info.items()},
                    stable=bool(np.all(np.real(poles) < 0)))


@register
class AdaptiveECMS(Strategy):
    """Adaptive ECMS: ``s`` from a PI law on the SOC error; causal.

        SOC_ref(v) = SOC_ref,0 - R(v)
        s(t) = clip(s0 + K_p (SOC_ref - SOC) + K_i int (SOC_ref - SOC) dt,  s_min, s_max)

    (Onori, Serrao and Rizzoni 2016), anti-windup by conditional integration
    (:class:`EcmsPolicy`), the decision of :class:`ECMS` (:func:`decide`).

    Gains: by :func:`design_pi` unless given. The SOC loop ``b / z`` (``b = d(dSOC/dt)/ds``
    estimated from the control table over the cycle) is closed to a damping of 0.7 and an
    envelope time constant of 100 s: ``K_p = 2 zeta w_n / b``, ``K_i = w_n^2 / b`` with
    ``w_n = 1 / (zeta tau)``; phase margin 64 degrees. A battery that responds little to
    ``s`` (small ``b``) gets large gains (the gains per vehicle and cycle:
    ``docs/defaults.md``).

    Reference: a PI law alone cannot know that the final deceleration will regenerate (the
    SOC that braking from 120 km/h returns, ``R(v)``, per vehicle: ``docs/defaults.md``)
    and ends that much above the target. The reference is lowered by the SOC that braking from the present
    speed would regenerate, ``R(v)`` (:func:`regen_soc`; setting
    ``kinetic_energy_reference``, after Ambuehl and Guzzella 2009); at rest it is the target.

    ``s0`` cannot be the tuned ECMS factor (that needs the whole cycle ahead); it defaults to
    :func:`nominal_equivalence_factor`, ``1 / eta_e,max`` from the vehicle data alone, and the
    integrator corrects it.

    Settings
    --------
    initial_equivalence_factor : float or None
        ``s0`` [-] (None: nominal).
    proportional_gain, integral_gain : float or None
        ``K_p`` [1/SOC], ``K_i`` [1/(SOC s)]; None: from :func:`design_pi`.
    time_constant_s, damping : float
        Closed-loop design targets (defaults 100 s, 0.7).
    soc_reference : float or None
        ``SOC_ref,0`` (None: the problem's target SOC).
    kinetic_energy_reference : bool
        Lower the reference by ``R(v)`` (default True).
    equivalence_factor_min, equivalence_factor_max : float
        Range of ``s`` (defaults 0.5, 10).
    control_points, soc_penalty, battery_power, start_fuel, decide_gear : as :class:`ECMS`.

    ``info``: ``equivalence_factor`` (mean over the cycle), ``initial_equivalence_factor``,
    ``final_equivalence_factor``, ``proportional_gain``, ``integral_gain``,
    ``infeasible_steps`` and, with designed gains, ``phase_margin_deg``, ``crossover_rad_s``,
    ``plant_gain``. Columns as :class:`ECMS` plus ``soc_reference [-]``.
    """

    name = "aecms"
    defaults = {"initial_equivalence_factor": None, "proportional_gain": None, "integral_gain": None,
                "time_constant_s": 100.0, "damping": 0.7, "soc_reference": None, "kinetic_energy_reference": True,
                "control_points": 101, "soc_penalty": 1.0, "battery_power": "stored", "start_fuel": 0.25,
                "equivalence_factor_min": 0.5,
                "equivalence_factor_max": 10.0, "decide_gear": False}

    def _check_settings(self, s):
        _check_common(s)
        for k in ("time_constant_s", "damping"):
            if s[k] is None:
                raise SettingsError(f"setting {k} = None must be a number")
        check_setting(s, "proportional_gain", low=0.0, high=1e6)
        check_setting(s, "integral_gain", low=0.0, high=1e6)
        check_setting(s, "time_constant_s", low=1e-3, high=1e7)
        check_setting(s, "damping", low=1e-3, high=100.0)
        check_setting(s, "soc_reference", low=0.0, high=1.0)
        check_setting(s, "kinetic_energy_reference", choices=(True, False))

    def design(self, problem) -> PIDesign:
        """The PI design for ``problem`` with this strategy's settings (:func:`design_pi`)."""
        st = self._settings
        return design_pi(problem, st["time_constant_s"], st["damping"], self._s0(problem), st["control_points"],
                         st["soc_penalty"], st["battery_power"], st["decide_gear"])

    def _s0(self, problem):
        s0 = self._settings["initial_equivalence_factor"]
        return float(s0) if s0 is not None else nominal_equivalence_factor(problem.vehicle)

    def _policy(self, problem):
        """``(policy factory, table, PI design or None)``."""
        st = self._settings
        table = problem.table(st["control_points"], gears=st["decide_gear"])
        kp, ki, des = st["proportional_gain"], st["integral_gain"], None
        if kp is None or ki is None:
            des = self.design(problem)
            kp = des.kp if kp is None else kp
            ki = des.ki if ki is None else ki
        regen = regen_soc(problem.vehicle, problem.target_soc) if st["kinetic_energy_reference"] else None
        model, s0 = _model(problem, st), self._s0(problem)
        factory = functools.partial(EcmsPolicy, problem, model, table.controls, s0, kp, ki,
                                    st["equivalence_factor_min"], st["equivalence_factor_max"],
                                    st["soc_reference"], regen)
        return factory, table, des

    def _solve(self, problem):
        if not problem.has_battery:
            return _no_battery_plan(problem, problem.table(self._settings["control_points"]))
        factory, table, des = self._policy(problem)
        pol = factory()
        run = run_table(problem, table, pol)
        info = {"equivalence_factor": float(np.mean(run.s)), "initial_equivalence_factor": pol.s0,
                "final_equivalence_factor": float(run.s[-1]), "proportional_gain": pol.kp, "integral_gain": pol.ki,
                "infeasible_steps": int(np.count_nonzero(~run.feasible))}
        if des is not None:
            info.update(phase_margin_deg=des.phase_margin_deg, crossover_rad_s=des.crossover_rad_s,
                        plant_gain=des.plant_gain)
        columns = _columns(table, run)
        columns["soc_reference [-]"] = run.soc_reference
        return Plan(controls=_controls(table, run), columns=columns, info=info, policy=factory)

    def controller(self, problem):
        """The stateful causal policy (:class:`EcmsPolicy`: integrator inside, ``reset()``
        clears it)."""
        if not problem.has_battery:
            return no_control
        return self._policy(problem)[0]()
