"""Closed-loop speed of the forward model: wall time of one full cycle per vehicle and strategy.

    python benchmarks/forward_speed.py [--cycles NEDC WLTC3b] [--strategies dp ecms] [--vehicles ...]
                                       [--repeat 3] [--reference]

Per run: the best of ``--repeat`` closed-loop simulations (``ForwardModel.simulate`` with the
strategy's controller; the backward solve, the controller's set-up and the first, compiling
run excluded) and its ratio to the 1 s target of issue 4 (``x target`` < 1: faster). With
``--reference`` the same runs on the reference evaluation (``compiled=False``; the DP and ECMS
policies then evaluate their grids through ``Powertrain.evaluate``), and the speed-up. The machine is
shared and timings are noisy: compare numbers of one invocation only.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import ems  # noqa: E402
import models  # noqa: E402
from models.forward import ForwardModel  # noqa: E402

TARGET_S = 1.0


def loop_time(problem, strat, compiled, repeat):
    """Best wall time [s] of ``repeat`` closed-loop runs (after one warm-up run) and the run."""
    best, run = float("inf"), None
    for k in range(repeat + 1):
        policy = strat.controller(problem)
        if not compiled and hasattr(policy, "_fast"):
            policy._fast = None
        model = ForwardModel(problem.vehicle, problem.cycle, compiled=compiled)
        t0 = time.perf_counter()
        run = model.simulate(policy, problem.soc_init)
        if k:
            best = min(best, time.perf_counter() - t0)
    return best, run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", nargs="+", default=["NEDC"])
    ap.add_argument("--strategies", nargs="+", default=["dp", "ecms"])
    ap.add_argument("--vehicles", nargs="+", default=models.vehicle_names())
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reference", action="store_true", help="also time the reference evaluation")
    a = ap.parse_args(argv)
    for c in a.cycles:
        for v in a.vehicles:
            for s in a.strategies:
                problem = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
                strat = ems.strategy(s)
                if strat.solve(problem).status == "cycle_infeasible":
                    print(f"{c:7s} {v:13s} {s:6s} the vehicle cannot follow the cycle", flush=True)
                    continue
                t, run = loop_time(problem, strat, True, a.repeat)
                line = (f"{c:7s} {v:13s} {s:6s} loop {t:6.3f} s  x target {t / TARGET_S:5.2f}  "
                        f"fuel {run.fuel_g:9.3f} g  SOC {run.soc_final:.5f}")
                if a.reference:
                    t_ref, ref = loop_time(problem, strat, False, max(1, a.repeat // 2))
                    same = ref.fuel_g == run.fuel_g and ref.soc_final == run.soc_final
                    line += f"  reference {t_ref:6.3f} s  speed-up {t_ref / t:5.1f}  {'identical' if same else 'DIFFERENT'}"
                print(line, flush=True)


if __name__ == "__main__":
    main()
