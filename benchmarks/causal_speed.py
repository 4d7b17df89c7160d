"""Backward runs of the causal strategies: ``Strategy.solve`` from a fresh problem of a loaded vehicle.

    python benchmarks/causal_speed.py [--cycles UDDS NEDC WLTC3b] [--vehicles ...] [--repeat 5]

Per vehicle, cycle and strategy, the best of ``--repeat`` solves, each on a new
``ems.Problem`` of the same loaded vehicle (so the cycle's demand, its check and every table
are rebuilt, the result built and evaluated on the backward model, as a user's solve does),
after a warm-up solve that compiles or loads the kernels. Strategies: the thermostat, the
mode rules (power follower for the series HEV), ECMS at a given equivalence factor (the one
its tuning finds, so that the run is the tuned run), ECMS with its automatic tuning, and
A-ECMS. The last lines compare the Prius on the UDDS with the targets of issue 17 (10 ms for
a run at given settings, 50 ms for ECMS with its tuning) and with FASTSim 3 (Rust), which
simulates its Prius on the UDDS in 50-80 ms on this machine (issue 17's measurement).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import ems  # noqa: E402
import models  # noqa: E402

TARGET_S = 0.010  # a causal run at given settings (issue 17)
TARGET_TUNED_S = 0.050  # ECMS with its automatic tuning
FASTSIM_S = (0.050, 0.080)  # FASTSim 3, its Prius on the UDDS (issue 17)


def best_time(vehicle, cycle, strategy, repeat):
    strategy.solve(ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6))  # warm-up
    best, res = float("inf"), None
    for _ in range(repeat):
        problem = ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6)
        t0 = time.perf_counter()
        res = strategy.solve(problem)
        best = min(best, time.perf_counter() - t0)
    return best, res


def strategies(vehicle, cycle):
    """``{label: strategy}``; ECMS at the factor its tuning finds on this problem."""
    tuned = ems.strategy("ecms").solve(ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6))
    s = tuned.info.get("equivalence_factor")
    out = {"thermostat": ems.strategy("thermostat"), "rules": ems.strategy("rules")}
    if s is not None:
        out[f"ecms s={s:.3f}"] = ems.strategy("ecms", equivalence_factor=s)
    out["ecms tuned"] = ems.strategy("ecms")
    out["aecms"] = ems.strategy("aecms")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", nargs="+", default=["UDDS", "NEDC", "WLTC3b"])
    ap.add_argument("--vehicles", nargs="+",
                    default=[v for v in models.vehicle_names() if models.load_vehicle(v).battery is not None])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    prius_udds = {}
    print(f"{'cycle':7s} {'vehicle':13s} {'strategy':16s} {'time':>9s}  {'fuel':>10s}  status")
    for c in a.cycles:
        for name in a.vehicles:
            vehicle = models.load_vehicle(name)
            for label, strat in strategies(vehicle, c).items():
                t, res = best_time(vehicle, c, strat, a.repeat)
                if (name, c) == ("prius", "UDDS"):
                    prius_udds[label.split(" s=")[0] + (" given s" if " s=" in label else "")] = t
                print(f"{c:7s} {name:13s} {label:16s} {1e3 * t:7.1f} ms  {res.fuel_g:8.2f} g  {res.status}", flush=True)
    if prius_udds:
        print(f"\nprius on UDDS against the targets (FASTSim 3: {1e3 * FASTSIM_S[0]:.0f}-{1e3 * FASTSIM_S[1]:.0f} ms):")
        for label, t in prius_udds.items():
            target = TARGET_TUNED_S if label == "ecms tuned" else TARGET_S
            print(f"  {label:16s} {1e3 * t:7.1f} ms   x target {t / target:5.2f} ({1e3 * target:.0f} ms)   "
                  f"FASTSim / this {FASTSIM_S[0] / t:5.1f}-{FASTSIM_S[1] / t:5.1f}x")


if __name__ == "__main__":
    main()
