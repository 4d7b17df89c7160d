"""Helpers for the component tests: components built from the shipped CSV files in ``models/data/maps``.

Scalars that are not in the CSV files come from the same ADVISOR 2002/2003 data files (see
``models/data/PROVENANCE.md``): LHV 42.6 kJ/g, Prius engine run between 1200 and
4000 rpm (PTC_PRIUS_JPN), NiMH module 6.0 Ah with coulombic efficiency 0.905.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import models.maps
from models.components.battery import BatteryModule
from models.components.electric_machine import MapMachine
from models.components.engine import RPM, Engine
from models.maps import read_table_csv, read_wide_csv

MAPS = Path(models.maps.__file__).resolve().parent / "data" / "maps"


def raw_wide(name):
    """The wide CSV read with the csv module only: (rows, cols, values) as numpy arrays."""
    rows = list(csv.reader((MAPS / name).read_text().splitlines()))
    cols = np.array([float(c) for c in rows[0][1:]])
    x = np.array([float(r[0]) for r in rows[1:]])
    z = np.array([[float(c) for c in r[1:]] for r in rows[1:]])
    return x, cols, z


def measured_fuel_map(name):
    """The raw fuel map of ``name`` with its cells past full load rebuilt as the engine model
    documents (written out here on its own): per row, the measured columns are those at or below
    the full-load torque; past them the fuel
    follows ``F_m + s (T - T_m)`` with ``s`` the larger of the last two columns' slope and
    ``F_m / T_m``. Returns (rows, cols, values, measured mask)."""
    x, y, z = raw_wide(f"{name}_fuel.csv")
    lim = read_table_csv(MAPS / f"{name}_limits.csv")
    t_max = np.interp(x, lim["speed [rad/s]"], lim["max_torque [N m]"])
    n_data = y.size
    if t_max.max() > y[-1] + 1e-6:
        y, z = np.append(y, t_max.max()), np.column_stack([z, z[:, -1]])
    z, measured = z.copy(), np.zeros(z.shape, bool)
    for i, row in enumerate(z):
        n = max(j for j in range(n_data) if y[j] <= t_max[i] + 1e-6)
        measured[i, : n + 1] = True
        s = max((row[n] - row[n - 1]) / (y[n] - y[n - 1]), row[n] / y[n])
        z[i, n + 1:] = row[n] + s * (y[n + 1:] - y[n])
    return x, y, z, measured


def build_engine(name, idle_rpm, min_rpm, max_rpm, **kw):
    fuel_map = read_wide_csv(MAPS / f"{name}_fuel.csv", "rad/s", "N m")
    lim = read_table_csv(MAPS / f"{name}_limits.csv")
    return Engine(name, fuel_map, lim["speed [rad/s]"], lim["max_torque [N m]"], lim["closed_throttle_torque [N m]"],
                  idle_rpm * RPM, min_rpm * RPM, max_rpm * RPM, **kw)


def build_machine(name, **kw):
    eff = read_wide_csv(MAPS / f"{name}_efficiency.csv", "rad/s", "N m")
    lim = read_table_csv(MAPS / f"{name}_limits.csv")
    return MapMachine(name, eff, lim["speed [rad/s]"], lim["max_motor_torque [N m]"],
                      lim["max_generator_torque [N m]"], **kw)


def build_module(capacity_Ah=6.0, coulombic_efficiency=0.905):
    t = read_table_csv(MAPS / "ESS_NIMH6_module.csv")
    return BatteryModule("ESS_NIMH6", t["soc [-]"], t["ocv [V]"], t["r_discharge [ohm]"], t["r_charge [ohm]"],
                         capacity_Ah=capacity_Ah, coulombic_efficiency=coulombic_efficiency, mass_kg=0.998)




def drift_resistance(battery, soc, dt):
    """``(dV_oc/dSOC) dt / (2 * 3600 Q)`` [ohm] by hand: the slope of the battery's own OCV table
    segment holding ``soc`` (the right-hand one at a breakpoint, the last one at the table's end)."""
    s, v = battery.soc_tables()[:2]
    soc = np.asarray(soc, float)
    j = np.clip(np.searchsorted(s, soc, side="right") - 1, 0, s.size - 2)
    slope = (v[j + 1] - v[j]) / (s[j + 1] - s[j])
    return 0.5 * slope * np.asarray(dt, float) / (3600.0 * battery.capacity_Ah)
