"""The electric-button study (studies/electric_button.py) on one vehicle and cycle."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("electric_button", ROOT / "studies" / "electric_button.py")
eb = importlib.util.module_from_spec(spec)
sys.modules["electric_button"] = eb
spec.loader.exec_module(eb)


@pytest.mark.slow
def test_the_study_runs_and_its_numbers_add_up(tmp_path):
    assert eb.main(["--out", str(tmp_path), "--vehicles", "parallel_hev", "--cycles", "UDDS", "--quiet"]) == 0
    df = pd.read_csv(tmp_path / "results.csv")
    assert len(df) == 4 and set(df["strategy"]) == set(eb.STRATEGIES)
    cost = 100 * (df["fuel with [L/100km]"] / df["fuel without [L/100km]"] - 1)
    assert np.allclose(df["cost [%]"], cost)
    dp = df[df["strategy"] == "dp"].iloc[0]
    assert dp["cost [%]"] > 0  # a constraint on the optimum costs fuel
    assert dp["engine on in window with [s]"] < dp["engine on in window without [s]"]
    assert (df["window [s] length"] == 505.0).all()
    html = (tmp_path / "report.html").read_text()
    assert "The answer" in html and "data:image/png;base64," in html
