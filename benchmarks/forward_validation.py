"""Forward validation matrix: every vehicle x strategy in closed loop on the forward model.

    python benchmarks/forward_validation.py [--cycles NEDC WLTC3b] [--strategies dp ecms thermostat]
                                            [--vehicles ...] [--dt 0.1] [--out out/forward.csv]

For each run: the verdict of ``ems.validate`` (speed within the +-2 km/h / +-1 s band, no limit
violated; fuel within 3 % of the backward prediction and final SOC within 0.01 for the strategies
that steer to a final SOC, fuel at equal battery energy within 3 % for the rule-based ones, marked
``*``), the figures behind it,
and the wall time of the closed-loop simulation (the backward solve excluded) and its ratio to the
1 s target of issue 4 (``x1s``). Where a vehicle cannot follow a cycle, the deficit is printed
instead. ``benchmarks/forward_speed.py`` times the loop alone (best of several runs, against the
reference evaluation with ``--reference``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import pandas as pd  # noqa: E402

import ems  # noqa: E402
import models  # noqa: E402
from models.forward import ForwardModel, ForwardSettings  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", nargs="+", default=["NEDC", "WLTC3b"])
    ap.add_argument("--strategies", nargs="+", default=["dp", "ecms", "thermostat"])
    ap.add_argument("--vehicles", nargs="+", default=models.vehicle_names())
    ap.add_argument("--dt", type=float, default=ForwardSettings.dt_s)
    ap.add_argument("--out", default="")
    a = ap.parse_args(argv)
    rows = []
    for c in a.cycles:
        for v in a.vehicles:
            for s in a.strategies:
                problem = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
                strat = ems.strategy(s)
                t0 = time.perf_counter()
                f = ems.validate(strat, problem, dt_s=a.dt)
                total = time.perf_counter() - t0
                row = f.summary()
                row["validate_time [s]"] = total
                if f.run is not None:  # the closed loop alone (backward solve and controller set-up excluded)
                    policy = strat.controller(problem)
                    t1 = time.perf_counter()
                    ForwardModel(problem.vehicle, problem.cycle, ForwardSettings(dt_s=a.dt)).simulate(policy, 0.6)
                    row["loop_time [s]"] = time.perf_counter() - t1
                rows.append(row)
                tail = f.deficit[:80] if f.deficit else "; ".join(f.reasons)[:110]
                print(f"{c:7s} {v:13s} {s:10s} {'PASS' if f.passed else 'FAIL'}  "
                      f"v err {row['speed_error_max [km/h]']:5.2f} km/h  fuel {100 * row['fuel_error [-]']:+5.1f} %  "
                      f"SOC {row['soc_error [-]']:+.4f}  "
                      f"at equal energy {100 * row['soc_corrected_fuel_error [-]']:+5.1f} %"
                      f"{'*' if row['fuel_judged'] != 'as run' else ' '}  "
                      f"loop {row.get('loop_time [s]', float('nan')):5.2f} s "
                      f"(x1s {row.get('loop_time [s]', float('nan')) / 1.0:4.2f})  {tail}",
                      flush=True)
    df = pd.DataFrame(rows)
    ok = int(df["passed"].sum())
    cannot = int((df["deficit"] != "").sum())
    print(f"{ok} of {len(df)} runs pass; {cannot} cannot follow the cycle (deficit reported); "
          f"{len(df) - ok - cannot} fail the verdict")
    if a.out:
        df.to_csv(a.out, index=False)


if __name__ == "__main__":
    main()
