"""The strategy comparison study (the README's main job) runs end to end on a short cycle."""
import numpy as np
import pandas as pd
import pytest

import ems

pytestmark = pytest.mark.slow  # a study: every strategy on every vehicle


def test_strategy_study_writes_report(tmp_path, load_study):
    mod = load_study("strategy_comparison")
    assert mod.main(["--out", str(tmp_path), "--cycles", "ECE", "--vehicles", "reference_car", "prius",
                     "--convergence", "prius:ECE", "--quiet"]) == 0
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 2  # fuel bars and the prius SOC trajectories
    assert "DP grid convergence" in html
    res = pd.read_csv(tmp_path / "results.csv")
    assert len(res) == 2 * (len(ems.strategy_names()) - 1)  # all but ocp
    prius = res[res["vehicle"] == "prius"]
    assert (prius["status"].isin(["ok", "soc_target_missed"])).all()
    # DP at the strategy's own final SOC is never above the strategy (1 % grid tolerance)
    other = prius[prius["strategy"] != "dp"]
    assert np.all(other["dp_same_soc [L/100km]"] <= other["fuel [L/100km]"] * 1.01)
    ref = res[res["vehicle"] == "reference_car"]["fuel [L/100km]"]
    assert np.allclose(ref, ref.iloc[0], rtol=1e-12)
    conv = pd.read_csv(tmp_path / "convergence.csv")
    assert conv["fuel [g]"].notna().all()
    assert len(list((tmp_path / "timeseries").glob("*.csv"))) == 2 * (len(ems.strategy_names()) - 1)  # all but ocp
