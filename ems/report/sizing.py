"""The report's pages for a sizing sweep (:mod:`ems.sweep`): fuel over the design grid and
the Pareto front of fuel against battery capacity and vehicle mass.

Fuel is the SOC-corrected fuel of each run (L/100 km); runs without a feasible result are
left out of the figures and listed in the report's table of failed runs. A design is on the
Pareto front when no other design of the same vehicle, cycle and strategy uses less fuel
with no more battery capacity (or mass), one of the two strictly less
(:func:`ems.sweep.pareto_front`).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..sweep import pareto_front
from .style import strategy_color

FUEL = "fuel_soc_corrected [L/100km]"
SIZES = (("battery_capacity [kWh]", "battery capacity [kWh]"), ("vehicle_mass [kg]", "test mass [kg]"))
FEASIBLE = ("ok", "soc_target_missed")


def feasible(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["status"].isin(FEASIBLE) & np.isfinite(pd.to_numeric(df[FUEL], errors="coerce"))]


def grid_figure(df: pd.DataFrame, paths: list[str], vehicle: str, cycle: str):
    """Fuel over the design grid of one vehicle and cycle: a map with the values written in
    for two swept paths, one line per strategy for one path (or for a sample of more paths,
    one panel per path); None when nothing is feasible."""
    import matplotlib.pyplot as plt

    every = df[(df["vehicle"] == vehicle) & (df["cycle"] == cycle)]
    sub = feasible(every)
    if not len(sub):
        return None
    labels = list(dict.fromkeys(sub["strategy"]))
    xs, ys = (sorted(set(every[p])) for p in paths[:2]) if len(paths) == 2 else ((), ())
    is_grid = len(paths) == 2 and all(len(every[every["strategy"] == s]) == len(xs) * len(ys) for s in labels)
    if is_grid:  # a full product of two paths: a map, designs without a feasible result marked
        fig, axes = plt.subplots(1, len(labels), figsize=(4.6 * len(labels) + 1, 3.8), squeeze=False)
        lo, hi = sub[FUEL].min(), sub[FUEL].max()
        for ax, lab in zip(axes[0], labels):
            s = sub[sub["strategy"] == lab].set_index(list(paths))[FUEL]
            z = np.array([[s.get((x, y), np.nan) for x in xs] for y in ys], dtype=float)
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis_r", vmin=lo, vmax=hi)
            for (j, i), v in np.ndenumerate(z):
                ax.text(i, j, "no result" if v != v else f"{v:.2f}", ha="center", va="center", fontsize=8,
                        color="w" if v > lo + 0.5 * (hi - lo) else "k")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
            ax.set_xlabel(paths[0])
            ax.set_ylabel(paths[1])
            ax.set_title(f"{lab}: {vehicle}, {cycle}", fontsize=10)
        fig.colorbar(im, ax=axes[0].tolist(), label="SOC-corrected fuel [L/100 km]")
        return fig
    fig, axes = plt.subplots(1, len(paths), figsize=(4.2 * len(paths) + 0.5, 3.6), squeeze=False)
    for ax, p in zip(axes[0], paths):
        for lab in labels:
            s = sub[sub["strategy"] == lab].sort_values(p)
            ax.plot(s[p], s[FUEL], "o-" if len(paths) == 1 else "o", color=strategy_color(lab), label=lab, ms=4)
        ax.set_xlabel(p)
        ax.set_ylabel("SOC-corrected fuel [L/100 km]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{vehicle}, {cycle}", fontsize=10)
    fig.tight_layout()
    return fig


def pareto_figure(df: pd.DataFrame, vehicle: str, cycle: str):
    """Fuel against battery capacity and against test mass for one vehicle and cycle: every
    design as a dot, the Pareto front of each strategy as a line; None when nothing is feasible."""
    import matplotlib.pyplot as plt

    sub = feasible(df[(df["vehicle"] == vehicle) & (df["cycle"] == cycle)])
    if not len(sub):
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (col, name) in zip(axes, SIZES):
        for lab in dict.fromkeys(sub["strategy"]):
            s = sub[sub["strategy"] == lab]
            color = strategy_color(lab)
            ax.plot(s[col], s[FUEL], "o", color=color, alpha=0.35, ms=5)
            front = s[pareto_front(s[FUEL].to_numpy(), s[col].to_numpy())].sort_values(col)
            ax.plot(front[col], front[FUEL], "o-", color=color, ms=6, label=f"{lab}: Pareto front")
        ax.set_xlabel(name)
        ax.set_ylabel("SOC-corrected fuel [L/100 km]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{vehicle}, {cycle}: every design (dots) and the designs no other beats in both", fontsize=10)
    fig.tight_layout()
    return fig


def pareto_table(df: pd.DataFrame, paths: list[str]) -> pd.DataFrame:
    """The designs on the fuel-against-battery-capacity front, per vehicle, cycle and strategy."""
    rows = []
    ok = feasible(df)
    for _, s in ok.groupby(["vehicle", "cycle", "strategy"], sort=False):
        col = SIZES[0][0]
        rows.append(s[pareto_front(s[FUEL].to_numpy(), s[col].to_numpy())].sort_values(col))
    cols = ["vehicle", "cycle", "strategy", *paths, SIZES[0][0], SIZES[1][0], FUEL]
    return pd.concat(rows)[cols] if rows else pd.DataFrame(columns=cols)
