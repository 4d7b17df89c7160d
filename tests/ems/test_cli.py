"""The ``ems`` command line: listings and exit codes."""
import subprocess
import sys

import pytest

from ems.cli import main

pytestmark = pytest.mark.slow  # command-line runs, some in subprocesses


def test_cycles_listing(capsys):
    assert main(["cycles"]) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if l.startswith("NEDC"))
    # duration and distance of the R83 NEDC
    assert line.split()[1:3] == ["1180", "11.013"]
    assert "WLTC3b" in out and "FTP75" in out


def test_vehicles_listing(capsys):
    assert main(["vehicles"]) == 0
    out = capsys.readouterr().out
    prius = next(l for l in out.splitlines() if l.startswith("prius "))
    assert prius.split()[1:4] == ["power_split", "1368", "42.7"]
    for name in ("reference_car", "series_hev", "parallel_hev", "insight"):
        assert name in out
    sc = next(l for l in out.splitlines() if l.startswith("series_hev_supercap"))
    assert "288 V 27.5 F" in sc  # a supercapacitor by its rated voltage and capacitance (6 x 48 V, 165 F / 6)


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "ems.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "cycles" in r.stdout and "vehicles" in r.stdout


def test_bad_command_exit_code():
    r = subprocess.run([sys.executable, "-m", "ems.cli", "nosuch"], capture_output=True, text=True)
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_strategies_lists_every_registered_name(capsys):
    import ems

    assert main(["strategies", "--settings"]) == 0
    out = capsys.readouterr().out
    for name in ems.strategy_names():
        assert any(line.startswith(name + " ") for line in out.splitlines())
    assert "soc_points = 401" in out


def test_run_prints_kpis_and_writes_the_time_series(capsys, tmp_path):
    import pandas as pd

    out = tmp_path / "ts.csv"
    assert main(["run", "--vehicle", "prius", "--cycle", "ECE", "--strategy", "dp", "--set", "soc_points=201",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fuel [L/100km]" in text and "SOC start / end [-]" in text and "ok: final SOC within" in text
    df = pd.read_csv(out)
    assert len(df) == 195 and "battery_discharge_power [W]" in df.columns


def test_run_exit_codes(capsys, tmp_path):
    # 1: solved, but no feasible result (unreachable SOC target); the message says why
    assert main(["run", "--vehicle", "prius", "--cycle", "ECE", "--soc-init", "0.42", "--soc-final", "0.79"]) == 1
    assert "reachable only from an initial SOC" in capsys.readouterr().out
    # 2: bad input, one line naming the setting / the file suffix
    assert main(["run", "--vehicle", "prius", "--cycle", "ECE", "--set", "soc_grid=3"]) == 2
    assert "unknown setting 'soc_grid'" in capsys.readouterr().err
    assert main(["run", "--vehicle", "prius", "--cycle", "ECE", "--out", str(tmp_path / "x.xlsx")]) == 2
    assert ".csv or .parquet" in capsys.readouterr().err


def test_run_with_validation(capsys):
    assert main(["run", "--vehicle", "prius", "--cycle", "ECE", "--strategy", "thermostat", "--validate"]) == 0
    text = capsys.readouterr().out
    assert "forward verdict" in text and "passed" in text
    assert "at equal battery energy" in text and "(judged: a rule-based controller" in text
