"""The fuel-vs-SOC report: DP's final-SOC sweep is the lower envelope, the regression fits."""
import numpy as np
import pandas as pd

from ems.cli import main
from ems.report import fuel_soc


def test_fuel_soc_report_end_to_end(tmp_path, capsys):
    assert main(["report", "fuel-soc", "--vehicle", "prius", "--cycle", "ECE", "--out", str(tmp_path), "--quiet"]) == 0
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 1 and "Regression over the DP sweep" in html
    df = pd.read_csv(tmp_path / "fuel_soc.csv")
    assert set(df["strategy"]) >= {"dp", "ecms", "thermostat", "rules", "aecms"}
    dp = df[df["strategy"] == "dp"].sort_values("battery_energy [kJ]")
    assert len(dp) == 7 and np.all(np.diff(dp["fuel [g]"].to_numpy()) < 0)  # more battery energy, less fuel
    # no run lies below the DP line at its own battery energy (1 % grid tolerance)
    others = df[(df["strategy"] != "dp")]
    inside = others[(others["battery_energy [kJ]"] >= dp["battery_energy [kJ]"].min())
                    & (others["battery_energy [kJ]"] <= dp["battery_energy [kJ]"].max())]
    line = np.interp(inside["battery_energy [kJ]"], dp["battery_energy [kJ]"], dp["fuel [g]"])
    assert len(inside) >= 3 and np.all(inside["fuel [g]"].to_numpy() >= 0.99 * line)
    assert "report:" in capsys.readouterr().out


def test_regression_over_the_dp_sweep():
    df, fit = fuel_soc.runs("parallel_hev", "ECE", soc_targets=np.linspace(0.585, 0.615, 5), factors=[2.5, 3.0])
    assert fit["r2"] > 0.99 and fit["n_runs"] == 5
    assert 0.2 < fit["marginal_efficiency"] < 0.5  # fuel -> stored battery energy, at the margin
    dp = df[df["strategy"] == "dp"]
    # corrected to zero battery energy change, the DP runs agree with each other within 2 %
    assert np.ptp(dp["fuel_corrected [g]"]) < 0.02 * dp["fuel_corrected [g]"].mean()


def test_conventional_car_is_refused_with_a_reason():
    import pytest

    with pytest.raises(ValueError, match="no battery"):
        fuel_soc.runs("reference_car", "ECE")
