"""Comparing strategies against dynamic programming: the gap to DP, a headline, its chart.

DP is the global optimum of the backward model on its grid, so each strategy's
SOC-corrected fuel is reported as its gap above DP's on the same vehicle and cycle,
``100 (F_strategy / F_dp - 1)`` [%]. Used by the main job's report
(``studies/strategy_comparison.py``) and by ``ems study``'s matrix report.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .style import strategy_color

FUEL = "fuel_soc_corrected [L/100km]"
GAP = "above DP [%]"
FEASIBLE = ("ok", "soc_target_missed")

#: what a reader needs to know to read the status column
STATUS_NOTE = ("Status: ok, the run ended inside the problem's final SOC window; soc_target_missed, it ended "
               "outside it. The thermostat and the rules do not steer to a final SOC (they hold the SOC in a band "
               "and end wherever the cycle leaves it) and the A-ECMS ends where its PI loop leaves it, so their "
               "runs are usually marked soc_target_missed; this is no failure, and their fuel is compared "
               "SOC-corrected (the battery energy they leave over or take is converted into fuel). "
               "cycle_infeasible: the vehicle cannot drive the cycle (the message says where and by how much).")


def with_gap(df: pd.DataFrame, dp_label: str = "dp") -> pd.DataFrame:
    """``df`` with the column ``above DP [%]``: each feasible run's SOC-corrected fuel over
    that of the ``dp_label`` run of the same vehicle and cycle (NaN where either is missing)."""
    out = df.copy()
    ok = out["status"].isin(FEASIBLE)
    dp = out[ok & (out["strategy"] == dp_label)].set_index(["vehicle", "cycle"])[FUEL]
    ref = [dp.get((v, c), np.nan) for v, c in zip(out["vehicle"], out["cycle"])]
    out[GAP] = np.where(ok, 100.0 * (out[FUEL] / np.asarray(ref, dtype=float) - 1.0), np.nan)
    return out


def gap_table(df: pd.DataFrame, dp_label: str = "dp") -> pd.DataFrame:
    """Vehicle x cycle rows; DP's SOC-corrected fuel and every other strategy's gap above it."""
    g = with_gap(df, dp_label)
    labels = [s for s in dict.fromkeys(g["strategy"]) if s != dp_label]
    rows = []
    for (v, c), sub in g.groupby(["vehicle", "cycle"], sort=False):
        row = {"vehicle": v, "cycle": c}
        d = sub[sub["strategy"] == dp_label]
        have = len(d) and d["status"].iloc[0] in FEASIBLE
        row["DP fuel, SOC-corrected [L/100km]"] = float(d[FUEL].iloc[0]) if have else np.nan
        for s in labels:
            r = sub[sub["strategy"] == s]
            row[f"{s} {GAP}"] = float(r[GAP].iloc[0]) if len(r) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def headline(df: pd.DataFrame, dp_label: str = "dp") -> str:
    """One sentence per strategy: its gap above DP over the vehicles and cycles (range, mean),
    and the vehicles and cycles where it has no result (naming the strategies where others have
    one)."""
    g = with_gap(df, dp_label)
    fuel = g[g["status"].isin(FEASIBLE)].groupby(["vehicle", "cycle"])[FUEL]
    # nothing to manage (no battery): every strategy alike (where there are several to compare)
    same = (fuel.max() - fuel.min() <= 1e-9 * fuel.max()) & (fuel.count() > 1)
    alike = sorted({v for (v, _), s in same.items() if s})
    g = g[[not same.get((v, c), False) for v, c in zip(g["vehicle"], g["cycle"])]]
    parts = []
    for s in dict.fromkeys(g["strategy"]):
        if s == dp_label:
            continue
        gaps = g.loc[g["strategy"] == s, GAP].dropna()
        if not len(gaps):
            continue
        parts.append(f"{s} {gaps.min():+.1f} to {gaps.max():+.1f} % (mean {gaps.mean():+.1f} %)")
    bad = ~g["status"].isin(FEASIBLE)
    text = ("SOC-corrected fuel above DP's, over the hybrids and cycles: " + "; ".join(parts) + "."
            if parts else "No strategy besides DP has a result to compare.")
    if alike:
        text += f" Every strategy burns the same in {', '.join(alike)} (no battery to manage)."
    if bad.any():  # per vehicle and cycle, the strategies without a result where some have one
        names = []
        for (v, c), rows in g.groupby(["vehicle", "cycle"], sort=False):
            failed = list(rows.loc[bad[rows.index], "strategy"])
            if failed:
                names.append(f"{v} on {c}" + ("" if len(failed) == len(rows) else f" ({', '.join(failed)})"))
        text += " No result (cycle not drivable or infeasible): " + ", ".join(names) + "."
    return text


def _failed(rows: pd.DataFrame) -> bool:
    """Did the (first) run of ``rows`` fail its forward validation (False where not validated)?"""
    if "forward_passed" not in rows or not len(rows):
        return False
    v = rows["forward_passed"].iloc[0]
    return v is not None and not (isinstance(v, float) and np.isnan(v)) and not bool(v)


def gap_bars(df: pd.DataFrame, cycle: str, dp_label: str = "dp"):
    """Bar chart of every strategy's SOC-corrected fuel above DP [%] per vehicle on ``cycle``,
    with value labels, DP's own fuel under each vehicle's name, and a note naming the
    vehicles without a result. Runs that fail their forward validation are hatched."""
    import matplotlib.pyplot as plt

    g = with_gap(df[df["cycle"] == cycle], dp_label)
    vehicles = list(dict.fromkeys(g["vehicle"]))
    labels = [s for s in dict.fromkeys(g["strategy"]) if s != dp_label]
    fig, ax = plt.subplots(figsize=(10, 4.2))
    width = 0.8 / max(1, len(labels))
    missing, ticks, labelled = [], [], set()
    for i, v in enumerate(vehicles):
        d = g[(g["vehicle"] == v) & (g["strategy"] == dp_label)]
        have_dp = len(d) and d["status"].iloc[0] in FEASIBLE
        ticks.append(f"{v}\nDP {d[FUEL].iloc[0]:.2f} L/100 km" if have_dp else f"{v}\n(no DP result)")
        if not have_dp:
            missing.append(v)
        for j, s in enumerate(labels):
            r = g[(g["vehicle"] == v) & (g["strategy"] == s)]
            if not len(r) or not np.isfinite(r[GAP].iloc[0]):
                continue
            x, y = i + (j - (len(labels) - 1) / 2) * width, float(r[GAP].iloc[0])
            failed = _failed(r)
            ax.bar(x, y, width, color=strategy_color(s), hatch="//" if failed else None,
                   edgecolor="k" if failed else None, label=None if s in labelled else s)
            labelled.add(s)
            ax.annotate(f"{y:.1f}", (x, y), xytext=(0, 2 if y >= 0 else -9), textcoords="offset points",
                        ha="center", fontsize=7)
    if labelled:
        ax.legend(fontsize=8, ncol=min(6, len(labelled)), loc="upper left")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(range(len(vehicles)), ticks, fontsize=8)
    ax.set_ylabel("SOC-corrected fuel above DP [%]")
    title = f"{cycle}: each strategy's fuel above the optimum (DP = 0)"
    if any(_failed(g.iloc[[k]]) for k in range(len(g))):
        title += "; hatched: forward validation failed"
    ax.set_title(title, fontsize=10)
    if missing:
        ax.text(0.99, 0.97, "no result: " + ", ".join(missing) + " (see the table)", transform=ax.transAxes,
                ha="right", va="top", fontsize=8, color="0.3")
    ax.grid(axis="y", alpha=0.3)
    ax.margins(y=0.15)
    fig.tight_layout()
    return fig
