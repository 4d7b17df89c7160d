"""The Insight's engine has no clutch: unfuelled, the wheels turn it and the motor carries its
drag. Where the battery cannot give that, the forward model fuels the engine at once (a
refuelling, not a start) instead of leaving the step infeasible (models.forward, _refuel)."""
import numpy as np
import pytest

import ems

pytestmark = pytest.mark.slow


def test_a_dragged_engine_the_battery_cannot_carry_is_refuelled_and_the_books_close():
    """UDDS under the mode rules: at t = 515.4 s the engine is unfuelled in 1st gear at 1550
    rpm, dragged by the wheels; its 14 N m of drag on top of the motor's 30 N m of traction
    need more than the 20-module pack gives. The step used to stay infeasible with its battery
    energy unbooked; now the engine is fuelled there, every step is feasible and the books
    close to rounding. (Under DP the case was at t = 408.4 s, with DP's gear changed on the
    spot by a re-decision; the forward model now changes the strategy's gear only at a
    decision, through its clutch, so DP's runs no longer reach it.)"""
    r = ems.validate(ems.strategy("rules"), ems.Problem(vehicle="insight", cycle="UDDS", soc_init=0.6))
    run = r.run
    assert run.infeasible_steps == 0
    assert abs(run.books["relative_residual"]) < 1e-12
    t = np.asarray(run.data["time [s]"])
    w = np.asarray(run.data["engine_speed [rad/s]"])
    cmd = np.asarray(run.data["engine_power_command [W]"])
    engine = r.backward.problem.vehicle.engine
    full = np.where(w > 0, engine.max_torque(np.maximum(w, 1.0)) * w, 0.0)
    refuelled = np.flatnonzero((w > 0) & np.isclose(cmd, full, rtol=1e-9) & (np.abs(t - 515.5) < 1.0))
    assert refuelled.size, "no refuelling near t = 515.5 s"  # (the command at its full load: _refuel's)
    k = int(refuelled[0])
    assert run.data["fuel_rate [g/s]"][k - 1] == 0 and run.data["engine_speed [rad/s]"][k - 1] > 150
    assert run.data["fuel_rate [g/s]"][k] > 0 and run.data["engine_speed [rad/s]"][k] > 150
    # refuelling an engine that turns is no start: starts from rest are where the wheels turn it
    # slower than its cranking speed in 1st gear (at 0.52 m/s, as the backward model counts them)
    state = list(run.data["engine_state"])
    v = np.asarray(run.data["speed [m/s]"])
    from_rest = sum(1 for i in range(1, len(state)) if state[i] == "cranking" and state[i - 1] != "cranking")
    assert run.engine_starts == from_rest == r.backward.engine_starts
    v_crank = r.backward.problem.vehicle.powertrain.turning_wheel_speed_rad_s * 0.275
    assert all(v[i] < v_crank for i in range(1, len(state)) if state[i] == "cranking" and state[i - 1] != "cranking")
