"""Is it better to allow a restart only some time after the last stop? (the 2004 thesis's
open question, chapter 8.2; issue 19)

The engine restart restriction (:mod:`ems.restart`) holds the engine's starts from rest back:
a **minimum off-time** (a start only once the engine has been off for at least ``min_off_s``
since it was last turned off) or a **start budget** (at most ``starts_per_km`` starts per km).
This study runs every vehicle and strategy over a range of each and reports the fuel
(SOC-corrected, charge-sustaining from SOC 0.6), the starts and the shortest time the engine
was off before a start, against the unrestricted run of the same strategy:

* DP keeps the restriction exactly (the minimum off-time as engine modes, the budget by a
  price per start found by bisection): its fuel against the restriction is what the
  restriction costs at best, the curve a designer reads;
* ECMS, the thermostat and the rules keep it as a hold (a start is held back unless electric
  drive cannot give the demand or the battery is below its reserve): what a causal
  controller gains or loses by it.

Run (from the repository root)::

    python studies/restart_restriction.py --out out/restart_restriction

Writes ``OUT/report.html``, ``OUT/results.csv`` and the figures as PNG.
"""
from __future__ import annotations

import argparse
import math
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
CYCLES = ("UDDS", "WLTC3b")
STRATEGIES = ("dp", "ecms", "thermostat", "rules")
#: the minimum off-times [s] (0: no restriction) and the start budgets [1/km] swept
MIN_OFF_S = (0.0, 5.0, 10.0, 20.0, 40.0, 60.0)
STARTS_PER_KM = (2.0, 1.0, 0.5, 0.25)
#: DP's grid in this study (the default 401 x 101 is about 4x slower with the held modes;
#: the grid's own error, 201 x 61 against 401 x 101, is measured in the report)
DP_GRID = {"soc_points": 301, "control_points": 61}
FUEL = "fuel_soc_corrected [L/100km]"


def _settings(name):
    return DP_GRID if name == "dp" else {}


def restrictions(min_off=MIN_OFF_S, starts=STARTS_PER_KM) -> list:
    """``(kind, value, spec)`` of each restriction of the sweep (spec None: unrestricted)."""
    out = [("min_off_s", float(t), {"min_off_s": float(t)} if t > 0 else None) for t in min_off]
    return out + [("starts_per_km", float(n), {"starts_per_km": float(n)}) for n in starts]


def run(vehicles=VEHICLES, cycles=CYCLES, strategies=STRATEGIES, min_off=MIN_OFF_S, starts=STARTS_PER_KM,
        quiet=False) -> pd.DataFrame:
    """Every (vehicle, cycle, strategy, restriction); one row each, with the same strategy's
    unrestricted fuel beside it."""
    rows = []
    jobs = [(v, c, s) for v in vehicles for c in cycles for s in strategies]
    sweep = restrictions(min_off, starts)
    for v, c, name in tqdm(jobs, desc="vehicles x cycles x strategies", disable=quiet):
        free = None
        for kind, value, spec in [("min_off_s", 0.0, None)] + [r for r in sweep if r[2] is not None]:
            p = ems.Problem(vehicle=v, cycle=c, soc_init=0.6, engine_restart=spec)
            r = ems.strategy(name, **_settings(name)).solve(p)
            s = r.summary()
            ok = r.trajectory is not None
            row = {"vehicle": v, "cycle": c, "strategy": name, "restriction": kind, "value": value,
                   "status": r.status, "fuel [L/100km]": s.get(FUEL, np.nan),
                   "engine starts [-]": r.engine_starts if ok else np.nan,
                   "starts per km [1/km]": r.engine_starts / p.cycle.distance_km if ok else np.nan,
                   "shortest off before a start [s]": r.shortest_off_before_start_s,
                   "engine on time [s]": s.get("engine_on_time [s]", np.nan),
                   "start price [g]": r.info.get("start_price [g]", 0.0), "message": r.message}
            if spec is None:
                free = row
                rows.append(dict(row, **{"fuel unrestricted [L/100km]": row["fuel [L/100km]"]}))
                if any(k == "starts_per_km" for k, _, _ in sweep):  # the unrestricted run on the budget curve too
                    rows.append(dict(row, restriction="starts_per_km", value=math.inf,
                                     **{"fuel unrestricted [L/100km]": row["fuel [L/100km]"]}))
                continue
            row["fuel unrestricted [L/100km]"] = free["fuel [L/100km]"]
            rows.append(row)
    df = pd.DataFrame(rows)
    df["cost [%]"] = 100 * (df["fuel [L/100km]"] / df["fuel unrestricted [L/100km]"] - 1)
    return df


def feasible(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["status"].isin(compare.FEASIBLE)]


def grid_error(vehicle="prius", cycle="UDDS") -> float:
    """DP's fuel on this study's grid against the default 401 x 101 [%] (unrestricted)."""
    p = ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6)
    a = ems.DynamicProgramming(**DP_GRID).solve(p).summary()[FUEL]
    b = ems.DynamicProgramming().solve(p).summary()[FUEL]
    return 100 * (a / b - 1)


def answer(df: pd.DataFrame, grid_err: float | None = None) -> str:
    """The answer in words, with the numbers of this run."""
    d = feasible(df[df["restriction"] == "min_off_s"])
    dp = d[d["strategy"] == "dp"]
    causal = d[d["strategy"] != "dp"]
    t_max = d["value"].max()
    at = dp[dp["value"] == t_max]
    first = []  # per vehicle and cycle, the longest minimum off-time that costs DP less than 0.5 %
    for (v, c), g in dp.groupby(["vehicle", "cycle"], sort=False):
        cheap = g[g["cost [%]"] < 0.5]["value"]
        first.append(f"{v} on the {c} {cheap.max():g} s")
    gains = causal[(causal["value"] > 0) & (causal["cost [%]"] < 0)]
    best = causal[causal["value"] > 0].sort_values("cost [%]").head(1)
    parts = [f"**Under the optimal strategy a minimum off-time never saves fuel and costs little while it is "
             f"shorter than the cycle's stops**: DP's fuel rises by {at['cost [%]'].min():.1f} to "
             f"{at['cost [%]'].max():.1f} % at {t_max:g} s (the longest minimum off-time that costs less than "
             f"0.5 %: {'; '.join(first)})."]
    if grid_err is not None:
        parts.append(f"(DP's grid here, {DP_GRID['soc_points']} x {DP_GRID['control_points']}, differs from the "
                     f"default 401 x 101 by {grid_err:+.2f} % on the Prius's UDDS: smaller changes are grid noise.)")
    parts.append(f"For a causal controller the hold is a way to stop restarts that do not pay: "
                 f"{len(gains)} of {int((causal['value'] > 0).sum())} restricted causal runs use less fuel than "
                 f"unrestricted" + (f", the most {best['cost [%]'].iloc[0]:+.1f} % ({best['strategy'].iloc[0]}, "
                                    f"{best['vehicle'].iloc[0]} on the {best['cycle'].iloc[0]}, "
                                    f"{best['value'].iloc[0]:g} s)" if len(best) else "") +
                 "; where a start is held back the battery drives instead, and the charge must be put back later.")
    b = feasible(df[(df["restriction"] == "starts_per_km") & (df["strategy"] == "dp") & np.isfinite(df["value"])])
    if len(b):
        tight = b[b["value"] == b["value"].min()]
        parts.append(f"A start budget costs DP more than a minimum off-time: at {b['value'].min():g} starts per km "
                     f"its fuel rises by {tight['cost [%]'].min():.1f} to {tight['cost [%]'].max():.1f} % "
                     f"(the engine must then run through stops it would have spent off, or the battery must carry "
                     f"longer stretches).")
    return " ".join(parts)


def figure(df: pd.DataFrame, kind: str):
    """Fuel against the restriction ``kind``, one panel per (cycle, vehicle), one line per strategy."""
    d = feasible(df[df["restriction"] == kind])
    cyc, veh = list(dict.fromkeys(d["cycle"])), list(dict.fromkeys(d["vehicle"]))
    fig, axes = plt.subplots(len(cyc), len(veh), figsize=(3.4 * len(veh), 2.9 * len(cyc)), squeeze=False,
                             sharex=True)
    for i, c in enumerate(cyc):
        for j, v in enumerate(veh):
            ax = axes[i][j]
            g = d[(d["cycle"] == c) & (d["vehicle"] == v)]
            for s in dict.fromkeys(g["strategy"]):
                h = g[g["strategy"] == s].sort_values("value")
                x = h["value"].to_numpy(float)
                if kind == "starts_per_km":  # the unrestricted run at the right edge
                    finite = x[np.isfinite(x)]
                    x = np.where(np.isfinite(x), x, 2 * finite.max() if finite.size else 1.0)
                ax.plot(x, h["fuel [L/100km]"], "o-", color=strategy_color(s), label=s, ms=3)
            ax.set_title(f"{v}, {c}", fontsize=9)
            ax.grid(alpha=0.3)
            if kind == "starts_per_km":
                ax.set_xscale("log")
            if j == 0:
                ax.set_ylabel("fuel, SOC-corrected\n[L/100km]", fontsize=8)
            if i == len(cyc) - 1:
                ax.set_xlabel("minimum off-time [s]" if kind == "min_off_s"
                              else "start budget [1/km] (right: none)", fontsize=8)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def build_report(df: pd.DataFrame, out: Path, grid_err: float | None = None) -> Path:
    rep = HtmlReport("Engine restart restrictions: fuel against the minimum off-time and the start budget")
    rep.text("The engine may start from rest only once it has been off for a minimum time since it was last "
             "turned off, or at most a number of times per km. DP keeps the restriction exactly; ECMS, the "
             "thermostat and the rules hold a start back unless electric drive cannot give the demand or the "
             "battery is below its reserve. Fuel is SOC-corrected, charge-sustaining from SOC 0.6; the cost is "
             "against the same strategy without the restriction.")
    rep.heading("The answer")
    rep.text(answer(df, grid_err))
    if (df["restriction"] == "min_off_s").any():
        rep.figure(figure(df, "min_off_s"), "fuel_vs_min_off",
                   caption="SOC-corrected fuel against the minimum off-time before a start, per vehicle and cycle")
    if (df["restriction"] == "starts_per_km").any():
        rep.figure(figure(df, "starts_per_km"), "fuel_vs_start_budget",
                   caption="SOC-corrected fuel against the start budget (starts per km; the rightmost point has "
                           "no budget)")
    rep.heading("Every run")
    rep.text(compare.STATUS_NOTE + " The shortest off-time before a start below the minimum off-time shows where a "
             "causal controller's hold gave way (electric drive could not give the demand, or the battery was "
             "at its reserve); DP's never gives way.")
    cols = ["vehicle", "cycle", "strategy", "restriction", "value", "status", "fuel [L/100km]", "cost [%]",
            "engine starts [-]", "starts per km [1/km]", "shortest off before a start [s]", "engine on time [s]",
            "start price [g]"]
    rep.table(df[cols])
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "results.csv", index=False)
    return rep.write(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/restart_restriction", help="output folder")
    ap.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    ap.add_argument("--cycles", nargs="+", default=list(CYCLES))
    ap.add_argument("--strategies", nargs="+", default=list(STRATEGIES))
    ap.add_argument("--min-off", nargs="+", type=float, default=list(MIN_OFF_S), help="minimum off-times [s]")
    ap.add_argument("--starts-per-km", nargs="*", type=float, default=list(STARTS_PER_KM),
                    help="start budgets [1/km] (none: no budget sweep)")
    ap.add_argument("--no-grid-check", action="store_true", help="skip DP's grid-error check")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    for t in a.min_off:
        if not 0 <= t <= 600:
            ap.error(f"--min-off {t:g} must lie in 0 to 600 s")
    for n in a.starts_per_km:
        if not n > 0:
            ap.error(f"--starts-per-km {n:g} must be > 0")
    df = run(a.vehicles, a.cycles, a.strategies, a.min_off, a.starts_per_km, quiet=a.quiet)
    err = None if a.no_grid_check or "dp" not in a.strategies else grid_error()
    path = build_report(df, Path(a.out), err)
    print(df[["vehicle", "cycle", "strategy", "restriction", "value", "fuel [L/100km]", "cost [%]",
              "engine starts [-]", "shortest off before a start [s]"]].to_string(index=False, float_format="%.3f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
