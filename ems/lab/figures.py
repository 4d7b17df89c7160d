"""The lab's figures (plotly): the components of a vehicle, a cycle's speed trace, and the
screens of runs. Every axis has its unit; every strategy keeps the colour of the reports
(:func:`ems.report.style.strategy_color`); runs of one strategy differ by line dash.

The data come from the toolbox's own models and helpers: the engine's BSFC and optimal
operating line (:class:`models.Engine`), the machines' efficiency maps, the battery's
open-circuit voltage and resistance over SOC, a run's energy books
(:func:`ems.report.figures.energy_table`) and fuelled operating points
(:func:`ems.report.figures.engine_points`).
"""
from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ..report.figures import _LOSSES, energy_table, engine_points
from ..report.style import strategy_color

RPM = 30.0 / np.pi  # rad/s -> rpm
DASHES = ("solid", "dash", "dot", "dashdot", "longdash", "longdashdot")
_LAYOUT = dict(template="plotly_white", margin=dict(l=60, r=20, t=50, b=50), legend=dict(font=dict(size=10)))


def _fig(title: str, height: int = 360, **kw) -> go.Figure:
    fig = kw.pop("fig", None) or go.Figure()
    fig.update_layout(title=dict(text=title, font=dict(size=14)), height=height, **_LAYOUT, **kw)
    return fig


def empty(title: str, text: str = "no data") -> go.Figure:
    fig = _fig(title, height=260)
    fig.add_annotation(text=text, showarrow=False, x=0.5, y=0.5, xref="paper", yref="paper", font=dict(size=13))
    fig.update_xaxes(visible=False)
    fig.update_yaxes(visible=False)
    return fig


# -- components -----------------------------------------------------------------------------
def bsfc_map(engine, points: dict | None = None, title: str = "") -> go.Figure:
    """BSFC [g/kWh] contours over speed [rpm] and torque [N m] below the full-load curve, the
    optimal operating line, and ``points`` ``{label: (speed_rad_s, torque_Nm, strategy)}``."""
    fig = go.Figure(_engine_map(engine))
    if title:
        fig.update_layout(title_text=title)
    if points:  # the contour labels cost the browser about a third of a second to place: hover shows the values
        fig.update_traces(contours_showlabels=False, selector=dict(type="contour"))
    for i, (label, (speed, torque, strategy)) in enumerate((points or {}).items()):
        fig.add_trace(go.Scatter(x=np.asarray(speed) * RPM, y=torque, mode="markers", name=label,
                                 marker=dict(size=5, color=strategy_color(strategy), opacity=0.6,
                                             symbol=("circle-open", "x-thin-open", "diamond-open")[i % 3],
                                             line=dict(width=1, color=strategy_color(strategy)))))
    return fig


_MAPS: dict = {}  # id(engine) -> (engine, figure dict); the engine is kept so that its id stays its own


def _engine_map(engine) -> go.Figure:
    """The engine's map, full load and optimal line, made once per engine (an engine is
    immutable, and every run's operating points are drawn on the same map)."""
    hit = _MAPS.get(id(engine))
    if hit is not None and hit[0] is engine:
        return hit[1]
    if len(_MAPS) > 32:
        _MAPS.clear()
    _MAPS[id(engine)] = (engine, _draw_engine_map(engine))
    return _MAPS[id(engine)][1]


def _draw_engine_map(engine) -> go.Figure:
    e = engine
    w = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, 90)
    tq = np.linspace(1.0, float(np.max(e.max_torque_Nm)), 90)
    W, T = np.meshgrid(w, tq)
    b = np.where(T <= e.max_torque(W), e.bsfc(W, T), np.nan)
    best = float(np.nanmin(b))
    fig = _fig(f"Engine {e.name}: BSFC [g/kWh] (best {best:.0f} g/kWh)", height=420)
    fig.add_trace(go.Contour(x=w * RPM, y=tq, z=np.minimum(b, 2.0 * best), colorscale="Viridis", reversescale=True,
                             contours=dict(start=np.ceil(best / 10) * 10, end=2.0 * best, size=10,
                                           showlabels=True, labelfont=dict(size=9, color="white")),
                             colorbar=dict(title="BSFC [g/kWh]"), name="BSFC",
                             hovertemplate="%{x:.0f} rpm, %{y:.0f} N m: %{z:.0f} g/kWh<extra></extra>"))
    fig.add_trace(go.Scatter(x=w * RPM, y=e.max_torque(w), mode="lines", line=dict(color="black", width=2),
                             name="full load"))
    _, ws, ts, _ = e.optimal_operating_line()
    fig.add_trace(go.Scatter(x=ws * RPM, y=ts, mode="lines", line=dict(color="white", width=2, dash="dash"),
                             name="optimal operating line"))
    fig.update_xaxes(title="engine speed [rpm]")
    fig.update_yaxes(title="engine torque [N m]", range=[0, float(np.max(e.max_torque_Nm)) * 1.05])
    fig.update_layout(legend=dict(orientation="h", y=-0.2))
    return fig


def machine_map(machine, title: str) -> go.Figure:
    """Efficiency [-] of an electric machine over speed [rpm] and torque [N m] (motoring > 0,
    generating < 0) inside its torque limits."""
    m = machine
    w = np.linspace(max(m.min_speed_rad_s, 0.0), m.max_speed_rad_s, 80)
    tmax = float(np.max(m.max_torque(w)))
    tq = np.linspace(-tmax, tmax, 81)
    W, T = np.meshgrid(w, tq)
    inside = (T <= m.max_torque(W)) & (T >= m.min_torque(W)) & (np.abs(T) > 1e-9 * tmax)
    eta = np.where(inside, m.efficiency_map(W, T), np.nan)
    fig = _fig(f"{title} {m.name}: efficiency [-] (best {np.nanmax(eta):.3f})", height=380)
    fig.add_trace(go.Contour(x=w * RPM, y=tq, z=eta, colorscale="Viridis", zmin=0.6, zmax=float(np.nanmax(eta)),
                             contours=dict(start=0.6, end=0.96, size=0.04, showlabels=True,
                                           labelfont=dict(size=9, color="white")),
                             colorbar=dict(title="η [-]"), name="efficiency",
                             hovertemplate="%{x:.0f} rpm, %{y:.0f} N m: η = %{z:.3f}<extra></extra>"))
    for f, name in ((m.max_torque, "motoring limit"), (m.min_torque, "generating limit")):
        fig.add_trace(go.Scatter(x=w * RPM, y=f(w), mode="lines", line=dict(color="black", width=2), name=name,
                                 showlegend=False))
    fig.update_xaxes(title="machine speed [rpm]")
    fig.update_yaxes(title="machine torque [N m]")
    return fig


def battery_curves(battery) -> go.Figure:
    """Open-circuit voltage [V] and internal resistance [Ω] (discharge, charge) over SOC [-],
    with the usable SOC window shaded."""
    b = battery
    table = b.soc_tables()[0]
    soc = np.linspace(table[0], table[-1], 101)  # where its data are (a supercapacitor's line from 0.25 up)
    fig = make_subplots(specs=[[{"secondary_y": True}]])
    _fig(b.summary[0].upper() + b.summary[1:], height=360, fig=fig)
    fig.add_trace(go.Scatter(x=soc, y=b.ocv(soc), name="open-circuit voltage [V]", line=dict(color="#1f77b4")))
    fig.add_trace(go.Scatter(x=soc, y=b.resistance(soc, True), name="resistance, discharge [Ω]",
                             line=dict(color="#d62728")), secondary_y=True)
    fig.add_trace(go.Scatter(x=soc, y=b.resistance(soc, False), name="resistance, charge [Ω]",
                             line=dict(color="#d62728", dash="dash")), secondary_y=True)
    fig.add_vrect(x0=b.soc_min, x1=b.soc_max, fillcolor="green", opacity=0.08, line_width=0,
                  annotation_text="usable SOC window", annotation_position="top left")
    fig.update_xaxes(title="state of charge [-]")
    fig.update_yaxes(title="open-circuit voltage [V]", secondary_y=False)
    fig.update_yaxes(title="internal resistance [Ω]", secondary_y=True, rangemode="tozero", tickformat=".3~g",
                     showgrid=False)
    fig.update_layout(legend=dict(orientation="h", y=-0.25))
    return fig


# -- cycle ----------------------------------------------------------------------------------
def cycle_trace(cycle) -> go.Figure:
    """Speed [km/h] against time [s] (and the gear schedule where the cycle prescribes one)."""
    fig = _fig(f"{cycle.name}: speed trace", height=320)
    fig.add_trace(go.Scatter(x=cycle.time_s, y=np.asarray(cycle.speed_mps) * 3.6, mode="lines", name="speed",
                             line=dict(color="black", width=1.2)))
    fig.update_xaxes(title="time [s]")
    fig.update_yaxes(title="speed [km/h]")
    return fig


# -- runs -----------------------------------------------------------------------------------
def _style(runs):
    """(run, colour, dash) per run: the strategy's colour, a new dash per run of one strategy."""
    seen: dict[str, int] = {}
    out = []
    for r in runs:
        n = seen.get(r.strategy, 0)
        seen[r.strategy] = n + 1
        out.append((r, strategy_color(r.strategy), DASHES[n % len(DASHES)]))
    return out


def run_screens(runs) -> go.Figure:
    """Speed [km/h], SOC [-], cumulative fuel [g] and (for one run) the power split [kW]
    against time [s], one line style per run; a validated run adds its forward speed and SOC."""
    one = len(runs) == 1
    rows = 4 if one else 3
    titles = ["speed [km/h]", "SOC [-]", "cumulative fuel [g]"] + (["power split [kW]"] if one else [])
    fig = make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=0.05, subplot_titles=titles)
    _fig("" if one else "Runs compared", height=230 * rows, fig=fig)
    traces, at = [], []

    def add(row, **kw):
        traces.append(go.Scatter(mode="lines", **kw))
        at.append(row)

    for k, (r, color, dash) in enumerate(_style(runs)):
        ts = r.timeseries
        t = ts["time [s]"].to_numpy()
        name = r.short
        if k == 0 or not one:
            add(1, x=t, y=ts["speed [km/h]"].to_numpy(), name="cycle (backward)" if one else name, legendgroup=name,
                line=dict(color="black" if one else color, dash=dash, width=1), showlegend=one)
        add(2, x=t, y=ts["soc [-]"].to_numpy(), name=name, legendgroup=name,
            line=dict(color=color, dash=dash, width=1.5))
        add(3, x=t, y=ts["fuel_cumulative [g]"].to_numpy(), name=name, legendgroup=name, showlegend=False,
            line=dict(color=color, dash=dash, width=1.5))
        fw = r.forward.timeseries if r.forward is not None and r.forward.run is not None else None
        if fw is not None:
            add(1, x=fw["time [s]"].to_numpy(), y=fw["speed [m/s]"].to_numpy() * 3.6, name=f"{name}: forward speed",
                legendgroup=name, line=dict(color=color, dash="dot", width=1))
            add(2, x=fw["time [s]"].to_numpy(), y=fw["soc [-]"].to_numpy(), name=f"{name}: forward SOC",
                legendgroup=name, line=dict(color=color, dash="dot", width=1))
        if one:
            for (label, y), c in zip(_power_split(ts).items(), ("#7f7f7f", "#ff7f0e", "#2ca02c", "#1f77b4", "black")):
                add(4, x=t, y=np.asarray(y) / 1e3, name=label, line=dict(color=c, width=1))
    fig.add_traces(traces, rows=at, cols=[1] * len(at))
    fig.update_xaxes(title="time [s]", row=rows, col=1)
    fig.update_layout(legend=dict(orientation="h", y=-0.08))
    return fig


def _power_split(ts) -> dict:
    """Mechanical powers [W] of the engine and the machines (speed x torque), the battery's
    discharge power and the power at the wheels (sign convention: > 0 propelling/discharging)."""
    out = {"engine [kW]": ts["engine_speed [rad/s]"] * ts["engine_torque [N m]"]}
    for part in ("motor", "generator"):
        if f"{part}_torque [N m]" in ts and np.any(ts[f"{part}_torque [N m]"].to_numpy() != 0):
            out[f"{part} [kW]"] = ts[f"{part}_speed [rad/s]"] * ts[f"{part}_torque [N m]"]
    out["battery discharge [kW]"] = ts["battery_discharge_power [W]"]
    out["wheels [kW]"] = ts["wheel_power [W]"]
    return out


def operating_points(engine, runs) -> go.Figure:
    """The fuelled engine operating points of ``runs`` on the engine's BSFC map."""
    pts = {r.short: (*engine_points(r.result), r.strategy) for r in runs}
    return bsfc_map(engine, pts, title="Engine operating points on the BSFC map [g/kWh]")


def energy_flows(runs) -> go.Figure:
    """The energy books of ``runs`` [kJ]: inputs (fuel, net battery energy taken) and where
    they went (every loss, auxiliaries, friction brakes, net wheel work, energy stored): both
    bars of a run have the same length when the books close."""
    t = energy_table({r.short: r.result for r in runs})
    fig = _fig("Energy flows over the cycle [kJ]: inputs and where they went", height=160 + 110 * max(1, len(t)))
    if t.empty:
        return fig
    y_in = [f"{r} in" for r in t["run"]]
    y_out = [f"{r} out" for r in t["run"]]
    bat = t["battery_net_taken [kJ]"].to_numpy()
    parts = [(y_in, "fuel", t["fuel [kJ]"].to_numpy(), "#595959"),
             (y_in, "battery (net taken)", np.maximum(bat, 0), "#1f77b4")]
    colors = ("#d62728", "#bcbd22", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#98df8a", "#c7c7c7",
              "#17becf")
    parts += [(y_out, name, t[f"{name} [kJ]"].to_numpy(), c) for (name, _), c in zip(_LOSSES, colors)]
    parts += [(y_out, "wheels (net work)", t["wheel_net [kJ]"].to_numpy(), "black"),
              (y_out, "battery (net stored)", np.maximum(-bat, 0), "#aec7e8")]
    for y, name, v, c in parts:
        if np.any(v > 0):
            fig.add_trace(go.Bar(x=v, y=y, name=name, orientation="h", marker_color=c,
                                 hovertemplate=f"{name}: %{{x:.0f}} kJ<extra></extra>"))
    fig.update_layout(barmode="stack", legend=dict(orientation="h", y=-0.3))
    fig.update_xaxes(title="energy [kJ]")
    fig.update_yaxes(categoryorder="array", categoryarray=[y for pair in zip(y_in, y_out) for y in pair],
                     autorange="reversed")
    return fig


def speed_error(runs) -> go.Figure:
    """Forward speed minus cycle speed [km/h] of the validated ``runs``."""
    fig = _fig("Forward model: speed error [km/h] (closed loop with the driver)", height=300)
    for r, color, dash in _style(runs):
        if r.forward is None or r.forward.run is None:
            continue
        fw = r.forward.timeseries
        fig.add_trace(go.Scatter(x=fw["time [s]"], y=r.forward.run.speed_error_kmh(), name=r.short,
                                 line=dict(color=color, dash=dash, width=1)))
    fig.update_xaxes(title="time [s]")
    fig.update_yaxes(title="speed error [km/h]")
    return fig
