"""Figures and tables shared by the reports and studies (matplotlib; the caller closes them).

* :func:`bsfc_map`: an engine's brake-specific fuel consumption map [g/kWh] with its full-load
  curve, its optimal operating line (least fuel per power, :meth:`models.components.Engine.
  optimal_operating_line`) and the fuelled operating points of one or more runs;
* :func:`energy_flows`: the energy books of runs as a table [kJ] and an in/out bar chart:
  in = fuel (chemical, LHV) + net stored battery energy taken; out = the losses of every
  component, auxiliaries, friction brakes, the net wheel work and the battery energy stored
  (when the run ends charged). Both bars of a run have the same length: the books close
  (``balance_residual``);
* :func:`trajectories`: SOC and cumulative fuel of runs against time.

Sign conventions as in :class:`ems.Result`: battery power > 0 discharging, wheel power > 0
propelling; braking energy at the wheels is reported positive.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .style import strategy_color

RPM = 30.0 / np.pi  # rad/s -> rpm

_LOSSES = (("engine loss", "engine_loss_J"), ("engine starts", "engine_start_loss_J"), ("motor loss", "motor_loss_J"),
           ("generator loss", "generator_loss_J"),
           ("transmission loss", "transmission_loss_J"), ("clutch loss", "clutch_loss_J"),
           ("battery resistive loss", "battery_loss_J"), ("battery coulombic loss", "battery_coulombic_loss_J"),
           ("auxiliaries", "aux_power_J"), ("friction brakes", "friction_brake_power_J"))


def bsfc_map(engine, points: dict | None = None, title: str = "", ax=None):
    """BSFC contours [g/kWh] of ``engine`` over speed [rpm] and torque [N m], full load,
    optimal operating line and ``points`` (``{label: (speed_rad_s, torque_Nm)}``); returns the
    figure."""
    import matplotlib.pyplot as plt

    e = engine
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.5))
    else:
        fig = ax.figure
    w = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, 120)
    tq = np.linspace(1.0, float(np.max(e.max_torque_Nm)), 120)
    W, T = np.meshgrid(w, tq)
    b = np.where(T <= e.max_torque(W), e.bsfc(W, T), np.nan)
    cs = ax.contour(W * RPM, T, b, levels=[240, 250, 260, 280, 300, 350, 400, 500], colors="0.5", linewidths=0.8)
    ax.clabel(cs, fmt="%d", fontsize=7)
    ax.plot(w * RPM, e.max_torque(w), "k-", label="full load")
    _, ws, ts, _ = e.optimal_operating_line()
    ax.plot(ws * RPM, ts, "g--", label="optimal operating line")
    for label, (speed, torque) in (points or {}).items():
        ax.plot(np.asarray(speed) * RPM, torque, "o", ms=3, alpha=0.5, mfc="none", color=strategy_color(label),
                label=label)
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("engine torque [N m]")
    ax.set_title(title or "BSFC [g/kWh] map and operating points")
    ax.legend(fontsize=8, loc="lower right")
    return fig


def engine_points(result) -> tuple[np.ndarray, np.ndarray]:
    """Fuelled engine operating points (speed [rad/s], torque [N m]) of a :class:`ems.Result`."""
    ts = result.timeseries
    on = ts["engine_on [-]"].to_numpy().astype(bool) & (ts["fuel_rate [g/s]"].to_numpy() > 0)
    return ts["engine_speed [rad/s]"].to_numpy()[on], ts["engine_torque [N m]"].to_numpy()[on]


def energy_table(results: dict) -> pd.DataFrame:
    """Energy books of ``{label: ems.Result}`` [kJ], one row per run: inputs, wheel traction
    and braking, regeneration, every loss, and the balance residual."""
    rows = []
    for label, r in results.items():
        if r.trajectory is None:
            continue
        e = r.energy()
        dt = np.asarray(r.trajectory.dt_s, float)
        wheel = r.timeseries["wheel_power [W]"].to_numpy()
        row = {"run": label, "fuel [kJ]": e["fuel_power_J"] / 1e3,
               "battery_net_taken [kJ]": e["battery_stored_power_J"] / 1e3,
               "wheel_traction [kJ]": float(np.sum(np.maximum(wheel, 0) * dt)) / 1e3,
               "wheel_braking [kJ]": float(-np.sum(np.minimum(wheel, 0) * dt)) / 1e3,
               "regenerated [kJ]": r.regenerated_energy_J / 1e3}
        row.update({f"{name} [kJ]": e[key] / 1e3 for name, key in _LOSSES})
        # the net work at the wheels, the parts geared to them included (their J w dw/dt)
        row["wheel_net [kJ]"] = (e["wheel_power_J"] + e.get("driveline_kinetic_J", 0.0)) / 1e3
        row["balance_residual [-]"] = e["relative_residual"]
        rows.append(row)
    return pd.DataFrame(rows)


def energy_flows(results: dict, title: str = ""):
    """In/out bars of the energy books of ``{label: ems.Result}`` (see the module docstring);
    returns ``(figure, energy_table)``."""
    import matplotlib.pyplot as plt

    t = energy_table(results)
    fig, ax = plt.subplots(figsize=(9, 0.9 + 0.8 * max(1, len(t))))
    y = np.arange(len(t))[::-1] * 1.0
    bat = t["battery_net_taken [kJ]"].to_numpy()
    ins = [("fuel", t["fuel [kJ]"].to_numpy(), "0.35"), ("battery (net taken)", np.maximum(bat, 0), "tab:blue")]
    colors = ("tab:red", "gold", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "0.7",
              "tab:cyan")
    assert len(colors) == len(_LOSSES)
    outs = [(name, t[f"{name} [kJ]"].to_numpy(), c) for (name, _), c in zip(_LOSSES, colors)]
    outs += [("wheels (net work)", t["wheel_net [kJ]"].to_numpy(), "k"),
             ("battery (net stored)", np.maximum(-bat, 0), "tab:blue")]
    for yy, parts, h in ((y + 0.2, ins, 0.35), (y - 0.2, outs, 0.35)):
        left = np.zeros(len(t))
        for name, v, color in parts:
            ax.barh(yy, v, h, left=left, color=color, label=name if np.any(v > 0) else None)
            left = left + v
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.set_yticks(y, [f"{r}\nin / out" for r in t["run"]], fontsize=8)
    ax.set_xlabel("energy over the cycle [kJ]")
    ax.set_title(title or "Energy flows: inputs (upper bar) and where they went (lower bar)")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    # below the axis label, whatever the number of runs (the figure is saved with a tight box)
    fig.legend(uniq.values(), uniq.keys(), fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, 0.0))
    return fig, t


def trajectories(results: dict, title: str = ""):
    """SOC [-] and cumulative fuel [g] of ``{label: ems.Result}`` against time [s]."""
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, r in results.items():
        if r.trajectory is None:
            continue
        ts = r.timeseries
        a1.plot(ts["time [s]"], ts["soc [-]"], label=label, lw=1, color=strategy_color(label))
        a2.plot(ts["time [s]"], ts["fuel_cumulative [g]"], label=label, lw=1, color=strategy_color(label))
    a1.set_ylabel("SOC [-]")
    a2.set_ylabel("cumulative fuel [g]")
    a2.set_xlabel("time [s]")
    a1.legend(ncol=5, fontsize=8)
    a1.set_title(title)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig
