"""Parallel hybrid's operating point (equations: :mod:`models.topologies.parallel`)."""

import numpy as np

from ..jit import noalloc
from . import engine as E
from . import machine as M
from .driveline import brake_power, gear_stage_in, gear_stage_out, geared_torque, stage_in, stage_out
from .limits import (
    BRAKE_RTOL,
    CONTROL_RANGE,
    DRIVELINE_OPEN,
    ENGINE_SPEED,
    ENGINE_TORQUE,
    MOTOR_SPEED,
    MOTOR_TORQUE,
    RTOL,
    TRACTION_ATOL,
    TRANSMISSION_TORQUE,
)
from .point import (
    MODE_EQUIVALENT,
    O_AUX,
    O_BRAKE,
    O_BUS,
    O_CLOSS,
    O_ELOSS,
    O_FLAGS,
    O_FUEL,
    O_GEAR,
    O_JGEAR,
    O_KIN,
    O_MLOSS,
    O_ON,
    O_PFUEL,
    O_PM,
    O_RATIO,
    O_TE,
    O_TLOSS,
    O_TM,
    O_WE,
    O_WHEEL,
    O_WM,
    equivalence_weight,
)
from .record import record
from .tables import interp

#: engine, motor records; is_cvt with ratio_min / ratio_max (CVT) or gear_ratios / n_gears
#: (manual); tx_eta, tx_drag: transmission efficiency and drag torque at its input [N m] (the
#: CVT's one value, or one per gear); tx_max: its input torque rating [N m] (inf: none);
#: final drive ratio / efficiency; engine_clutch;
#: motor_ratio (motor / shaft speed); max_regen [W]; aux electrical power [W]; the engine's
#: optimal operating line (ool_power [W] -> ool_speed [rad/s]); off_ratios: the CVT ratios
#: tried with the engine unfuelled; min_drive: per gear, the lowest shaft speed [rad/s] in
#: motion of a gear given as a control (manual); j_engine, j_motor: the engine's and the
#: motor's rotating inertia [kg m^2]; j_final: the final drive's at the wheel axle [kg m^2]
ParallelRecord = record("ParallelRecord", "engine motor is_cvt ratio_min ratio_max gear_ratios n_gears tx_eta "
                                              "tx_drag tx_max fd_ratio fd_eta engine_clutch motor_ratio max_regen aux "
                                              "ool_power ool_speed off_ratios min_drive j_engine j_motor "
                                              "j_final")


@noalloc
def operating_point(pr, w_wheel, t_wheel, dw_wheel, p_e, x, out, load):
    """The operating point at engine power ``p_e`` [W] and CVT ratio or gear ``x`` into ``out``,
    the wheels accelerating at ``dw_wheel`` [rad/s^2]; with ``load``, ``p_e`` is the engine
    load instead: the fraction (0..1) of the full-load torque at the engine's speed (manual
    gearbox only). The motor turns with the wheels where the transmission is engaged and the
    clutch does not slip, the engine where it also turns (fuelled or dragged): behind a manual
    gearbox both are accelerated with them (:func:`.driveline.geared_torque`); behind a CVT the
    ratio, not the wheels, sets their speed, and only the final drive is geared to the wheels."""
    e, m = pr.engine, pr.motor
    idle = e.idle
    flags = 0
    if p_e < 0 or (load and (p_e > 1.0 or pr.is_cvt)):
        flags |= CONTROL_RANGE
    fuelled = p_e > 0
    if pr.is_cvt:
        r = x
        if (r < pr.ratio_min * (1 - RTOL)) or (r > pr.ratio_max * (1 + RTOL)):
            flags |= CONTROL_RANGE
        gear, gsafe = -1, 0
        engaged = w_wheel > 0
    else:
        gear = 0 if x < 0 else int(x)
        if gear > pr.n_gears:
            flags |= CONTROL_RANGE
        gsafe = min(max(gear, 0), pr.n_gears)
        r = np.nan if gsafe == 0 else pr.gear_ratios[gsafe - 1]
        engaged = gsafe > 0 and w_wheel > 0
    r_eff = r if engaged else 1.0
    k_tx = 0 if pr.is_cvt else max(gsafe - 1, 0)  # the CVT's one efficiency and drag, or the gear's
    eta, drag = pr.tx_eta[k_tx], (pr.tx_drag[k_tx] if engaged else 0.0)
    w_out = w_wheel * pr.fd_ratio
    w_tx_in = w_out * r_eff
    launch = idle
    if t_wheel > TRACTION_ATOL and w_wheel > 0 and not engaged:
        flags |= DRIVELINE_OPEN
    motor_geared = engaged and not (w_tx_in < launch and fuelled)
    engine_geared = engaged and not w_tx_in < launch and (fuelled or not pr.engine_clutch)
    j_shaft = (pr.j_motor * pr.motor_ratio ** 2 if motor_geared else 0.0) + (pr.j_engine if engine_geared else 0.0)
    # a CVT's shaft turns at the speed its ratio gives it, not at a fixed ratio to the wheels: the
    # wheels' acceleration does not accelerate it (its own kinetic energy is in neither model)
    j_geared = pr.j_final + (0.0 if pr.is_cvt else j_shaft * (r_eff * pr.fd_ratio) ** 2)
    t_kin = geared_torque(j_geared, w_wheel, dw_wheel)
    t_total = t_wheel + t_kin
    t_out = stage_in(t_total, pr.fd_ratio, pr.fd_eta)
    t_s = gear_stage_in(t_out, r_eff, eta, drag) if engaged else 0.0
    if pr.is_cvt and fuelled:
        w_ool = interp(p_e, pr.ool_power, pr.ool_speed)
        w_free = w_ool if w_ool != w_ool else max(w_ool, launch)
    else:
        w_free = launch
    slip = engaged and (w_tx_in < launch) and fuelled
    if engaged and not slip:
        w_s = w_tx_in
    else:
        w_s = w_free if fuelled else w_tx_in
    if slip and t_s < 0:  # a slipping clutch passes torque from its faster (engine) side only:
        t_s = 0.0  # no braking through it, the friction brakes take the wheels' braking
    if not engaged:
        w_s = w_free if fuelled else 0.0
    dragged = (not fuelled) and (not pr.engine_clutch) and engaged and (w_tx_in >= launch)
    stopped_nc = (not fuelled) and (not pr.engine_clutch) and (not dragged)
    w_e = w_s if (fuelled or dragged) else 0.0
    if fuelled and load:
        t_e = min(p_e, 1.0) * E.max_torque(e, w_e)
    elif fuelled:
        t_e = p_e / w_e if w_e > 0 else np.nan
    else:
        t_e = 0.0
    if dragged:
        t_e = E.closed_throttle_torque(e, w_e)
    if stopped_nc:
        w_s = w_tx_in if engaged else 0.0
        if w_s > 0 and abs(t_s) > 0 and t_s > 0:
            flags |= ENGINE_SPEED
    w_m = pr.motor_ratio * w_s
    t_m_req = (t_s - t_e) / pr.motor_ratio
    regen_lim = M.regen_limit(m, w_m, pr.max_regen)
    braking = (not fuelled) and (t_m_req < 0)
    t_m_clamped = regen_lim if t_m_req < regen_lim else t_m_req
    t_m = t_m_clamped if braking else t_m_req
    if stopped_nc and not engaged:
        t_m = 0.0
    fuel = E.fuel_rate(e, w_e, t_e) if fuelled else 0.0
    if dragged and w_e < e.cutoff_speed:  # below the fuel cut-off speed the injection stays on:
        fuel = E.fuel_rate(e, w_e, t_e)  # the closed-throttle point's fuel (as in the conventional car)
    p_el = M.electric_power(m, w_m, t_m)
    p_bus = p_el + pr.aux
    t_s_eff = t_e + pr.motor_ratio * t_m if engaged else 0.0
    w_tx = w_tx_in if engaged else 0.0
    t_out_eff = gear_stage_out(t_s_eff, r_eff, eta, drag)
    t_wh_eff = stage_out(t_out_eff, pr.fd_ratio, pr.fd_eta)
    if not engaged:
        t_wh_eff = 0.0
    p_wheel = t_wheel * w_wheel
    p_brake = brake_power(t_wh_eff, t_total, w_wheel)
    p_tx_in = t_s_eff * w_tx
    p_fd_in = t_out_eff * w_out * (1.0 if engaged else 0.0)
    p_clutch = t_s_eff * (w_s - w_tx) if (engaged and not stopped_nc) else 0.0
    p_e_brake = t_e * w_e
    p_fuel = fuel * e.lhv
    bad_es, bad_et = E.violations(e, w_e, t_e)
    if fuelled and bad_et:
        flags |= ENGINE_TORQUE
    if (fuelled or dragged) and bad_es:
        flags |= ENGINE_SPEED
    bad_ms, bad_mt = M.violations(m, w_m, t_m)
    if bad_ms:
        flags |= MOTOR_SPEED
    if bad_mt:
        flags |= MOTOR_TORQUE
    if p_brake < -BRAKE_RTOL * (1.0 + abs(t_total * w_wheel)):
        flags |= MOTOR_TORQUE
    if engaged and abs(t_s_eff) > pr.tx_max * (1 + RTOL):
        flags |= TRANSMISSION_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0 if fuelled else 0.0, w_e, t_e
    out[O_WM], out[O_TM], out[O_PM], out[O_BUS] = w_m, t_m, p_el, p_bus
    out[O_GEAR] = gear if pr.is_cvt else (gear if engaged else 0)
    out[O_RATIO] = r if engaged else np.nan
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS], out[O_MLOSS] = p_wheel, p_brake, p_fuel - p_e_brake, p_el - t_m * w_m
    out[O_TLOSS] = (p_tx_in - p_fd_in) + (p_fd_in - t_wh_eff * w_wheel)
    out[O_CLOSS], out[O_AUX], out[O_PFUEL], out[O_FLAGS] = p_clutch, pr.aux + 0.0 * p_e, p_fuel, flags
    out[O_KIN], out[O_JGEAR] = t_kin * w_wheel, j_geared


@noalloc
def default_cvt_point(pr, w_wheel, t_wheel, dw_wheel, p_e, out):
    """The CVT without a ratio control: fuelled, the ratio ``w_ool(P_e) / w_out`` that puts the
    engine on its optimal operating line (clipped to the range; the largest ratio at
    standstill); unfuelled, of ``off_ratios``, the feasible one of least bus power (the first
    on ties and where none is feasible)."""
    w_out = w_wheel * pr.fd_ratio
    w_ool = interp(p_e, pr.ool_power, pr.ool_speed)
    r_on = w_ool / (w_out if w_out > 0 else np.nan)
    if r_on == r_on:
        r_on = min(max(r_on, pr.ratio_min), pr.ratio_max)
    if not (r_on - r_on == 0.0):  # not finite
        r_on = pr.ratio_max
    if not p_e <= 0:
        operating_point(pr, w_wheel, t_wheel, dw_wheel, p_e, r_on, out, False)
        return
    best, jb = np.inf, 0
    for j in range(pr.off_ratios.size):
        operating_point(pr, w_wheel, t_wheel, dw_wheel, p_e, pr.off_ratios[j], out, False)
        s = out[O_BUS] if out[O_FLAGS] == 0 else np.inf
        if s < best:
            best, jb = s, j
    operating_point(pr, w_wheel, t_wheel, dw_wheel, p_e, pr.off_ratios[jb], out, False)


@noalloc
def equivalent_cvt_point(pr, w_wheel, t_wheel, dw_wheel, p_e, s, out):
    """The CVT's ratio chosen on equivalent fuel at equivalence factor ``s`` [-]: fuelled, of
    the optimal-operating-line ratio (:func:`default_cvt_point`) and ``off_ratios``, the
    feasible one of least ``fuel + equivalence_weight(lhv, s) P_bus`` (the line's ratio on
    ties and where none is feasible); unfuelled, :func:`default_cvt_point`."""
    default_cvt_point(pr, w_wheel, t_wheel, dw_wheel, p_e, out)
    if p_e <= 0:
        return
    weight = equivalence_weight(pr.engine.lhv, s)
    best, jb = (out[O_FUEL] + weight * out[O_BUS] if out[O_FLAGS] == 0 else np.inf), -1
    for j in range(pr.off_ratios.size):
        operating_point(pr, w_wheel, t_wheel, dw_wheel, p_e, pr.off_ratios[j], out, False)
        c = out[O_FUEL] + weight * out[O_BUS] if out[O_FLAGS] == 0 else np.inf
        if c < best:
            best, jb = c, j
    if jb < 0:
        default_cvt_point(pr, w_wheel, t_wheel, dw_wheel, p_e, out)
    else:
        operating_point(pr, w_wheel, t_wheel, dw_wheel, p_e, pr.off_ratios[jb], out, False)


@noalloc
def chosen_gear_point(pr, w_wheel, t_wheel, dw_wheel, a, gear, out, load):
    """:func:`operating_point` in a gear given as a control (manual): infeasible
    (``ENGINE_SPEED``) where the shaft turns below the gear's ``min_drive`` speed while moving."""
    operating_point(pr, w_wheel, t_wheel, dw_wheel, a, gear, out, load)
    g = int(gear)
    if w_wheel > 0 and 1 <= g <= pr.n_gears and w_wheel * pr.fd_ratio * pr.gear_ratios[g - 1] < pr.min_drive[g - 1]:
        out[O_FLAGS] = float(int(out[O_FLAGS]) | ENGINE_SPEED)


@noalloc
def point(pr, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """Generic operating point: engine power ``a`` (``mode`` 0, 1) or engine load ``a``
    (``mode`` 2, 3: fraction of full-load torque, manual gearbox); ``mode`` 1 and 3: CVT
    ratio or gear ``b`` given; ``MODE_EQUIVALENT`` (CVT): the ratio chosen on equivalent fuel
    at equivalence factor ``b``; else the default CVT ratio, or the step's ``gear``."""
    if mode == MODE_EQUIVALENT and pr.is_cvt:
        equivalent_cvt_point(pr, w_wheel, t_wheel, dw_wheel, a, b, out)
    elif (mode == 1 or mode == 3) and not pr.is_cvt:
        chosen_gear_point(pr, w_wheel, t_wheel, dw_wheel, a, b, out, mode == 3)
    elif mode == 1 or mode == 3:
        operating_point(pr, w_wheel, t_wheel, dw_wheel, a, b, out, mode == 3)
    elif pr.is_cvt and mode == 0:
        default_cvt_point(pr, w_wheel, t_wheel, dw_wheel, a, out)
    else:
        operating_point(pr, w_wheel, t_wheel, dw_wheel, a, float(gear), out, mode == 2)
