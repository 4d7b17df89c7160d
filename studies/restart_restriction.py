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

Writes ``OUT/report.html``, ``OUT/results.csv``, ``OUT/same_starts.csv`` and the figures as PNG.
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
from cycles import names as cycle_names  # noqa: E402
from ems.report import HtmlReport, compare  # noqa: E402
from ems.report.style import strategy_color  # noqa: E402
from ems.restart import ALLOWANCE, off_before_starts  # noqa: E402
from models.vehicle import vehicle_names  # noqa: E402

VEHICLES = ("series_hev", "parallel_hev", "prius", "insight")
CYCLES = ("UDDS", "WLTC3b")
STRATEGIES = ("dp", "ecms", "thermostat", "rules")
#: the minimum off-times [s] (0: no restriction) and the start budgets [1/km] swept
MIN_OFF_S = (0.0, 5.0, 10.0, 20.0, 40.0, 60.0)
STARTS_PER_KM = (2.0, 1.0, 0.5, 0.25)
#: the finer DP grid the default 401 x 101 is checked against (grid_error)
FINE_GRID = {"soc_points": 801, "control_points": 201}
FUEL = "fuel_soc_corrected [L/100km]"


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
            r = ems.strategy(name).solve(p)
            s = r.summary()
            ok = r.trajectory is not None
            off = (off_before_starts(r.trajectory.operation.engine_on, p.starts_from_rest, r.trajectory.dt_s)
                   if ok else np.array([]))
            row = {"vehicle": v, "cycle": c, "strategy": name, "restriction": kind, "value": value,
                   "status": r.status, "fuel [L/100km]": s.get(FUEL, np.nan),
                   "engine starts [-]": r.engine_starts if ok else np.nan,
                   "distance [km]": float(p.cycle.distance_km),
                   "starts per km [1/km]": r.engine_starts / p.cycle.distance_km if ok else np.nan,
                   "shortest off before a start [s]": r.shortest_off_before_start_s,
                   "starts before the minimum off-time [-]": int((off < value).sum()) if ok and kind == "min_off_s"
                   else np.nan,
                   "engine on time [s]": s.get("engine_on_time [s]", np.nan),
                   "start price [g]": r.info.get("start_price [g]", 0.0),
                   "start budget gap [%]": r.info.get("start_budget_gap [%]", np.nan), "message": r.message}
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
    """DP's fuel on its default grid (401 x 101) against the finer FINE_GRID [%] (unrestricted)."""
    p = ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=0.6)
    a = ems.DynamicProgramming().solve(p).summary()[FUEL]
    b = ems.DynamicProgramming(**FINE_GRID).solve(p).summary()[FUEL]
    return 100 * (a / b - 1)


def same_starts(df: pd.DataFrame, quiet=False) -> pd.DataFrame:
    """Per vehicle and cycle, DP at the longest minimum off-time swept against DP under the start
    budget that allows exactly as many starts (``starts_per_km`` = starts / distance): the
    cheapest way to the same number of starts."""
    d = feasible(df[(df["strategy"] == "dp") & (df["restriction"] == "min_off_s") & (df["value"] > 0)])
    rows = []
    for (v, c), g in tqdm(list(d.groupby(["vehicle", "cycle"], sort=False)), desc="same starts", disable=quiet):
        at = g.loc[g["value"].idxmax()]
        n = float(at["engine starts [-]"])
        if n < 1:
            continue
        p = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
        p = ems.Problem(vehicle=v, cycle=c, soc_init=0.6,
                        engine_restart={"starts_per_km": n / float(p.cycle.distance_km)})
        r = ems.DynamicProgramming().solve(p)
        fuel = r.summary().get(FUEL, np.nan) if r.status in compare.FEASIBLE else np.nan
        rows.append({"vehicle": v, "cycle": c, "minimum off-time [s]": at["value"], "engine starts [-]": n,
                     "fuel, minimum off-time [L/100km]": at["fuel [L/100km]"],
                     "engine starts, budget [-]": r.engine_starts if r.trajectory is not None else np.nan,
                     "fuel, budget [L/100km]": fuel,
                     "budget's gap bound [%]": r.info.get("start_budget_gap [%]", np.nan)})
    out = pd.DataFrame(rows)
    if len(out):
        out["budget against off-time [%]"] = 100 * (out["fuel, budget [L/100km]"]
                                                    / out["fuel, minimum off-time [L/100km]"] - 1)
    return out


def answer(df: pd.DataFrame, grid_err: float | None = None, same: pd.DataFrame | None = None) -> str:
    """The answer in words, with the numbers of this run."""
    d = feasible(df[df["restriction"] == "min_off_s"])
    dp = d[d["strategy"] == "dp"]
    t_max = d["value"].max()
    at = dp[dp["value"] == t_max]
    first = []  # per vehicle and cycle, the longest minimum off-time that costs DP less than 0.5 %
    for (v, c), g in dp.groupby(["vehicle", "cycle"], sort=False):
        cheap = g[g["cost [%]"] < 0.5]["value"]
        first.append(f"{v} on the {c} {cheap.max():g} s")
    parts = []
    if len(at):
        parts.append(f"**Under the optimal strategy a minimum off-time does not save fuel, and costs little while "
                     f"it is shorter than most of the cycle's stops**: DP's fuel rises by {at['cost [%]'].min():.1f} "
                     f"to {at['cost [%]'].max():.1f} % at {t_max:g} s (the longest minimum off-time that costs "
                     f"less than 0.5 %: {'; '.join(first)}).")
    if grid_err is not None:
        parts.append(f"(DP's default grid, 401 x 101, differs from a finer {FINE_GRID['soc_points']} x "
                     f"{FINE_GRID['control_points']} by {grid_err:+.2f} % on the Prius's UDDS: changes smaller "
                     f"than that are grid noise.)")
    if same is not None and len(same.dropna()):
        diff = same.dropna()["budget against off-time [%]"]
        noise = abs(grid_err) if grid_err is not None else 0.0
        lead = "**If the aim is fewer starts, a budget is the cheaper way to them**: " if diff.max() <= noise else ""
        span = (f"{-diff.min():.1f} % less to {diff.max():.1f} % more" if diff.max() > 0
                else f"{-diff.max():.1f} to {-diff.min():.1f} % less")
        parts.append(f"{lead}with as many starts as the {same['minimum off-time [s]'].max():g} s minimum "
                     f"off-time leaves, DP under a start budget uses {span} fuel: the budget lets it choose which "
                     f"stops to keep the engine running through, where the minimum off-time refuses every short "
                     f"one" + (f" (the {diff.max():.1f} % more is within the grid's noise)."
                               if 0 < diff.max() <= noise else "."))
    gaps = feasible(df[(df["strategy"] == "dp") & (df["restriction"] == "starts_per_km")])["start budget gap [%]"]
    if gaps.notna().any():
        parts.append(f"DP meets a budget by a price per start; on every budget of this sweep its plan is within "
                     f"{gaps.max():.1f} % of the optimum under the budget (the Lagrangian dual bound, up to the "
                     f"grid).")
    causal = d[(d["strategy"] != "dp") & (d["value"] > 0)]
    if len(causal):
        med = causal.groupby("strategy", sort=False)["cost [%]"].agg(["min", "max", "median"])
        per = "; ".join(f"{s} {r['min']:+.1f} to {r['max']:+.1f} % (median {r['median']:+.1f} %)"
                        for s, r in med.iterrows())
        early = causal["starts before the minimum off-time [-]"].sum()
        parts.append(f"For the causal controllers the hold changes the fuel by {per} against their unrestricted "
                     f"runs: each start held back is paid for by the battery, and whether that pays depends on "
                     f"how well the controller's own starts did. The hold gives way where electric drive cannot "
                     f"give the demand or the battery is at its reserve: {early:.0f} of their "
                     f"{causal['engine starts [-]'].sum():.0f} starts in these runs came before the minimum "
                     f"off-time.")
    b = feasible(df[(df["restriction"] == "starts_per_km") & np.isfinite(df["value"]) & (df["strategy"] != "dp")])
    if len(b):
        over = b[b["engine starts [-]"] > ALLOWANCE + b["value"] * b["distance [km]"]]
        parts.append(f"A start budget is soft for them in the same way: in {len(over)} of {len(b)} budget runs a "
                     f"causal controller started more often than the budget allows, which is why at the tightest "
                     f"budgets they can use less fuel than DP, which keeps it.")
    return " ".join(parts)


def figure(df: pd.DataFrame, kind: str):
    """Fuel against the restriction ``kind``, one panel per (cycle, vehicle), one line per strategy
    (the start budgets evenly spaced, tightest on the left, no budget on the right)."""
    all_ = df[df["restriction"] == kind]
    d = feasible(all_)
    cyc, veh = list(dict.fromkeys(all_["cycle"])), list(dict.fromkeys(all_["vehicle"]))
    values = sorted(set(all_["value"]))
    fig, axes = plt.subplots(len(cyc), len(veh), figsize=(3.4 * len(veh), 2.9 * len(cyc)), squeeze=False,
                             sharex=True)
    for i, c in enumerate(cyc):
        for j, v in enumerate(veh):
            ax = axes[i][j]
            g = d[(d["cycle"] == c) & (d["vehicle"] == v)]
            if g.empty:
                ax.text(0.5, 0.5, "no run followed the cycle\n(see the table)", ha="center", va="center",
                        transform=ax.transAxes, fontsize=8, color="0.4")
                ax.set_yticks([])
            for s in dict.fromkeys(g["strategy"]):
                h = g[g["strategy"] == s].sort_values("value")
                x = h["value"].to_numpy(float)
                if kind == "starts_per_km":
                    x = np.array([values.index(b) for b in x], float)
                ax.plot(x, h["fuel [L/100km]"], "o-", color=strategy_color(s), label=s, ms=3)
            ax.set_title(f"{v}, {c}", fontsize=9)
            ax.grid(alpha=0.3)
            if kind == "starts_per_km":
                ax.set_xticks(range(len(values)), [f"{b:g}" if np.isfinite(b) else "none" for b in values],
                              fontsize=8)
            if j == 0:
                ax.set_ylabel("fuel, SOC-corrected\n[L/100km]", fontsize=8)
            if i == len(cyc) - 1:
                ax.set_xlabel("minimum off-time [s]" if kind == "min_off_s" else "start budget [1/km]", fontsize=8)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def build_report(df: pd.DataFrame, out: Path, grid_err: float | None = None,
                 same: pd.DataFrame | None = None) -> Path:
    rep = HtmlReport("Engine restart restrictions: fuel against the minimum off-time and the start budget")
    rep.text("The engine may start from rest only once it has been off for a minimum time since it was last "
             "turned off, or at most a number of times per km. DP keeps the restriction exactly; ECMS, the "
             "thermostat and the rules hold a start back unless electric drive cannot give the demand or the "
             "battery is below its reserve. Fuel is SOC-corrected, charge-sustaining from SOC 0.6; the cost is "
             "against the same strategy without the restriction.")
    rep.heading("The answer")
    rep.text(answer(df, grid_err, same))
    if (df["restriction"] == "min_off_s").any():
        rep.figure(figure(df, "min_off_s"), "fuel_vs_min_off",
                   caption="SOC-corrected fuel against the minimum off-time before a start, per vehicle and cycle")
    if (df["restriction"] == "starts_per_km").any():
        rep.figure(figure(df, "starts_per_km"), "fuel_vs_start_budget",
                   caption="SOC-corrected fuel against the start budget (starts per km; the rightmost point has "
                           "no budget). DP keeps the budget; the causal controllers' hold gives way where electric "
                           "drive cannot give the demand, so they may start more often")
    if same is not None and len(same):
        rep.heading("The same number of starts, two ways")
        rep.text("DP at the longest minimum off-time against DP under a start budget of exactly as many starts "
                 "over the cycle: what the minimum off-time costs beyond the starts it saves. DP meets a budget "
                 "by a price per start; where the price jumps over the budget (from plans with more starts to "
                 "plans with fewer) its plan may miss the optimum under the budget by up to the gap bound.")
        rep.table(same)
    rep.heading("Every run")
    rep.text(compare.STATUS_NOTE + " The shortest off-time before a start below the minimum off-time shows where a "
             "causal controller's hold gave way (electric drive could not give the demand, or the battery was "
             "at its reserve); DP's never gives way.")
    cols = ["vehicle", "cycle", "strategy", "restriction", "value", "status", "fuel [L/100km]", "cost [%]",
            "engine starts [-]", "starts per km [1/km]", "shortest off before a start [s]",
            "starts before the minimum off-time [-]", "engine on time [s]",
            "start price [g]", "start budget gap [%]"]
    rep.table(df[cols])
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "results.csv", index=False)
    if same is not None:
        same.to_csv(out / "same_starts.csv", index=False)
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
    for flag, given, known in (("--vehicles", a.vehicles, vehicle_names()), ("--cycles", a.cycles, cycle_names()),
                               ("--strategies", a.strategies, ems.strategy_names())):
        for x in given:
            if x not in known:
                ap.error(f"{flag} {x!r} is not one of {', '.join(known)}")
    for t in a.min_off:
        if not 0 <= t <= 600:
            ap.error(f"--min-off {t:g} must lie in 0 to 600 s")
    for n in a.starts_per_km:
        if not n > 0:
            ap.error(f"--starts-per-km {n:g} must be > 0")
    df = run(a.vehicles, a.cycles, a.strategies, a.min_off, a.starts_per_km, quiet=a.quiet)
    dp = "dp" in a.strategies
    same = same_starts(df, quiet=a.quiet) if dp and any(t > 0 for t in a.min_off) else None
    err = None if a.no_grid_check or not dp else grid_error()
    path = build_report(df, Path(a.out), err, same)
    print(df[["vehicle", "cycle", "strategy", "restriction", "value", "fuel [L/100km]", "cost [%]",
              "engine starts [-]", "shortest off before a start [s]"]].to_string(index=False, float_format="%.3f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
