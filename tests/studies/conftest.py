"""Shared by the study tests: load a script of ``studies/`` as a module."""
import importlib.util
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parents[2] / "studies"


@pytest.fixture
def load_study():
    """``load_study("name")`` imports ``studies/name.py`` and returns the module."""
    def load(name):
        spec = importlib.util.spec_from_file_location(name, STUDIES / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
