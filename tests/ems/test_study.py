"""Declarative study files (``ems study``): every key checked before anything runs, a small
matrix run end to end, the fuel-soc kind, the shipped study files parse."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ems
from ems import study
from ems.cli import main

ROOT = Path(__file__).resolve().parents[2]

SMALL = """title = "small"
vehicles = ["prius", "reference_car"]
cycles = ["ECE"]
validate = true
[[strategies]]
name = "dp"
settings = {soc_points = 401}
[[strategies]]
name = "thermostat"
"""


@pytest.mark.parametrize("text, words", [
    ('title = "t"\nvehicle = ["prius"]\n',
     ["unknown key 'vehicle'", "the top level", "did you mean 'vehicles'", "'cycles'"]),
    ('vehicles = ["pruis"]\ncycles = ["ECE"]\n[[strategies]]\nname = "dp"\n',
     ["vehicle = 'pruis'", "did you mean 'prius'", "insight"]),
    ('vehicles = ["prius"]\ncycles = ["NEDD"]\n[[strategies]]\nname = "dp"\n', ["cycle 'NEDD'", "did you mean 'NEDC'"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n[[strategies]]\nname = "dpp"\n',
     ["strategy = 'dpp'", "did you mean 'dp'"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n[[strategies]]\nname = "dp"\nsettings = {soc_point = 3}\n',
     ["strategy 'dp': unknown setting 'soc_point'", "did you mean 'soc_points'"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n[[strategies]]\nname = "dp"\nsettings = {soc_points = 1}\n',
     ["soc_points = 1", "lower limit"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n[[strategies]]\nname = "dp"\nsweeps = {soc_points = [3]}\n',
     ["unknown key 'sweeps'", "[[strategies]] entry 1", "did you mean 'sweep'"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n[[strategies]]\nname = "dp"\nsweep = {soc_points = 201}\n',
     ["sweep soc_points = 201", "non-empty list"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\nvalidate = "yes"\n[[strategies]]\nname = "dp"\n',
     ["'validate'", "must be a bool"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n[forward]\ndt = 0.1\n[[strategies]]\nname = "dp"\n',
     ["[forward]: unknown key 'dt'", "dt_s"]),
    ('vehicles = ["prius"]\ncycles = ["ECE"]\n', ["needs a non-empty 'strategies'"]),
    ('kind = "fuel_soc"\n', ["kind = 'fuel_soc'", "did you mean 'fuel-soc'"]),
    ('kind = "fuel-soc"\nvehicle = "prius"\n', ["needs 'cycle'"]),
    ('title = "t\n', ["not valid TOML", "line 1"]),
])
def test_a_typo_is_named_with_the_allowed_values(text, words, study_file):
    f = study_file(text)
    with pytest.raises(study.StudyError) as e:
        study.load(f)
    msg = str(e.value)
    assert str(f) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_cli_study_bad_file_exit_code_2_and_one_line(tmp_path, capsys, study_file):
    f = study_file('vehicles = ["prius"]\ncycles = ["ECE"]\n[[strategies]]\nname = "ecms"\nsetting = {}\n')
    assert main(["study", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown key 'setting'" in err and "did you mean 'settings'" in err
    assert not (tmp_path / "o").exists()  # nothing ran


def test_sweep_expands_and_labels(study_file):
    f = study_file('vehicles = ["prius", "insight"]\ncycles = ["ECE", "EUDC"]\n[[strategies]]\nname = "dp"\n'
                        'sweep = {soc_points = [101, 201], control_points = [51]}\n[[strategies]]\nname = "rules"\n')
    runs = study.load(f).runs()
    assert len(runs) == 2 * 2 * 3
    assert [r.label for r in runs[:3]] == ["dp soc_points=101 control_points=51", "dp soc_points=201 control_points=51",
                                           "rules"]
    assert runs[1].settings == {"soc_points": 201, "control_points": 51}


def test_a_cycle_csv_relative_to_the_study_file(tmp_path, study_file):
    import cycles

    cycles.write_csv(cycles.load("ECE"), tmp_path / "my_cycle.csv")
    f = study_file('vehicles = ["prius"]\ncycles = ["my_cycle.csv"]\n[[strategies]]\nname = "dp"\n')
    assert study.load(f).cycles == (str(tmp_path / "my_cycle.csv"),)


@pytest.mark.slow
def test_small_matrix_end_to_end(tmp_path, capsys, study_file):
    f = study_file(SMALL)
    out = tmp_path / "out"
    assert main(["study", str(f), "--out", str(out), "--quiet"]) == 0
    assert "report:" in capsys.readouterr().out
    df = pd.read_csv(out / "results.csv")
    assert len(df) == 4 and set(df["strategy"]) == {"dp", "thermostat"}
    assert {"forward_passed", "forward_fuel_error [%]", "speed_error_max [km/h]",
            "fuel_soc_corrected [L/100km]"} <= set(df)
    # the study runs exactly what ems.Problem + strategy.solve give
    import ems

    p = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)
    direct = ems.DynamicProgramming(soc_points=401).solve(p).fuel_l_per_100km
    got = df[(df["vehicle"] == "prius") & (df["strategy"] == "dp")]["fuel [L/100km]"].item()
    assert got == pytest.approx(direct, rel=1e-12)
    # the reference car has no battery: every strategy gives the same fuel
    ref = df[df["vehicle"] == "reference_car"]["fuel [L/100km]"]
    assert ref.max() == pytest.approx(ref.min(), rel=1e-12)
    assert df["forward_passed"].all()
    html = (out / "report.html").read_text()
    assert html.count("<img") == 1 and "data:image/png;base64," in html  # the ECE bar chart, embedded
    assert "Forward validation" in html and "pass / FAIL per run" in html and "<table" in html
    assert "Is the parallel HEV" not in html
    assert (out / "fuel_ECE.png").stat().st_size > 1000
    ts = sorted(p.name for p in (out / "timeseries").iterdir())  # NAME.<run id>.parquet
    assert len(ts) == 8 and all(n.endswith(".parquet") for n in ts)
    assert any(n.startswith("prius_ECE_dp.") for n in ts) and any(n.startswith("prius_ECE_dp_forward.") for n in ts)


def test_parallel_vs_prius_table():
    df = pd.DataFrame({"vehicle": ["parallel_hev", "prius", "parallel_hev", "prius", "series_hev"],
                       "cycle": ["NEDC"] * 5, "strategy": ["dp", "dp", "rules", "rules", "dp"],
                       "status": ["ok"] * 5, "fuel_soc_corrected [L/100km]": [3.5, 3.6, 4.2, 4.0, 4.4]})
    t = study.parallel_vs_prius(df)
    assert list(t["parallel / prius [-]"]) == pytest.approx([3.5 / 3.6, 4.2 / 4.0])
    assert study.parallel_vs_prius(df[df["vehicle"] != "prius"]) is None


def test_fuel_soc_kind(tmp_path, monkeypatch, study_file):
    calls = {}
    from ems.report import fuel_soc

    def fake_build(vehicle, cycle, out, soc_init, progress):  # the report itself is tested in test_fuel_soc_report
        calls.update(vehicle=vehicle, cycle=cycle, soc_init=soc_init)
        return pd.DataFrame()

    monkeypatch.setattr(fuel_soc, "build", fake_build)
    f = study_file('kind = "fuel-soc"\nvehicle = "prius"\ncycle = "ECE"\nsoc_init = 0.55\n')
    study.run(f, tmp_path / "o")
    assert calls == {"vehicle": "prius", "cycle": "ECE", "soc_init": 0.55}


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "studies").glob("*.toml")))
def test_shipped_study_files_parse(name):
    s = study.load(ROOT / "studies" / name)
    assert s.title and (s.kind == "fuel-soc" or s.runs())


def test_same_body_study_puts_every_powertrain_on_the_prius_body():
    """studies/same_body_comparison.toml: every vehicle gets the Prius's test mass, drag
    coefficient, frontal area and rolling coefficient, and keeps its own wheels. The reference
    car on that body (1368 kg, CdA 0.61 m^2 against its own 1520 kg, 0.62 m^2) burns less on
    the NEDC, by less than its traction work falls (hand-computed road load, positive part)."""
    import cycles as cyc
    import models
    s = study.load(ROOT / "studies" / "same_body_comparison.toml")
    prius = models.load_vehicle("prius").chassis
    for name in s.vehicles:
        ch, own = s.vehicle(name).chassis, models.load_vehicle(name).chassis
        for f in ("mass_kg", "drag_coefficient", "frontal_area_m2", "rolling_coefficient"):
            assert getattr(ch, f) == getattr(prius, f), (name, f)
        assert ch.wheel_radius_m == own.wheel_radius_m
    c = cyc.load("NEDC")
    v = np.asarray(c.speed_mps, float)
    a, vm, dt = np.diff(v) / np.diff(c.time_s), 0.5 * (v[1:] + v[:-1]), np.diff(c.time_s)

    def work(ch):  # traction work [J]: inertia (translational), rolling, aerodynamic drag
        f = ch.mass_kg * a + ch.mass_kg * 9.81 * ch.rolling_coefficient * (vm > 0) \
            + 0.5 * ch.air_density_kgpm3 * ch.drag_coefficient * ch.frontal_area_m2 * vm ** 2
        return float(np.sum(np.maximum(f * vm, 0.0) * dt))

    own_car, same = models.load_vehicle("reference_car"), s.vehicle("reference_car")
    fuel = [ems.DynamicProgramming().solve(ems.Problem(vehicle=veh, cycle="NEDC", soc_init=0.6)).fuel_g
            for veh in (own_car, same)]
    w_ratio = work(same.chassis) / work(own_car.chassis)
    assert 0.8 < w_ratio < 1.0
    assert w_ratio < fuel[1] / fuel[0] < 1.0   # fuel falls less than the work: the idle and low-load share
