"""Rebuild the map files in ``models/data/maps`` from the raw ADVISOR data in a folder ``RAW``.

The raw material is NREL ADVISOR 2002/2003 (``Copyright 2003-2010 Alliance for Sustainable
Energy, LLC``), as kept in the public repository ``huckl3b3rry87/ADVISOR_555`` (commit
``c99ec0850f04662c0aec9f9d52d8e279e9b60e17``): the numeric tables of its data files

* ``data/fuel_converter/FC_PRIUS_JPN.m``, ``FC_SI95.m``, ``FC_INSIGHT.m``, ``FC_SI41_emis.m``,
  ``FC_SI63_emis.m`` (engines),
* ``data/motor/MC_PRIUS_JPN.m`` and ``data/generator/GC_PRIUS_JPN.m`` (the Prius MG2 and MG1),
* ``data/energy_storage/ESS_NIMH6.m`` (the NiMH module),

each extracted to ``RAW/<NAME>.json`` with every scale factor the .m file applies applied as
written there (rpm -> rad/s, lb-ft -> N m, the x0.95 inverter factor of the machine
efficiencies, g/kWh or ug/(W s) -> g/s). The script reads these JSON fields: engines
``speed_rad_s``, ``torque_Nm``, ``fuel_g_s.data`` (rows = speed), ``max_torque_Nm.data``,
``closed_throttle_torque_Nm.data``; machines ``speed_rad_s``, ``torque_Nm``,
``efficiency.data``, ``max_torque_Nm.data`` and (MC only) ``max_gen_torque_Nm.data``;
battery ``module.soc``, ``module.voc_V``, ``module.r_dis_ohm``, ``module.r_chg_ohm``.
``models/data/PROVENANCE.md`` says what each shipped file holds. This script only changes
layout and sign conventions; it never changes a number except where stated:

* engine maps: fuel rate [g/s] over speed [rad/s] (rows) and torque [N m] (columns),
  copied as they are; the limit curves in a second file.
* electric machines: efficiency [-] over speed [rad/s] and torque [N m] in the toolbox's
  convention (torque > 0 motoring). The Prius generator file (GC_PRIUS_JPN) gives the
  *input* torque (> 0 generating), so its torque axis is negated and re-sorted.
* battery: the NiMH module table (per module: OCV [V], discharge and charge resistance [ohm]).

Run from the repository root: ``python tools/build_models_data.py RAW [--out DIR]``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "models" / "data" / "maps"

ENGINES = ["FC_PRIUS_JPN", "FC_SI95", "FC_INSIGHT", "FC_SI41_emis", "FC_SI63_emis"]
MACHINES = ["MC_PRIUS_JPN", "GC_PRIUS_JPN"]


def write_wide(path: Path, row_name: str, col_name: str, rows, cols, values, fmt="%.6g"):
    lines = [",".join([f"{row_name} \\ {col_name}"] + [f"{c:.6g}" for c in cols])]
    for r, vals in zip(rows, values):
        lines.append(",".join([f"{r:.6g}"] + [fmt % v for v in vals]))
    path.write_text("\n".join(lines) + "\n")


def write_table(path: Path, header, columns):
    lines = [",".join(header)]
    for row in zip(*columns):
        lines.append(",".join(f"{v:.6g}" for v in row))
    path.write_text("\n".join(lines) + "\n")


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def build(raw: Path, out: Path = OUT) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    report = []
    for name in ENGINES:
        d = json.loads((raw / f"{name}.json").read_text())
        w = np.array(d["speed_rad_s"])
        T = np.array(d["torque_Nm"])
        fuel = np.array(d["fuel_g_s"]["data"], dtype=float)
        assert fuel.shape == (w.size, T.size), name
        f1 = out / f"{name}_fuel.csv"
        write_wide(f1, "speed [rad/s]", "torque [N m]", w, T, fuel)
        f2 = out / f"{name}_limits.csv"
        write_table(f2, ["speed [rad/s]", "max_torque [N m]", "closed_throttle_torque [N m]"],
                    [w, d["max_torque_Nm"]["data"], d["closed_throttle_torque_Nm"]["data"]])
        report += [f"{f1.name} ({sha(f1)}) and {f2.name} ({sha(f2)}) from {name}.json"]
    for name in MACHINES:
        d = json.loads((raw / f"{name}.json").read_text())
        w = np.array(d["speed_rad_s"])
        T = np.array(d["torque_Nm"])
        eff = np.array(d["efficiency"]["data"], dtype=float)
        assert eff.shape == (w.size, T.size), name
        tmax = np.array(d["max_torque_Nm"]["data"], dtype=float)
        if name.startswith("GC_"):
            # input torque (> 0 generating) -> machine torque (> 0 motoring)
            T = -T[::-1] + 0.0
            eff = eff[:, ::-1]
            tmot, tgen = tmax, -tmax
        else:
            tmot, tgen = tmax, np.array(d["max_gen_torque_Nm"]["data"], dtype=float)
        f1 = out / f"{name}_efficiency.csv"
        write_wide(f1, "speed [rad/s]", "torque [N m]", w, T, eff)
        f2 = out / f"{name}_limits.csv"
        write_table(f2, ["speed [rad/s]", "max_motor_torque [N m]", "max_generator_torque [N m]"],
                    [w, tmot, tgen])
        report += [f"{f1.name} ({sha(f1)}) and {f2.name} ({sha(f2)}) from {name}.json"]
    d = json.loads((raw / "ESS_NIMH6.json").read_text())["module"]
    f = out / "ESS_NIMH6_module.csv"
    write_table(f, ["soc [-]", "ocv [V]", "r_discharge [ohm]", "r_charge [ohm]"],
                [d["soc"], d["voc_V"], d["r_dis_ohm"], d["r_chg_ohm"]])
    report += [f"{f.name} ({sha(f)}) from ESS_NIMH6.json (module columns)"]
    return report


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("raw", type=Path, metavar="RAW",
                   help="folder of the ADVISOR data extracted to JSON (see the module docstring)")
    p.add_argument("--out", type=Path, default=OUT, help="output folder (default: models/data/maps)")
    args = p.parse_args()
    for line in build(args.raw, args.out):
        print(line)
