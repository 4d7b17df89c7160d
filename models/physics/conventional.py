"""Conventional car's operating point (equations: :mod:`models.topologies.conventional`)."""

import numpy as np

from ..jit import noalloc
from . import engine as E
from .driveline import brake_power, gear_stage_in, gear_stage_out, geared_torque, stage_in, stage_out
from .limits import BRAKE_RTOL, CONTROL_RANGE, DRIVELINE_OPEN, ENGINE_SPEED, ENGINE_TORQUE, TRACTION_ATOL
from .point import (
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
    O_ON,
    O_PFUEL,
    O_RATIO,
    O_TE,
    O_TLOSS,
    O_WE,
    O_WHEEL,
)
from .record import record

#: engine: EngineRecord; gear_ratios, gb_eta, gb_drag (gears 1..n: ratio, efficiency, drag
#: torque at the input [N m]), n_gears; final drive ratio / efficiency; aux: mechanical
#: auxiliary power [W]; j_engine: the engine's rotating inertia [kg m^2]; j_final: the final
#: drive's at the wheel axle [kg m^2]
ConventionalRecord = record("ConventionalRecord", "engine gear_ratios n_gears fd_ratio fd_eta gb_eta gb_drag aux "
                                                  "j_engine j_final")


@noalloc
def operating_point(c, w_wheel, t_wheel, dw_wheel, gear_in, out):
    """The operating point in gear ``gear_in`` (0: neutral) into ``out``, the wheels
    accelerating at ``dw_wheel`` [rad/s^2]: an engine turning with them (gear engaged, clutch
    closed) is accelerated too (:func:`.driveline.geared_torque`)."""
    e = c.engine
    gear = 0 if gear_in < 0 else gear_in
    bad_gear = gear < 0 or gear > c.n_gears
    g_safe = min(max(gear, 0), c.n_gears)
    ratio = np.nan if g_safe == 0 else c.gear_ratios[g_safe - 1]
    engaged = g_safe > 0 and w_wheel > 0
    r = ratio if engaged else 1.0
    eta = c.gb_eta[g_safe - 1] if engaged else 1.0
    drag = c.gb_drag[g_safe - 1] if engaged else 0.0
    w_fd_in = w_wheel * c.fd_ratio
    w_gb = w_fd_in * r
    j_geared = c.j_final + (c.j_engine * (r * c.fd_ratio) ** 2 if (engaged and not w_gb < e.idle) else 0.0)
    t_kin = geared_torque(j_geared, w_wheel, dw_wheel)
    t_total = t_wheel + t_kin
    t_fd_in = stage_in(t_total, c.fd_ratio, c.fd_eta)
    t_gb = gear_stage_in(t_fd_in, r, eta, drag)
    driving = t_gb > 0
    below_idle = w_gb < e.idle
    open_clutch = (not engaged) or (below_idle and not driving)
    slip = engaged and below_idle and driving
    w_e = e.idle if (open_clutch or slip) else w_gb
    if open_clutch:
        t_gb = 0.0
    t_aux = c.aux / w_e
    t_e_req = t_gb + t_aux
    t_ct = E.closed_throttle_torque(e, w_e)
    dragged = t_e_req < t_ct
    t_e = t_ct if dragged else t_e_req
    fuel = E.fuel_rate(e, w_e, t_e)
    if dragged and w_e >= e.cutoff_speed:
        fuel = 0.0
    t_gb_eff = t_e - t_aux
    t_fd_eff = gear_stage_out(t_gb_eff, r, eta, drag)
    t_wheel_eff = stage_out(t_fd_eff, c.fd_ratio, c.fd_eta)
    if open_clutch:
        t_wheel_eff = 0.0
    brake_torque = t_total - t_wheel_eff
    p_wheel = t_wheel * w_wheel
    p_brake = brake_power(t_wheel_eff, t_total, w_wheel)
    p_gb_in = 0.0 if open_clutch else t_gb_eff * w_gb
    p_fd_in = 0.0 if open_clutch else t_fd_eff * w_fd_in
    p_wheel_drv = t_wheel_eff * w_wheel
    p_clutch = t_gb_eff * (w_e - w_gb) if slip else 0.0
    p_e = t_e * w_e
    p_fuel = fuel * e.lhv
    bad_speed, bad_torque = E.violations(e, w_e, t_e)
    flags = 0
    if bad_torque:
        flags |= ENGINE_TORQUE
    if bad_speed:
        flags |= ENGINE_SPEED
    if bad_gear:
        flags |= CONTROL_RANGE
    if t_wheel > TRACTION_ATOL and w_wheel > 0 and not engaged:
        flags |= DRIVELINE_OPEN
    if brake_torque > BRAKE_RTOL * (1 + abs(t_total)):
        flags |= ENGINE_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0, w_e, t_e
    out[O_BUS] = 0.0
    out[O_GEAR] = g_safe if engaged else 0
    out[O_RATIO] = ratio if engaged else np.nan
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS] = p_wheel, p_brake, p_fuel - p_e
    out[O_TLOSS] = (p_gb_in - p_fd_in) + (p_fd_in - p_wheel_drv)
    out[O_CLOSS], out[O_AUX], out[O_PFUEL], out[O_FLAGS] = p_clutch, c.aux + 0.0 * p_e, p_fuel, flags
    out[O_KIN], out[O_JGEAR] = t_kin * w_wheel, j_geared


@noalloc
def point(c, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """The generic operating point (:func:`models.physics.evaluate.operating_point`): the gear."""
    operating_point(c, w_wheel, t_wheel, dw_wheel, gear, out)
