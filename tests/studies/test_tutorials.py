"""The tutorial scripts of studies/tutorials/ run headless and write their figures.

Each script runs in its own interpreter (as a student would run it), from the repository
root, with ``EMS_TUTORIAL_OUT`` pointing into ``tmp_path`` and the Agg backend.
``NUMBA_NUM_THREADS`` defaults to 1 here: the DP kernel's OpenMP threads slow down many
times over when the cores are shared with other jobs (an environment variable already set
wins).
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each tutorial runs whole cycles end to end

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = ROOT / "studies" / "tutorials"
SCRIPTS = sorted(TUTORIALS.glob("*.py"))


def test_there_are_at_least_five_lessons():
    assert len(SCRIPTS) >= 5, [p.name for p in SCRIPTS]
    assert (TUTORIALS / "README.md").is_file()


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_tutorial_runs_and_writes_figures(script, tmp_path):
    out = tmp_path / script.stem
    env = dict(os.environ, EMS_TUTORIAL_OUT=str(out), MPLBACKEND="Agg")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    figures = sorted(out.glob("*.png"))
    assert figures, f"{script.name} wrote no figure into {out}"
    assert all(f.stat().st_size > 1000 for f in figures), [(f.name, f.stat().st_size) for f in figures]
