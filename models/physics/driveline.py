"""Gear stages: torque through a stage of ratio ``r`` (input speed / output speed) and
efficiency ``eta``, the loss always >= 0:

    T_in  = T_out / (r eta)  if T_out >= 0 (power to the wheels),  T_out eta / r  otherwise
    T_out = T_in r eta       if T_in >= 0,                         T_in r / eta   otherwise

Friction brakes at the wheels: ``P_brake = (T_delivered - T_wheel) w_wheel`` [W], >= 0 where the
drivetrain delivers more wheel torque than the cycle asks (:func:`brake_power`).
"""
from ..jit import noalloc
from .limits import BRAKE_ROUNDOFF


@noalloc
def stage_in(t_out, ratio, eta):
    """Input torque [N m] of a stage delivering ``t_out`` [N m]."""
    return t_out / (ratio * eta) if t_out >= 0 else t_out * eta / ratio


@noalloc
def stage_out(t_in, ratio, eta):
    """Output torque [N m] of a stage driven with ``t_in`` [N m]."""
    return t_in * ratio * eta if t_in >= 0 else t_in * ratio / eta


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
