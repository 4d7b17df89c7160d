"""Session fixtures: components built from the shipped CSV files (see compdata.py)."""
from __future__ import annotations

import pytest
from compdata import build_engine, build_machine, build_module

from models.components.battery import ModulePack


@pytest.fixture(scope="session")
def prius_engine():
    return build_engine("FC_PRIUS_JPN", 1000, 1200, 4000, start_fuel_g=1.0, displacement_L=1.5, inertia_kgm2=0.18)


@pytest.fixture(scope="session")
def si95_engine():
    return build_engine("FC_SI95", 800, 1000, 6000, displacement_L=1.9)


@pytest.fixture(scope="session")
def mg2():
    return build_machine("MC_PRIUS_JPN", inertia_kgm2=0.0226)


@pytest.fixture(scope="session")
def mg1():
    return build_machine("GC_PRIUS_JPN", inertia_kgm2=0.0226)


@pytest.fixture(scope="session")
def nimh_module():
    return build_module()


@pytest.fixture(scope="session")
def pack40(nimh_module):
    return ModulePack(nimh_module, n_series=40, max_discharge_current_A=80.0, max_charge_current_A=80.0,
                      soc_min=0.2, soc_max=0.9)


@pytest.fixture(scope="session")
def pack40_table(pack40):
    return pack40.as_table()
