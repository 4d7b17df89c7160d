"""When to charge the battery: only at the lower SOC limit, or at every good opportunity?

The 2004 thesis asks (chapter 8.2) whether a hybrid should charge its battery only when the
SOC has fallen to its lower limit, or whenever a good opportunity appears. This study answers
it with the toolbox's strategies on the backward model, charge-sustaining from SOC 0.6:

* **at the lower limit**: the thermostat (engine on at its best-efficiency point once the SOC
  falls below ``soc_on``, off above ``soc_off``; :mod:`ems.thermostat`);
* **at every opportunity**: ECMS (the engine charges whenever the equivalent fuel says a
  joule stored now is cheap) and DP (the global optimum, the yardstick);
* **rules**: the series HEV's power follower and the parallel hybrids' mode rules
  (:mod:`ems.rules`), which charge with a fraction of the engine's power on the way.

Per vehicle and cycle: the SOC-corrected fuel and its gap above DP (:mod:`ems.report.compare`),
the engine starts, and the battery's charge throughput ``sum |I| dt / 3600`` [Ah]
(:attr:`ems.Result.battery_throughput_Ah`), the duty a battery's wear is counted in. The runs
come from ``charging_strategies.toml`` beside this script (an :mod:`ems.study` matrix, run on
Dask and stored in ``OUT/runs/``: a second run reuses them).

Run (from the repository root)::

    python studies/charging_strategies.py --out out/charging

Writes ``OUT/report.html`` (the answer with its numbers, tables, figures), ``OUT/results.csv``
and the figures as PNG.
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

from ems import study  # noqa: E402
from ems.report import HtmlReport, compare  # noqa: E402
from ems.report.style import strategy_color  # noqa: E402

STUDY_FILE = Path(__file__).with_suffix(".toml")
THROUGHPUT = "battery_throughput [Ah]"
STARTS = "engine_starts [-]"
#: what each strategy stands for in the question
ROLE = {"thermostat": "at the lower SOC limit", "ecms": "at every opportunity", "dp": "at every opportunity (optimum)",
        "rules": "rules (follower / modes)"}
MARKERS = {"series_hev": "s", "parallel_hev": "o", "prius": "^", "insight": "D"}


def compared(df: pd.DataFrame) -> pd.DataFrame:
    """Each feasible run with its gap above DP and its throughput and starts relative to DP's
    on the same vehicle and cycle."""
    d = compare.with_gap(df)
    d = d[d["status"].isin(compare.FEASIBLE)].copy()
    dp = d[d["strategy"] == "dp"].set_index(["vehicle", "cycle"])
    key = list(zip(d["vehicle"], d["cycle"]))
    d["throughput / DP [-]"] = [t / dp[THROUGHPUT].get(k, np.nan) for t, k in zip(d[THROUGHPUT], key)]
    d["starts / DP [-]"] = [s / dp[STARTS].get(k, np.nan) for s, k in zip(d[STARTS], key)]
    return d


def summary_table(d: pd.DataFrame) -> pd.DataFrame:
    """Per strategy over every vehicle and cycle: the median and range of its gap above DP, of
    its throughput and of its starts relative to DP's."""
    rows = []
    for s, g in d.groupby("strategy", sort=False):
        gap, thr, st = g[compare.GAP], g["throughput / DP [-]"], g["starts / DP [-]"]
        rows.append({"strategy": s, "charges": ROLE.get(s, s), "runs": len(g),
                     "above DP, median [%]": gap.median(), "above DP, min [%]": gap.min(),
                     "above DP, max [%]": gap.max(), "throughput / DP, median [-]": thr.median(),
                     "throughput / DP, min [-]": thr.min(), "throughput / DP, max [-]": thr.max(),
                     "starts / DP, median [-]": st.median()})
    return pd.DataFrame(rows)


def answer(d: pd.DataFrame, t: pd.DataFrame) -> str:
    """The answer in words, with the numbers of this run of the study."""
    row = t.set_index("strategy")
    th, ec = row.loc["thermostat"], row.loc["ecms"]
    wins = d[d["strategy"].isin(["thermostat", "ecms"])].pivot_table(index=["vehicle", "cycle"], columns="strategy",
                                                                      values=compare.GAP)
    ecms_better = int((wins["ecms"] < wins["thermostat"]).sum())
    pairs = int(wins.notna().all(axis=1).sum())
    return (f"**Charge at every good opportunity.** Charging only at the lower SOC limit (the thermostat) costs "
            f"{th['above DP, median [%]']:.1f} % more fuel than the optimum in the median "
            f"({th['above DP, min [%]']:.1f} to {th['above DP, max [%]']:.1f} % over the vehicles and cycles), "
            f"against {ec['above DP, median [%]']:.1f} % ({ec['above DP, min [%]']:.1f} to "
            f"{ec['above DP, max [%]']:.1f} %) for ECMS, which charges whenever a joule stored is cheap; ECMS uses "
            f"less fuel than the thermostat in {ecms_better} of {pairs} vehicle-cycle pairs. The thermostat "
            f"moves {th['throughput / DP, median [-]']:.2f} times DP's charge through the battery in the median "
            f"(ECMS {ec['throughput / DP, median [-]']:.2f}) and starts the engine "
            f"{th['starts / DP, median [-]']:.2f} times as often as DP (ECMS {ec['starts / DP, median [-]']:.2f}). "
            f"Running the engine only in long blocks at its best point is not enough: the energy it stores goes "
            f"through the battery twice (charge, then discharge) with the losses of both machines and of the "
            f"battery, where the optimum charges a little on the way, when the engine runs anyway at a load where "
            f"one more kilowatt is cheap, and drives electrically only where the engine would run badly.")


def figure(d: pd.DataFrame):
    """Gap above DP [%] against the battery's charge throughput [Ah], one panel per cycle."""
    cyc = list(dict.fromkeys(d["cycle"]))
    fig, axes = plt.subplots(1, len(cyc), figsize=(4.2 * len(cyc), 4.0), sharey=True, squeeze=False)
    for ax, c in zip(axes[0], cyc):
        g = d[d["cycle"] == c]
        for _, r in g.iterrows():
            ax.plot(r[THROUGHPUT], r[compare.GAP], MARKERS.get(r["vehicle"], "x"), color=strategy_color(r["strategy"]),
                    ms=7, mfc="none" if r["strategy"] == "dp" else strategy_color(r["strategy"]))
        ax.set_title(c)
        ax.set_xlabel("battery charge throughput [Ah]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("SOC-corrected fuel above DP [%]")
    handles = [plt.Line2D([], [], ls="", marker="o", color=strategy_color(s), label=f"{s}: {ROLE.get(s, s)}")
               for s in dict.fromkeys(d["strategy"])]
    handles += [plt.Line2D([], [], ls="", marker=m, color="0.3", mfc="none", label=v) for v, m in MARKERS.items()
                if v in set(d["vehicle"])]
    fig.legend(handles=handles, loc="upper center", ncol=4, fontsize=8, bbox_to_anchor=(0.5, 0.0))
    fig.tight_layout()
    return fig


def build_report(df: pd.DataFrame, out: Path) -> Path:
    d = compared(df)
    t = summary_table(d)
    rep = HtmlReport("When to charge: at the lower SOC limit or at every good opportunity")
    rep.text("The 2004 thesis asks whether a hybrid should charge its battery only when the SOC has reached its "
             "lower limit, or whenever a good opportunity appears. Here: the four shipped hybrids on NEDC, WLTC "
             "class 3b, UDDS and HWFET, charge-sustaining from SOC 0.6 on the backward model; the thermostat charges "
             "at the lower limit, ECMS and DP at every opportunity, the rules in between.")
    rep.heading("The answer")
    rep.text(answer(d, t))
    rep.table(t, caption="Per strategy over every feasible vehicle and cycle: SOC-corrected fuel above DP, and "
                         "the battery's charge throughput and engine starts relative to DP's")
    rep.figure(figure(d), "gap_against_throughput",
               caption="Each run's SOC-corrected fuel above DP against the charge it moved through the battery "
                       "(colour: strategy; marker: vehicle; DP open)")
    rep.heading("Every run")
    rep.text(compare.STATUS_NOTE)
    cols = ["vehicle", "cycle", "strategy", "status", "fuel [L/100km]", "fuel_soc_corrected [L/100km]", compare.GAP,
            "soc_final [-]", STARTS, THROUGHPUT, "throughput / DP [-]", "engine_on_time [s]"]
    everything = compare.with_gap(df)
    everything = everything.merge(d[["vehicle", "cycle", "strategy", "throughput / DP [-]"]], how="left",
                                  on=["vehicle", "cycle", "strategy"])
    rep.table(everything[[c for c in cols if c in everything]])
    bad = df[~df["status"].isin(compare.FEASIBLE)]
    if len(bad):
        rep.heading("Runs without a feasible trajectory", 3)
        rep.table(bad[["vehicle", "cycle", "strategy", "status", "message"]])
    everything.to_csv(out / "results.csv", index=False)
    return rep.write(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/charging", help="output folder (default out/charging)")
    ap.add_argument("--workers", type=int, default=None, help="local Dask workers (default: one per core)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--study", default=str(STUDY_FILE), help="the study file (default charging_strategies.toml)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    df, _ = study.run(study.load(args.study), out / "runs", progress=not args.quiet, workers=args.workers)
    path = build_report(df, out)
    t = summary_table(compared(df))
    print(t.to_string(index=False, float_format="%.2f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
