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
    (0.4 s: 4 steps of 0.1 s), with no traction torque at the wheels and the engine's fuel
    cut (the driver's foot off the throttle)."""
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
                assert j - i == n_steps, run.data["time [s]"][i]
                traction = t_req[i:j] > 0
                assert np.all(t_wheel[i:j][traction] == 0.0)
                assert np.all(fuel[i:j] == 0.0)
            i = j
        else:
            assert not (g[i] > 0 and g[i - 1] > 0 and g[i] != g[i - 1] and v[i] > 0.5), \
                f"a gear change without the clutch at t = {run.data['time [s]'][i]:.1f} s"
            i += 1
    assert shifts > 100  # DP's plan changes gear 215 times in motion on the UDDS


def test_the_gear_changes_at_the_strategys_decisions_only(udds_dp):
    """A shift starts at a decision (every ``decision_interval_s``, 1 s), or where the gear
    held would lug the engine below its lowest speed in that gear or run it past its top speed."""
    _, run = udds_dp
    g = np.asarray(run.data["gear [-]"])
    t = np.asarray(run.data["time [s]"])
    v = np.asarray(run.data["speed [m/s]"])
    opens = [i for i in range(1, g.size) if g[i] == 0 and g[i - 1] > 0 and v[i] > 0.5]
    at_decision = [abs(t[i] - round(t[i])) < 1e-6 for i in opens]
    assert np.mean(at_decision) > 0.9, np.mean(at_decision)


def test_books_close_and_the_car_follows(udds_dp):
    _, run = udds_dp
    assert run.infeasible_steps == 0
    assert abs(run.books["relative_residual"]) < 1e-12
    assert run.tolerance_band_violation_s() < 5.0


def test_the_verdict_names_the_shifts_the_backward_model_does_not_book(udds_dp):
    """DP's plan changes gear 215 times in motion on the UDDS; the closed loop pays for each shift
    (0.4 s without traction, the regeneration of a braking lost), the backward model for none:
    the forward fuel lies several per cent above it, and the verdict says why."""
    fwd, run = udds_dp
    assert fwd.fuel_error > 0.03
    assert not fwd.passed
    text = "; ".join(fwd.reasons)
    assert f"{run.gear_changes} gear changes through the clutch" in text and run.gear_changes > 100
