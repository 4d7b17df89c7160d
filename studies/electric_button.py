"""What does an electric-mode button cost in fuel? (the 2004 thesis's open question, issue 19)

The driver presses an electric-mode button (:mod:`ems.electric`) for the city part of a
cycle: the engine stays off there unless electric drive cannot give the demand (the
powertrain's limits, or the battery's power; a causal controller also gives way below the
battery's reserve SOC). The cost is the extra SOC-corrected fuel over the whole cycle,
charge-sustaining from SOC 0.6 (the energy used electrically must be put back by the engine
elsewhere), per vehicle and strategy:

* the WLTC class 3b with the button pressed over its city part, the low and medium phases
  (0-1022 s, WLTP's "WLTC city");
* the UDDS with the button pressed over its first 505 s (the FTP-75's transient phase).

DP gives the least any strategy can pay for the button (it plans the charge the window
needs); ECMS, the thermostat and the rules show what a causal controller pays. Also the time
the engine still runs inside the window (where electric drive cannot give the demand).

Run (from the repository root)::

    python studies/electric_button.py --out out/electric_button

Writes ``OUT/report.html``, ``OUT/results.csv`` and the figure as PNG.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

import ems  # noqa: E402
from ems.report import HtmlReport, compare  # noqa: E402
from ems.report.style import strategy_color  # noqa: E402

VEHICLES = ("series_hev", "parallel_hev", "prius", "insight")
#: cycle -> (the window the button is pressed in [s], what it is)
WINDOWS = {"WLTC3b": ([0.0, 1022.0], "the city part, low and medium phases, 0-1022 s"),
           "UDDS": ([0.0, 505.0], "the first 505 s, the FTP-75's transient phase")}
STRATEGIES = ("dp", "ecms", "thermostat", "rules")
FUEL = "fuel_soc_corrected [L/100km]"


def run(vehicles=VEHICLES, cycles=tuple(WINDOWS), strategies=STRATEGIES, quiet=False) -> pd.DataFrame:
    """Every (vehicle, cycle, strategy) without and with the button; one row each."""
    rows = []
    jobs = [(v, c) for v in vehicles for c in cycles]
    for v, c in tqdm(jobs, desc="vehicles x cycles", disable=quiet):
        window = WINDOWS[c][0]
        base = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
        pressed = ems.Problem(vehicle=v, cycle=c, soc_init=0.6, electric_request={"time_s": [window]})
        in_window = pressed.electric_steps
        for name in strategies:
            row = {"vehicle": v, "cycle": c, "strategy": name, "window [s]": f"{window[0]:g}-{window[1]:g}"}
            for label, problem in (("without", base), ("with", pressed)):
                r = ems.strategy(name).solve(problem)
                s = r.summary()
                row[f"status {label}"] = r.status
                row[f"fuel {label} [L/100km]"] = s.get(FUEL, np.nan)
                row[f"engine starts {label} [-]"] = s.get("engine_starts [-]", np.nan)
                on = (r.timeseries["engine_on [-]"].to_numpy() > 0) if r.trajectory is not None else None
                row[f"engine on in window {label} [s]"] = (float(np.sum(np.asarray(r.trajectory.dt_s)[in_window & on]))
                                                           if on is not None else np.nan)
                row["message"] = r.message if r.trajectory is None else row.get("message", "")
            row["cost [%]"] = 100 * (row["fuel with [L/100km]"] / row["fuel without [L/100km]"] - 1)
            row["window [s] length"] = float(np.sum(np.asarray(pressed.demand.steps.dt_s)[in_window]))
            rows.append(row)
    return pd.DataFrame(rows)


def feasible(df: pd.DataFrame) -> pd.DataFrame:
    ok = df["status without"].isin(compare.FEASIBLE) & df["status with"].isin(compare.FEASIBLE)
    return df[ok]


def answer(df: pd.DataFrame) -> str:
    """The answer in words, with the numbers of this run."""
    d = feasible(df)
    dp = d[d["strategy"] == "dp"]
    parts = [f"{r.vehicle} {r.cost:+.1f} % on the {r.cycle}" for r in
             dp.rename(columns={"cost [%]": "cost"}).itertuples()]
    causal = d[d["strategy"] != "dp"]
    lo, hi = causal["cost [%]"].min(), causal["cost [%]"].max()
    kept = 1 - d["engine on in window with [s]"].sum() / max(d["engine on in window without [s]"].sum(), 1e-9)
    return (f"**Under the optimal strategy the button costs {dp['cost [%]'].min():.1f} to "
            f"{dp['cost [%]'].max():.1f} % of fuel** over the whole cycle ({'; '.join(parts)}): the energy driven "
            f"electrically in the window must be put back by the engine elsewhere, through both machines and the "
            f"battery, and the engine cannot run in the window where its efficiency would be best. A causal "
            f"controller pays {lo:+.1f} to {hi:+.1f} % against its own fuel without the button (ECMS, thermostat, "
            f"rules). Over all runs the button removes {100 * kept:.0f} % of the engine's running time inside the "
            f"window; the rest is where electric drive cannot give what the cycle asks (the motor's or the "
            f"battery's power, or the battery at its reserve).")


def figure(df: pd.DataFrame):
    d = feasible(df)
    cyc = list(dict.fromkeys(d["cycle"]))
    fig, axes = plt.subplots(1, len(cyc), figsize=(5.5 * len(cyc), 3.8), sharey=True, squeeze=False)
    strategies = list(dict.fromkeys(d["strategy"]))
    vehicles = list(dict.fromkeys(d["vehicle"]))
    width = 0.8 / max(len(strategies), 1)
    for ax, c in zip(axes[0], cyc):
        g = d[d["cycle"] == c]
        for i, s in enumerate(strategies):
            vals = [g[(g["vehicle"] == v) & (g["strategy"] == s)]["cost [%]"].mean() for v in vehicles]
            ax.bar(np.arange(len(vehicles)) + (i - (len(strategies) - 1) / 2) * width, vals, width,
                   color=strategy_color(s), label=s)
        ax.set_xticks(np.arange(len(vehicles)), vehicles, fontsize=8)
        ax.set_title(f"{c}: button over {WINDOWS[c][0][0]:g}-{WINDOWS[c][0][1]:g} s")
        ax.axhline(0, color="k", lw=0.8)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("extra SOC-corrected fuel [%]")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def build_report(df: pd.DataFrame, out: Path) -> Path:
    rep = HtmlReport("What an electric-mode button costs in fuel")
    rep.text("The driver presses an electric-mode button for the city part of the cycle: the engine stays off "
             "there unless electric drive cannot give the demand. " + "; ".join(
                 f"{c}: {what}" for c, (_, what) in WINDOWS.items()) + ". The cost is the extra SOC-corrected fuel "
             "over the whole cycle, charge-sustaining from SOC 0.6, against the same strategy without the button.")
    rep.heading("The answer")
    rep.text(answer(df))
    rep.figure(figure(df), "button_cost", caption="Extra SOC-corrected fuel with the button, per vehicle and strategy")
    rep.heading("Every run")
    rep.text(compare.STATUS_NOTE)
    cols = ["vehicle", "cycle", "strategy", "status without", "status with", "fuel without [L/100km]",
            "fuel with [L/100km]", "cost [%]", "engine on in window without [s]", "engine on in window with [s]",
            "engine starts without [-]", "engine starts with [-]"]
    rep.table(df[cols])
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "results.csv", index=False)
    return rep.write(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/electric_button", help="output folder")
    ap.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    ap.add_argument("--cycles", nargs="+", default=list(WINDOWS), choices=list(WINDOWS))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    df = run(a.vehicles, a.cycles, quiet=a.quiet)
    path = build_report(df, Path(a.out))
    print(df[["vehicle", "cycle", "strategy", "fuel without [L/100km]", "fuel with [L/100km]", "cost [%]",
              "engine on in window without [s]", "engine on in window with [s]"]].to_string(index=False,
                                                                                           float_format="%.3f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
