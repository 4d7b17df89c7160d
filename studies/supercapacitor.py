"""Does a supercapacitor let the series HEV or the Prius use a smaller engine? (the 2004
thesis's open question, chapter 8.2; issue 19)

The series HEV and the Prius with their batteries (38 and 40 NiMH modules, about 1 ohm)
against the same cars with a supercapacitor in its place (``series_hev_supercap``,
``prius_supercap``: six Maxwell BMOD0165 P048 modules, 238 Wh usable, 81 kg, 38 mohm; and
twelve, two strings), each with its engine cut down to smaller maximum powers
(``engine.target_power_kW``; the engines' data give no mass, so the test mass changes only
with the storage). Under DP, charge-sustaining (the battery from
SOC 0.6, the supercapacitor from 0.8, near the middle of its usable energy): does the car still
follow the cycle, what fuel (SOC-corrected), at what storage mass.

Run (from the repository root)::

    python studies/supercapacitor.py --out out/supercapacitor

Writes ``OUT/report.html``, ``OUT/results.csv`` and the figure as PNG.
"""
from __future__ import annotations

import argparse
import functools
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

import ems  # noqa: E402
import models  # noqa: E402
from cycles import names as cycle_names  # noqa: E402
from ems.report import HtmlReport, compare  # noqa: E402
from models.vehicle import COMPONENTS, VEHICLES  # noqa: E402

CYCLES = ("UDDS", "HWFET", "NEDC", "WLTC3b")
#: engine maximum powers [kW] swept (None: the vehicle's own, 42.7 kW)
ENGINE_KW = (None, 30.0, 25.0, 20.0, 16.0)
FUEL = "fuel_soc_corrected [L/100km]"
#: the cars: (battery vehicle, supercapacitor vehicle)
CARS = {"series HEV": ("series_hev", "series_hev_supercap"), "Prius": ("prius", "prius_supercap")}
BATTERY, SC1, SC2 = "battery (NiMH)", "supercapacitor, 6 modules", "supercapacitor, 2 x 6 modules"


@functools.cache
def _table_battery_mass(vehicle: str) -> float:
    """The mass [kg] of a table battery (which has none of its own) from its vehicle file: its
    module's mass times ``voltage_scale``, the modules in series the scaled table stands for."""
    sec = tomllib.loads((VEHICLES / f"{vehicle}.toml").read_text())["battery"]
    module = tomllib.loads((COMPONENTS / f"{sec['module']}.toml").read_text())
    return float(module["mass_kg"]) * float(sec["voltage_scale"])


def storages(cars=tuple(CARS)) -> list[dict]:
    """The storage variants of each car: label, vehicle, overrides (the second supercapacitor
    string's modules added to the test mass), initial SOC."""
    out = []
    for car in cars:
        bat, sup = CARS[car]
        sc = models.load_vehicle(sup)
        out += [{"car": car, "storage": BATTERY, "vehicle": bat, "overrides": {}, "soc_init": 0.6},
                {"car": car, "storage": SC1, "vehicle": sup, "overrides": {}, "soc_init": 0.8},
                {"car": car, "storage": SC2, "vehicle": sup, "soc_init": 0.8,
                 "overrides": {"battery.n_parallel": 2, "chassis.mass_kg": sc.chassis.mass_kg + sc.battery.mass_kg}}]
    return out


def run(cycles=CYCLES, engine_kw=ENGINE_KW, cars=tuple(CARS), quiet=False) -> pd.DataFrame:
    """DP for every (car, storage, engine power, cycle): one row each."""
    rows = []
    jobs = [(s, kw, c) for s in storages(cars) for kw in engine_kw for c in cycles]
    for s, kw, c in tqdm(jobs, desc="car x storage x engine x cycle", disable=quiet):
        over = dict(s["overrides"], **({"engine.target_power_kW": kw} if kw else {}))
        v = models.load_vehicle(s["vehicle"], overrides=over)
        b = v.battery
        r = ems.DynamicProgramming().solve(ems.Problem(vehicle=v, cycle=c, soc_init=s["soc_init"]))
        usable = getattr(b, "usable_energy_Wh", None)
        if usable is None:  # a battery: its nominal energy over its SOC window
            usable = b.energy_capacity_Wh * (b.soc_max - b.soc_min)
        mass = getattr(b, "mass_kg", None)
        if mass is None:
            mass = _table_battery_mass(s["vehicle"])
        loss = np.nan
        if r.trajectory is not None:  # the storage's resistive loss over the energy through its terminals
            through = np.sum(np.abs(np.asarray(r.trajectory.operation.bus_power_W)) * r.trajectory.dt_s)
            loss = 100 * r.energy()["battery_loss_J"] / through if through > 0 else np.nan
        rows.append({"car": s["car"], "storage": s["storage"], "cycle": c,
                     "engine power [kW]": v.engine.max_power_W / 1e3,
                     "status": r.status, "fuel [L/100km]": r.summary().get(FUEL, np.nan),
                     "engine starts [-]": r.engine_starts if r.trajectory is not None else np.nan,
                     "storage mass [kg]": mass, "storage usable energy [Wh]": usable,
                     "test mass [kg]": v.chassis.mass_kg, "storage loss [% of throughput]": loss,
                     "message": r.message})
    return pd.DataFrame(rows)


def smallest_engine(df: pd.DataFrame) -> pd.DataFrame:
    """Per car, storage and cycle, the smallest engine power swept that still follows the cycle."""
    ok = df[df["status"].isin(compare.FEASIBLE)]
    return ok.groupby(["car", "storage", "cycle"], sort=False)["engine power [kW]"].min().unstack("cycle")


def _car(df: pd.DataFrame, car: str) -> str:
    """One car's answer: the fuel with its own engine and the smallest engine, battery against
    six supercapacitor modules."""
    d = df[df["car"] == car]
    ok = d[d["status"].isin(compare.FEASIBLE)]
    own = ok[ok["engine power [kW]"] == d["engine power [kW]"].max()]
    base = own[own["storage"] == BATTERY].set_index("cycle")
    sc = own[own["storage"] == SC1].set_index("cycle")
    common = [c for c in base.index if c in sc.index]
    parts = []
    if common:
        diff = 100 * (sc.loc[common, "fuel [L/100km]"] / base.loc[common, "fuel [L/100km]"] - 1)
        each = ", ".join(f"{c} {diff[c]:+.1f} %" for c in common)
        lb, ls = base["storage loss [% of throughput]"], sc["storage loss [% of throughput]"]
        parts.append(f"**The {car} with its own engine uses {-diff.max():.1f} to {-diff.min():.1f} % less fuel on six "
                     f"supercapacitor modules than on its battery** ({each}; the storage loses {ls.min():.1f} to "
                     f"{ls.max():.1f} % of what passes through it, the NiMH pack {lb.min():.1f} to "
                     f"{lb.max():.1f} %)")
    missing = [c for c in sc.index if c not in base.index]
    if missing:
        parts[-1] += f", and it follows the {', '.join(missing)}, which the battery car cannot"
    if parts:
        parts[-1] += "."
    small = smallest_engine(df)
    if (car, BATTERY) in small.index and (car, SC1) in small.index:
        b, s = small.loc[(car, BATTERY)], small.loc[(car, SC1)]
        cmp_ = [f"{c} {b[c]:.0f} -> {s[c]:.0f} kW" if np.isfinite(b[c]) else f"{c} none -> {s[c]:.0f} kW"
                for c in small.columns if np.isfinite(s[c])]
        parts.append(f"The smallest engine that still follows each cycle (of those swept, battery -> six modules): "
                     f"{'; '.join(cmp_)}.")
    return " ".join(parts)


def answer(df: pd.DataFrame) -> str:
    """The answer in words, with the numbers of this run."""
    parts = [_car(df, car) for car in dict.fromkeys(df["car"])]
    small = smallest_engine(df).fillna(np.inf)  # inf: no engine swept follows the cycle
    cars = list(dict.fromkeys(df["car"]))

    def kw(car, storage):
        return small.loc[(car, storage)] if (car, storage) in small.index else pd.Series(np.inf, small.columns)

    shrinks = [car for car in cars if (kw(car, SC1) <= kw(car, BATTERY)).all()
               and (kw(car, SC1) < kw(car, BATTERY)).any()]
    helped = [f"{car} on the {c}" for car in cars for c in small.columns if kw(car, SC2)[c] < kw(car, SC1)[c]]
    lead = (f"**Yes, a supercapacitor lets the {' and the '.join(shrinks)} use a smaller engine**"
            if shrinks else "**A supercapacitor does not let these cars use a smaller engine**")
    parts.append(f"{lead}: it takes the engine's power at its best operating point and the braking energy in full, "
                 "and loses less on the way (its 38 mohm against the NiMH packs' 1 ohm, whose voltage window also "
                 "holds them to 15-20 kW). It gives the peaks' power, but not for long: where a cycle asks more "
                 "than the engine gives for minutes its energy ends the downsizing"
                 + (f"; a second string of modules moves that limit down again ({', '.join(helped)})" if helped
                    else "") + ".")
    masses = df.groupby("storage", sort=False)["storage mass [kg]"].agg(["min", "max"])
    parts.append(f"The price is mass: {masses.loc[SC1, 'max']:.0f} kg of supercapacitor against "
                 f"{masses.loc[BATTERY, 'min']:.0f} to {masses.loc[BATTERY, 'max']:.0f} kg of NiMH battery (the second "
                 f"string, {masses.loc[SC2, 'max']:.0f} kg in all, costs more fuel than it saves where six modules "
                 f"suffice). A smaller engine uses less fuel here with every storage, since its scaled map runs "
                 f"nearer its best load; the engines' data give no mass, so what a smaller engine saves in mass is "
                 f"not counted.")
    return " ".join(parts)


def figure(df: pd.DataFrame):
    """Fuel against the engine's maximum power, one panel per (car, cycle), one line per storage."""
    cars, cyc = list(dict.fromkeys(df["car"])), list(dict.fromkeys(df["cycle"]))
    colors = dict(zip((BATTERY, SC1, SC2), ("#4c72b0", "#dd8452", "#55a868")))
    fig, axes = plt.subplots(len(cars), len(cyc), figsize=(3.6 * len(cyc), 3.0 * len(cars)), squeeze=False)
    for i, car in enumerate(cars):
        for ax, c in zip(axes[i], cyc):
            g = df[(df["car"] == car) & (df["cycle"] == c) & df["status"].isin(compare.FEASIBLE)]
            for s, h in g.groupby("storage", sort=False):
                h = h.sort_values("engine power [kW]")
                ax.plot(h["engine power [kW]"], h["fuel [L/100km]"], "o-", color=colors[s], label=s, ms=4)
            ax.set_title(f"{car}, {c}", fontsize=9)
            ax.grid(alpha=0.3)
            if i == len(cars) - 1:
                ax.set_xlabel("engine maximum power [kW]", fontsize=8)
        axes[i][0].set_ylabel("fuel, SOC-corrected\n[L/100km]", fontsize=8)
    handles = max((a.get_legend_handles_labels() for row in axes for a in row), key=lambda hl: len(hl[1]))
    axes[0][0].legend(*handles, fontsize=7)
    fig.tight_layout()
    return fig


def build_report(df: pd.DataFrame, out: Path) -> Path:
    rep = HtmlReport("A supercapacitor in place of the battery: fuel, engine size and mass")
    rep.text("The series HEV and the Prius on their NiMH batteries and on a Maxwell supercapacitor pack (one or two "
             "strings of six 48 V modules), with the engine cut down to smaller maximum powers, under dynamic "
             "programming "
             "(charge-sustaining; the battery from SOC 0.6, the supercapacitor from 0.8). Fuel is SOC-corrected; "
             "a missing point is a cycle the car cannot follow with that engine and storage.")
    rep.heading("The answer")
    rep.text(answer(df))
    rep.figure(figure(df), "fuel_vs_engine_power",
               caption="SOC-corrected fuel against the engine's maximum power, per cycle and storage")
    rep.heading("The smallest engine that follows each cycle [kW]")
    rep.table(smallest_engine(df).reset_index())
    rep.heading("Every run")
    rep.text(compare.STATUS_NOTE + " no_solution: DP found no way through the cycle inside the storage's window "
             "(with that engine the storage's energy runs out).")
    rep.table(df[["car", "storage", "cycle", "engine power [kW]", "status", "fuel [L/100km]", "engine starts [-]",
                  "storage mass [kg]", "storage usable energy [Wh]", "test mass [kg]",
                  "storage loss [% of throughput]"]])
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "results.csv", index=False)
    return rep.write(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/supercapacitor", help="output folder")
    ap.add_argument("--cycles", nargs="+", default=list(CYCLES))
    ap.add_argument("--engine-kw", nargs="+", type=float, default=[k for k in ENGINE_KW if k],
                    help="engine maximum powers [kW] besides the vehicle's own")
    ap.add_argument("--cars", nargs="+", default=list(CARS), help=f"of {', '.join(CARS)}")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    for car in a.cars:
        if car not in CARS:
            ap.error(f"--cars {car!r} is not one of {', '.join(CARS)}")
    for c in a.cycles:
        if c not in cycle_names():
            ap.error(f"--cycles {c!r} is not one of {', '.join(cycle_names())}")
    for kw in a.engine_kw:
        if not 5.0 <= kw <= 42.7:
            ap.error(f"--engine-kw {kw:g} must lie in 5 to 42.7 kW (the series HEV's engine at most)")
    df = run(a.cycles, (None, *a.engine_kw), a.cars, quiet=a.quiet)
    path = build_report(df, Path(a.out))
    cols = ["car", "storage", "cycle", "engine power [kW]", "status", "fuel [L/100km]", "storage mass [kg]"]
    print(df[cols].to_string(index=False, float_format="%.3f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
