"""Throughput of the SOC-independent powertrain precompute over a whole cycle.

Dynamic programming and ECMS evaluate, once per cycle, every step against every value of
a control grid: ``pt.evaluate(step, grid)`` with the step fields shaped ``(n_steps, 1)``
and the grid shaped ``(1, n_u)``. This script prints, per vehicle and cycle, the time of
that call (best of ``--repeat``: wall-clock time, and the process CPU time, which other
load on the machine disturbs less) and the throughput in (step, control) pairs per second
of wall-clock time. The reference car has no control grid and is evaluated with ``{}``
(one pair per step).

Run: ``python benchmarks/topology_eval.py [--controls 201] [--repeat 3] [--cycles NEDC WLTC3b]``.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import fields

import numpy as np

import cycles
import models
from models.topologies.base import StepDemand


def best_of(fn, repeat: int) -> tuple[float, float]:
    """Shortest wall-clock and shortest CPU time [s] of ``repeat`` calls of ``fn``."""
    wall = cpu = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def column_steps(demand) -> StepDemand:
    """The cycle's steps with every field shaped ``(n_steps, 1)``."""
    s = demand.steps
    return StepDemand(**{f.name: np.asarray(getattr(s, f.name))[:, None] for f in fields(StepDemand)})


def row_grid(powertrain, n: int) -> dict:
    """The powertrain's default control grid of ``n`` values, shaped ``(1, n)`` (``{}``
    for a powertrain without controls)."""
    if not powertrain.control_names:
        return {}
    return {k: np.asarray(v)[None, :] for k, v in powertrain.control_grid(n).items()}


def main(argv=None):
    """Time the full-grid precompute of every vehicle on each cycle and print a table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controls", type=int, default=201)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--cycles", nargs="+", default=["NEDC", "WLTC3b"])
    a = p.parse_args(argv)
    print(f"{'vehicle':14s} {'cycle':8s} {'steps':>6s} {'controls':>8s} {'time [s]':>9s} {'cpu [s]':>8s} "
          f"{'pairs/s':>10s}")
    for cname in a.cycles:
        cyc = cycles.load(cname)
        for name in models.vehicle_names():
            pt = models.load_vehicle(name).powertrain
            d = pt.demand(cyc)
            grid = row_grid(pt, a.controls)
            t, cpu = best_of(lambda pt=pt, d=d, grid=grid: pt.evaluate(column_steps(d), grid), a.repeat)
            n_u = next(iter(grid.values())).size if grid else 1
            print(f"{name:14s} {cname:8s} {d.n_steps:6d} {n_u:8d} {t:9.4f} {cpu:8.4f} {d.n_steps * n_u / t:10.3g}")


if __name__ == "__main__":
    main()
