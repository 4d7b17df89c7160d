"""Series hybrid's operating point (equations: :mod:`models.topologies.series`)."""

from ..jit import noalloc, point_loop
from . import engine as E
from . import machine as M
from .driveline import brake_power, geared_torque, stage_in, stage_out
from .limits import (
    CONTROL_RANGE,
    ENGINE_SPEED,
    ENGINE_TORQUE,
    GENERATOR_SPEED,
    GENERATOR_TORQUE,
    MOTOR_SPEED,
    MOTOR_TORQUE,
    RTOL,
)
from .point import (
    O_AUX,
    O_BRAKE,
    O_BUS,
    O_ELOSS,
    O_FLAGS,
    O_FUEL,
    O_GEAR,
    O_GLOSS,
    O_JGEAR,
    O_KIN,
    O_MLOSS,
    O_ON,
    O_PFUEL,
    O_PG,
    O_PM,
    O_RATIO,
    O_TE,
    O_TG,
    O_TLOSS,
    O_TM,
    O_WE,
    O_WG,
    O_WHEEL,
    O_WM,
)
from .record import record
from .tables import interp

#: engine, motor, generator records; reduction ratio and efficiency; max_regen [W]; aux
#: electrical power [W]; the genset operating line (power [W] -> engine speed [rad/s],
#: torque [N m]) and its largest power [W]; j_motor: the traction motor's rotating inertia,
#: j_final: the final drive's at the wheel axle [kg m^2]
SeriesRecord = record("SeriesRecord", "engine motor generator red_ratio red_eta max_regen aux line_power "
                                          "line_speed line_torque line_max_power j_motor j_final")

#: fixed-point iterations for the engine torque that gives the genset power asked
GENSET_ITERATIONS = 6


@noalloc
def genset_torque(g, w, p, t):
    """Engine torque [N m] at speed ``w`` [rad/s] that makes the genset deliver ``p`` [W] to the
    bus, ``p = T w - P_loss,g(w, -T)``: fixed-point iterations from ``t``."""
    for _ in range(GENSET_ITERATIONS):
        t = (p + M.loss(g, w, -t)) / w
    return t


@noalloc
def genset_torque_loop(g, w, p, t, out):
    for k in range(out.size):
        out[k] = genset_torque(g, w[k], p[k], t[k])


@noalloc
def genset(s, p, w_e_in, t_e_in, explicit):
    """The genset at its command: ``(on, w_e, t_e, fuel [g/s], P_gen [W] to the bus, flags)``
    for genset power ``p`` on its operating line, or with ``explicit`` the engine point
    ``(w_e_in, t_e_in)``; ``flags``: its control-range and engine/generator limit bits.
    Independent of the step (what :func:`points_tabled` tabulates)."""
    e, g = s.engine, s.generator
    flags = 0
    if explicit:
        on = (w_e_in > 0) and (t_e_in > 0)
        w_e = w_e_in if on else 0.0
        t_e = t_e_in if on else 0.0
    else:
        on = p > 0
        if (p < 0) or (p > s.line_max_power * (1 + RTOL)):
            flags = CONTROL_RANGE
        w_e = interp(p, s.line_power, s.line_speed) if on else 0.0
        t_e = interp(p, s.line_power, s.line_torque) if on else 0.0
        t_e = genset_torque(g, w_e, p, t_e) if on else 0.0
    fuel = E.fuel_rate(e, w_e, t_e) if on else 0.0
    p_gen = -M.electric_power(g, w_e, -t_e) if on else 0.0
    bad_es, bad_et = E.violations(e, w_e, t_e)
    bad_gs, bad_gt = M.violations(g, w_e, -t_e)
    if on and bad_es:
        flags |= ENGINE_SPEED
    if on and bad_et:
        flags |= ENGINE_TORQUE
    if on and bad_gs:
        flags |= GENERATOR_SPEED
    if on and bad_gt:
        flags |= GENERATOR_TORQUE
    return on, w_e, t_e, fuel, p_gen, flags


@noalloc
def operating_point_with(s, w_wheel, t_wheel, dw_wheel, on, w_e, t_e, fuel, p_gen, flags, out):
    """The operating point with the genset at ``(on, w_e, t_e, fuel, p_gen, flags)``
    (:func:`genset`): the traction motor at the step, into ``out``, the wheels accelerating
    at ``dw_wheel`` [rad/s^2] and the motor with them (:func:`.driveline.geared_torque`; the
    genset turns free of the wheels)."""
    e, m = s.engine, s.motor
    w_m = w_wheel * s.red_ratio
    j_geared = s.j_final + s.j_motor * s.red_ratio ** 2
    t_kin = geared_torque(j_geared, w_wheel, dw_wheel)
    t_total = t_wheel + t_kin
    t_m_req = stage_in(t_total, s.red_ratio, s.red_eta)
    # braking: the motor's regenerative shaft power within what the battery accepts less what
    # the genset (and the auxiliaries, net) already put on the bus; the friction brakes take the rest
    lim = M.regen_limit(m, w_m, M.regen_room(s.max_regen, s.aux - p_gen))
    t_m = lim if t_m_req < lim else t_m_req
    if not w_m > 0:
        t_m = t_m_req if t_m_req > 0 else 0.0
    p_m = M.electric_power(m, w_m, t_m)
    p_bus = p_m - p_gen + s.aux
    t_wh_eff = stage_out(t_m, s.red_ratio, s.red_eta)
    p_wheel = t_wheel * w_wheel
    p_brake = brake_power(t_wh_eff, t_total, w_wheel)
    p_fuel = fuel * e.lhv
    p_e = t_e * w_e
    bad_ms, bad_mt = M.violations(m, w_m, t_m)
    if bad_ms:
        flags |= MOTOR_SPEED
    if bad_mt:
        flags |= MOTOR_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0 if on else 0.0, w_e, t_e
    out[O_WM], out[O_TM], out[O_PM] = w_m, t_m, p_m
    out[O_WG], out[O_TG], out[O_PG], out[O_BUS] = w_e, -t_e, -p_gen, p_bus
    out[O_GEAR], out[O_RATIO] = -1.0, s.red_ratio
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS], out[O_MLOSS] = p_wheel, p_brake, p_fuel - p_e, p_m - t_m * w_m
    out[O_GLOSS], out[O_TLOSS] = p_e - p_gen, t_m * w_m - t_wh_eff * w_wheel
    out[O_AUX], out[O_PFUEL], out[O_FLAGS] = s.aux + 0.0 * p_e, p_fuel, flags
    out[O_KIN], out[O_JGEAR] = t_kin * w_wheel, j_geared


@noalloc
def operating_point(s, w_wheel, t_wheel, dw_wheel, p, w_e_in, t_e_in, explicit, out):
    """Genset power ``p`` on its operating line, or with ``explicit`` the engine point
    ``(w_e_in, t_e_in)``, into ``out``."""
    on, w_e, t_e, fuel, p_gen, flags = genset(s, p, w_e_in, t_e_in, explicit)
    operating_point_with(s, w_wheel, t_wheel, dw_wheel, on, w_e, t_e, fuel, p_gen, flags, out)


@noalloc
def genset_table(s, powers, on, w_e, t_e, fuel, p_gen, flags):
    """:func:`genset` on its operating line at each power of ``powers``."""
    for j in range(powers.size):
        on[j], w_e[j], t_e[j], fuel[j], p_gen[j], flags[j] = genset(s, powers[j], 0.0, 0.0, False)


@point_loop
def points_tabled(s, w_wheel, t_wheel, dw_wheel, power_index, on, w_e, t_e, fuel, p_gen, flags, out):
    """The operating point on the genset's line at every point of the flat arrays, the
    genset of point ``k`` being row ``power_index[k]`` of the :func:`genset_table` (a grid
    evaluation has few distinct powers)."""
    for k in range(w_wheel.size):
        j = power_index[k]
        operating_point_with(s, w_wheel[k], t_wheel[k], dw_wheel[k], on[j], w_e[j], t_e[j], fuel[j], p_gen[j], flags[j],
                             out[k])


@noalloc
def point(s, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """Generic operating point: ``a`` the genset power, or (``mode`` 1) the engine speed
    ``a`` and torque ``b``."""
    operating_point(s, w_wheel, t_wheel, dw_wheel, a, a, b, mode == 1, out)
