"""Execute the tutorial notebooks for the documentation site.

The notebooks ``studies/tutorials/NN_*.ipynb`` are committed without outputs (they are the
Jupytext pairs of the lesson scripts). The site shows them *with* their outputs: this script
executes each one with nbclient, as a student's Jupyter would (a kernel of this interpreter,
ipykernel's own kernel spec; the repository root as working directory; matplotlib's inline
backend; the figures the lesson also writes go into a temporary folder), and writes it with
its outputs to ``docs/tutorials/NAME.ipynb`` (ignored by git), which mkdocs-jupyter renders
without executing again.

A notebook is executed again only when its own file or the toolbox's sources and data
(``cycles/``, ``models/``, ``ems/``) have changed since it was last executed (a stamp in the
executed notebook's metadata), so a second ``docs/build.sh`` costs seconds; ``--force``
executes every notebook. Exit code 1 when a notebook fails (the failing cell's error is
printed).

    python docs/execute_notebooks.py [--force] [NAME ...]
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

with warnings.catch_warnings():  # jupyter_core < 5.8 warns at import about its future paths
    warnings.filterwarnings("ignore", message="Jupyter is migrating its paths", category=DeprecationWarning)
    import nbformat
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpecManager
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "studies" / "tutorials"
TARGET = ROOT / "docs" / "tutorials"
PACKAGES = ("cycles", "models", "ems")
STAMP_KEY = "hev_ems_docs"


def _shown(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def toolbox_hash() -> str:
    """SHA-256 of the toolbox's sources and data (path and content of every file)."""
    h = hashlib.sha256()
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*")):
            if f.is_file() and f.suffix in (".py", ".toml", ".csv") and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(ROOT)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()


def stamp(notebook: Path, toolbox: str) -> str:
    return hashlib.sha256(notebook.read_bytes() + toolbox.encode()).hexdigest()


def up_to_date(notebook: Path, target: Path, key: str) -> bool:
    if not target.is_file():
        return False
    try:
        done = nbformat.read(target, as_version=4)
    except Exception:  # a broken or truncated file: execute again
        return False
    return done.metadata.get(STAMP_KEY, {}).get("stamp") == key


def execute(notebook: Path, target: Path, key: str, timeout: int) -> float:
    """Execute ``notebook`` and write it with its outputs to ``target``; returns the seconds."""
    nb = nbformat.read(notebook, as_version=4)
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}  # the kernel's inline backend
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"ems-docs-{notebook.stem}-") as out:
        env["EMS_TUTORIAL_OUT"] = out
        # no kernel spec directory: "python3" is ipykernel's own spec, this interpreter
        km = AsyncKernelManager(kernel_name="python3", kernel_spec_manager=KernelSpecManager(kernel_dirs=[]))
        # the kernel's log at ERROR: ipykernel 7 warns at every start that its local TCP
        # sockets are not encrypted (a kernel on this machine, for one notebook)
        client = NotebookClient(nb, km=km, timeout=timeout, resources={"metadata": {"path": str(ROOT)}},
                                extra_arguments=["--IPKernelApp.log_level=ERROR"])
        client.execute(cleanup_kc=True, env=env)
    nb.metadata[STAMP_KEY] = {"stamp": key, "source": _shown(notebook)}
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".ipynb.tmp")
    nbformat.write(nb, tmp)
    tmp.replace(target)  # never a half-written notebook for mkdocs to render
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="lessons to execute (file stems, e.g. 01_backward_model); default all")
    ap.add_argument("--force", action="store_true", help="execute even where the stamp says up to date")
    ap.add_argument("--timeout", type=int, default=600, help="seconds per cell (default 600)")
    args = ap.parse_args(argv)
    notebooks = sorted(SOURCE.glob("[0-9]*.ipynb"))
    if args.names:
        unknown = set(args.names) - {p.stem for p in notebooks}
        if unknown:
            ap.error(f"no such lesson: {sorted(unknown)}; the lessons are {[p.stem for p in notebooks]}")
        notebooks = [p for p in notebooks if p.stem in args.names]
    toolbox = toolbox_hash()
    for nb in notebooks:
        target = TARGET / nb.name
        key = stamp(nb, toolbox)
        if not args.force and up_to_date(nb, target, key):
            print(f"{nb.name}: up to date")
            continue
        print(f"{nb.name}: executing ...", flush=True)
        try:
            seconds = execute(nb, target, key, args.timeout)
        except CellExecutionError as e:
            print(f"{nb.name} failed:\n{e}", file=sys.stderr)
            return 1
        print(f"{nb.name}: executed in {seconds:.0f} s -> {_shown(target)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
