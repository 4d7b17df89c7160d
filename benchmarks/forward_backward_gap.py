"""How far the forward model's fuel lies from the backward prediction, per vehicle, cycle and strategy.

Issue 13 item 8 asks that forward and backward agree within 2 % under DP and ECMS on every
shipped cycle for every vehicle that can drive it. For each hybrid, each of NEDC, WLTC 3b,
UDDS and HWFET, and DP and ECMS (default settings, charge-sustaining from SOC 0.6), this
prints the forward run's fuel against the backward one as run and at equal battery energy
(``ForwardResult.soc_corrected_fuel_error``), the final SOC difference, the verdict, and how
many cells are within 2 % at equal battery energy.

Run::

    python benchmarks/forward_backward_gap.py [--vehicles ...] [--cycles ...] [--strategies dp ecms]

About a minute on two cores.
"""
from __future__ import annotations

import argparse

import pandas as pd

import ems

VEHICLES = ("series_hev", "parallel_hev", "prius", "insight")
CYCLES = ("NEDC", "WLTC3b", "UDDS", "HWFET")


def gaps(vehicles=VEHICLES, cycles=CYCLES, strategies=("dp", "ecms")) -> pd.DataFrame:
    rows = []
    for v in vehicles:
        for c in cycles:
            p = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
            for name in strategies:
                r = ems.validate(ems.strategy(name), p)
                row = {"vehicle": v, "cycle": c, "strategy": name, "passed": r.passed}
                if r.run is None:
                    row["note"] = "; ".join(r.reasons)[:80]
                else:
                    b = r.backward
                    row.update({"fuel_error [%]": 100 * (r.fuel_g / b.fuel_g - 1),
                                "fuel_error_equal_energy [%]": 100 * r.soc_corrected_fuel_error,
                                "soc_error [-]": r.soc_final - b.soc_final, "starts_backward [-]": b.engine_starts,
                                "starts_forward [-]": r.run.engine_starts})
                rows.append(row)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    ap.add_argument("--cycles", nargs="+", default=list(CYCLES))
    ap.add_argument("--strategies", nargs="+", default=["dp", "ecms"])
    a = ap.parse_args(argv)
    df = gaps(a.vehicles, a.cycles, a.strategies)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(df.round(3).to_string(index=False))
    driven = df.dropna(subset=["fuel_error_equal_energy [%]"])
    within = driven["fuel_error_equal_energy [%]"].abs() <= 2.0
    print(f"\n{int(within.sum())} of {len(driven)} runs within 2 % at equal battery energy "
          f"({int((driven['fuel_error [%]'].abs() <= 2.0).sum())} as run); "
          f"{len(df) - len(driven)} cannot follow their cycle")
    for name, sub in driven.groupby("strategy"):
        e = sub["fuel_error_equal_energy [%]"]
        print(f"  {name}: {e.min():+.2f} to {e.max():+.2f} %, median {e.median():+.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
