"""How far the forward model's fuel lies from the backward prediction, per vehicle, cycle and strategy.

Issue 13 item 8 asks that forward and backward agree within 2 % under DP and ECMS on every
shipped cycle for every vehicle that can drive it. For each hybrid, each of NEDC, WLTC 3b,
UDDS and HWFET, and DP and ECMS (default settings, charge-sustaining from SOC 0.6), this
prints the forward run's fuel against the backward one as run and at equal battery energy
(``ForwardResult.soc_corrected_fuel_error``), the final SOC difference, the verdict, and how
many cells are within 2 % at equal battery energy. ``--books`` also prints, per run, where the
two models' energy differs: each energy book of the forward run against the backward one [kJ]
(the fuel with the start fuel; the losses, the battery's stored energy, the friction brakes,
the geared parts' kinetic energy), the first place to look for a gap's cause.

Run::

    python benchmarks/forward_backward_gap.py [--vehicles ...] [--cycles ...] [--strategies dp ecms] [--books]

About a minute on two cores.
"""
from __future__ import annotations

import argparse

import pandas as pd

import ems

VEHICLES = ("series_hev", "parallel_hev", "prius", "insight")
CYCLES = ("NEDC", "WLTC3b", "UDDS", "HWFET")


#: the energy books compared by ``--books`` (the keys of both models' books, [J])
BOOKS = ("fuel_power_J", "battery_stored_power_J", "wheel_power_J", "driveline_kinetic_J", "friction_brake_power_J",
         "engine_loss_J", "motor_loss_J", "generator_loss_J", "transmission_loss_J", "clutch_loss_J",
         "battery_loss_J", "battery_coulombic_loss_J", "engine_start_loss_J", "start_fuel_J")


def books(r) -> pd.DataFrame:
    """Forward against backward energy books [kJ] of a validation ``r`` (:func:`ems.validate`):
    the fuel with the start fuel in both (also a row of its own), the wheel work the vehicle's
    (the forward model's wheels also accelerate the geared parts: their work is the
    ``driveline_kinetic`` row in both)."""
    fwd, bwd = r.run.books, r.backward.energy()
    f = {k: fwd.get(k, 0.0) for k in BOOKS}  # (the forward model's fuel holds its start fuel)
    b = {k: bwd.get(k, 0.0) for k in BOOKS}
    f["wheel_power_J"] -= f["driveline_kinetic_J"]
    b["start_fuel_J"] = r.backward.start_fuel_g * r.backward.problem.vehicle.engine.lhv_J_per_g
    b["fuel_power_J"] += b["start_fuel_J"]
    rows = [{"book": k.removesuffix("_J"), "backward [kJ]": b[k] / 1e3, "forward [kJ]": f[k] / 1e3,
             "forward - backward [kJ]": (f[k] - b[k]) / 1e3} for k in BOOKS]
    return pd.DataFrame(rows)


def gaps(vehicles=VEHICLES, cycles=CYCLES, strategies=("dp", "ecms"), show_books: bool = False) -> pd.DataFrame:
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
                    if show_books:
                        print(f"\n{v} {c} {name}: energy books, forward against backward")
                        print(books(r).round(1).to_string(index=False))
                rows.append(row)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    ap.add_argument("--cycles", nargs="+", default=list(CYCLES))
    ap.add_argument("--strategies", nargs="+", default=["dp", "ecms"])
    ap.add_argument("--books", action="store_true", help="each run's energy books, forward against backward")
    a = ap.parse_args(argv)
    df = gaps(a.vehicles, a.cycles, a.strategies, a.books)
    if a.books:
        print()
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
