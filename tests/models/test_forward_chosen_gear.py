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
    engine's fuel cut (the driver's foot off the throttle)."""
    _, run = udds_dp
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
                assert np.all(fuel[i:j] == 0.0)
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
    clutch, burns what the backward model predicts: within 2 % at equal battery energy (+9.7 %
    when the backward model booked no shift)."""
    fwd, run = udds_dp
    booked = fwd.backward.trajectory.shifts
    assert booked > 100
    assert abs(run.gear_changes - booked) <= 0.1 * booked  # (the forward's own lugging shifts aside)
    assert abs(fwd.soc_corrected_fuel_error) < 0.02
    assert fwd.passed
