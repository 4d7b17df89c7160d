"""Does a supercapacitor let the series HEV use a smaller engine? (the 2004 thesis's open
question, chapter 8.2; issue 19)

The series HEV with its battery (38 NiMH modules, 1.7 kWh, 38 kg, about 1 ohm) against the same
car with a supercapacitor in its place (``series_hev_supercap``: six Maxwell BMOD0165 P048
modules, 238 Wh usable, 81 kg, 38 mohm; and twelve, two strings), each with its engine cut
down to smaller maximum powers (``engine.target_power_kW``; the engines' data give no mass, so
the test mass changes only with the storage). Under DP, charge-sustaining (the battery from
SOC 0.6, the supercapacitor from 0.8, near the middle of its usable energy): does the car still
follow the cycle, what fuel (SOC-corrected), at what storage mass.

Run (from the repository root)::

    python studies/supercapacitor.py --out out/supercapacitor

Writes ``OUT/report.html``, ``OUT/results.csv`` and the figure as PNG.
"""
from __future__ import annotations

import argparse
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
from models.vehicle import COMPONENTS  # noqa: E402

CYCLES = ("UDDS", "HWFET", "NEDC", "WLTC3b")
#: engine maximum powers [kW] swept (None: the vehicle's own, 42.7 kW)
ENGINE_KW = (None, 30.0, 25.0, 20.0, 16.0)
FUEL = "fuel_soc_corrected [L/100km]"
NIMH_MODULES = 38  # the series HEV's battery (models/data/vehicles/series_hev.toml: voltage_scale)


def _module_mass(name: str) -> float:
    """A module's mass [kg] from its component file."""
    return float(tomllib.loads((COMPONENTS / f"{name}.toml").read_text())["mass_kg"])


def storages() -> list[dict]:
    """The storage variants: label, vehicle, overrides (the second supercapacitor string's
    modules added to the test mass), initial SOC."""
    sc = models.load_vehicle("series_hev_supercap")
    return [
        {"storage": "battery, 38 NiMH modules", "vehicle": "series_hev", "overrides": {}, "soc_init": 0.6},
        {"storage": "supercapacitor, 6 modules", "vehicle": "series_hev_supercap", "overrides": {},
         "soc_init": 0.8},
        {"storage": "supercapacitor, 2 x 6 modules", "vehicle": "series_hev_supercap",
         "overrides": {"battery.n_parallel": 2, "chassis.mass_kg": sc.chassis.mass_kg + sc.battery.mass_kg},
         "soc_init": 0.8},
    ]


def run(cycles=CYCLES, engine_kw=ENGINE_KW, quiet=False) -> pd.DataFrame:
    """DP for every (storage, engine power, cycle): one row each."""
    rows = []
    jobs = [(s, kw, c) for s in storages() for kw in engine_kw for c in cycles]
    for s, kw, c in tqdm(jobs, desc="storage x engine x cycle", disable=quiet):
        over = dict(s["overrides"], **({"engine.target_power_kW": kw} if kw else {}))
        v = models.load_vehicle(s["vehicle"], overrides=over)
        b = v.battery
        r = ems.DynamicProgramming().solve(ems.Problem(vehicle=v, cycle=c, soc_init=s["soc_init"]))
        usable = getattr(b, "usable_energy_Wh", None)
        if usable is None:  # a battery: its nominal energy over its SOC window
            usable = b.energy_capacity_Wh * (b.soc_max - b.soc_min)
        mass = getattr(b, "mass_kg", None)
        if mass is None:  # the series HEV's table battery: 38 ESS_NIMH6 modules
            mass = NIMH_MODULES * _module_mass("ESS_NIMH6")
        loss = np.nan
        if r.trajectory is not None:  # the storage's resistive loss over the energy through its terminals
            through = np.sum(np.abs(np.asarray(r.trajectory.operation.bus_power_W)) * r.trajectory.dt_s)
            loss = 100 * r.energy()["battery_loss_J"] / through if through > 0 else np.nan
        rows.append({"storage": s["storage"], "cycle": c, "engine power [kW]": v.engine.max_power_W / 1e3,
                     "status": r.status, "fuel [L/100km]": r.summary().get(FUEL, np.nan),
                     "engine starts [-]": r.engine_starts if r.trajectory is not None else np.nan,
                     "storage mass [kg]": mass, "storage usable energy [Wh]": usable,
                     "test mass [kg]": v.chassis.mass_kg, "storage loss [% of throughput]": loss,
                     "message": r.message})
    return pd.DataFrame(rows)


def smallest_engine(df: pd.DataFrame) -> pd.DataFrame:
    """Per storage and cycle, the smallest engine power swept that still follows the cycle."""
    ok = df[df["status"].isin(compare.FEASIBLE)]
    return ok.groupby(["storage", "cycle"], sort=False)["engine power [kW]"].min().unstack("cycle")


def answer(df: pd.DataFrame) -> str:
    """The answer in words, with the numbers of this run."""
    ok = df[df["status"].isin(compare.FEASIBLE)]
    full = ok[ok["engine power [kW]"] == ok["engine power [kW]"].max()]
    base = full[full["storage"].str.startswith("battery")].set_index("cycle")["fuel [L/100km]"]
    sc = full[full["storage"] == "supercapacitor, 6 modules"].set_index("cycle")["fuel [L/100km]"]
    common = [c for c in base.index if c in sc.index]
    parts = []
    if common:
        d = 100 * (sc[common] / base[common] - 1)
        each = ", ".join(f"{c} {d[c]:+.1f} %" for c in common)
        lb = full[full["storage"].str.startswith("battery")]["storage loss [% of throughput]"]
        ls = full[full["storage"] == "supercapacitor, 6 modules"]["storage loss [% of throughput]"]
        parts.append(f"**With its own engine, the series HEV on six supercapacitor modules uses {-d.max():.0f} to "
                     f"{-d.min():.0f} % less fuel than on its battery** ({each}): the supercapacitor takes the "
                     f"genset's power at its best operating point and the braking energy in full, where the "
                     f"battery's voltage window holds it to 15-20 kW, and it loses less of what passes through "
                     f"it ({ls.min():.1f} to {ls.max():.1f} % in its 38 mohm, against {lb.min():.1f} to "
                     f"{lb.max():.1f} % in the NiMH pack's 1 ohm); its 238 Wh are enough when DP plans the "
                     f"genset around the cycle.")
    missing = [c for c in df["cycle"].unique() if c not in base.index and c in sc.index]
    if missing:
        parts.append(f"It also follows the {', '.join(missing)}, which the battery car cannot (the battery's voltage "
                     f"window holds it to about 15 kW where the cycle asks the genset's 25.8 kW and more).")
    small = smallest_engine(df)
    if "battery, 38 NiMH modules" in small.index and "supercapacitor, 6 modules" in small.index:
        b, s = small.loc["battery, 38 NiMH modules"], small.loc["supercapacitor, 6 modules"]
        cmp_ = [f"{c} {b[c]:.0f} -> {s[c]:.0f} kW" if np.isfinite(b[c]) else f"{c} none -> {s[c]:.0f} kW"
                for c in small.columns if np.isfinite(s[c])]
        parts.append(f"**Yes, it lets the engine shrink**: the smallest engine that still follows the cycle (of "
                     f"those swept, battery -> six supercapacitor modules) is {'; '.join(cmp_)}. The "
                     f"supercapacitor gives the peaks' power, but not for long: where a cycle asks more than the "
                     f"genset for minutes (the WLTC's extra-high phase) its energy ends the downsizing, and a "
                     f"second string of modules moves that limit down again.")
    masses = df.groupby("storage", sort=False)["storage mass [kg]"].first()
    parts.append(f"The price is mass: {masses.iloc[1]:.0f} kg of supercapacitor against "
                 f"{masses.iloc[0]:.0f} kg of NiMH battery (the second string, {masses.iloc[-1]:.0f} kg in all, "
                 f"costs more fuel than it saves where six modules suffice). A smaller engine uses less fuel here "
                 f"with every storage, since its scaled map runs nearer its best load; the engines' data give "
                 f"no mass, so what a smaller engine saves in mass is not counted.")
    return " ".join(parts)


def figure(df: pd.DataFrame):
    """Fuel against the engine's maximum power, one panel per cycle, one line per storage."""
    cyc = list(dict.fromkeys(df["cycle"]))
    colors = dict(zip(dict.fromkeys(df["storage"]), ("#4c72b0", "#dd8452", "#55a868")))
    fig, axes = plt.subplots(1, len(cyc), figsize=(3.6 * len(cyc), 3.2), squeeze=False)
    for ax, c in zip(axes[0], cyc):
        g = df[(df["cycle"] == c) & df["status"].isin(compare.FEASIBLE)]
        for s, h in g.groupby("storage", sort=False):
            h = h.sort_values("engine power [kW]")
            ax.plot(h["engine power [kW]"], h["fuel [L/100km]"], "o-", color=colors[s], label=s, ms=4)
        ax.set_title(c, fontsize=9)
        ax.set_xlabel("engine maximum power [kW]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fuel, SOC-corrected [L/100km]", fontsize=8)
    axes[0][0].legend(*max((a.get_legend_handles_labels() for a in axes[0]), key=lambda hl: len(hl[1])), fontsize=7)
    fig.tight_layout()
    return fig


def build_report(df: pd.DataFrame, out: Path) -> Path:
    rep = HtmlReport("A supercapacitor in place of the series HEV's battery: fuel, engine size and mass")
    rep.text("The series HEV on its NiMH battery and on a Maxwell supercapacitor pack (one or two strings of six "
             "48 V modules), with its engine cut down to smaller maximum powers, under dynamic programming "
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
    rep.table(df[["storage", "cycle", "engine power [kW]", "status", "fuel [L/100km]", "engine starts [-]",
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
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    for c in a.cycles:
        if c not in cycle_names():
            ap.error(f"--cycles {c!r} is not one of {', '.join(cycle_names())}")
    for kw in a.engine_kw:
        if not 5.0 <= kw <= 42.7:
            ap.error(f"--engine-kw {kw:g} must lie in 5 to 42.7 kW (the series HEV's engine at most)")
    df = run(a.cycles, (None, *a.engine_kw), quiet=a.quiet)
    path = build_report(df, Path(a.out))
    print(df[["storage", "cycle", "engine power [kW]", "status", "fuel [L/100km]", "storage mass [kg]"]].to_string(
        index=False, float_format="%.3f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
