"""Backward baseline study: what the shipped cycles ask of the shipped vehicles.

For every vehicle and cycle: the road-load energy (traction, braking, aero, rolling per
100 km), whether the powertrain can follow the cycle (or the time, power asked and power
available where it cannot); for the conventional reference car, the fuel consumption from
the backward model on every cycle (L/100 km, g CO2/km, energy flows) and its engine
operating points on the BSFC map with the optimal operating line.

Run (from the repository root)::

    python studies/backward_baseline.py --out out/baseline
    python studies/backward_baseline.py --out out/quick --cycles ECE --vehicles reference_car prius

Writes ``report.html`` (self-contained), ``results.csv``, ``road_load.csv`` and PNG figures.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

import cycles  # noqa: E402
import models  # noqa: E402
from ems.report import HtmlReport  # noqa: E402
from ems.report.figures import bsfc_map  # noqa: E402

CO2_PER_FUEL = 3.17  # kg CO2 per kg gasoline (carbon mass fraction 0.865 x 44/12), as in ems.result
DEFAULT_CYCLES = ("NEDC", "WLTC3b", "UDDS", "FTP75", "HWFET", "US06")


def road_load_table(vehicle_names, cycle_names) -> pd.DataFrame:
    rows = []
    for v in vehicle_names:
        veh = models.load_vehicle(v)
        for c in cycle_names:
            cyc = cycles.load(c)
            e = models.road_load(veh.chassis, cyc).energy_breakdown()
            per100 = 100.0 / cyc.distance_km / 3.6e6
            row = {"vehicle": v, "cycle": c}
            for k in ("traction_J", "braking_J", "aero_J", "rolling_J"):
                row[k.replace("_J", " [kWh/100km]")] = e[k] * per100
            demand = veh.powertrain.demand(cyc)
            try:
                veh.powertrain.check_cycle(demand)
                row["follows cycle"] = "yes"
                row["deficit"] = ""
            except models.CycleInfeasibleError as err:
                row["follows cycle"] = "no"
                row["deficit"] = (f"t = {err.time_s:g} s: asks {err.power_asked_W / 1e3:.1f} kW, "
                                  f"has {err.power_available_W / 1e3:.1f} kW")
            rows.append(row)
    return pd.DataFrame(rows)


def reference_fuel(cycle_names):
    veh = models.load_vehicle("reference_car")
    rows, trajs = [], {}
    for c in cycle_names:
        cyc = cycles.load(c)
        t0 = time.perf_counter()
        tr = models.evaluate_trajectory(veh, cyc)
        dt = time.perf_counter() - t0
        e = tr.energy()
        fuel = tr.fuel_g
        rows.append({
            "cycle": c, "distance [km]": cyc.distance_km, "fuel [g]": fuel,
            "fuel [L/100km]": fuel / veh.engine.fuel_density_g_per_L / cyc.distance_km * 100.0,
            "CO2 [g/km]": fuel * CO2_PER_FUEL / cyc.distance_km,
            "fuel energy [MJ]": e["fuel_power_J"] / 1e6,
            "engine loss [MJ]": e["engine_loss_J"] / 1e6,
            "transmission+clutch loss [MJ]": (e["transmission_loss_J"] + e["clutch_loss_J"]) / 1e6,
            "aux [MJ]": e["aux_power_J"] / 1e6, "friction brakes [MJ]": e["friction_brake_power_J"] / 1e6,
            "wheel net [MJ]": e["wheel_power_J"] / 1e6, "balance error [-]": e["relative_residual"],
            "feasible": tr.feasible, "time [s]": dt})
        trajs[c] = tr
    return veh, pd.DataFrame(rows), trajs


def speed_figure(cycle_names):
    fig, axes = plt.subplots(len(cycle_names), 1, figsize=(8, 1.6 * len(cycle_names)), sharex=False)
    axes = np.atleast_1d(axes)
    for ax, c in zip(axes, cycle_names):
        cyc = cycles.load(c)
        ax.plot(cyc.time_s, cyc.speed_mps * 3.6, lw=0.8)
        ax.set_ylabel("km/h")
        ax.set_title(c, fontsize=9, loc="left")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def energy_figure(rl: pd.DataFrame, cycle_name):
    sub = rl[rl["cycle"] == cycle_name]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    x = np.arange(len(sub))
    bottom = np.zeros(len(sub))
    for col in ("aero [kWh/100km]", "rolling [kWh/100km]", "braking [kWh/100km]"):
        ax.bar(x, sub[col], bottom=bottom, label=col.split(" ")[0])
        bottom += sub[col].to_numpy()
    ax.set_xticks(x, sub["vehicle"], rotation=15)
    ax.set_ylabel("kWh per 100 km at the wheels")
    ax.set_title(f"Where the traction energy goes on the {cycle_name}")
    ax.legend(fontsize=8)
    return fig


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/baseline"), help="output folder (default out/baseline)")
    p.add_argument("--cycles", nargs="+", default=list(DEFAULT_CYCLES), help="cycle names")
    p.add_argument("--vehicles", nargs="+", default=models.vehicle_names(), help="vehicle names")
    args = p.parse_args(argv)
    try:
        for c in args.cycles:
            cycles.load(c)
        for v in args.vehicles:
            models.load_vehicle(v)
    except ValueError as e:
        print(f"backward_baseline: error: {e}", file=sys.stderr)
        return 2

    steps = tqdm(total=3, desc="backward baseline", disable=None)
    rl = road_load_table(args.vehicles, args.cycles)
    steps.update()
    veh, fuel, trajs = reference_fuel(args.cycles)
    steps.update()

    r = HtmlReport("Backward baseline: what the drive cycles ask of the vehicles")
    r.text("Backward quasi-static model: over each interval the mean speed and the forward-difference acceleration; "
           "power > 0 propels; battery power > 0 discharges. Fuel: gasoline, LHV 42.6 MJ/kg, 749 g/L, 3.17 kg CO2/kg.")
    r.heading("Drive cycles")
    r.table(pd.DataFrame([{"cycle": c, **cycles.load(c).stats()} for c in args.cycles]), caption="cycle statistics")
    r.figure(speed_figure(args.cycles), "cycles", "speed traces")
    r.heading("Road load and whether each vehicle can follow each cycle")
    r.table(rl, caption="wheel energy per 100 km and cycle-following check")
    r.figure(energy_figure(rl, args.cycles[0]), "road_load", "traction energy split")
    r.heading("Reference car (conventional): fuel from the backward model")
    r.text("The 2004 thesis found 6.34 L/100 km on the NEDC for its reference car and expected 7-8 L/100 km. "
           "Here the reference car follows the R83 gear schedule on the NEDC and a speed-based shift rule elsewhere.")
    r.table(fuel, caption="reference car fuel consumption and energy flows")
    op = trajs[args.cycles[0]].operation
    points = {f"operating points ({args.cycles[0]})": (op.engine_speed_rad_s, op.engine_torque_Nm)}
    r.figure(bsfc_map(veh.engine, points, f"{veh.name}: BSFC [g/kWh] map and operating points"),
             "reference_bsfc", "engine operating points")
    steps.update()
    steps.close()

    args.out.mkdir(parents=True, exist_ok=True)
    fuel.to_csv(args.out / "results.csv", index=False)
    rl.to_csv(args.out / "road_load.csv", index=False)
    path = r.write(args.out)
    print(fuel[["cycle", "fuel [L/100km]", "CO2 [g/km]", "balance error [-]"]].to_string(index=False))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
