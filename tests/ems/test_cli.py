"""The ``ems`` command line: listings and exit codes."""
import subprocess
import sys

from ems.cli import main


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
    prius = next(l for l in out.splitlines() if l.startswith("prius"))
    assert prius.split()[1:4] == ["power_split", "1368", "42.7"]
    for name in ("reference_car", "series_hev", "parallel_hev", "insight"):
        assert name in out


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
