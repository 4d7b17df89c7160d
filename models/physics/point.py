"""The operating point as the kernels write it: one row of ``N_OUT`` floats per point, the
fields of :class:`models.Operation` before the battery step, in this order (``engine_on``
0/1, ``gear`` and ``infeasible`` whole numbers as floats). ``O_<NAME>`` is a field's column.

``driveline_kinetic_W`` is the power into the kinetic energy of the parts geared to the
wheels (engine and machines turning at a fixed ratio to them), ``J w_wheel dw_wheel/dt``,
and ``geared_inertia_kgm2`` their inertia ``J = sum J_i r_i^2`` referred to the wheel axle
(:func:`.driveline.geared_torque`; at rest, what would turn with the wheels as they start):
the wheel power ``wheel_power_W`` is the vehicle's, the powertrain delivers both.
"""
from ..jit import noalloc

POINT_FIELDS = ("fuel_rate_g_s", "engine_on", "engine_speed_rad_s", "engine_torque_Nm", "motor_speed_rad_s",
                "motor_torque_Nm", "motor_electric_power_W", "generator_speed_rad_s", "generator_torque_Nm",
                "generator_electric_power_W", "bus_power_W", "gear", "ratio", "wheel_power_W",
                "friction_brake_power_W", "engine_loss_W", "motor_loss_W", "generator_loss_W",
                "transmission_loss_W", "clutch_loss_W", "aux_power_W", "fuel_power_W", "driveline_kinetic_W",
                "geared_inertia_kgm2", "infeasible")
N_OUT = len(POINT_FIELDS)
(O_FUEL, O_ON, O_WE, O_TE, O_WM, O_TM, O_PM, O_WG, O_TG, O_PG, O_BUS, O_GEAR, O_RATIO, O_WHEEL, O_BRAKE, O_ELOSS,
 O_MLOSS, O_GLOSS, O_TLOSS, O_CLOSS, O_AUX, O_PFUEL, O_KIN, O_JGEAR, O_FLAGS) = range(N_OUT)

#: control mode of an equivalent-fuel inner choice (:mod:`.evaluate`): the topology's inner
#: variable (the power split's engine speed, the CVT's ratio) is the feasible candidate of
#: least ``fuel + equivalence_weight(lhv, s) P_bus``, ``s`` (the control ``b``) an
#: equivalence factor [-] as in ECMS (0: fuel alone)
MODE_EQUIVALENT = 4
#: [g/s per W]: the weight of the bus power at ``s = 0``, a tie-breaker among equal fuel
BUS_TIE_WEIGHT = 1e-12


@noalloc
def equivalence_weight(lhv, s):
    """Weight [g/J] of the bus energy in the inner choice at equivalence factor ``s`` [-]
    and fuel heating value ``lhv`` [J/g]: ``s / lhv``, plus the tie-breaker."""
    return BUS_TIE_WEIGHT + s / lhv
