"""Packaging hygiene: one version source, and no reference to files outside the repository."""
import importlib.metadata
from pathlib import Path

import pytest

import ems

ROOT = Path(__file__).resolve().parents[1]


def test_installed_version_is_the_package_version():
    # pyproject.toml reads its version from ems.__version__ (dynamic = ["version"]); an
    # install made before a version change shows up here until it is reinstalled
    assert importlib.metadata.version("hev-ems") == ems.__version__


# paths of the workspace the project was built in, which a clone of the repository does not have
OUTSIDE = ("shared/" + "data-raw", "../" + "shared", "DESIGN" + ".md", "STYLE" + ".md")
CHECKED = ["README.md", "cycles", "tools", "tests", "studies", "benchmarks", "models/data/PROVENANCE.md"]


def _files():
    for name in CHECKED:
        p = ROOT / name
        if p.is_file():
            yield p
        else:
            yield from (f for f in sorted(p.rglob("*")) if f.suffix in (".py", ".md", ".toml") and f.is_file())


@pytest.mark.parametrize("pattern", OUTSIDE)
def test_no_reference_to_files_outside_the_repository(pattern):
    hits = [str(f.relative_to(ROOT)) for f in _files() if pattern in f.read_text(encoding="utf-8")]
    assert not hits, f"{pattern!r} in {hits}"
