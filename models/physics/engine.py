"""Engine: fuel rate from the map, torque limits, speed range (see
:class:`models.components.engine.Engine` for the model and its data).

* ``mdot_f = max(F(w, T), 0)`` [g/s]: bilinear in the fuel map, extended below its lowest
  torque by the Willans line (the record holds the extended map); NaN stays NaN.
* Full load ``T_max(w)`` and closed throttle ``T_ct(w)`` [N m]: linear in the curves.
* Fuelled operation needs ``w_min (1 - RTOL) <= w <= w_max (1 + RTOL)`` and
  ``T <= T_max(w) + ENGINE_TORQUE_ATOL``.
"""

from ..jit import noalloc
from .limits import ENGINE_TORQUE_ATOL, RTOL
from .record import record
from .tables import interp, map2d

#: fuel_map: MapRecord [g/s] over speed [rad/s] x torque [N m] (Willans-extended);
#: curve_speed, max_torque, ct_torque: full-load and closed-throttle curves [rad/s], [N m];
#: idle, min_speed, max_speed, cutoff_speed [rad/s]; lhv [J/g]
EngineRecord = record("EngineRecord", "fuel_map curve_speed max_torque ct_torque idle min_speed max_speed "
                                          "cutoff_speed lhv")


@noalloc
def fuel_rate(e, w, t):
    """Fuel rate [g/s] of the fuelled engine at speed ``w`` [rad/s] and torque ``t`` [N m]."""
    v = map2d(e.fuel_map, w, t)
    return v if v != v else max(v, 0.0)


@noalloc
def max_torque(e, w):
    """Full-load torque [N m] at ``w`` [rad/s]."""
    return interp(w, e.curve_speed, e.max_torque)


@noalloc
def closed_throttle_torque(e, w):
    """Drag torque of the unfuelled engine [N m] (<= 0) at ``w`` [rad/s]."""
    return interp(w, e.curve_speed, e.ct_torque)


@noalloc
def violations(e, w, t):
    """``(speed outside the range, torque above full load)`` of a fuelled point."""
    bad_speed = (w < e.min_speed * (1 - RTOL)) or (w > e.max_speed * (1 + RTOL))
    bad_torque = t > max_torque(e, w) + ENGINE_TORQUE_ATOL
    return bad_speed, bad_torque


@noalloc
def fuel_rate_loop(e, w, t, out):
    for k in range(out.size):
        out[k] = fuel_rate(e, w[k], t[k])


@noalloc
def max_torque_loop(e, w, out):
    for k in range(out.size):
        out[k] = max_torque(e, w[k])


@noalloc
def closed_throttle_torque_loop(e, w, out):
    for k in range(out.size):
        out[k] = closed_throttle_torque(e, w[k])


@noalloc
def violations_loop(e, w, t, bad_speed, bad_torque):
    for k in range(w.size):
        bad_speed[k], bad_torque[k] = violations(e, w[k], t[k])
