"""The restart-restriction study (studies/restart_restriction.py) on one vehicle and a short cycle."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("restart_restriction", ROOT / "studies" / "restart_restriction.py")
rr = importlib.util.module_from_spec(spec)
sys.modules["restart_restriction"] = rr
spec.loader.exec_module(rr)


@pytest.mark.slow
def test_the_study_runs_and_its_numbers_add_up(tmp_path):
    args = ["--out", str(tmp_path), "--vehicles", "insight", "--cycles", "ECE", "--strategies", "dp", "ecms",
            "--min-off", "0", "36", "--starts-per-km", "3", "--no-grid-check", "--quiet"]
    assert rr.main(args) == 0
    df = pd.read_csv(tmp_path / "results.csv")
    assert len(df) == 2 * (1 + 1 + 1 + 1)  # per strategy: unrestricted (twice: both curves), 36 s, 3 per km
    assert np.allclose(df["cost [%]"], 100 * (df["fuel [L/100km]"] / df["fuel unrestricted [L/100km]"] - 1))
    dp = df[(df["strategy"] == "dp") & (df["restriction"] == "min_off_s")].set_index("value")
    assert dp.loc[36.0, "shortest off before a start [s]"] >= 36  # DP keeps it
    assert dp.loc[0.0, "shortest off before a start [s]"] < 36  # and it binds
    budget = df[(df["strategy"] == "dp") & (df["restriction"] == "starts_per_km") & (df["value"] == 3.0)].iloc[0]
    assert budget["engine starts [-]"] <= 3.0 * 1.0146  # the ECE: 1.0146 km
    same = pd.read_csv(tmp_path / "same_starts.csv").iloc[0]  # DP under a budget of as many starts as 36 s leaves
    assert same["engine starts, budget [-]"] <= same["engine starts [-]"]
    # the budget is the looser restriction at the same starts: its plan is no dearer (within DP's grid noise on
    # the ECE, 1 %) unless the price search jumped over the budget, and then the table says by how much it may
    # miss (here it does: the Insight's ECE plans go from 3 starts to 1)
    dearer = same["fuel, budget [L/100km]"] > 1.01 * same["fuel, minimum off-time [L/100km]"]
    assert not dearer or same["budget's gap bound [%]"] > 0.5
    html = (tmp_path / "report.html").read_text()
    assert "The answer" in html and "The same number of starts" in html
    assert html.count("data:image/png;base64,") == 2


def test_bad_sweep_values_are_refused_before_anything_runs(tmp_path, capsys):
    with pytest.raises(SystemExit):
        rr.main(["--out", str(tmp_path / "x"), "--min-off", "-5"])
    assert "--min-off -5 must lie in 0 to 600 s" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_an_unknown_vehicle_is_refused_before_anything_runs(tmp_path, capsys):
    with pytest.raises(SystemExit):
        rr.main(["--out", str(tmp_path / "x"), "--vehicles", "prius", "tesla"])
    assert "--vehicles 'tesla' is not one of" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
