"""Sizing sweeps: the ``[vehicle_sweep]`` table of a study file.

A sweep changes vehicle data by dotted path (the paths of :func:`models.load_vehicle`'s
overrides) and makes one *design* per combination; every vehicle of the study is run in
every design::

    [vehicle_sweep]
    mode = "product"                      # Cartesian product of the lists (the default)
    "battery.n_series" = [20, 30, 40, 50]
    "motor.torque_scale" = [0.8, 1.0, 1.2]

``mode = "zip"`` pairs the lists element by element (equal lengths). ``mode = "lhs"`` draws
``samples`` designs from a Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`, with
``seed``), each path then given as its range ``[low, high]``; a path whose two ends are
whole numbers (battery modules) gets whole numbers.

Mass: ``chassis.mass_kg`` is the test mass of the whole car. Unless the sweep sets the mass
itself or says ``mass_follows_components = false``, each design's test mass is the
vehicle's plus the change of its battery-and-machine mass
(:attr:`models.vehicle.Vehicle.component_mass_kg`: module mass x modules, machine mass x
torque scale; the engines' data give no mass, so an engine scale leaves the mass as it
is). Every design of every vehicle is built before anything runs: a path or value that a
vehicle cannot take raises :class:`ems.study.StudyError` naming the file, the design and the
override's own message.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

MODES = ("product", "zip", "lhs")
OPTIONS = {"mode", "samples", "seed", "mass_follows_components"}
MASS = "chassis.mass_kg"


@dataclass(frozen=True)
class Design:
    """One point of a sweep: its label and the overrides it applies (``{}``: no sweep)."""

    label: str
    values: tuple = ()  # ((path, value), ...), in the sweep's order

    @property
    def overrides(self) -> dict:
        return dict(self.values)


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"battery": {"n_series": [..]}}`` (unquoted dotted keys in TOML) -> ``{"battery.n_series": [..]}``."""
    out = {}
    for k, v in table.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, path + "."))
        else:
            out[path] = v
    return out


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _label(values) -> str:
    names = [p.rsplit(".", 1)[-1] for p, _ in values]
    if len(set(names)) < len(names):  # the same field name in two sections: the whole path
        names = [p for p, _ in values]
    return " ".join(f"{n}={v:g}" if _number(v) else f"{n}={v}" for n, (_, v) in zip(names, values))


def parse(table: dict, where: str, error) -> tuple[tuple[Design, ...], bool]:
    """The designs of a ``[vehicle_sweep]`` table and whether the mass follows the
    components; raises ``error`` (a :class:`ems.study.StudyError`) naming ``where`` for a
    malformed table. The values themselves are checked by :func:`designs_for`."""
    from models.settings import closest

    if not isinstance(table, dict):
        raise error(f"{where} must be a table of 'section.field' = [values], got {table!r}")
    options = {k: table[k] for k in OPTIONS if k in table}
    paths = _flatten({k: v for k, v in table.items() if k not in OPTIONS})
    mode = options.get("mode", "product")
    if mode not in MODES:
        raise error(f"{where}: mode = {mode!r}{closest(str(mode), MODES)}; the modes are {list(MODES)}")
    follow = options.get("mass_follows_components", True)
    if not isinstance(follow, bool):
        raise error(f"{where}: mass_follows_components = {follow!r} must be true or false")
    if not paths:
        raise error(f"{where} sweeps nothing; add e.g. \"battery.n_series\" = [30, 40]")
    for p, v in paths.items():
        if "." not in p:
            raise error(f"{where}: {p!r} is not a 'section.field' path (e.g. \"battery.n_series\"); "
                        f"the options are {sorted(OPTIONS)}")
        if not isinstance(v, list) or not v:
            raise error(f"{where}: {p} = {v!r} must be a non-empty list of values")
    for k in ("samples", "seed"):
        if k in options and mode != "lhs":
            raise error(f"{where}: {k} is for mode = \"lhs\" only (mode is {mode!r})")
    keys = list(paths)
    if mode == "product":
        combos = list(itertools.product(*(paths[k] for k in keys)))
    elif mode == "zip":
        lengths = {k: len(v) for k, v in paths.items()}
        if len(set(lengths.values())) > 1:
            raise error(f"{where}: mode = \"zip\" pairs the lists element by element, but their lengths differ: "
                        f"{lengths}")
        combos = list(zip(*(paths[k] for k in keys)))
    else:
        combos = _latin_hypercube(paths, options, where, error)
    designs = tuple(Design(_label(tuple(zip(keys, c))), tuple(zip(keys, c))) for c in combos)
    if len({d.label for d in designs}) < len(designs):
        raise error(f"{where}: the sweep gives the same design twice ({[d.label for d in designs]}); "
                    f"remove the repeated values")
    return designs, follow and MASS not in paths


def _latin_hypercube(paths: dict, options: dict, where: str, error) -> list[tuple]:
    from scipy.stats import qmc

    n = options.get("samples")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise error(f"{where}: mode = \"lhs\" needs samples = a whole number >= 1, got {n!r}")
    seed = options.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise error(f"{where}: seed = {seed!r} must be a whole number")
    lo, hi, whole = [], [], []
    for p, v in paths.items():
        if len(v) != 2 or not all(_number(x) for x in v) or not v[0] < v[1]:
            raise error(f"{where}: {p} = {v!r}: with mode = \"lhs\" each path is a range [low, high] of two numbers "
                        f"with low < high")
        lo.append(float(v[0]))
        hi.append(float(v[1]))
        whole.append(all(isinstance(x, int) for x in v))
    x = qmc.scale(qmc.LatinHypercube(d=len(paths), seed=seed).random(n), lo, hi)
    return [tuple(int(round(c)) if w else float(c) for c, w in zip(row, whole)) for row in x]


def designs_for(vehicle: str, designs, follow_mass: bool, overrides: dict, where: str, error) -> list[tuple]:
    """``(design, overrides, vehicle data)`` of every design of ``vehicle``: the study's
    ``overrides``, the design's values and, with ``follow_mass``, the test mass moved by the
    change of the component mass. Builds each design's vehicle (so a bad value raises here,
    naming the design)."""
    import models

    base = models.load_vehicle(vehicle, overrides=overrides or None) if follow_mass else None
    out = []
    for d in designs:
        ov = {**overrides, **d.overrides}
        try:
            veh = models.load_vehicle(vehicle, overrides=ov or None)
            if follow_mass and d.values:
                ov[MASS] = base.chassis.mass_kg + veh.component_mass_kg - base.component_mass_kg
                veh = models.load_vehicle(vehicle, overrides=ov)
        except ValueError as e:
            raise error(f"{where}: vehicle {vehicle!r}, design {d.label!r}: {e}") from None
        out.append((d, ov, veh.data))
    return out


def design_columns(designs) -> list[str]:
    """The swept paths, in order (the results table gets one column per path)."""
    return list(dict.fromkeys(p for d in designs for p, _ in d.values))


def pareto_front(cost: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Mask of the designs no other design beats in both ``cost`` and ``size`` (lower is
    better in both; ties kept)."""
    cost, size = np.asarray(cost, float), np.asarray(size, float)
    keep = np.ones(len(cost), bool)
    for i in range(len(cost)):
        better = (cost <= cost[i]) & (size <= size[i]) & ((cost < cost[i]) | (size < size[i]))
        keep[i] = not better.any()
    return keep
