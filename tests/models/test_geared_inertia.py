"""The inertia of the parts geared to the wheels in the backward model (issue 13, item 7):
``J = sum J_i r_i^2`` from the vehicle data, its torque ``J dw/dt`` delivered on top of the
vehicle's, and its kinetic energy in the books."""
import numpy as np
import pytest

import ems
import models


def _j_final(veh):
    return float(veh.axle.final_drive_inertia_kgm2)


def test_the_geared_inertia_is_the_data_referred_to_the_wheels():
    ref = models.load_vehicle("reference_car")
    pt = ref.powertrain
    r1 = float(pt.gear_ratios[0]) * pt.final_drive.ratio
    w = 100.0 / r1  # the engine at 100 rad/s in first gear: the clutch closed
    j1 = ref.engine.inertia_kgm2 * r1 ** 2 + _j_final(ref)
    assert pt.point(w, 100.0, 1, {}).geared_inertia_kgm2 == pytest.approx(j1, rel=1e-12)
    # below idle in first the clutch slips: the engine is not geared to the wheels, the final drive is
    assert pt.point(0.2 * w, 100.0, 1, {}).geared_inertia_kgm2 == pytest.approx(_j_final(ref), rel=1e-12)
    # at rest (no gear engaged) the final drive's alone, which then asks no torque
    assert pt.point(0.0, 0.0, 1, {}, 3.0).geared_inertia_kgm2 == pytest.approx(_j_final(ref), rel=1e-12)
    assert pt.point(0.0, 0.0, 1, {}, 3.0).driveline_kinetic_W == 0.0
    prius = models.load_vehicle("prius")
    ps = prius.powertrain
    assert ps.point(30.0, 50.0, -1, {"engine_power_W": 0.0}).geared_inertia_kgm2 == pytest.approx(
        prius.motor.inertia_kgm2 * ps.final_drive.ratio ** 2 + _j_final(prius), rel=1e-12)  # MG2 on the ring gear
    par = models.load_vehicle("parallel_hev")
    pp = par.powertrain
    # the CVT's input shaft turns at the speed its ratio gives (the engine's operating line), not at
    # a fixed ratio to the wheels: fuelled or not, only the final drive is accelerated with them
    for p_e in (20e3, 0.0):
        op = pp.point(40.0, 200.0, -1, {"engine_power_W": p_e, "cvt_ratio": 1.5})
        assert op.geared_inertia_kgm2 == pytest.approx(_j_final(par), rel=1e-12)
    ins = models.load_vehicle("insight")  # behind a manual gearbox the engine and the IMA motor are
    pi = ins.powertrain
    r3 = float(pi.gear_ratios[2]) * pi.final_drive.ratio
    j3 = (ins.engine.inertia_kgm2 + ins.motor.inertia_kgm2 * pi.motor_ratio ** 2) * r3 ** 2 + _j_final(ins)
    assert pi.point(200.0 / r3, 100.0, 3, {"engine_power_W": 8e3}).geared_inertia_kgm2 == pytest.approx(j3, rel=1e-12)


@pytest.mark.parametrize("name, gear, controls", [
    ("reference_car", 2, {}),
    ("insight", 3, {"engine_power_W": 8e3}),
    ("parallel_hev", -1, {"engine_power_W": 15e3}),
    ("series_hev", -1, {"genset_power_W": 15e3}),
    ("prius", -1, {"engine_power_W": 15e3}),
])
def test_an_accelerating_step_is_the_steady_step_with_the_geared_torque_added(name, gear, controls):
    """``J dw/dt`` is delivered through the same gears and losses as the vehicle's own torque:
    the point at ``(T, dw)`` is the point at ``(T + J dw, 0)``, and its books hold the wheel
    power ``T w`` and the geared parts' kinetic power ``J w dw`` apart."""
    pt = models.load_vehicle(name).powertrain
    w, t, dw = 30.0, 250.0, 4.0
    acc = pt.point(w, t, gear, controls, dw)
    j = acc.geared_inertia_kgm2
    assert j > 0
    steady = pt.point(w, t + j * dw, gear, controls)
    for f in ("fuel_rate_g_s", "engine_torque_Nm", "motor_torque_Nm", "bus_power_W", "transmission_loss_W"):
        assert getattr(acc, f) == pytest.approx(getattr(steady, f), rel=1e-12, abs=1e-12), f
    assert acc.wheel_power_W == pytest.approx(t * w, rel=1e-12)
    assert acc.driveline_kinetic_W == pytest.approx(j * w * dw, rel=1e-12)
    assert steady.driveline_kinetic_W == 0.0


def test_the_reference_cars_engine_torque_rises_by_the_reflected_inertia():
    """Hand computation in 1st gear, driving: the engine gives ``J_e r dw_e/dt`` more through
    the gearbox and final drive, ``dT_e = J dw / (r eta_gb eta_fd)`` with ``J`` the geared
    inertia at the wheels, ``r`` the overall ratio."""
    veh = models.load_vehicle("reference_car")
    pt = veh.powertrain
    r = float(pt.gear_ratios[0]) * pt.final_drive.ratio
    w, t, dw = 100.0 / r, 300.0, 5.0
    a, b = pt.point(w, t, 1, {}, dw), pt.point(w, t, 1, {})
    eta = float(np.ravel(pt.gearbox.efficiencies)[0]) * pt.final_drive.efficiency
    assert a.engine_torque_Nm - b.engine_torque_Nm == pytest.approx(a.geared_inertia_kgm2 * dw / (r * eta), rel=1e-9)


@pytest.mark.parametrize("name", ["series_hev", "prius"])
def test_a_constant_geared_inertia_gives_back_its_kinetic_energy_over_a_cycle(name):
    """With ``J`` constant (the series motor, MG2: always geared) the books' kinetic energy is
    ``J / r^2 sum v_mean (v_k+1 - v_k) = J / (2 r^2) (v_end^2 - v_0^2)``: zero from rest to rest,
    while each step's power is ``J w dw/dt``."""
    res = ems.DynamicProgramming(soc_points=101, control_points=21).solve(ems.Problem(vehicle=name, cycle="ECE"))
    op, dt = res.trajectory.operation, res.trajectory.dt_s
    steps = res.problem.demand.steps
    j = op.geared_inertia_kgm2
    assert np.ptp(j) == 0 and j[0] > 0
    expect = np.where(steps.wheel_speed_rad_s > 0, j[0] * steps.wheel_speed_rad_s * steps.wheel_acceleration_rad_s2, 0)
    np.testing.assert_allclose(op.driveline_kinetic_W, expect, rtol=1e-12, atol=1e-9)
    e = res.energy()
    peak = float(np.sum(np.maximum(op.driveline_kinetic_W, 0) * dt))
    assert peak > 100.0  # J: the motor is spun up with the car ...
    assert abs(e["driveline_kinetic_J"]) < 1e-9 * peak  # ... and gives it all back
    assert abs(e["relative_residual"]) < 1e-12


def test_the_geared_inertia_costs_the_geared_cars_fuel():
    """Against the same DP with the inertias zeroed, the reference car's fuel on the UDDS rises
    by about what the engine's spin-up costs (1-2 %), the series HEV's (the motor only, geared
    through 1:10) by much less."""
    def fuel(name, bare):
        veh = models.load_vehicle(name)
        if bare:
            veh.powertrain.__dict__["record"] = veh.powertrain.record._replace(
                **{f: 0.0 for f in veh.powertrain.record._fields if f.startswith("j_")})
        return ems.DynamicProgramming(soc_points=101, control_points=41).solve(
            ems.Problem(vehicle=veh, cycle="UDDS")).fuel_g

    ref = fuel("reference_car", False) / fuel("reference_car", True) - 1
    assert 0.003 < ref < 0.03
    ser = fuel("series_hev", False) / fuel("series_hev", True) - 1
    assert 0 <= ser < ref
