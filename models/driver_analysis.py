"""Linear analysis of the forward model's driver loop (python-control), and pole placement.

The driver of :mod:`models.forward` sets a pedal ``u`` in [-1, 1] from the speed error
``e = v_ref - v`` [m/s] with a PI law ``u = u_ff + Kp e + Ki int(e) dt`` plus feed-forward.
Around a cruise speed ``v0`` the longitudinal dynamics

    m_eq dv/dt = F_max u - F_road(v)

linearise to the first-order plant (pedal -> speed deviation)

    G(s) = F_max / (m_eq s + c),   c = dF_road/dv (v0) = 2 (1/2 rho c_d A) |v0 + v_wind| + m g c_r1

(aerodynamic term plus the speed-dependent rolling term; the constant rolling resistance
and the grade have no slope). ``F_max`` is the pedal's full force at ``v0``: the forward
model's table ``ForwardModel.max_force`` (the largest wheel force of the powertrain at that
speed), which is what ``u = 1`` gives. The forward model scales the pedal with
``F_max(max(v, v_ref))``, which below the reference does not depend on the measured speed, so
``F_max`` is a constant gain of the linear plant. The PI driver is ``C(s) = Kp + Ki / s`` and
the closed loop ``T = C G / (1 + C G)`` has the characteristic polynomial

    m_eq s^2 + (c + F_max Kp) s + F_max Ki,

so ``w_n = sqrt(F_max Ki / m_eq)`` and ``zeta = (c + F_max Kp) / (2 sqrt(m_eq F_max Ki))``.
:func:`tune_driver` inverts these two relations (pole placement).
An actuator lag ``1 / (tau s + 1)`` (the conventional car's engine torque lag,
``ForwardSettings.engine_time_constant_s`` = 0.2 s) can be added with ``lag_s``: the loop
becomes third order and loses phase margin (the gain margin stays infinite: the phase of
``L`` tends to -180 deg without crossing it).

With the thesis gains (Kp = 0.3 per m/s, Ki = 0.1 per m) every shipped vehicle's loop is
stable, well damped and slow (time constant ``1 / (zeta w_n)`` of seconds): the table of its
natural frequency, damping, margins, step response and ramp errors per vehicle is in
``docs/defaults.md`` (``python benchmarks/defaults.py driver``).

Why the feed-forward matters. The loop is type 1 (one integrator), so PI alone follows a
ramp ``v_ref = v0 + a t`` with the steady-state error ``e_ss = a c / (F_max Ki)``, small
(``K_v = F_max Ki / c`` is large: the road load's slope ``c`` is small), but it gets there
with the loop's slow time constant while the cycles' ramps last only 4-10 s: on the way the
error peaks at ``e_pk`` (about 2 s into the ramp), of the order of the +-2 km/h band of
the regulations at the ECE's steepest 1.04 m/s^2 (``docs/defaults.md``). The feed-forward
``u_ff = (m_eq a_ref + F_road(v_ref)) / F_max`` supplies the ramp's force directly, so the
linear error dynamics are unforced and the PI only corrects model mismatch (lags, torque
limits, gear shifts); with it every shipped vehicle stays within the band on ECE (see
``tests/models/test_forward.py``).

Examples
--------
>>> from models.driver_analysis import driver_loop_analysis, tune_driver
>>> a = driver_loop_analysis("insight", speed_mps=15.0, max_force_N=3500.0)
>>> round(a["natural_frequency_rad_s"], 3), round(a["damping"], 3)
(0.582, 0.881)
>>> bool(a["gain_margin"] == float("inf")), a["phase_margin_deg"] > 60
(True, True)
>>> kp, ki = tune_driver("insight", bandwidth_rad_s=1.0, damping=0.7, max_force_N=3500.0)
>>> round(kp, 4), round(ki, 4)
(0.4103, 0.2948)
"""
from __future__ import annotations

import numpy as np

__all__ = ["driver_loop_analysis", "tune_driver", "road_damping", "plant_parameters"]


def road_damping(chassis, speed_mps: float) -> float:
    """Slope of the road load ``dF_road/dv`` [N s/m] at ``speed_mps`` on the level:
    ``rho c_d A |v + v_wind| + m g c_r1`` (see the module docstring)."""
    v = float(speed_mps)
    k = 0.5 * chassis.air_density_kgpm3 * chassis.drag_coefficient * chassis.frontal_area_m2
    return (2.0 * k * abs(v + chassis.head_wind_mps)
            + chassis.mass_kg * chassis.gravity_mps2 * chassis.rolling_speed_coefficient_spm)


def _forward_model(vehicle, speed_mps):
    """A ForwardModel given, or one of ``vehicle`` (a Vehicle or a shipped name) on a
    constant-speed cycle at ``speed_mps`` (its force table covers that speed)."""
    from .forward import ForwardModel

    if isinstance(vehicle, ForwardModel):
        return vehicle
    import cycles

    from .vehicle import load_vehicle

    veh = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
    cyc = cycles.Cycle(name=f"cruise {speed_mps:g} m/s", time_s=np.array([0.0, 10.0]),
                       speed_mps=np.array([speed_mps, speed_mps]))
    return ForwardModel(veh, cyc)


def plant_parameters(vehicle, speed_mps: float = 15.0, max_force_N: float | None = None) -> dict:
    """Parameters of the linear plant at ``speed_mps``: ``equivalent_mass_kg`` (m_eq),
    ``road_damping_Ns_per_m`` (c), ``max_force_N`` (F_max) and the ``vehicle`` name.

    ``vehicle`` is a :class:`models.Vehicle`, a shipped vehicle name or a
    :class:`models.forward.ForwardModel` (whose force table then gives ``F_max``; it must
    cover ``speed_mps``). ``max_force_N`` given: used as ``F_max`` (no forward model built).
    """
    v0 = float(speed_mps)
    if not np.isfinite(v0) or v0 <= 0:
        raise ValueError(f"speed_mps = {speed_mps!r} must be a finite speed > 0 (the loop is linearised at cruise)")
    if max_force_N is not None and not (np.isfinite(max_force_N) and max_force_N > 0):
        raise ValueError(f"max_force_N = {max_force_N!r} must be a finite force > 0")
    from .forward import ForwardModel

    if max_force_N is None or isinstance(vehicle, ForwardModel):
        fm = _forward_model(vehicle, v0)
        veh, ch = fm.vehicle, fm.ch
        if max_force_N is None:
            if v0 > fm.max_force_speed_mps:
                raise ValueError(f"speed_mps = {v0:g} is beyond the forward model's force table "
                                 f"(up to {fm.max_force_speed_mps:.1f} m/s on cycle '{fm.cycle.name}')")
            max_force_N = fm.max_force(v0)
    else:
        from .vehicle import load_vehicle

        veh = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
        ch = veh.chassis
    return {"vehicle": veh.name, "speed_mps": v0, "equivalent_mass_kg": float(ch.equivalent_mass_kg),
            "road_damping_Ns_per_m": float(road_damping(ch, v0)), "max_force_N": float(max_force_N)}


def driver_loop_analysis(vehicle, speed_mps: float = 15.0, kp: float = 0.3, ki: float = 0.1,
                         max_force_N: float | None = None, lag_s: float = 0.0, acceleration_mps2: float = 1.0) -> dict:
    """Linear analysis of the PI driver loop at a cruise speed (see the module docstring).

    Parameters
    ----------
    vehicle : models.Vehicle, str or models.forward.ForwardModel
        The vehicle (or a shipped name); a forward model supplies its force table.
    speed_mps : float
        Cruise speed ``v0`` of the linearisation [m/s].
    kp, ki : float
        Driver gains [pedal per m/s], [pedal per m] (``ForwardSettings.kp``, ``.ki``).
    max_force_N : float, optional
        Full-pedal force ``F_max`` at ``v0`` [N]; default: the forward model's table.
    lag_s : float
        Actuator time constant ``tau`` [s] of a lag ``1 / (tau s + 1)`` in the plant (0: none).
    acceleration_mps2 : float
        Slope ``a`` of the reference ramp for the ramp-error figures [m/s^2].

    Returns
    -------
    dict
        ``plant`` G(s), ``controller`` C(s), ``open_loop`` L = C G, ``closed_loop`` T,
        ``ramp_error`` (the error's response to the ramp, as a step response: a S(s) / s)
        (python-control transfer functions); ``characteristic_polynomial`` (coefficients,
        highest power first); ``poles`` (closed loop); ``natural_frequency_rad_s`` and
        ``damping`` of the least-damped pole (``control.damp``; 1 for real poles) and
        ``polynomial_damping`` ``(c + F Kp) / (2 sqrt(m F Ki))`` (> 1 when overdamped; no lag
        only); ``bandwidth_rad_s`` (-3 dB of T); ``gain_margin`` (inf where the phase never
        reaches -180 deg), ``phase_margin_deg``, ``gain_crossover_rad_s``,
        ``phase_crossover_rad_s`` (``control.stability_margins``); ``sensitivity_peak``
        ``sup |1 / (1 + L(jw))|`` (on a frequency grid; at least 1, its limit at high
        frequency); ``stable``; ``rise_time_s``, ``settling_time_s`` (2 %), ``overshoot_pct``
        (``control.step_info`` of T);
        ``velocity_constant_per_s`` ``K_v = lim s L(s) = F Ki / c``,
        ``ramp_error_ss_mps`` ``a / K_v`` and ``ramp_error_peak_mps``,
        ``ramp_error_peak_time_s`` (PI alone, the ramp starting from a steady cruise); and the
        inputs and plant parameters (``equivalent_mass_kg``, ``road_damping_Ns_per_m``,
        ``max_force_N``, ``speed_mps``, ``kp``, ``ki``, ``lag_s``, ``vehicle``).
    """
    import control

    for name, val in (("kp", kp), ("ki", ki), ("lag_s", lag_s)):
        if not np.isfinite(val) or val < 0:
            raise ValueError(f"{name} = {val!r} must be a finite number >= 0")
    if not ki > 0:
        raise ValueError(f"ki = {ki!r} must be > 0 (the analysis is of the PI loop)")
    if not np.isfinite(acceleration_mps2):
        raise ValueError(f"acceleration_mps2 = {acceleration_mps2!r} must be finite")
    par = plant_parameters(vehicle, speed_mps, max_force_N)
    m, c, f = par["equivalent_mass_kg"], par["road_damping_Ns_per_m"], par["max_force_N"]
    plant = control.tf([f], [m, c])
    if lag_s > 0:
        plant = plant * control.tf([1.0], [lag_s, 1.0])
    controller = control.tf([kp, ki], [1.0, 0.0])
    loop = controller * plant
    closed = control.feedback(loop, 1)
    poles = np.asarray(closed.poles())
    wn, zeta, _ = control.damp(closed, doprint=False)
    i = int(np.argmin(zeta))
    gm, pm, _, wpc, wgc, _ = control.stability_margins(loop)
    w = np.logspace(-4, 4, 4001)
    mag = np.abs(1.0 + np.asarray(loop(1j * w)).ravel())
    horizon = 15.0 / max(float(np.min(-poles.real)), 1e-3)  # 15 time constants of the slowest pole
    t_grid = np.linspace(0.0, horizon, 3001)
    info = control.step_info(closed, T=t_grid, SettlingTimeThreshold=0.02)
    # error to a ramp of slope a: E(s) = S(s) a / s^2, i.e. the step response of a S(s) / s
    ramp = acceleration_mps2 * control.feedback(1, loop) * control.tf([1.0], [1.0, 0.0])
    resp = control.step_response(ramp, T=t_grid)
    e = np.asarray(resp.outputs).ravel()
    k_peak = int(np.argmax(np.abs(e)))
    kv = f * ki / c if c > 0 else float("inf")
    char = np.asarray(closed.den[0][0], dtype=float)
    char = char / char[0] * (m * (lag_s if lag_s > 0 else 1.0))
    out = dict(par)
    out.update(kp=float(kp), ki=float(ki), lag_s=float(lag_s), acceleration_mps2=float(acceleration_mps2),
               plant=plant, controller=controller, open_loop=loop, closed_loop=closed, ramp_error=ramp,
               characteristic_polynomial=char, poles=poles, natural_frequency_rad_s=float(wn[i]),
               damping=float(zeta[i]),
               polynomial_damping=float((c + f * kp) / (2.0 * np.sqrt(m * f * ki))) if lag_s == 0 else float("nan"),
               bandwidth_rad_s=float(control.bandwidth(closed)), gain_margin=float(gm), phase_margin_deg=float(pm),
               gain_crossover_rad_s=float(wgc), phase_crossover_rad_s=float(wpc),
               sensitivity_peak=max(1.0, float(1.0 / np.min(mag))), stable=bool(np.all(poles.real < 0)),
               rise_time_s=float(info["RiseTime"]), settling_time_s=float(info["SettlingTime"]),
               overshoot_pct=float(info["Overshoot"]), velocity_constant_per_s=float(kv),
               ramp_error_ss_mps=float(acceleration_mps2 / kv), ramp_error_peak_mps=float(e[k_peak]),
               ramp_error_peak_time_s=float(t_grid[k_peak]))
    return out


def tune_driver(vehicle, bandwidth_rad_s: float = 0.5, damping: float = 0.7, speed_mps: float = 15.0,
                max_force_N: float | None = None) -> tuple[float, float]:
    """Driver gains ``(kp, ki)`` that place the closed-loop poles of the PI loop at the
    natural frequency ``bandwidth_rad_s`` and the damping ratio ``damping``.

    Matching ``m_eq s^2 + (c + F_max Kp) s + F_max Ki = m_eq (s^2 + 2 zeta w_n s + w_n^2)``:
    ``Ki = m_eq w_n^2 / F_max``, ``Kp = (2 zeta w_n m_eq - c) / F_max``. ``w_n`` (the poles'
    distance from the origin) stands for the loop's bandwidth; the -3 dB bandwidth of the
    closed loop lies somewhat above it (the PI zero), see :func:`driver_loop_analysis`.
    Plant parameters as in :func:`driver_loop_analysis` (no lag).

    Raises
    ------
    ValueError
        for a bandwidth or damping that is not a positive number, or a bandwidth so low that
        the road damping alone exceeds ``2 zeta w_n m_eq`` (it would need ``Kp < 0``).
    """
    for name, val in (("bandwidth_rad_s", bandwidth_rad_s), ("damping", damping)):
        if not np.isfinite(val) or val <= 0:
            raise ValueError(f"{name} = {val!r} must be a finite number > 0")
    par = plant_parameters(vehicle, speed_mps, max_force_N)
    m, c, f = par["equivalent_mass_kg"], par["road_damping_Ns_per_m"], par["max_force_N"]
    wn, z = float(bandwidth_rad_s), float(damping)
    kp = (2.0 * z * wn * m - c) / f
    if kp < 0:
        raise ValueError(f"bandwidth_rad_s = {wn:g} with damping = {z:g} needs kp = {kp:.4g} < 0: the road damping "
                         f"c = {c:.3g} N s/m alone gives more; ask for w_n >= {c / (2 * z * m):.3g} rad/s")
    return float(kp), float(m * wn ** 2 / f)
