"""Dynamic programming throughput: the compiled HEV kernel against the plain numpy DP.

    python benchmarks/dp_throughput.py [--vehicle parallel_hev] [--cycle NEDC]
                                       [--soc-points 1001] [--control-points 201] [--repeat 3]
                                       [--skip-numpy] [--scaling-only]

Prints, for the backward recursion of ``ems.DynamicProgramming`` (one SOC state, no engine
state, so that cells = steps x SOC points x controls as the issue defines them):

* nominal cells per second: steps x SOC points x controls / backward time;
* evaluated pairs per second: the (SOC, control) pairs the kernel really computed (states
  outside the boundary lines and controls the powertrain table marks infeasible are skipped)
  / backward time;
* the same with the engine on/off mode as a second (discrete) state, cells = steps x SOC
  points x modes x controls;
* the same for the plain vectorised numpy DP (the generic core, :func:`ems.dp.solve`, on
  the same tables) and the ratio of the two;
* the whole solve (table, backward, forward, backward-model evaluation of the result) with
  default settings and at the benchmark grid, for every shipped hybrid;
* how the backward time grows with the SOC points, the control points and the cycle's
  length (the cycle repeated): a table of times and the log-log slope between neighbours
  (1 = linear; a hidden quadratic term shows as a slope towards 2);
* the gear as a state (``--gear-state-only`` for this alone): the Insight on the UDDS, whose
  gear DP chooses and whose shifts cost (:mod:`ems.dp.gears`): its table with the shift rows,
  the backward pass and the whole solve at the defaults.

Timings are best of ``--repeat`` runs after a warm-up (numba compilation excluded).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

import ems  # noqa: E402
import models  # noqa: E402


def best_of(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="parallel_hev")
    ap.add_argument("--cycle", default="NEDC")
    ap.add_argument("--soc-points", type=int, default=1001)
    ap.add_argument("--control-points", type=int, default=201)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-numpy", action="store_true", help="do not run the (slow) numpy reference")
    ap.add_argument("--scaling-only", action="store_true", help="only the scaling table")
    ap.add_argument("--gear-state-only", action="store_true", help="only the gear state's timing")
    a = ap.parse_args(argv)
    if a.scaling_only:
        scaling(a.vehicle, a.cycle, a.repeat)
        return
    if a.gear_state_only:
        gear_state(a.repeat)
        return
    import numba

    p = ems.Problem(vehicle=a.vehicle, cycle=a.cycle, soc_init=0.6)
    from ems.table import ControlTable

    t_table, _ = best_of(lambda: ControlTable.build(p, a.control_points), 1)
    p.table(a.control_points)
    kw = dict(soc_points=a.soc_points, control_points=a.control_points, engine_state=False)
    nominal = p.n_steps * a.soc_points * a.control_points
    print(f"{a.vehicle} on {a.cycle}: {p.n_steps} steps x {a.soc_points} SOC points x {a.control_points} controls "
          f"= {nominal:.3e} nominal cells; {numba.get_num_threads()} numba threads")
    print(f"  powertrain table (SOC-independent part, once per problem): {t_table:.3f} s")
    fast = ems.DynamicProgramming(backend="numba", **kw)
    t_fast, tabs = best_of(lambda: fast.backward(p), a.repeat)
    print(f"  numba backward: {t_fast:.3f} s   {nominal / t_fast:.3e} nominal cells/s   "
          f"{tabs.cells / t_fast:.3e} evaluated pairs/s ({tabs.cells / nominal:.0%} of the nominal cells evaluated)")
    two = ems.DynamicProgramming(backend="numba", soc_points=a.soc_points, control_points=a.control_points,
                                 engine_state=True)
    t_two, tabs2 = best_of(lambda: two.backward(p), a.repeat)
    nominal2 = nominal * tabs2.n_modes
    print(f"  numba backward with the engine on/off state ({tabs2.n_modes} modes): {t_two:.3f} s   "
          f"{nominal2 / t_two:.3e} nominal (state, control) pairs/s ({nominal2:.3e} pairs; the battery step of a "
          f"(SOC, control) pair serves every mode)")
    if not a.skip_numpy:
        slow = ems.DynamicProgramming(backend="numpy", **kw)
        t_slow, tabs_np = best_of(lambda: slow.backward(p), 1)
        same = np.allclose(np.nan_to_num(tabs.cost_to_go, posinf=1e300),
                           np.nan_to_num(tabs_np.cost_to_go, posinf=1e300), rtol=1e-9, atol=1e-9)
        print(f"  numpy backward: {t_slow:.3f} s   {nominal / t_slow:.3e} cells/s   "
              f"ratio numba/numpy = {t_slow / t_fast:.1f}x   cost-to-go identical: {same}")
    scaling(a.vehicle, a.cycle, a.repeat)
    gear_state(a.repeat)
    print("whole solve (table cached per problem, forward pass, backward-model result):")
    for veh in [v for v in models.vehicle_names() if models.load_vehicle(v).battery is not None]:
        for cyc in ("NEDC", "WLTC3b"):
            q = ems.Problem(vehicle=veh, cycle=cyc, soc_init=0.6)
            t0 = time.perf_counter()
            q.table(ems.DynamicProgramming.defaults["control_points"])
            t_tab = time.perf_counter() - t0
            t_def, r = best_of(lambda q=q: ems.DynamicProgramming().solve(q), a.repeat)
            if not r.success:
                print(f"  {veh:13s} {cyc:7s} {r.status}: {r.message[:90]}")
                continue
            print(f"  {veh:13s} {cyc:7s} defaults (401 x 101, engine state): table {t_tab:.3f} s + solve {t_def:.3f} s "
                  f"-> {r.fuel_l_per_100km:.3f} L/100km, SOC end {r.soc_final:.4f}, "
                  f"{r.summary()['grid_cells']:.2e} cells")


def gear_state(repeat):
    """The Insight on the UDDS with its gear as a state of DP (module docstring)."""
    from ems.table import ControlTable

    p = ems.Problem(vehicle="insight", cycle="UDDS", soc_init=0.6)
    n_u = ems.DynamicProgramming.defaults["control_points"]
    t_table, table = best_of(lambda: ControlTable.build(p, n_u), 1)
    p.table(n_u)
    dp = ems.DynamicProgramming()
    t_back, tabs = best_of(lambda: dp.backward(p), repeat)
    t_solve, r = best_of(lambda: dp.solve(p), repeat)
    nominal = p.n_steps * dp.settings["soc_points"] * tabs.n_modes * table.n_controls
    print(f"the gear as a state: insight on UDDS, {tabs.n_gears + 1} gear states x {tabs.n_engine_modes} engine "
          f"modes x {table.n_controls} controls: table with the shift rows {t_table:.3f} s, backward {t_back:.3f} s "
          f"({nominal / t_back:.2e} nominal cells/s, {tabs.cells / t_back:.2e} evaluated pairs/s), solve (table "
          f"cached) {t_solve:.3f} s -> {r.fuel_l_per_100km:.3f} L/100km, {r.trajectory.shifts} shifts")


def repeated(cycle, times: int):
    """The cycle driven ``times`` times in a row (one sample per time, no gap)."""
    from cycles.cycle import Cycle

    t, v = np.asarray(cycle.time_s, float), np.asarray(cycle.speed_mps, float)
    span = t[-1] - t[0] + (t[1] - t[0])
    tt = np.concatenate([t + k * span for k in range(times)])
    return Cycle(name=f"{cycle.name} x{times}", time_s=tt, speed_mps=np.tile(v, times))


def scaling(vehicle, cycle, repeat):
    """Backward time against SOC points, control points and cycle length (module docstring)."""
    import cycles

    base = {"soc": 401, "controls": 101, "repeats": 1}
    axes = {"soc": (201, 401, 801, 1601), "controls": (51, 101, 201, 401), "repeats": (1, 2, 4)}
    cyc = cycles.load(cycle)
    print(f"scaling of the numba backward ({vehicle}, {cycle}; one axis varied from {base['soc']} SOC x "
          f"{base['controls']} controls x 1 cycle; single state; log-log slope to the previous row):")
    print(f"  {'axis':9s} {'value':>6s} {'time [s]':>9s} {'cells':>10s} {'cells/s':>10s} {'slope':>6s}")
    for axis, values in axes.items():
        prev = None
        for val in values:
            x = {**base, axis: val}
            p = ems.Problem(vehicle=vehicle, cycle=repeated(cyc, x["repeats"]), soc_init=0.6)
            p.table(x["controls"])
            dp = ems.DynamicProgramming(backend="numba", soc_points=x["soc"], control_points=x["controls"],
                                        engine_state=False)
            t, _ = best_of(lambda dp=dp, p=p: dp.backward(p), repeat)
            cells = p.n_steps * x["soc"] * x["controls"]
            slope = "" if prev is None else f"{np.log(t / prev[1]) / np.log(val / prev[0]):6.2f}"
            print(f"  {axis:9s} {val:6d} {t:9.3f} {cells:10.3e} {cells / t:10.3e} {slope:>6s}")
            prev = (val, t)


if __name__ == "__main__":
    main()
