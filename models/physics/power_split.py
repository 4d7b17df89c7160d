"""Power-split hybrid's operating point (equations: :mod:`models.topologies.power_split`).

The engine speed of a fuelled point without an engine speed given: among the candidate
speeds, the one of least cost ``fuel + w P_bus`` among the feasible ones (the first on equal
cost), or the first candidate where none is feasible; ``w`` [g/J] is
:func:`.point.equivalence_weight` of the equivalence factor ``s`` (mode
``MODE_EQUIVALENT``, ``b = s``), or the tie-breaker alone (mode 0: the least-fuel speed). The
candidates are visited by increasing fuel (which depends on the engine power and speed
alone) and the search stops once no further candidate can cost as little (its cost is at
least ``fuel + w P_bus,floor``, ``P_bus,floor`` a bound below the bus power of any feasible
point at the step and engine power, :func:`bus_floor`, ``w >= 0``).
"""

import numpy as np

from ..jit import njit, noalloc, point_loop
from . import engine as E
from . import machine as M
from .driveline import brake_power, geared_torque, stage_in, stage_out
from .limits import (
    BRAKE_RTOL,
    CONTROL_RANGE,
    ENGINE_SPEED,
    ENGINE_TORQUE,
    GENERATOR_SPEED,
    GENERATOR_TORQUE,
    MOTOR_SPEED,
    MOTOR_TORQUE,
)
from .point import (
    MODE_EQUIVALENT,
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
    equivalence_weight,
)
from .record import record

#: relative margin for the rounding of the cost sums (far above 1 ulp)
COST_ROUNDING = 1e-12

#: engine, motor (MG2), generator (MG1) records; sun / ring teeth; final drive ratio and
#: efficiency; max_regen [W]; aux electrical power [W]; bus_floor: no feasible point draws
#: less from the bus [W]; speed_candidates: engine speeds of the least-fuel search [rad/s];
#: j_motor: MG2's rotating inertia, j_final: the final drive's at the wheel axle [kg m^2]
PowerSplitRecord = record("PowerSplitRecord", "engine motor generator sun ring fd_ratio fd_eta max_regen aux "
                                                  "bus_floor speed_candidates j_motor j_final")


@noalloc
def geared_inertia(ps):
    """Inertia turning with the wheels [kg m^2] at the wheel axle: MG2 on the ring gear and
    the final drive (the engine and MG1 are the planetary gear's second degree of freedom)."""
    return ps.j_final + ps.j_motor * ps.fd_ratio ** 2


@noalloc
def sun_speed(ps, w_e, w_r):
    """MG1 (sun) speed [rad/s] by Willis: ``((Ns + Nr) w_e - Nr w_r) / Ns``."""
    return ((ps.sun + ps.ring) * w_e - ps.ring * w_r) / ps.sun


@noalloc
def operating_point(ps, w_wheel, t_wheel, dw_wheel, p_e, w_e_on, w_e_off, out):
    """The operating point at engine power ``p_e`` [W] and fuelled engine speed ``w_e_on``
    into ``out``; ``w_e_off``: the unfuelled engine's speed (NaN: the default, at rest or
    spun just fast enough to keep MG1 within its speed range). The wheels accelerate at
    ``dw_wheel`` [rad/s^2] and MG2 on the ring gear with them (:func:`.driveline.geared_torque`;
    the engine and MG1 are the planetary gear's second degree of freedom, not geared to the
    wheels)."""
    e, m, g = ps.engine, ps.motor, ps.generator
    ns, nr = ps.sun, ps.ring
    on = p_e > 0
    w_r = w_wheel * ps.fd_ratio
    w_spin0 = (nr * w_r + ns * g.min_speed) / (ns + nr)
    w_spin = w_spin0 if w_spin0 != w_spin0 else max(0.0, w_spin0)
    w_off = w_spin if w_e_off != w_e_off else w_e_off
    spun = (not on) and (w_off > 0)
    w_e = w_e_on if on else w_off
    if on:
        t_e = p_e / w_e if w_e > 0 else np.nan
    else:
        t_e = E.closed_throttle_torque(e, w_off) if spun else 0.0
    t_kin = geared_torque(geared_inertia(ps), w_wheel, dw_wheel)
    t_total = t_wheel + t_kin
    t_r_req = stage_in(t_total, ps.fd_ratio, ps.fd_eta)
    t_sun = t_e * ns / (ns + nr)
    t_ring = t_e * nr / (ns + nr)
    t_g = -t_sun
    w_g = sun_speed(ps, w_e, w_r)
    t_m_req = t_r_req - t_ring
    p_g = M.electric_power(g, w_g, t_g)
    # braking: MG2's regenerative shaft power within what the battery accepts less what MG1
    # (holding a spun, unfuelled engine) and the auxiliaries already put on the bus
    lim = M.regen_limit(m, w_r, M.regen_room(ps.max_regen, p_g + ps.aux))
    braking = (not on) and (t_m_req < 0)
    t_m_cl = lim if t_m_req < lim else t_m_req
    t_m = t_m_cl if braking else t_m_req
    if (w_r <= 0) and (t_m < 0):
        t_m = 0.0
    fuel = E.fuel_rate(e, w_e, t_e) if on else 0.0
    p_m = M.electric_power(m, w_r, t_m)
    p_bus = p_g + p_m + ps.aux
    t_r_eff = t_ring + t_m
    t_wh_eff = stage_out(t_r_eff, ps.fd_ratio, ps.fd_eta)
    p_wheel = t_wheel * w_wheel
    p_brake = brake_power(t_wh_eff, t_total, w_wheel)
    p_fuel = fuel * e.lhv
    p_e_b = t_e * w_e
    bad_es, bad_et = E.violations(e, w_e, t_e)
    bad_gs, bad_gt = M.violations(g, w_g, t_g)
    bad_ms, bad_mt = M.violations(m, w_r, t_m)
    flags = 0
    if p_e < 0:
        flags |= CONTROL_RANGE
    if (on and bad_es) or (spun and (w_e > e.max_speed)):
        flags |= ENGINE_SPEED
    if on and bad_et:
        flags |= ENGINE_TORQUE
    if bad_gs:
        flags |= GENERATOR_SPEED
    if bad_gt:
        flags |= GENERATOR_TORQUE
    if bad_ms:
        flags |= MOTOR_SPEED
    if bad_mt:
        flags |= MOTOR_TORQUE
    if p_brake < -BRAKE_RTOL * (1.0 + abs(t_total * w_wheel)):
        flags |= MOTOR_TORQUE
    out[:] = 0.0
    out[O_FUEL], out[O_ON], out[O_WE], out[O_TE] = fuel, 1.0 if on else 0.0, w_e, t_e
    out[O_WM], out[O_TM], out[O_PM] = w_r, t_m, p_m
    out[O_WG], out[O_TG], out[O_PG], out[O_BUS] = w_g, t_g, p_g, p_bus
    out[O_GEAR], out[O_RATIO] = -1.0, np.nan
    out[O_WHEEL], out[O_BRAKE], out[O_ELOSS], out[O_MLOSS] = p_wheel, p_brake, p_fuel - p_e_b, p_m - t_m * w_r
    out[O_GLOSS], out[O_TLOSS] = p_g - t_g * w_g, t_r_eff * w_r - t_wh_eff * w_wheel
    out[O_AUX], out[O_PFUEL], out[O_FLAGS] = ps.aux + 0.0 * p_e, p_fuel, flags
    out[O_KIN], out[O_JGEAR] = t_kin * w_wheel, geared_inertia(ps)


@noalloc
def candidates(ps, p_e, fuel, order, ok):
    """Per candidate speed at a fuelled power ``p_e``: the fuel rate ``F(w_k, p_e / w_k)``
    into ``fuel``, the candidates by increasing fuel (stable) into ``order``, and into ``ok``
    whether the engine's speed range and full load allow it."""
    cand = ps.speed_candidates
    n = cand.size
    for k in range(n):
        t_e = p_e / cand[k]
        fuel[k] = E.fuel_rate(ps.engine, cand[k], t_e)
        bad_s, bad_t = E.violations(ps.engine, cand[k], t_e)
        ok[k] = not (bad_s or bad_t)
        order[k] = k
    for a in range(1, n):  # insertion sort by fuel (stable)
        k = order[a]
        b = a - 1
        while b >= 0 and fuel[order[b]] > fuel[k]:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = k


@noalloc
def bus_floor(ps, w_r, t_r_req, p_e):
    """A bound [W] below the bus power of every feasible point of a fuelled engine power
    ``p_e`` [W] at ring speed ``w_r`` [rad/s] and ring torque demand ``t_r_req`` [N m],
    whatever the engine speed: the machines' mechanical powers add up to
    ``t_r_req w_r - p_e`` (the planetary's power balance, Willis) and each machine's
    electrical power is at least its mechanical power (losses >= 0), so
    ``P_bus >= t_r_req w_r - p_e + P_aux``; with the record's constant bound where the ring
    turns backwards (MG2's torque is then cut to 0 at standstill, which can lower its power)."""
    if w_r >= 0:
        return max(ps.bus_floor, t_r_req * w_r - p_e + ps.aux)
    return ps.bus_floor


@noalloc
def least_cost_point(ps, w_wheel, t_wheel, dw_wheel, p_e, fuel, order, ok, weight, out):
    """The operating point at the least-cost candidate speed (module docstring; ``weight``
    [g/J] >= 0 on the bus power) into ``out``; ``fuel``, ``order``, ``ok`` from
    :func:`candidates` at the same power."""
    cand = ps.speed_candidates
    w_r = w_wheel * ps.fd_ratio
    t_total = t_wheel + geared_torque(geared_inertia(ps), w_wheel, dw_wheel)
    floor = bus_floor(ps, w_r, stage_in(t_total, ps.fd_ratio, ps.fd_eta), p_e)
    best, kb, last = np.inf, 0, -1
    if not M.speed_violated(ps.motor, w_r):  # else every candidate is infeasible (MG2 speed): the first
        for a in range(cand.size):
            k = order[a]
            if best < np.inf and fuel[k] + weight * floor > best + COST_ROUNDING * (1.0 + abs(best)):
                break  # this and every later candidate costs more than the best
            if not ok[k]:
                continue
            if M.speed_violated(ps.generator, sun_speed(ps, cand[k], w_r)):
                continue  # MG1 out of its speed range: infeasible
            operating_point(ps, w_wheel, t_wheel, dw_wheel, p_e, cand[k], np.nan, out)
            last = k
            c = out[O_FUEL] + weight * out[O_BUS] if out[O_FLAGS] == 0 else np.inf
            if c < best or (c == best and k < kb):
                best, kb = c, k
    if last != kb:  # (``out`` holds the last candidate evaluated)
        operating_point(ps, w_wheel, t_wheel, dw_wheel, p_e, cand[kb], np.nan, out)


@noalloc
def point_tabled(ps, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out):
    """:func:`point` with the candidate tables of engine power ``a`` given (:func:`prepare`)."""
    cand = ps.speed_candidates
    if mode == 1:
        operating_point(ps, w_wheel, t_wheel, dw_wheel, a, b, b, out)
    elif not a > 0:  # unfuelled: the candidate does not matter, the first
        operating_point(ps, w_wheel, t_wheel, dw_wheel, a, cand[0], np.nan, out)
    else:
        weight = equivalence_weight(ps.engine.lhv, b if mode == MODE_EQUIVALENT else 0.0)
        least_cost_point(ps, w_wheel, t_wheel, dw_wheel, a, fuel, order, ok, weight, out)


@noalloc
def prepare(ps, a, fuel, order, ok):
    """The candidate tables (:func:`candidates`) of engine power ``a`` where it is fuelled."""
    if a > 0:
        candidates(ps, a, fuel, order, ok)


def table_width(ps) -> int:
    """Entries per row of the candidate tables: one per candidate speed."""
    return int(ps.speed_candidates.size)


@njit  # allocates the candidate tables
def point(ps, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """Generic operating point: engine power ``a``; ``mode`` 1: at engine speed ``b`` (also
    the unfuelled engine's, held by MG1); ``MODE_EQUIVALENT``: at the least-cost candidate
    speed at equivalence factor ``b``; else at the least-fuel candidate speed."""
    n = ps.speed_candidates.size
    fuel, order, ok = np.empty(n), np.empty(n, np.int64), np.empty(n, np.bool_)
    if mode != 1:
        prepare(ps, a, fuel, order, ok)
    point_tabled(ps, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out)


@noalloc
def candidate_tables(ps, powers, fuel, order, ok):
    """:func:`candidates` for each power of a fixed grid (rows)."""
    for j in range(powers.size):
        if powers[j] > 0:
            candidates(ps, powers[j], fuel[j], order[j], ok[j])


@noalloc
def row(ps, w_wheel, t_wheel, dw_wheel, powers, fuel, order, ok, out):
    """The default operating point at each power of ``powers`` at one step, with the
    candidate tables of :func:`candidate_tables` for the same powers."""
    cand = ps.speed_candidates
    for j in range(powers.size):
        if powers[j] > 0:
            least_cost_point(ps, w_wheel, t_wheel, dw_wheel, powers[j], fuel[j], order[j], ok[j],
                             equivalence_weight(ps.engine.lhv, 0.0), out[j])
        else:
            operating_point(ps, w_wheel, t_wheel, dw_wheel, powers[j], cand[0], np.nan, out[j])


@point_loop
def points_tabled(ps, w_wheel, t_wheel, dw_wheel, power_index, powers, s, fuel, order, ok, out):
    """The operating point at the least-cost speed at every point of the flat arrays, the
    engine power of point ``k`` being ``powers[power_index[k]]``, its equivalence factor
    ``s[k]`` [-] (0: the least-fuel speed), with the candidate tables of :func:`candidate_tables` for ``powers``
    (a grid evaluation has few distinct powers)."""
    cand = ps.speed_candidates
    for k in range(w_wheel.size):
        j = power_index[k]
        if powers[j] > 0:
            weight = equivalence_weight(ps.engine.lhv, s[k])
            least_cost_point(ps, w_wheel[k], t_wheel[k], dw_wheel[k], powers[j], fuel[j], order[j], ok[j], weight,
                             out[k])
        else:
            operating_point(ps, w_wheel[k], t_wheel[k], dw_wheel[k], powers[j], cand[0], np.nan, out[k])
