"""Backward solve time of each strategy: ``Strategy.solve`` on a fresh problem, warm kernels.

    python benchmarks/solve_speed.py [--cycles NEDC] [--strategies dp ecms aecms thermostat rules]
                                     [--vehicles ...] [--repeat 3]

Per vehicle, cycle and strategy: the best of ``--repeat`` solves, each on a new
``ems.Problem`` (so the problem's cached demand and control table are rebuilt, as a user's
first solve does), after one warm-up solve that compiles the kernels. Uses the public API
only, so the same script times any commit (run two commits one after the other on a quiet
machine to compare them).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import ems  # noqa: E402
import models  # noqa: E402


def best_time(vehicle, cycle, name, repeat):
    ems.strategy(name).solve(ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6))  # warm-up
    best, res = float("inf"), None
    for _ in range(repeat):
        problem = ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6)
        t0 = time.perf_counter()
        res = ems.strategy(name).solve(problem)
        best = min(best, time.perf_counter() - t0)
    return best, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", nargs="+", default=["NEDC"])
    ap.add_argument("--strategies", nargs="+", default=["dp", "ecms", "aecms", "thermostat", "rules"])
    ap.add_argument("--vehicles", nargs="+", default=[v for v in models.vehicle_names() if v != "reference_car"])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    total = 0.0
    for c in a.cycles:
        for v in a.vehicles:
            for s in a.strategies:
                t, res = best_time(v, c, s, a.repeat)
                total += t
                print(f"{c:7s} {v:13s} {s:10s} {1e3 * t:8.1f} ms  fuel {res.fuel_g:9.3f} g  {res.status}", flush=True)
    print(f"total {total:.3f} s")


if __name__ == "__main__":
    main()
