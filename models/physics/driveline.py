"""Gear stages: torque through a stage of ratio ``r`` (input speed / output speed) and
efficiency ``eta``, the loss always >= 0:

    T_in  = T_out / (r eta)  if T_out >= 0 (power to the wheels),  T_out eta / r  otherwise
    T_out = T_in r eta       if T_in >= 0,                         T_in r / eta   otherwise

Friction brakes at the wheels: ``P_brake = (T_delivered - T_wheel) w_wheel`` [W], >= 0 where the
drivetrain delivers more wheel torque than the cycle asks (:func:`brake_power`). A share
``beta`` of a braking wheel torque ``T_wheel < 0`` may go to the friction brakes before the
drivetrain (:func:`brake_split`): the drivetrain then works at ``(1 - beta) T_wheel`` and the
brakes take ``-beta T_wheel w_wheel`` [W] more; of the geared parts' braking torque ``J dw/dt``
(:func:`geared_torque`) they take the same share (:func:`book_brake_share`).
"""
from ..jit import noalloc
from .limits import BRAKE_ROUNDOFF
from .point import O_BRAKE, O_JGEAR, O_KIN, O_WHEEL


@noalloc
def stage_in(t_out, ratio, eta):
    """Input torque [N m] of a stage delivering ``t_out`` [N m]."""
    return t_out / (ratio * eta) if t_out >= 0 else t_out * eta / ratio


@noalloc
def stage_out(t_in, ratio, eta):
    """Output torque [N m] of a stage driven with ``t_in`` [N m]."""
    return t_in * ratio * eta if t_in >= 0 else t_in * ratio / eta


@noalloc
def gear_stage_in(t_out, ratio, eta, drag):
    """Input torque [N m] of a gear delivering ``t_out`` with the drag torque ``drag`` >= 0
    at its input (:class:`models.components.transmission.Gearbox`)."""
    return stage_in(t_out, ratio, eta) + drag


@noalloc
def gear_stage_out(t_in, ratio, eta, drag):
    """Output torque [N m] of a gear driven with ``t_in``, its drag ``drag`` taken first."""
    return stage_out(t_in - drag, ratio, eta)


@noalloc
def stage_in_array(t_out, ratio, eta, out):
    for k in range(out.size):
        out[k] = stage_in(t_out[k], ratio[k], eta[k])


@noalloc
def stage_out_array(t_in, ratio, eta, out):
    for k in range(out.size):
        out[k] = stage_out(t_in[k], ratio[k], eta[k])


@noalloc
def brake_power(t_delivered, t_wheel, w_wheel):
    """Friction-brake power [W] when the drivetrain delivers ``t_delivered`` [N m] at the
    wheels that ask ``t_wheel`` [N m] at ``w_wheel`` [rad/s]: round-off below zero (within
    ``BRAKE_ROUNDOFF`` of the wheel power) is 0; a real shortfall stays negative, for the
    caller's feasibility flag."""
    p = (t_delivered - t_wheel) * w_wheel
    return 0.0 if -BRAKE_ROUNDOFF * (1.0 + abs(t_wheel * w_wheel)) <= p < 0.0 else p


@noalloc
def geared_torque(j_axle, w_wheel, dw_wheel):
    """Wheel torque [N m] that accelerates the parts geared to the wheels, ``J dw/dt``: ``J``
    [kg m^2] their inertia referred to the wheel axle (``sum J_i r_i^2``, ``r_i`` part speed
    / wheel speed), ``dw_wheel`` the wheels' angular acceleration [rad/s^2]; 0 at rest
    (``w_wheel`` = 0, no part turns with the wheels). The powertrain delivers it on top of
    the vehicle's wheel torque, through the same gears and losses (the forward model's
    ``rotating_inertia``: the same inertia as an equivalent mass ``J / r_wheel^2``)."""
    return j_axle * dw_wheel if w_wheel > 0 else 0.0


@noalloc
def brake_split(t_wheel, w_wheel, share):
    """``(drivetrain torque [N m], extra friction-brake power [W])`` when the friction brakes
    take the share ``share`` in [0, 1] of a braking wheel torque ``t_wheel < 0`` at
    ``w_wheel`` [rad/s] (module docstring); a driving torque is left alone."""
    if t_wheel < 0 and share != 0:
        return (1.0 - share) * t_wheel, -share * t_wheel * w_wheel
    return t_wheel, 0.0


@noalloc
def brake_kept(t_wheel, share):
    """The fraction of a braking wheel torque ``t_wheel < 0`` the drivetrain keeps when the
    friction brakes take the share ``share`` (1 where the wheels do not brake)."""
    return 1.0 - share if (t_wheel < 0 and share != 0) else 1.0


@noalloc
def book_brake_share(row, t_wheel, w_wheel, dw_wheel, extra):
    """Book a friction-brake share in an operating point's ``row`` evaluated at the
    drivetrain's torque of :func:`brake_split` and the wheels' angular acceleration
    ``dw_wheel`` scaled by the same :func:`brake_kept`: the wheel power of the wheels' torque
    ``t_wheel w_wheel``, the geared parts' whole kinetic power ``J w dw``, the brakes'
    ``extra`` [W] and their share of that kinetic power added to the friction-brake power."""
    if extra != 0.0:
        row[O_WHEEL] = t_wheel * w_wheel
        kin = geared_torque(row[O_JGEAR], w_wheel, dw_wheel) * w_wheel
        row[O_BRAKE] += extra + row[O_KIN] - kin
        row[O_KIN] = kin


@noalloc
def brake_kept_loop(t_wheel, share, out):
    """:func:`brake_kept` at every point of the flat arrays."""
    for k in range(out.size):
        out[k] = brake_kept(t_wheel[k], share[k])


@noalloc
def book_brake_share_loop(rows, t_wheel, w_wheel, dw_wheel, extra):
    """:func:`book_brake_share` in every row of ``rows`` (one per point of the flat arrays)."""
    for k in range(rows.shape[0]):
        book_brake_share(rows[k], t_wheel[k], w_wheel[k], dw_wheel[k], extra[k])


@noalloc
def brake_split_loop(t_wheel, w_wheel, share, t_out, extra_out):
    """:func:`brake_split` at every point of the flat arrays."""
    for k in range(t_out.size):
        t_out[k], extra_out[k] = brake_split(t_wheel[k], w_wheel[k], share[k])
