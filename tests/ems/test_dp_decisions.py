"""What dynamic programming decides on beyond the engine power (issue 13, item 6): the power
split's engine speed on equivalent fuel and the friction brakes' share; and the battery's
terminal-voltage window inside the compiled kernel."""
from __future__ import annotations

import numpy as np
import pytest

import ems
import models
from ems.errors import SettingsError
from models.physics.battery import current_window, step_at, step_tables
from models.physics.limits import Infeasible

KW = dict(soc_points=201, control_points=41)


def plan_controls(strategy, problem) -> dict:
    return {k: np.asarray(v) for k, v in strategy._solve(problem).controls.items()}


def test_dp_with_the_engine_speed_as_a_decision_burns_less_on_the_eudc():
    """The Prius on the EUDC: choosing the engine speed on equivalent fuel beside the
    least-fuel speed lowers DP's fuel (by more than grid noise), and DP uses it."""
    p = ems.Problem(vehicle="prius", cycle="EUDC", soc_init=0.6)
    with_speed = ems.DynamicProgramming(**KW)
    least_fuel = ems.DynamicProgramming(speed_equivalences=[], **KW)
    a, b = with_speed.solve(p), least_fuel.solve(p)
    assert a.success and b.success
    assert a.fuel_g < b.fuel_g * (1 - 1e-3)
    assert np.count_nonzero(plan_controls(with_speed, p)["speed_equivalence"] > 0) > 20
    assert "speed_equivalence" not in p.table(41, True, ()).controls


@pytest.mark.slow
def test_dp_speed_choice_is_as_good_as_an_explicit_engine_speed_grid():
    """Brute force: DP over every (engine power, candidate speed) pair of the power split
    explicitly (41 x 26 columns, speed 0 the engine at rest) does no better than DP with
    one equivalence factor beside the least-fuel speed (41 + 40 columns), on the EUDC."""
    p = ems.Problem(vehicle="prius", cycle="EUDC", soc_init=0.6)
    pt = p.vehicle.powertrain
    pw = pt.control_grid(41)["engine_power_W"]
    sp = np.concatenate([[0.0], pt.speed_candidates])
    explicit = {"engine_power_W": np.repeat(pw, sp.size), "engine_speed_rad_s": np.tile(sp, pw.size)}
    default = ems.DynamicProgramming(**KW).solve(p).fuel_g
    grid = pt.decision_grid
    try:
        pt.decision_grid = lambda n=21, choose_gear=True, equivalences=None: explicit
        p._tables.clear()
        brute = ems.DynamicProgramming(**KW).solve(p).fuel_g
    finally:
        pt.decision_grid = grid
        p._tables.clear()
    assert default <= brute * (1 + 1e-3)


def test_dp_brakes_by_friction_where_regeneration_would_cost_power():
    """The Prius at 1.7 km/h braking (NEDC, t = 27 s): MG2's loss exceeds the braking power,
    so regeneration draws from the battery (about 450 W above braking by friction); DP
    takes all of it on the friction brakes there, and keeps regenerating at speed."""
    p = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
    c = plan_controls(ems.DynamicProgramming(**KW), p)
    k = 27
    st = p.demand[k]
    assert float(st.wheel_torque_Nm) < 0 and float(st.speed_mps) * 3.6 < 2.0
    pt = p.vehicle.powertrain
    regen = pt.evaluate(st, {"engine_power_W": 0.0})
    friction = pt.evaluate(st, {"engine_power_W": 0.0, "friction_brake_share": 1.0})
    assert float(regen.motor_loss_W) > -float(regen.wheel_power_W) > 0  # the loss beats the braking power
    # all friction: the bus carries the auxiliaries and the two machines' no-load losses only
    idle = pt.aux_elec_W + float(friction.motor_loss_W) + float(friction.generator_loss_W)
    assert float(regen.bus_power_W) > float(friction.bus_power_W) == pytest.approx(idle, rel=1e-12)
    assert float(friction.motor_torque_Nm) == 0.0 and float(friction.generator_torque_Nm) == 0.0
    assert c["friction_brake_share"][k] == 1.0 and c["engine_power_W"][k] == 0.0
    fast = np.asarray(p.demand.steps.wheel_torque_Nm) < 0
    fast &= np.asarray(p.demand.steps.speed_mps) > 10
    assert np.mean(c["friction_brake_share"][fast] == 0) > 0.9


def test_speed_equivalences_setting_errors():
    with pytest.raises(SettingsError, match=r"speed_equivalences\[1\] = -1.0 is below its lower limit 0.0"):
        ems.DynamicProgramming(speed_equivalences=[2.5, -1.0])
    with pytest.raises(SettingsError, match="speed_equivalences = 'fast' must be None or a list"):
        ems.DynamicProgramming(speed_equivalences="fast")


def test_current_window_is_where_the_battery_step_flags_neither_current_nor_voltage():
    """Random SOC and currents around the window of the Prius pack: a current strictly inside
    :func:`current_window` steps without a current or voltage flag, one outside has one (the
    compiled DP stage uses the window)."""
    b = models.load_vehicle("prius").battery
    rec = b.record
    rng = np.random.default_rng(3)
    bad = int(Infeasible.BATTERY_CURRENT) | int(Infeasible.BATTERY_VOLTAGE)
    inside = outside = 0
    for soc in rng.uniform(b.soc_min, b.soc_max, 40):
        v0 = float(b.ocv(soc))
        rd0, rc0 = float(b.resistance(soc, True)), float(b.resistance(soc, False))
        v, rd, rc = step_tables(rec, soc, v0, rd0, rc0, 1.0)  # what a 1 s step's current meets
        lo, hi = current_window(rec, v, rd, rc)
        assert lo < 0 < hi
        for i in np.concatenate([rng.uniform(1.3 * lo, 1.3 * hi, 30), [lo * 0.999, hi * 0.999]]):
            r = rd if i > 0 else rc
            p = v * i - r * i * i  # terminal power of that current
            st = step_at(rec, soc, v0, rd0, rc0, p, 1.0)
            if lo * (1 - 1e-9) < i < hi * (1 - 1e-9):
                assert st.flags & bad == 0
                inside += 1
            elif i < lo * (1 + 1e-9) or i > hi * (1 + 1e-9):
                assert st.flags & bad != 0
                outside += 1
    assert inside > 300 and outside > 100
    # the voltage binds on charge in this window (9 V per module), not the 80 A limit
    assert -lo < b.max_charge_current_A
