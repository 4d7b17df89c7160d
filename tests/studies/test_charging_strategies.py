"""The charging-strategies study (studies/charging_strategies.py): its comparison with DP on
a hand-made table, and the whole study on a short cycle."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("charging_strategies", ROOT / "studies" / "charging_strategies.py")
cs = importlib.util.module_from_spec(spec)
sys.modules["charging_strategies"] = cs
spec.loader.exec_module(cs)


def _table():
    rows = []
    for v, dp_fuel, dp_ah, dp_starts in (("prius", 4.0, 10.0, 10), ("series_hev", 5.0, 20.0, 5)):
        rows += [{"vehicle": v, "cycle": "NEDC", "strategy": "dp", "status": "ok",
                  "fuel_soc_corrected [L/100km]": dp_fuel, cs.THROUGHPUT: dp_ah, cs.STARTS: dp_starts},
                 {"vehicle": v, "cycle": "NEDC", "strategy": "ecms", "status": "ok",
                  "fuel_soc_corrected [L/100km]": dp_fuel * 1.02, cs.THROUGHPUT: dp_ah * 1.5, cs.STARTS: dp_starts},
                 {"vehicle": v, "cycle": "NEDC", "strategy": "thermostat", "status": "soc_target_missed",
                  "fuel_soc_corrected [L/100km]": dp_fuel * 1.10, cs.THROUGHPUT: dp_ah * 3.0,
                  cs.STARTS: 2 * dp_starts}]
    rows.append({"vehicle": "insight", "cycle": "NEDC", "strategy": "thermostat", "status": "cycle_infeasible",
                 "fuel_soc_corrected [L/100km]": np.nan, cs.THROUGHPUT: np.nan, cs.STARTS: np.nan})
    return pd.DataFrame(rows)


def test_comparison_with_dp_by_hand():
    d = cs.compared(_table())
    assert "insight" not in set(d["vehicle"])  # an infeasible run is left out
    t = cs.summary_table(d).set_index("strategy")
    assert t.loc["thermostat", "above DP, median [%]"] == pytest.approx(10.0)
    assert t.loc["ecms", "above DP, max [%]"] == pytest.approx(2.0)
    assert t.loc["thermostat", "throughput / DP, median [-]"] == pytest.approx(3.0)
    assert t.loc["thermostat", "starts / DP, median [-]"] == pytest.approx(2.0)
    assert t.loc["dp", "above DP, max [%]"] == 0.0
    text = cs.answer(d, cs.summary_table(d))
    assert "10.0 % more fuel" in text and "2.0 %" in text and "in 2 of 2 vehicle-cycle pairs" in text


@pytest.mark.slow
def test_the_study_runs_and_writes_its_report(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text((ROOT / "studies" / "charging_strategies.toml").read_text()
                 .replace('vehicles = ["series_hev", "parallel_hev", "prius", "insight"]',
                          'vehicles = ["series_hev", "prius"]')
                 .replace('cycles = ["NEDC", "WLTC3b", "UDDS", "HWFET"]', 'cycles = ["ECE"]'))
    assert cs.main(["--out", str(tmp_path / "out"), "--workers", "1", "--quiet", "--study", str(f)]) == 0
    df = pd.read_csv(tmp_path / "out" / "results.csv")
    assert len(df) == 2 * 4 and set(df["strategy"]) == {"dp", "ecms", "thermostat", "rules"}
    ok = df[df["status"].isin(["ok", "soc_target_missed"])]
    assert (ok[cs.THROUGHPUT] > 0).all()
    dp = ok[ok["strategy"] == "dp"]
    assert np.allclose(dp["throughput / DP [-]"], 1.0) and np.allclose(dp["above DP [%]"], 0.0)
    html = (tmp_path / "out" / "report.html").read_text()
    assert "The answer" in html and "data:image/png;base64," in html  # self-contained: the figure inside
    assert (tmp_path / "out" / "gap_against_throughput.png").stat().st_size > 10_000
