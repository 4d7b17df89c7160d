"""The generic-DP examples of studies/dp_custom_models.py run and make sense."""
import runpy
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "studies" / "dp_custom_models.py"


@pytest.mark.slow  # a study: DP on custom models
def test_examples_run_and_beat_simple_policies(capsys):
    ns = runpy.run_path(str(SCRIPT), run_name="example")
    out = capsys.readouterr().out
    assert "textbook parallel HEV on the NEDC" in out and "reservoir" in out
    sol = ns["sol"]
    assert sol.success and 0.599 - 1e-9 <= sol.x[-1] <= 0.601 + 1e-9
    assert 2.0 < ns["fuel_l"] < 6.0
    # engine-only on the same model (split 0 when propelling): DP must use less fuel
    p_w = ns["P_wheel"]
    engine_only = np.sum(np.where(p_w > 0, (p_w + ns["P0"]) / ns["E_W"] / ns["LHV"], 0.0))
    assert sol.cost < engine_only
    # reservoir: releasing the inflow as it comes is feasible and earns less than the optimum
    res, price, inflow = ns["res"], ns["price"], ns["inflow"]
    assert res.success and res.x[-1] >= 5.0 - 1e-9
    assert -res.cost > float(np.sum(price * 0.9 * inflow))
