"""A manual gearbox whose gear the strategy chooses (the Insight under DP and ECMS): the forward
model shifts to that gear through its clutch, at the strategy's decisions. It used to take the
strategy's gear into the operating point at once, without a shift, and to open the clutch at
the shift rule's gear changes instead, which the strategy did not make (models.forward,
ForwardModel._shift)."""
import numpy as np
import pytest

import ems
from models.forward import ForwardSettings

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def udds_dp():
    p = ems.Problem(vehicle="insight", cycle="UDDS", soc_init=0.6)
    dp = ems.DynamicProgramming().solve(p)
    fwd = ems.validate(dp)
    return fwd, fwd.run


def test_every_shift_in_motion_opens_the_clutch_for_the_shift_time(udds_dp):
    """Between two engaged gears in motion the gearbox is in neutral for ``shift_time_s``
    (0.4 s: 4 steps of 0.1 s; twice that where a shift the engine's speed range forces is
    followed at once by the strategy's own), with no traction torque at the wheels and the
    engine's throttle closed (the driver's foot off it): its fuel cut above the fuel cut-off
    speed, below it the closed-throttle point's fuel."""
    fwd, run = udds_dp
    engine = fwd.backward.problem.vehicle.engine
    w_e = np.asarray(run.data["engine_speed [rad/s]"])
    g = np.asarray(run.data["gear [-]"])
    v = np.asarray(run.data["speed [m/s]"])
    t_req = np.asarray(run.data["wheel_torque_request [N m]"])
    t_wheel = np.asarray(run.data["wheel_torque [N m]"])
    fuel = np.asarray(run.data["fuel_rate [g/s]"])
    n_steps = round(ForwardSettings().shift_time_s / ForwardSettings().dt_s)
    shifts = 0
    i = 1
    while i < g.size:
        if g[i] == 0 and g[i - 1] > 0 and v[i] > 0.5:  # the clutch opens in motion
            j = i
            while j < g.size and g[j] == 0:
                j += 1
            if j < g.size and g[j] > 0:
                shifts += 1
                assert (j - i) % n_steps == 0 and j - i <= 2 * n_steps, run.data["time [s]"][i]
                traction = t_req[i:j] > 0
                assert np.all(t_wheel[i:j][traction] == 0.0)
                w = w_e[i:j]
                closed = np.where(w > 0, engine.fuel_rate(w, engine.closed_throttle_torque(w)), 0.0)
                np.testing.assert_allclose(fuel[i:j], np.where(w < engine.fuel_cutoff_speed_rad_s, closed, 0.0),
                                           rtol=1e-9, atol=0.0)
            i = j
        else:
            assert not (g[i] > 0 and g[i - 1] > 0 and g[i] != g[i - 1] and v[i] > 0.5), \
                f"a gear change without the clutch at t = {run.data['time [s]'][i]:.1f} s"
            i += 1
    assert shifts > 100  # DP's plan changes gear 137 times in motion on the UDDS


def test_the_gear_changes_at_the_strategys_decisions_only(udds_dp):
    """A shift starts at a decision (every ``decision_interval_s``, 1 s), or where the gear
    held would lug the engine below its lowest speed in that gear or run it past its top speed.
    DP, which pays for each shift, holds a gear down to its lowest engine speed at the interval's
    mean speed; the forward model shifts down where the speed at the step's end would lug: 17 %
    of the openings on the UDDS (a shift at the next decision then often returns to DP's gear)."""
    _, run = udds_dp
    g = np.asarray(run.data["gear [-]"])
    t = np.asarray(run.data["time [s]"])
    v = np.asarray(run.data["speed [m/s]"])
    opens = [i for i in range(1, g.size) if g[i] == 0 and g[i - 1] > 0 and v[i] > 0.5]
    at_decision = [abs(t[i] - round(t[i])) < 1e-6 for i in opens]
    assert np.mean(at_decision) > 0.8, np.mean(at_decision)


def test_books_close_and_the_car_follows(udds_dp):
    _, run = udds_dp
    assert run.infeasible_steps == 0
    assert abs(run.books["relative_residual"]) < 1e-12
    assert run.tolerance_band_violation_s() < 5.0


def test_the_backward_model_books_the_shifts_the_closed_loop_makes(udds_dp):
    """DP's plan on the UDDS changes gear over a hundred times in motion; the backward model
    books each change as a shift (models.shift: the clutch open for 0.4 s of the interval),
    as DP plans with it (the gear a state), so that the closed loop, which shifts through its
    clutch, burns what the backward model predicts: within the verdict's 3 % at equal battery
    energy (+9.7 % when the backward model booked no shift). Measured +2.3 %: the closed loop's
    shift intervals burn 5.9 g more than the plan's, 4.9 g of it in the 73 s it runs in another
    gear than DP's (it takes some of DP's shifts one decision late). It was -0.45 % while the
    closed loop left the engine at rest with the clutch open: the IMA's saved drag (225 kJ less
    from the battery in the shift intervals) paid for 5.7 g less fuel elsewhere."""
    fwd, run = udds_dp
    booked = fwd.backward.trajectory.shifts
    assert booked > 100
    assert abs(run.gear_changes - booked) <= 0.1 * booked  # (the forward's own lugging shifts aside)
    assert abs(fwd.soc_corrected_fuel_error) < 0.03
    assert fwd.passed


def test_the_engine_turns_through_a_shift_its_drag_on_the_ima(udds_dp):
    """While the clutch is open for a shift the Insight's engine keeps turning at the speed of
    the gear being engaged, unfuelled, and the IMA motor on its crankshaft (ratio 1) holds it
    there against its closed-throttle drag: ``T_motor = -T_engine = |T_ct(w)|`` at ``w_motor
    = w_engine`` (models.shift.open_controls, as the backward model books the shift). It used
    to leave the engine at rest for the open time, the drag free; where the IMA cannot carry
    the drag, the engine is let go (at rest in the data)."""
    fwd, run = udds_dp
    d = run.data
    g, v = np.asarray(d["gear [-]"]), np.asarray(d["speed [m/s]"])
    w_e, t_e = np.asarray(d["engine_speed [rad/s]"]), np.asarray(d["engine_torque [N m]"])
    w_m, t_m = np.asarray(d["motor_speed [rad/s]"]), np.asarray(d["motor_torque [N m]"])
    held = (g == 0) & (v > 0.5) & (w_e > 0)
    assert np.count_nonzero(held) > 0.7 * np.count_nonzero((g == 0) & (v > 0.5))
    engine = fwd.backward.problem.vehicle.engine
    drag = np.array([float(engine.closed_throttle_torque(w)) for w in w_e[held]])
    np.testing.assert_allclose(t_e[held], drag, rtol=1e-9)
    np.testing.assert_allclose(w_m[held], w_e[held], rtol=1e-12)
    np.testing.assert_allclose(t_m[held], -drag, rtol=1e-9)
    above = w_e[held] >= engine.fuel_cutoff_speed_rad_s  # (below: the closed-throttle point's fuel)
    assert np.all(np.asarray(d["fuel_rate [g/s]"])[held][above] == 0.0) and np.count_nonzero(above) > 100
    # at a gear's speed: w_e / (v / r) is one gear's overall ratio (v at the step's start, the
    # engine at the step's mean speed: within the step's speed change, 2 % in a hard braking)
    vehicle = fwd.backward.problem.vehicle
    pt = vehicle.powertrain
    ratio = w_e[held] / (v[held] / vehicle.chassis.wheel_radius_m)
    gears = pt.final_drive.ratio * pt.gear_ratios
    assert np.all(np.min(np.abs(ratio[:, None] / gears[None, :] - 1.0), axis=1) < 0.03)
