"""The forward model applies the strategy's friction-brake share (DP's and ECMS's decision,
``friction_brake_share``): it was left out of the closed loop, which then regenerated every
braking the strategy meant for the friction brakes (models.forward, ForwardModel._attempt)."""
import pytest

import ems

pytestmark = pytest.mark.slow


def test_a_supercapacitor_car_under_dp_ends_on_its_planned_soc_in_closed_loop():
    """The Prius on a supercapacitor (238 Wh usable), NEDC: DP brakes by friction (260 kJ,
    on the EUDC's last deceleration among others, t = 1128-1146 s) where regeneration would
    overfill the small pack for the final SOC. Without the share the closed loop regenerated
    it all (its friction brakes took 1e-13 kJ) and ended at SOC 0.739 against DP's 0.600."""
    r = ems.validate(ems.strategy("dp"), ems.Problem(vehicle="prius_supercap", cycle="NEDC"))
    # DP's plan touches the small pack's window: with the geared inertia (MG2, the final drive)
    # the closed loop crosses it in one 0.1 s step (t = 808.2 s) that no torque reduction
    # mends; every other step is feasible and the final SOC is DP's
    assert r.run.infeasible_steps <= 1, r.reasons
    assert abs(r.soc_final - r.backward.soc_final) < 0.01
    assert abs(r.run.books["relative_residual"]) < 1e-12
    # the friction brakes take in closed loop what DP gives them (within 10 %; the closed
    # loop decides each second on the measured SOC, so not always on the same seconds)
    fwd_J, dp_J = r.run.books["friction_brake_power_J"], r.backward.energy()["friction_brake_power_J"]
    assert dp_J > 200e3
    assert fwd_J == pytest.approx(dp_J, rel=0.10)
