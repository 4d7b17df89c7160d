"""The forward-depth study (studies/forward_depth.py) on one vehicle and a short cycle."""
import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("forward_depth_study", ROOT / "studies" / "forward_depth.py")
fd = importlib.util.module_from_spec(spec)
sys.modules["forward_depth_study"] = fd
spec.loader.exec_module(fd)


def test_the_study_runs_and_its_numbers_add_up(tmp_path):
    assert fd.main(["--out", str(tmp_path), "--vehicles", "reference_car", "--cycles", "ECE", "--cold-vehicles",
                    "prius", "--cold-cycles", "ECE", "--quiet"]) == 0
    df = pd.read_csv(tmp_path / "results.csv").set_index("options")
    assert list(df.index) == list(fd.OPTIONS)
    # the late driver leaves the speed band on the ECE's ramps, the cold engine the hot prediction; the rest pass
    assert df.drop(["person-like driver", "cold start", "all"])["passed"].all()
    assert df.loc["person-like driver", "speed error max [km/h]"] > df.loc["as shipped", "speed error max [km/h]"]
    assert df.loc["as shipped", "fuel vs as shipped [%]"] == 0.0
    # the engine's inertia geared to the wheels costs fuel: without it the closed loop burns less
    assert df.loc["no rotating inertia", "fuel vs as shipped [%]"] < 0
    assert df.loc["all", "slip max [-]"] > 0 and df.loc["as shipped", "slip max [-]"] == 0
    assert df.loc["all", "tyre slip loss [kJ]"] > 0 and df.loc["all", "shaft damping loss [kJ]"] > 0
    assert (df["wheel residual [-]"].abs() < 2e-3).all()
    cold = pd.read_csv(tmp_path / "cold_start.csv").iloc[0]
    assert cold["cold-start penalty [%]"] > 5  # the ECE from 23 deg C: the engine stays cold
    assert cold["cold, backward (cold-aware DP) [g]"] <= cold["cold, backward (hot plan) [g]"] * 1.002
    html = (tmp_path / "report.html").read_text()
    assert "The answer" in html and html.count("data:image/png;base64,") == 6
    assert "on ice" in html and "Cold start" in html and "Mean-value engine" in html
    # the mean-value engine: its steady state is the map's within 5 % (tests/models/test_mvem.py), so the
    # closed loop's fuel stays within a few per cent of the map engine's
    assert abs(df.loc["mean-value engine", "fuel vs as shipped [%]"]) < 3
    assert abs(cold["mean-value vs map engine [%]"]) < 3
    calib = pd.read_csv(tmp_path / "mvem_calibration.csv")
    assert (calib["fuel vs map, max |error| [%]"] < 5).all()


def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys):
    with pytest.raises(SystemExit):
        fd.main(["--out", str(tmp_path / "x"), "--vehicles", "tesla"])
    assert "--vehicles 'tesla' is not one of" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        fd.main(["--out", str(tmp_path / "x"), "--cycles", "XYZ"])
    assert not (tmp_path / "x").exists()
