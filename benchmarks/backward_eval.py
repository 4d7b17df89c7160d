"""Throughput of the backward model: one time step, a grid of controls x SOC values.

Prints, per vehicle, the time of one ``Powertrain.evaluate`` call on ``n_u`` controls
(powertrain part) and with ``n_soc`` SOC values (battery stepped), and the evaluations per
second. Run: ``python benchmarks/backward_eval.py [--controls 201] [--soc 1001]``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import cycles
import models


def best_of(fn, repeat=5):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controls", type=int, default=201)
    p.add_argument("--soc", type=int, default=1001)
    a = p.parse_args(argv)
    cyc = cycles.load("NEDC")
    print(f"{'vehicle':14s} {'powertrain [ms]':>15s} {'with battery [ms]':>17s} {'cells/s':>10s}  "
          f"(k = 300, {a.controls} controls x {a.soc} SOC)")
    for name in models.vehicle_names():
        veh = models.load_vehicle(name)
        pt = veh.powertrain
        d = pt.demand(cyc)
        grid = {k: np.asarray(v) for k, v in pt.control_grid(a.controls).items()}
        step = d[300]
        t_pt = best_of(lambda pt=pt, step=step, grid=grid: pt.evaluate(step, grid))
        socs = np.linspace(0.45, 0.75, a.soc)
        g2 = {k: v[:, None] for k, v in grid.items()}
        t_b = best_of(lambda pt=pt, step=step, g2=g2, socs=socs: pt.evaluate(step, g2, soc=socs[None, :]), repeat=3)
        n = max(1, len(grid and next(iter(grid.values())))) * a.soc
        print(f"{name:14s} {t_pt * 1e3:15.3f} {t_b * 1e3:17.2f} {n / t_b:10.3g}")


if __name__ == "__main__":
    main()
