"""cycles.load: names, aliases, suggestions."""

from __future__ import annotations

import pytest

import cycles
from cycles import CycleError


@pytest.mark.parametrize(
    ("alias", "name"),
    [("nedc", "NEDC"), ("WLTC_class3b", "WLTC3b"), ("WLTP3b", "WLTC3b"), ("wltc", "WLTC3b"),
     ("wltc class 1", "WLTC1"), ("WLTC-3a", "WLTC3a"), ("FTP-75", "FTP75"), ("HWY", "HWFET"),
     ("la4", "UDDS"), ("ECE-15", "ECE"), ("us06", "US06")],
)
def test_aliases(alias: str, name: str) -> None:
    assert cycles.load(alias).name == name


def test_unknown_name_suggests() -> None:
    with pytest.raises(CycleError, match=r"unknown cycle 'WLTC3c'.*NEDC, ECE, EUDC.*Did you mean 'WLTC3b'"):
        cycles.load("WLTC3c")
    with pytest.raises(CycleError, match=r"Did you mean 'HWFET'"):
        cycles.load("HWFTE")


def test_reexports() -> None:
    for n in ("Cycle", "CycleError", "read_csv", "write_csv", "load", "names"):
        assert hasattr(cycles, n)
    assert cycles.load("NEDC").source.startswith("NEDC")
