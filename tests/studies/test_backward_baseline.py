"""The README's main job runs end to end and its report holds its figures and tables."""
import pandas as pd
import pytest


@pytest.mark.slow  # a study: every vehicle on several cycles
def test_baseline_study_writes_report(tmp_path, load_study):
    mod = load_study("backward_baseline")
    assert mod.main(["--out", str(tmp_path), "--cycles", "ECE", "--vehicles", "reference_car", "prius"]) == 0
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3
    assert "reference car fuel consumption" in html
    res = pd.read_csv(tmp_path / "results.csv")
    # energy books of the backward model close
    assert abs(res["balance error [-]"].iloc[0]) < 1e-9
    # ECE: the reference car is a thirsty city car (idle + low gears): well above its NEDC figure
    assert 8.0 < res["fuel [L/100km]"].iloc[0] < 12.0
    rl = pd.read_csv(tmp_path / "road_load.csv")
    assert set(rl["vehicle"]) == {"reference_car", "prius"} and (rl["follows cycle"] == "yes").all()
    for png in ("cycles", "road_load", "reference_bsfc"):
        assert (tmp_path / f"{png}.png").stat().st_size > 1000


def test_baseline_bad_cycle_name(tmp_path, capsys, load_study):
    mod = load_study("backward_baseline")
    assert mod.main(["--out", str(tmp_path), "--cycles", "NEDX"]) == 2
    assert "NEDX" in capsys.readouterr().err
