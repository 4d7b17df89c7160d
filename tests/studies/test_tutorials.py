"""The tutorial scripts of studies/tutorials/ run headless and write their figures.

Every lesson runs in full as a notebook (``test_notebooks.py``: a Jupyter kernel, figures
shown inline and written, the printed output checked), and each notebook is checked to hold
the cells of its script. What only the script path does, drawing with matplotlib's Agg
backend without a kernel (``ems.report.lesson``), is run here on the shortest lesson, as a
student would run it: in its own interpreter, from the repository root, with
``EMS_TUTORIAL_OUT`` pointing into ``tmp_path``. ``NUMBA_NUM_THREADS`` defaults to 1 here: the
DP kernel's OpenMP threads slow down many times over when the cores are shared with other
jobs (an environment variable already set wins).
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = ROOT / "studies" / "tutorials"
SCRIPTS = sorted(TUTORIALS.glob("[0-9]*.py"))
#: the lesson run as a script (about 5 s; the others take 20-40 s each, run as notebooks)
HEADLESS = [TUTORIALS / "05_forward_validation.py"]


def test_there_are_at_least_five_lessons():
    assert len(SCRIPTS) >= 5, [p.name for p in SCRIPTS]
    assert (TUTORIALS / "README.md").is_file()
    assert all(p in SCRIPTS for p in HEADLESS), HEADLESS


@pytest.mark.slow  # a whole lesson end to end
@pytest.mark.parametrize("script", HEADLESS, ids=[p.stem for p in HEADLESS])
def test_tutorial_runs_as_a_script_and_writes_figures(script, tmp_path):
    out = tmp_path / script.stem
    env = dict(os.environ, EMS_TUTORIAL_OUT=str(out))
    env.pop("MPLBACKEND", None)  # the lesson picks Agg itself when no kernel runs it
    env.setdefault("NUMBA_NUM_THREADS", "1")
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    figures = sorted(out.glob("*.png"))
    assert figures, f"{script.name} wrote no figure into {out}"
    assert all(f.stat().st_size > 1000 for f in figures), [(f.name, f.stat().st_size) for f in figures]
