"""The tutorial notebooks of studies/tutorials/: paired with their scripts, and run.

Each lesson is a pair, ``NAME.py`` (the source, Jupytext's percent format) and ``NAME.ipynb``
(the same cells, committed without outputs; ``studies/tutorials/jupytext.toml``). The fast
tests read both with Jupytext and compare their cells, so neither can be edited without the
other (``jupytext --sync studies/tutorials/*.py`` after editing a script).

The slow test executes every notebook with nbclient, as a student's Jupyter would: a kernel
of the interpreter running the tests (ipykernel's own kernel spec, whatever kernel specs the
user has installed), the repository root as its working directory, ``EMS_TUTORIAL_OUT``
in ``tmp_path``, matplotlib's inline backend. It checks that no cell fails, that the lesson
prints, shows its figures inline (image outputs) and writes them into the output folder.
``NUMBA_NUM_THREADS`` defaults to 1 here, as in ``test_tutorials.py`` (an environment
variable already set wins).

jupyter_core before 5.8 warns at import (a DeprecationWarning, an error under the project's
``filterwarnings = ["error"]``) that its paths will move to platformdirs; that one warning is
ignored where this module imports the Jupyter packages, nothing else.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Jupyter is migrating its paths", category=DeprecationWarning)
    import jupytext
    import nbformat
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpecManager
    from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = ROOT / "studies" / "tutorials"
SCRIPTS = sorted(TUTORIALS.glob("[0-9]*.py"))
NOTEBOOKS = sorted(TUTORIALS.glob("[0-9]*.ipynb"))


def _cells(path: Path, fmt: str | None = None) -> list[tuple[str, str]]:
    nb = jupytext.read(path, fmt=fmt)
    return [(c.cell_type, c.source) for c in nb.cells]


def test_every_lesson_is_a_script_and_a_notebook():
    assert len(SCRIPTS) >= 5, [p.name for p in SCRIPTS]
    assert [p.stem for p in SCRIPTS] == [p.stem for p in NOTEBOOKS], (
        "each studies/tutorials/NAME.py needs its NAME.ipynb and back: run "
        "`jupytext --sync studies/tutorials/*.py`")
    config = (TUTORIALS / "jupytext.toml").read_text()
    assert 'formats = "ipynb,py:percent"' in config


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_notebook_has_the_cells_of_its_script(script):
    notebook = script.with_suffix(".ipynb")
    py, ipynb = _cells(script, "py:percent"), _cells(notebook)
    for i, (a, b) in enumerate(zip(py, ipynb)):
        assert a == b, (f"cell {i} of {notebook.name} differs from {script.name} (edit the .py, then run "
                        f"`jupytext --sync studies/tutorials/*.py`):\n--- {script.name}:\n{a[1][:600]}\n"
                        f"--- {notebook.name}:\n{b[1][:600]}")
    assert len(py) == len(ipynb), f"{script.name} has {len(py)} cells, {notebook.name} {len(ipynb)}"


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_carries_no_outputs(notebook):
    """Outputs (figures as base64, numbers that move with every change) stay out of git; the
    documentation site shows them executed (``docs/build.sh``)."""
    nb = nbformat.read(notebook, as_version=4)
    run = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not run, (f"{notebook.name}: cells {run} carry outputs; clear them with "
                     f"`jupyter nbconvert --clear-output --inplace {notebook.relative_to(ROOT)}`")


@pytest.mark.slow  # each lesson runs whole cycles end to end
@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_and_shows_its_figures(notebook, tmp_path, monkeypatch):
    out = tmp_path / notebook.stem
    monkeypatch.setenv("EMS_TUTORIAL_OUT", str(out))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend, not a headless one
    if "NUMBA_NUM_THREADS" not in os.environ:
        monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    # no kernel spec directory: "python3" is then ipykernel's own spec, this interpreter
    km = AsyncKernelManager(kernel_name="python3", kernel_spec_manager=KernelSpecManager(kernel_dirs=[]))
    nb = nbformat.read(notebook, as_version=4)
    client = NotebookClient(nb, km=km, timeout=300, resources={"metadata": {"path": str(ROOT)}})
    client.execute(cleanup_kc=True)  # shut the kernel down and close its channels (the manager is ours)

    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    stdout = "".join(o.get("text", "") for o in outputs if o.output_type == "stream" and o.name == "stdout")
    images = [o for o in outputs if o.output_type in ("display_data", "execute_result") and "image/png" in o.data]
    figures = sorted(out.glob("*.png"))
    assert stdout.strip(), f"{notebook.name} printed nothing"
    assert images, f"{notebook.name} showed no figure inline"
    assert figures, f"{notebook.name} wrote no figure into {out}"
    assert all(f.stat().st_size > 1000 for f in figures), [(f.name, f.stat().st_size) for f in figures]
    assert len(images) >= len(figures), f"{notebook.name}: {len(figures)} figures written, {len(images)} shown"
