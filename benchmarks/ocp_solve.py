"""OCP solve time against DP: where the time of ``ems.strategy("ocp")`` goes.

For each vehicle and cycle (charge-sustaining from SOC 0.6): the DP that fixes the engine
pattern (default grids), the per-interval fits of the exact model, the NLP solves (IPOPT)
and the exact evaluation, against a default DP solve; fuel of both on the exact model.

    python benchmarks/ocp_solve.py
    python benchmarks/ocp_solve.py --vehicles prius --cycles NEDC WLTC3b
"""
from __future__ import annotations

import argparse
import time

import ems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=["series_hev", "parallel_hev", "prius", "insight"])
    ap.add_argument("--cycles", nargs="+", default=["NEDC", "WLTC3b"])
    a = ap.parse_args(argv)
    ems.strategy("ocp").solve(ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6))  # compile / import once
    print(f"{'vehicle':13s} {'cycle':7s} {'dp [s]':>7s} {'ocp [s]':>8s} {'setup [s]':>9s} {'nlp [s]':>8s} {'iter':>5s} "
          f"{'solves':>6s} {'intervals':>9s} {'dp fuel [g]':>11s} {'ocp fuel [g]':>12s} {'ocp/dp':>7s}  ipopt")
    for v in a.vehicles:
        for c in a.cycles:
            p = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
            try:
                p.check()
            except ValueError as e:
                print(f"{v:13s} {c:7s} cannot follow the cycle: {e}")
                continue
            t = time.perf_counter()
            dp = ems.DynamicProgramming().solve(ems.Problem(vehicle=v, cycle=c, soc_init=0.6))
            t_dp = time.perf_counter() - t
            r = ems.strategy("ocp").solve(ems.Problem(vehicle=v, cycle=c, soc_init=0.6))
            i = r.info
            print(f"{v:13s} {c:7s} {t_dp:7.2f} {r.computation_time_s:8.2f} {i['setup_time_s']:9.2f} "
                  f"{i['nlp_time_s']:8.2f} "
                  f"{i['ipopt_iterations']:5d} {i['nlp_solves']:6d} {i['free_intervals']:9d} {dp.fuel_g:11.2f} "
                  f"{r.fuel_g:12.2f} {r.fuel_g / dp.fuel_g:7.4f}  {i['ipopt_status']}")
    print("setup: the DP for the engine pattern, the fits (sampling the exact model on every engine-on interval) and "
          "building the NLP with its derivatives; "
          "nlp: IPOPT solves incl. the exact evaluation after each")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
