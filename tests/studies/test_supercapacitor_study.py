"""The supercapacitor study (studies/supercapacitor.py) on one cycle and one engine size."""
import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("supercapacitor_study", ROOT / "studies" / "supercapacitor.py")
sc = importlib.util.module_from_spec(spec)
sys.modules["supercapacitor_study"] = sc
spec.loader.exec_module(sc)


@pytest.mark.slow
def test_the_study_runs_and_its_numbers_add_up(tmp_path):
    assert sc.main(["--out", str(tmp_path), "--cars", "series HEV", "--cycles", "UDDS", "--engine-kw", "20",
                    "--quiet"]) == 0
    df = pd.read_csv(tmp_path / "results.csv")
    assert len(df) == 3 * 2  # three storages x (own engine, 20 kW)
    own = df[df["engine power [kW]"] > 40].set_index("storage")
    # the storages' masses from their data: 38 NiMH modules of 0.998 kg, 6 and 12 modules of 13.5 kg
    assert own["storage mass [kg]"].tolist() == pytest.approx([38 * 0.998, 81.0, 162.0])
    assert own.loc[sc.SC2, "test mass [kg]"] == pytest.approx(1411.1 + 81.0)
    assert own["storage usable energy [Wh]"].iloc[1] == pytest.approx(0.5 * 27.5 * (288**2 - 144**2) / 3600)
    small = df[(df["engine power [kW]"] - 20.0).abs() < 1e-6].set_index("storage")
    # a 20 kW genset cannot carry the UDDS's hill on the battery's 15-20 kW; the supercapacitor's power can
    assert small.loc[sc.BATTERY, "status"] == "cycle_infeasible"
    assert small.loc[sc.SC1, "status"] == "ok"
    html = (tmp_path / "report.html").read_text()
    assert "The answer" in html and html.count("data:image/png;base64,") == 1


def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys):
    with pytest.raises(SystemExit):
        sc.main(["--out", str(tmp_path / "x"), "--engine-kw", "60"])
    assert "--engine-kw 60 must lie in 5 to 42.7 kW" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sc.main(["--out", str(tmp_path / "x"), "--cycles", "XYZ"])
    assert "--cycles 'XYZ' is not one of" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sc.main(["--out", str(tmp_path / "x"), "--cars", "Escape"])
    assert "--cars 'Escape' is not one of series HEV, Prius" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
