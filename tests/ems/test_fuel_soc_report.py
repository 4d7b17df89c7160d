"""The fuel-vs-SOC report: DP's final-SOC sweep is the lower envelope, the regression fits."""
import numpy as np
import pandas as pd
import pytest

from ems.cli import main
from ems.report import fuel_soc

pytestmark = pytest.mark.slow  # DP sweeps over the SOC window


def test_fuel_soc_report_end_to_end(tmp_path, capsys):
    assert main(["report", "fuel-soc", "--vehicle", "prius", "--cycle", "ECE", "--out", str(tmp_path), "--quiet"]) == 0
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 5 and "Regression over the DP sweep" in html
    df = pd.read_csv(tmp_path / "fuel_soc.csv")
    assert set(df["strategy"]) >= {"dp", "ecms", "thermostat", "rules", "aecms", "ocp"}
    dp = df[df["strategy"] == "dp"].sort_values("battery_energy [kJ]")
    assert len(dp) == 7 and np.all(np.diff(dp["fuel [g]"].to_numpy()) < 0)  # more battery energy, less fuel
    # no run lies below the DP line at its own battery energy (1 % grid tolerance); the OCP, a
    # continuous optimum, may (measured 1.0 % below DP's 401 x 101 line on the Prius ECE)
    ocp = df[df["strategy"] == "ocp"]
    line_ocp = np.interp(ocp["battery_energy [kJ]"], dp["battery_energy [kJ]"], dp["fuel [g]"])
    assert len(ocp) == 1 and np.all(np.abs(ocp["fuel [g]"].to_numpy() / line_ocp - 1) < 0.015)
    others = df[(df["strategy"] != "dp") & (df["strategy"] != "ocp")]
    inside = others[(others["battery_energy [kJ]"] >= dp["battery_energy [kJ]"].min())
                    & (others["battery_energy [kJ]"] <= dp["battery_energy [kJ]"].max())]
    line = np.interp(inside["battery_energy [kJ]"], dp["battery_energy [kJ]"], dp["fuel [g]"])
    assert len(inside) >= 3 and np.all(inside["fuel [g]"].to_numpy() >= 0.99 * line)
    assert "report:" in capsys.readouterr().out


def test_regression_over_the_dp_sweep():
    df, fit, _ = fuel_soc.runs("parallel_hev", "ECE", soc_targets=np.linspace(0.585, 0.615, 5), factors=[2.5, 3.0])
    assert fit["r2"] > 0.99 and fit["n_runs"] == 5
    assert 0.2 < fit["marginal_efficiency"] < 0.5  # fuel -> stored battery energy, at the margin
    dp = df[df["strategy"] == "dp"]
    # corrected to zero battery energy change, the DP runs agree with each other within 2 %
    assert np.ptp(dp["fuel_corrected [g]"]) < 0.02 * dp["fuel_corrected [g]"].mean()


def test_conventional_car_is_refused_with_a_reason():
    with pytest.raises(ValueError, match="no battery"):
        fuel_soc.runs("reference_car", "ECE")


def test_energy_flows_close_and_split_the_wheel_work():
    import ems
    from ems.report import figures

    p = ems.Problem(vehicle="series_hev", cycle="ECE", soc_init=0.6)
    res = {"dp": ems.DynamicProgramming().solve(p), "thermostat": ems.Thermostat().solve(p)}
    fig, t = figures.energy_flows(res)
    import matplotlib.pyplot as plt

    plt.close(fig)
    losses = [f"{n} [kJ]" for n, _ in figures._LOSSES]
    stored = np.maximum(-t["battery_net_taken [kJ]"], 0)
    ins = t["fuel [kJ]"] + np.maximum(t["battery_net_taken [kJ]"], 0)
    outs = t[losses].sum(axis=1) + t["wheel_net [kJ]"] + stored
    assert np.allclose(ins, outs, rtol=1e-9)  # the two bars of each run have the same length
    assert np.allclose(t["wheel_traction [kJ]"] - t["wheel_braking [kJ]"], t["wheel_net [kJ]"], rtol=1e-9)
    # the same cycle and vehicle: the wheels ask the same whatever the strategy
    assert t["wheel_traction [kJ]"].nunique() == 1
    # regeneration is what the braking energy gives back, never more
    assert np.all(t["regenerated [kJ]"] <= t["wheel_braking [kJ]"]) and np.all(t["regenerated [kJ]"] > 0)
    # the wheel energies are the road load's, computed independently of the powertrain
    import models

    rl = models.road_load(p.vehicle.chassis, p.cycle).energy_breakdown()
    assert t["wheel_traction [kJ]"].iloc[0] == pytest.approx(rl["traction_J"] / 1e3, rel=1e-9)
    assert t["wheel_braking [kJ]"].iloc[0] == pytest.approx(rl["braking_J"] / 1e3, rel=1e-9)


def test_bsfc_map_draws_points_on_the_engine_map():
    import matplotlib.pyplot as plt

    import ems
    from ems.report import figures

    r = ems.DynamicProgramming().solve(ems.Problem(vehicle="parallel_hev", cycle="ECE", soc_init=0.6))
    w, tq = figures.engine_points(r)
    e = r.problem.vehicle.engine
    assert len(w) == int(np.sum(r.timeseries["fuel_rate [g/s]"] > 0)) and len(w) > 10
    assert np.all(tq <= e.max_torque(w) + 1e-9) and np.all(w >= e.min_speed_rad_s - 1e-9)
    fig = figures.bsfc_map(e, {"dp": (w, tq)})
    labels = [l.get_label() for l in fig.axes[0].lines]
    assert {"full load", "optimal operating line", "dp"} <= set(labels)
    plt.close(fig)
