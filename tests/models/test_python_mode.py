"""``NUMBA_DISABLE_JIT=1`` runs the same physics as plain Python (one implementation, readable
and debuggable with a Python debugger): the ECE for every shipped vehicle, the backward model
on a grid of controls and a coarse DP, gives the compiled results."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = r"""
import json, sys, warnings
import numpy as np
import cycles, models, ems

warnings.simplefilter("ignore")
out = {}
for name in models.vehicle_names():
    veh = models.load_vehicle(name)
    pt = veh.powertrain
    d = pt.demand(cycles.load("ECE"))
    steps = d[np.arange(0, d.n_steps, 7)]
    grid = {k: np.asarray(v)[None, :] for k, v in pt.control_grid(5).items()}
    col = models.topologies.StepDemand(**{f: np.asarray(getattr(steps, f))[:, None]
                                           for f in ("time_s", "dt_s", "speed_mps", "acceleration_mps2",
                                                     "wheel_speed_rad_s", "wheel_torque_Nm", "gear",
                                                     "wheel_acceleration_rad_s2")})
    op = pt.evaluate(col, grid, soc=0.6 if veh.battery is not None else None)
    problem = ems.Problem(vehicle=name, cycle="ECE", soc_init=0.6)
    res = ems.DynamicProgramming(soc_points=41, control_points=11).solve(problem)
    out[name] = {"fuel_rate": np.nan_to_num(np.asarray(op.fuel_rate_g_s, float), nan=-1.0).ravel().tolist(),
                 "bus": np.nan_to_num(np.asarray(op.bus_power_W, float), nan=-1.0).ravel().tolist(),
                 "infeasible": np.asarray(op.infeasible).ravel().tolist(), "dp_fuel": res.fuel_g,
                 "dp_soc": res.soc_final}
json.dump(out, sys.stdout)
"""


def _run(disable_jit: bool) -> dict:
    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)
    if disable_jit:
        env["NUMBA_DISABLE_JIT"] = "1"
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


@pytest.mark.slow
def test_plain_python_gives_the_compiled_results():
    py, jit = _run(True), _run(False)
    assert py.keys() == jit.keys()
    for name in jit:
        a, b = py[name], jit[name]
        # the same operations in the same order: the same floats (no fast-math in these kernels)
        assert a["infeasible"] == b["infeasible"], name
        np.testing.assert_array_equal(a["fuel_rate"], b["fuel_rate"], err_msg=name)
        np.testing.assert_array_equal(a["bus"], b["bus"], err_msg=name)
        # DP's backward stage is compiled with fast-math (reassociation): equal to rounding
        assert a["dp_fuel"] == pytest.approx(b["dp_fuel"], rel=1e-9), name
        assert a["dp_soc"] == pytest.approx(b["dp_soc"], rel=1e-9), name
