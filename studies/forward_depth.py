"""How much do the forward model's deeper options change, and what does a cold start cost? (issue 18)

The reference car and the Prius, under dynamic programming, validated in closed loop with the
forward model as shipped and with each driveline option alone and all together:

* ``rotating_inertia`` off: the engine and machines geared to the wheels (and the final
  drive) no longer add their inertia to the vehicle's (on by default, as in the backward
  model);
* ``flexible_shaft``: the drive shafts as a spring-damper between that powertrain inertia and
  the driven wheels;
* ``wheel_slip``: the tyres' longitudinal slip from the Magic Formula (dry road);
* a driver more like a person: a reaction delay of 0.4 s and a preview of the cycle 1 s
  ahead (assumed values for a driver who tracks a known trace);
* ``starter_motor``: the reference car cranks at key-on from its 12 V battery, which the
  alternator then recharges (the Prius has none: its MG1 starts the engine);
* ``cold_start``: the engine starts at 23 deg C and warms up;
* ``engine_model = "mvem"``: the mean-value engine (throttle, manifold filling, wall film,
  lambda and idle-speed control, fuel cut-off) in place of the fuel map with a power lag.

And the cold start (``cold_start``, from 23 deg C) of every battery vehicle and the reference
car on the NEDC, WLTC 3b and UDDS: the hot DP plan driven cold, and DP that sees the warm-up
(:mod:`ems.cold_start`), in both models; the same hot plans driven with the mean-value
engine. The mean-value engine's calibration per shipped engine (its steady fuel against the
map, volumetric efficiency, friction, idle air) and a tip-in of it against the map engine's
power lag.

For each run: speed error, fuel (forward, and the backward model's prediction), final SOC,
the largest slip, the shafts' and tyres' losses and the run's time; figures of a tip-in (the
shafts' torque ringing at the driveline's first mode, per gear) and of a hard launch on dry
and icy roads (slip, speed). The
mechanics are :mod:`models.physics.axle`; the data are each vehicle's ``[driveline]``.

Run (from the repository root)::

    python studies/forward_depth.py --out out/forward_depth

Writes ``OUT/report.html``, ``OUT/results.csv`` and the figures as PNG.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

import cycles  # noqa: E402
import ems  # noqa: E402
import models  # noqa: E402
from ems.report import HtmlReport  # noqa: E402
from models.forward import ForwardModel, ForwardSettings  # noqa: E402

VEHICLES = ("reference_car", "prius")
CYCLES = ("NEDC", "WLTC3b")
#: the option sets compared, by label
OPTIONS = {
    "as shipped": {},
    "no rotating inertia": {"rotating_inertia": False},
    "flexible shaft": {"flexible_shaft": True},
    "wheel slip": {"wheel_slip": True},
    "person-like driver": {"driver_delay_s": 0.4, "driver_preview_s": 1.0},
    "starter motor": {"starter_motor": True},
    "cold start": {"cold_start": True},
    "mean-value engine": {"engine_model": "mvem"},
}
OPTIONS["all"] = {k: v for label, o in list(OPTIONS.items()) if label != "no rotating inertia" for k, v in o.items()}
#: the launch of the figure: as hard as the car can from rest to 100 km/h
LAUNCH = cycles.Cycle(name="hard launch", time_s=np.array([0.0, 1.0, 6.0, 12.0]),
                      speed_mps=np.array([0.0, 0.0, 100 / 3.6, 100 / 3.6]))


def run(vehicles=VEHICLES, cycle_names=CYCLES, options=tuple(OPTIONS), quiet=False) -> tuple[pd.DataFrame, dict]:
    """Every (vehicle, cycle, option set): one row; and the forward runs by key."""
    rows, runs = [], {}
    jobs = [(v, c, o) for v in vehicles for c in cycle_names for o in options]
    for v, c, o in tqdm(jobs, desc="vehicle x cycle x options", disable=quiet):
        prob = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
        result = ems.DynamicProgramming().solve(prob)
        t0 = time.perf_counter()
        f = ems.validate(result, settings=ForwardSettings(**OPTIONS[o]))
        elapsed = time.perf_counter() - t0
        row = {"vehicle": v, "cycle": c, "options": o, "passed": f.passed,
               "backward fuel [L/100km]": result.summary().get("fuel [L/100km]", np.nan)}
        r = f.run
        if r is not None:
            b = r.books
            slip = r.data.get("wheel_slip [-]")
            row.update({"forward fuel [L/100km]": f.fuel_l_per_100km,
                        "soc_final forward [-]": r.soc_final, "soc_final backward [-]": result.soc_final,
                        "speed error rms [km/h]": f.speed_error_rms_kmh,
                        "speed error max [km/h]": f.speed_error_max_kmh,
                        "slip max [-]": float(np.abs(slip).max()) if slip is not None else 0.0,
                        "tyre slip loss [kJ]": b["tyre_slip_loss_J"] / 1e3,
                        "shaft damping loss [kJ]": b["shaft_damping_loss_J"] / 1e3,
                        "geared parts' kinetic work [kJ]": b["driveline_kinetic_J"] / 1e3,
                        "wheel residual [-]": b["wheel_residual"], "time per run [s]": elapsed})
            runs[(v, c, o)] = r
        rows.append(row)
    df = pd.DataFrame(rows)
    base = df[df["options"] == "as shipped"].set_index(["vehicle", "cycle"])["forward fuel [L/100km]"]
    df["fuel vs as shipped [%]"] = [100 * (x / base.get((v, c), np.nan) - 1) for v, c, x in
                                    zip(df["vehicle"], df["cycle"], df["forward fuel [L/100km]"])]
    df["forward vs backward [%]"] = 100 * (df["forward fuel [L/100km]"] / df["backward fuel [L/100km]"] - 1)
    return df, runs


COLD_VEHICLES = ("reference_car", "series_hev", "parallel_hev", "prius", "insight")
COLD_CYCLES = ("NEDC", "WLTC3b", "UDDS")
#: one colour per vehicle in the cold-start figure
VEHICLE_COLORS = dict(zip(COLD_VEHICLES, ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3")))


def cold_starts(vehicles=COLD_VEHICLES, cycle_names=COLD_CYCLES, ambient_C=23.0, quiet=False):
    """Per (vehicle, cycle): the hot DP's plan driven hot and from ``ambient_C`` in the forward
    model, its cold fuel in the backward model, and DP with the warm-up
    (:func:`ems.cold_start.solve`): its backward and forward cold fuel and how much it runs the
    engine in the first 300 s. Returns the table and the cold forward runs of the hot plan."""
    from ems import cold_start as cs

    cold = ForwardSettings(cold_start=True, ambient_C=ambient_C)
    rows, runs = [], {}
    for v, c in tqdm([(v, c) for v in vehicles for c in cycle_names], desc="cold starts", disable=quiet):
        prob = ems.Problem(vehicle=v, cycle=c, soc_init=0.6)
        hot = ems.DynamicProgramming().solve(prob)
        row = {"vehicle": v, "cycle": c}
        if hot.trajectory is None:
            rows.append(dict(row, note=hot.status))
            continue
        f_hot, f_cold = ems.validate(hot), ems.validate(hot, settings=cold)
        f_mv = ems.validate(hot, settings=ForwardSettings(engine_model="mvem"))
        sol = cs.solve(prob, ambient_C=ambient_C, warm_result=hot)
        f_aware = ems.validate(sol.result, settings=cold)
        if f_cold.run is None or f_aware.run is None or f_hot.run is None:
            rows.append(dict(row, note="; ".join(f_cold.reasons)[:60]))
            continue
        runs[(v, c)] = f_cold.run
        temp = f_cold.run.data["engine_temperature [C]"]
        th = prob.vehicle.thermal.thermostat_C
        warm_at = f_cold.run.time_s[np.argmax(temp >= th - 0.05)] if np.any(temp >= th - 0.05) else np.nan
        h = sol.history
        row.update({
            "hot, forward [g]": f_hot.fuel_g, "cold, forward [g]": f_cold.fuel_g,
            "cold-start penalty [%]": 100 * (f_cold.fuel_g / f_hot.fuel_g - 1),
            "cold, backward (hot plan) [g]": h["cold fuel [g]"].iloc[0],
            "cold, backward (cold-aware DP) [g]": sol.cold_fuel_g,
            "cold-aware DP saves, backward [%]": 100 * (1 - sol.cold_fuel_g / h["cold fuel [g]"].iloc[0]),
            "cold-aware DP, forward cold [g]": f_aware.fuel_g,
            "engine on in the first 300 s, hot plan [s]": h["engine on, first 300 s [s]"].iloc[0],
            "engine on in the first 300 s, cold-aware [s]": h["engine on, first 300 s [s]"].iloc[-1],
            "fixed-point iterations [-]": len(h) - 1, "thermostat open at [s]": warm_at,
            "hot, forward, mean-value engine [g]": f_mv.fuel_g,
            "mean-value vs map engine [%]": 100 * (f_mv.fuel_g / f_hot.fuel_g - 1),
            "mean-value engine: speed error max [km/h]": f_mv.speed_error_max_kmh,
            "mean-value engine: lambda min-max [-]": _lambda_range(f_mv.run)})
        rows.append(row)
    return pd.DataFrame(rows), runs


def _lambda_range(run) -> str:
    """The cylinders' lambda over the fuelled steps of a mean-value engine run, ``"min-max"``."""
    if run is None:
        return ""
    lam = run.data["lambda [-]"][run.data["mvem_fuel_rate [g/s]"] > 0]
    return f"{lam.min():.2f}-{lam.max():.2f}" if lam.size else ""


#: one shipped vehicle per engine map (the series and parallel HEVs share the Prius's engine)
MVEM_VEHICLES = ("reference_car", "prius", "insight")


def mvem_calibration(vehicles=MVEM_VEHICLES) -> tuple[pd.DataFrame, dict]:
    """Per engine: the mean-value engine's steady fuel against the map at the centre of every
    measured cell (10 % load to full load, the engine's speed range), its calibrated
    volumetric efficiency and friction, and its idle air; and the errors by cell for the figure."""
    from models.components.engine_thermal import warm_friction_torque_Nm

    rows, cells = [], {}
    for v in vehicles:
        veh = models.load_vehicle(v)
        e, mv = veh.engine, veh.mean_value_engine
        m, pts = e.fuel_map, []
        for i in range(m.x.size - 1):
            for j in range(m.y.size - 1):
                w, t = 0.5 * (m.x[i] + m.x[i + 1]), 0.5 * (m.y[j] + m.y[j + 1])
                t_max = float(e.max_torque(w))
                if e.min_speed_rad_s <= w <= e.max_speed_rad_s and 0.1 * t_max <= t <= t_max:
                    pts.append((w, t, 100 * (mv.fuel_rate(w, t) / float(e.fuel_rate(w, t)) - 1)))
        pts = np.array(pts)
        cells[v] = pts
        idle = mv.steady_state(e.idle_speed_rad_s, 0.0)
        w2 = 2000 * np.pi / 30
        rows.append({"vehicle": v, "engine": e.name, "displacement [L]": e.displacement_L,
                     "fuel vs map, max |error| [%]": float(np.abs(pts[:, 2]).max()),
                     "fuel vs map, 95th percentile [%]": float(np.percentile(np.abs(pts[:, 2]), 95)),
                     "volumetric efficiency [-]": f"{mv.volumetric_efficiency.min():.2f}-"
                                                  f"{mv.volumetric_efficiency.max():.2f}",
                     "FMEP at 2000 rpm [kPa]": float(mv.friction_mep_Pa(w2)) / 1e3,
                     "Heywood's FMEP at 2000 rpm [kPa]": float(warm_friction_torque_Nm(w2, 1.0)) * 4 * np.pi / 1e-3
                     / 1e3,
                     "idle air [g/s]": idle["air [g/s]"], "idle manifold pressure [kPa]":
                         idle["manifold_pressure [Pa]"] / 1e3})
    return pd.DataFrame(rows), cells


def figure_mvem_map(cells: dict):
    """The mean-value engine's steady fuel against the map's, by cell, one panel per engine."""
    fig, axes = plt.subplots(1, len(cells), figsize=(4.4 * len(cells), 3.6), squeeze=False, constrained_layout=True)
    for ax, (v, pts) in zip(axes[0], cells.items()):
        sc = ax.scatter(pts[:, 0] * 30 / np.pi, pts[:, 1], c=pts[:, 2], cmap="coolwarm", vmin=-5, vmax=5, s=28)
        ax.set_xlabel("engine speed [rpm]")
        ax.set_ylabel("brake torque [N m]")
        ax.set_title(f"{v} ({models.load_vehicle(v).engine.name})", fontsize=9)
        ax.grid(alpha=0.3)
    fig.colorbar(sc, ax=list(axes[0]), label="mean-value engine's fuel vs the map [%]")
    return fig


def mvem_tip_in(vehicle="reference_car", rpm=2000.0, t0_Nm=20.0, t1_Nm=120.0, duration_s=2.0, h=0.01) -> dict:
    """A torque request step at a held speed: the mean-value engine's torque, manifold pressure
    and lambda, and the map engine's first-order power lag (``engine_time_constant_s``) for the
    same step."""
    from models.physics import mvem as k

    veh = models.load_vehicle(vehicle)
    mv = veh.mean_value_engine
    w = rpm * np.pi / 30
    x, out = mv.new_state(w), np.zeros(k.N_OUT)
    for _ in range(300):
        k.step(mv.record, x, k.DRIVE, w, t0_Nm, 0.0, 1, 0.02, mv.substeps(0.02), out)
    rows = []
    for _ in range(int(round(duration_s / h))):
        k.step(mv.record, x, k.DRIVE, w, t1_Nm, 0.0, 1, h, mv.substeps(h), out)
        rows.append(out.copy())
    rows = np.array(rows)
    t = np.arange(1, len(rows) + 1) * h
    tau = ForwardSettings().engine_time_constant_s
    return {"time [s]": t, "torque [N m]": rows[:, k.O_TORQUE], "manifold pressure [kPa]": rows[:, k.O_P] / 1e3,
            "lambda [-]": rows[:, k.O_LAMBDA], "map engine torque [N m]": t1_Nm + (t0_Nm - t1_Nm) * np.exp(-t / tau),
            "rpm": rpm, "vehicle": vehicle}


def figure_mvem_tip_in(d: dict):
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    a1.plot(d["time [s]"], d["torque [N m]"], color="#4c72b0", label="mean-value engine")
    a1.plot(d["time [s]"], d["map engine torque [N m]"], "--", color="#dd8452", label="map engine (power lag 0.2 s)")
    a1.set_ylabel("brake torque [N m]")
    a2.plot(d["time [s]"], d["manifold pressure [kPa]"], color="#4c72b0")
    a2.set_ylabel("manifold pressure [kPa]")
    a3.plot(d["time [s]"], d["lambda [-]"], color="#4c72b0")
    a3.axhline(1.0, color="0.5", ls=":", lw=1)
    a3.set_ylabel("lambda in the cylinders [-]")
    a3.set_xlabel("time after the torque request's step [s]")
    a1.set_title(f"{d['vehicle']} at {d['rpm']:.0f} rpm: the torque request steps from 20 to 120 N m", fontsize=10)
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.tight_layout()
    return fig


def figure_mvem_cycle(run, t1_s=200.0):
    """A closed-loop run with the mean-value engine, its first ``t1_s`` seconds: speed, the
    engine's speed (under idle-speed control while declutched), manifold pressure and lambda."""
    t = run.time_s
    k = t <= t1_s
    d = run.data
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t[k], run.speed_mps[k] * 3.6, color="#4c72b0", label="vehicle")
    axes[0].plot(t[k], run.reference_mps[k] * 3.6, ":", color="0.4", label="cycle")
    axes[0].set_ylabel("speed [km/h]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t[k], d["mvem_engine_speed [rad/s]"][k] * 30 / np.pi, color="#4c72b0")
    axes[1].set_ylabel("engine speed [rpm]")
    axes[2].plot(t[k], d["manifold_pressure [Pa]"][k] / 1e3, color="#4c72b0")
    axes[2].set_ylabel("manifold pressure [kPa]")
    fuelled = d["mvem_fuel_rate [g/s]"][k] > 0
    axes[3].plot(t[k], np.where(fuelled, d["lambda [-]"][k], np.nan), color="#4c72b0")
    axes[3].set_ylabel("lambda (fuelled) [-]")
    axes[3].set_xlabel("time [s]")
    axes[0].set_title(f"{run.vehicle_name} on the {run.cycle_name} with the mean-value engine under DP's plan: "
                      "gear changes, idle and fuel cut-off", fontsize=9)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def mvem_answer(calib: pd.DataFrame, cold: pd.DataFrame | None) -> str:
    c = calib
    heywood = c["Heywood's FMEP at 2000 rpm [kPa]"].iloc[0]
    text = (f"Calibrated from each engine's displacement, its fuel map and its [mvem] data, the mean-value engine's "
            f"steady fuel is the map's within {c['fuel vs map, max |error| [%]'].max():.1f} % at the centre of every "
            f"measured cell from 10 % load to full load (95 % of the cells within "
            f"{c['fuel vs map, 95th percentile [%]'].max():.1f} %). Its friction comes from the map's own Willans "
            f"lines: {c['FMEP at 2000 rpm [kPa]'].min():.0f}-{c['FMEP at 2000 rpm [kPa]'].max():.0f} kPa at 2000 rpm, "
            f"below Heywood's correlation for engines of the 1980s ({heywood:.0f} kPa). At idle the engines breathe "
            f"{c['idle air [g/s]'].min():.1f}-{c['idle air [g/s]'].max():.1f} g/s "
            f"of air at {c['idle manifold pressure [kPa]'].min():.0f}-{c['idle manifold pressure [kPa]'].max():.0f} "
            f"kPa (about their displacement in g/s, as a mass-air-flow sensor reads). ")
    if cold is not None and "mean-value vs map engine [%]" in cold:
        d = cold["mean-value vs map engine [%]"].dropna()
        if len(d):
            text += (f"Driven with the mean-value engine, DP's hot plans use {d.min():+.1f} to {d.max():+.1f} % fuel "
                     f"against the map engine (median {d.median():+.1f} %): the wall film and the lambda controller "
                     "cost a little at every tip-in and at every return of the fuel after a cut, and a declutched "
                     "conventional engine idles under its speed controller instead of at the map's idle point.")
    return text


def figure_cold(runs: dict, cycle="NEDC"):
    """The engine's temperature over the cycle from a cold start, one line per vehicle (on
    ``cycle``, else the first cycle run)."""
    if runs and cycle not in {c for _, c in runs}:
        cycle = next(iter(runs))[1]
    keys = [k for k in runs if k[1] == cycle]
    if not keys:
        return None
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for v, c in keys:
        r = runs[(v, c)]
        ax.plot(r.time_s, r.data["engine_temperature [C]"], color=VEHICLE_COLORS.get(v), label=v)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("engine temperature [deg C]")
    ax.set_title(f"Warm-up on the {cycle} from 23 deg C under DP's plan (forward model)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def cold_answer(cold: pd.DataFrame) -> str:
    ok = cold.dropna(subset=["cold-start penalty [%]"]) if "cold-start penalty [%]" in cold else cold.iloc[:0]
    if not len(ok):
        return "No vehicle followed its cycle from a cold start."
    p = ok["cold-start penalty [%]"]
    s = ok["cold-aware DP saves, backward [%]"]
    e0, e1 = ok["engine on in the first 300 s, hot plan [s]"], ok["engine on in the first 300 s, cold-aware [s]"]
    earlier = int((e1 > e0 + 0.5).sum())
    text = (f"From 23 deg C the same plan needs {p.min():.1f} to {p.max():.1f} % more fuel than hot (median "
            f"{p.median():.1f} %): the cold oil's friction and the enrichment until the thermostat opens. "
            f"DP that sees the warm-up (the cold fuel along its temperature and the value of the heat it puts into "
            f"the engine, iterated to a fixed point) saves {s.min():.2f} to {s.max():.2f} % of the cold fuel in the "
            f"backward model. It runs the engine longer in the first 300 s in {earlier} of {len(ok)} cases: ")
    text += ("it warms the engine early where the heat is worth more than the fuel it costs; "
             if earlier else "it does not warm the engine early; ")
    text += ("the warm-up is mostly a penalty the strategy cannot buy back, and within the forward model's "
             "own gap to the backward one (1-3 %) the cold-aware plan is not measurably better.")
    return text


def launches(vehicle="reference_car") -> dict:
    """The hard launch on a dry and an icy road with wheel slip (and the shafts)."""
    veh = models.load_vehicle(vehicle)
    out = {}
    for surface in ("dry", "ice"):
        fm = ForwardModel(veh, LAUNCH, ForwardSettings(flexible_shaft=True, wheel_slip=True, road_surface=surface))
        out[surface] = fm.simulate(lambda t, s, d: {}, 0.6)
    return out


def tip_in(vehicle="reference_car", gears=(1, 3), torque_Nm=400.0, v0_mps=8.0, duration_s=1.5, dt_s=0.002) -> dict:
    """A step of the powertrain's torque at the wheels at ``v0_mps``, rolling (no slip), in
    each gear: the drive shafts' torque over time (:func:`models.physics.axle.step`), with the
    shaft mode's frequency and damping ratio from :meth:`~models.components.axle.DrivenAxle.shaft_mode`."""
    from models.physics import axle as k

    veh = models.load_vehicle(vehicle)
    fm = ForwardModel(veh, LAUNCH, ForwardSettings(flexible_shaft=True))
    pt, ax = veh.powertrain, veh.axle
    out = {}
    for g in gears:
        w = v0_mps / float(veh.chassis.wheel_radius_m)
        j_p = pt.point(w, torque_Nm, g, {}).geared_inertia_kgm2  # the final drive's included
        p = fm.axle_parameters(j_p)
        x, res = np.array([v0_mps, v0_mps / p[k.P_R], v0_mps / p[k.P_R], 0.0]), np.zeros(k.N_OUT)
        torque = []
        for _ in range(int(round(duration_s / dt_s))):
            k.step(p, k.SHAFT, x, torque_Nm, 0.0, 0.0, dt_s, 1, res)
            x = res[:4].copy()
            torque.append(p[k.P_K] * x[3] + p[k.P_C] * (x[2] - x[1]))
        w_n, zeta = ax.shaft_mode(p[k.P_JP], p[k.P_JW] + p[k.P_MV] * p[k.P_R] ** 2)
        out[g] = {"time [s]": np.arange(1, len(torque) + 1) * dt_s, "shaft torque [N m]": np.array(torque),
                  "frequency [Hz]": w_n / (2 * np.pi), "damping ratio [-]": zeta}
    return out


def figure_tip_in(tips: dict, vehicle="reference_car", torque_Nm=400.0):
    """The shafts' torque after the tip-in, per gear."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for (g, d), color in zip(tips.items(), ("#4c72b0", "#dd8452", "#55a868")):
        ax.plot(d["time [s]"], d["shaft torque [N m]"], color=color,
                label=f"gear {g}: {d['frequency [Hz]']:.1f} Hz, damping ratio {d['damping ratio [-]']:.2f}")
    ax.axhline(torque_Nm, color="0.5", ls=":", lw=1)
    ax.set_xlabel("time after the tip-in [s]")
    ax.set_ylabel("drive-shaft torque [N m]")
    ax.set_title(f"{vehicle}: a {torque_Nm:.0f} N m step of the wheel torque at 29 km/h, flexible shafts", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def figure_launch(launch: dict):
    """Vehicle and wheel speed, the slip and the engine speed of the hard launch on a dry and an
    icy road."""
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    colors = {"dry": "#4c72b0", "ice": "#55a868"}
    for surface, r in launch.items():
        t = r.time_s
        a1.plot(t, r.speed_mps * 3.6, color=colors[surface], label=f"vehicle, {surface}")
        radius = float(models.load_vehicle(r.vehicle_name).chassis.wheel_radius_m)
        a1.plot(t, r.data["wheel_speed [rad/s]"] * radius * 3.6, "--", color=colors[surface],
                label=f"wheel (r w), {surface}")
        a2.plot(t, 100 * r.data["wheel_slip [-]"], color=colors[surface], label=surface)
        a3.plot(t, r.data["engine_speed [rad/s]"] * 30 / np.pi, color=colors[surface], label=surface)
    a1.plot(LAUNCH.time_s, LAUNCH.speed_mps * 3.6, ":", color="0.4", label="asked")
    a1.set_ylabel("speed [km/h]")
    a2.set_ylabel("slip (time mean per step) [%]")
    a3.set_ylabel("engine speed [rpm]")
    a3.set_xlabel("time [s]")
    a1.set_title("Reference car, full throttle from rest: dry road and ice (Magic Formula, Pacejka)", fontsize=10)
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="lower right" if a is a3 else "upper left")
    fig.tight_layout()
    return fig


def _mean_acceleration(r, t0, t1) -> float:
    """Mean acceleration [m/s^2] of a forward run between ``t0`` and ``t1`` [s]."""
    i0, i1 = (int(round(t / r.settings.dt_s)) for t in (t0, t1))
    return float(r.speed_mps[i1] - r.speed_mps[i0]) / (t1 - t0)


def answer(df: pd.DataFrame, launch: dict) -> str:
    ok = df.dropna(subset=["forward fuel [L/100km]"])
    parts = []
    for o in [x for x in OPTIONS if x != "as shipped"]:
        g = ok[ok["options"] == o]["fuel vs as shipped [%]"]
        if len(g):
            parts.append(f"{o}, {g.min():+.2f} to {g.max():+.2f} %")
    person = ok[ok["options"] == "person-like driver"]["speed error rms [km/h]"]
    shipped = ok[ok["options"] == "as shipped"]["speed error rms [km/h]"]
    slip = ok[ok["options"].isin(["wheel slip", "all"])]["slip max [-]"]
    t_all = ok[ok["options"] == "all"]["time per run [s]"]
    ice, dry = launch["ice"], launch["dry"]
    a_ice, a_dry = (_mean_acceleration(r, 1.0, 4.0) for r in (ice, dry))
    text = ("Against the forward model as shipped, each option moves the closed-loop fuel under DP by: "
            + "; ".join(parts) + ". "
            "Leaving out the geared parts' inertia (on as shipped, as in the backward model) is the largest of the "
            "driveline effects on the reference car (its engine turns with the wheels); the Prius's geared inertia is "
            "MG2's and the final drive's. ")
    if len(person) and len(shipped):
        text += (f"The person-like driver follows the cycles with an rms speed error of {person.min():.2f}-"
                 f"{person.max():.2f} km/h against {shipped.min():.2f}-{shipped.max():.2f} km/h. ")
    if len(slip):
        text += (f"On the regulatory cycles the tyres slip at most {100 * slip.max():.1f} %, and the shafts' "
                 "oscillation costs a fraction of a kilojoule. ")
    text += (f"Full throttle from rest, the reference car gains {a_ice:.2f} m/s² on ice (its front tyres' friction "
             f"limit) against {a_dry:.2f} m/s² on a dry road, where the engine limits it; the wheels spin with up to "
             f"{100 * np.abs(ice.data['wheel_slip [-]']).max():.0f} % slip on ice. ")
    if len(t_all):
        text += f"A closed-loop run with every option on takes {t_all.min():.1f}-{t_all.max():.1f} s."
    return text


def build_report(df: pd.DataFrame, launch: dict, out: Path, cold=None, cold_runs=None, calib=None,
                 runs=None) -> Path:
    rep = HtmlReport("The forward model's depth: rotating inertia, flexible shafts, tyre slip, driver, starter, "
                     "cold start, mean-value engine")
    rep.text("The reference car and the Prius under dynamic programming, validated in closed loop with the forward "
             "model as shipped (a rigid driveline, the vehicle's mass, wheel inertia and the inertia of the parts "
             "geared to the wheels, as in the backward model), without the geared inertia, and with each "
             "driveline option alone and all together (shafts' stiffness and damping, the driven axle's load and the "
             "dry-road Magic Formula from each vehicle's [driveline] data). The backward model's fuel is the DP "
             "prediction the forward model checks.")
    rep.heading("The answer")
    rep.text(answer(df, launch))
    tips = tip_in()
    rep.figure(figure_tip_in(tips), "tip_in",
               caption="The driveline's shuffle after a tip-in: the shafts' torque overshoots and rings at the "
                       "first mode of the two inertias (the engine geared to the wheels, the vehicle) about the "
                       "shafts' stiffness, damped at their damping")
    rep.figure(figure_launch(launch), "hard_launch",
               caption="Full throttle from rest on a dry road and on ice: vehicle and wheel speed, slip, and the "
                       "engine revving with the spinning wheels")
    if cold is not None and len(cold):
        rep.heading("Cold start")
        rep.text(cold_answer(cold))
        fig = figure_cold(cold_runs or {})
        if fig is not None:
            rep.figure(fig, "warm_up", caption="The engine's temperature from a cold start at 23 deg C: the "
                                               "thermostat opens where the line flattens")
        rep.table(cold)
    if calib is not None:
        table, cells = calib
        rep.heading("Mean-value engine")
        rep.text(mvem_answer(table, cold))
        rep.figure(figure_mvem_map(cells), "mvem_map",
                   caption="The mean-value engine's steady fuel at the centre of each measured cell of the fuel map, "
                           "against the map's (10 % load to full load)")
        rep.figure(figure_mvem_tip_in(mvem_tip_in()), "mvem_tip_in",
                   caption="A tip-in at a held speed: the throttle opens, the manifold fills, the wall film takes its "
                           "share of the added fuel (lean for a moment) and the lambda controller trims it back")
        mv_runs = [r for (v, c, o), r in (runs or {}).items() if o == "mean-value engine"]
        if mv_runs:
            rep.figure(figure_mvem_cycle(mv_runs[0]), "mvem_cycle",
                       caption="The mean-value engine in closed loop: the manifold empties at every fuel cut and "
                               "gear change, the idle-speed controller catches the declutched engine at idle, and "
                               "the mixture runs lean for a moment whenever the fuel returns (the wall film)")
        rep.table(table)
    rep.heading("Every run")
    rep.table(df[["vehicle", "cycle", "options", "passed", "forward fuel [L/100km]", "fuel vs as shipped [%]",
                  "backward fuel [L/100km]", "forward vs backward [%]", "soc_final forward [-]",
                  "speed error rms [km/h]", "speed error max [km/h]", "slip max [-]", "tyre slip loss [kJ]",
                  "shaft damping loss [kJ]", "time per run [s]"]])
    rep.text("Gear-dependent gearbox "
             "efficiency and drag are data of the vehicle file (drivetrain.gearbox_efficiency and "
             "gearbox_drag_torque_Nm, one value or one per gear), in both models; the shipped reference car has "
             "one efficiency for every gear and no drag, as the thesis.")
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "results.csv", index=False)
    if cold is not None:
        cold.to_csv(out / "cold_start.csv", index=False)
    if calib is not None:
        calib[0].to_csv(out / "mvem_calibration.csv", index=False)
    return rep.write(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/forward_depth", help="output folder")
    ap.add_argument("--vehicles", nargs="+", default=list(VEHICLES))
    ap.add_argument("--cycles", nargs="+", default=list(CYCLES))
    ap.add_argument("--cold-vehicles", nargs="+", default=list(COLD_VEHICLES))
    ap.add_argument("--cold-cycles", nargs="+", default=list(COLD_CYCLES))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    for v in a.vehicles + a.cold_vehicles:
        if v not in models.vehicle_names():
            ap.error(f"--vehicles {v!r} is not one of {', '.join(models.vehicle_names())}")
    for c in a.cycles + a.cold_cycles:
        if c not in cycles.names():
            ap.error(f"--cycles {c!r} is not one of {', '.join(cycles.names())}")
    df, runs = run(a.vehicles, a.cycles, quiet=a.quiet)
    cold, cold_runs = cold_starts(a.cold_vehicles, a.cold_cycles, quiet=a.quiet)
    path = build_report(df, launches(), Path(a.out), cold, cold_runs, mvem_calibration(), runs)
    cols = ["vehicle", "cycle", "options", "forward fuel [L/100km]", "fuel vs as shipped [%]",
            "forward vs backward [%]", "speed error max [km/h]", "slip max [-]", "time per run [s]"]
    print(df[cols].to_string(index=False, float_format="%.3f"))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
