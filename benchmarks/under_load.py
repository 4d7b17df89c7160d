"""Robust under load: dynamic programming, a grid evaluation and the forward model, quiet and
with one core busy with another process.

    python benchmarks/under_load.py [--repeat 3] [--busy 1]

Times (median of ``--repeat``, after a warm-up) of: the DP backward recursion of
``parallel_hev`` on the NEDC at 1001 SOC x 201 controls (numba's OpenMP threads); building
the Prius's ECMS control table on the UDDS (the grid evaluation on the toolbox's thread
pool); one closed-loop NEDC of ``parallel_hev`` under ECMS on the forward model. Each is
timed on a quiet machine, then with ``--busy`` processes spinning in a busy loop beside it
(started by this script, stopped at its end), and the ratio is compared with issue 17's
target (at most 2x the quiet time with one core busy). The thread settings in force are
printed: ``EMS_NUM_THREADS`` and ``OMP_WAIT_POLICY`` (:mod:`models.jit`; set
``OMP_WAIT_POLICY=ACTIVE`` before the run to see what spinning OpenMP threads cost).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numba  # noqa: E402
import numpy as np  # noqa: E402

import ems  # noqa: E402
import models  # noqa: E402
from models.forward import ForwardModel  # noqa: E402
from models.jit import pool_threads  # noqa: E402

TARGET = 2.0


def median_time(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def jobs():
    p = ems.Problem(vehicle="parallel_hev", cycle="NEDC", soc_init=0.6)
    p.table(201)
    dp = ems.DynamicProgramming(backend="numba", soc_points=1001, control_points=201, engine_state=False)
    prius = models.load_vehicle("prius")
    ecms = ems.strategy("ecms").solve(p)
    return {
        "DP backward, parallel_hev NEDC 1001 x 201": lambda: dp.backward(p),
        "ECMS table, prius UDDS (grid evaluation)": lambda: ems.Problem(vehicle=prius, cycle="UDDS").table(101),
        "forward closed loop, parallel_hev NEDC ECMS": lambda: ForwardModel(p.vehicle, p.cycle).simulate(
            ecms.controller(), 0.6),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--busy", type=int, default=1, help="busy-loop processes beside the benchmark")
    a = ap.parse_args(argv)
    work = jobs()
    quiet = {k: median_time(f, a.repeat) for k, f in work.items()}
    print(f"numba threads {numba.get_num_threads()} ({numba.threading_layer()} layer), pool threads "
          f"{pool_threads()}, EMS_NUM_THREADS={os.environ.get('EMS_NUM_THREADS', '')!r}, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '')!r}, {os.cpu_count()} cores")
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    try:
        time.sleep(0.5)
        loaded = {k: median_time(f, a.repeat) for k, f in work.items()}
    finally:
        for b in busy:
            b.kill()
    print(f"{'':45s} {'quiet':>8s} {'loaded':>8s} {'ratio':>6s}  (target <= {TARGET:g}x with {a.busy} busy)")
    for k in work:
        r = loaded[k] / quiet[k]
        print(f"{k:45s} {quiet[k]:7.3f}s {loaded[k]:7.3f}s {r:6.2f}  {'ok' if r <= TARGET else 'above target'}")


if __name__ == "__main__":
    main()
