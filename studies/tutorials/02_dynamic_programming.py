# %% [markdown]
# # Lesson 2: dynamic programming, the global optimum
#
# **What you will learn**
#
# * Bellman's principle and the backward recursion of the cost-to-go, on a toy problem
#   solved by the generic solver `ems.dp.solve` and checked against brute force;
# * how to solve the HEV problem with `ems.DynamicProgramming` and read its result (fuel,
#   SOC, engine starts, grid cells, computation time);
# * what the cost-to-go and the boundary lines of the final-SOC constraint look like, and
#   why the boundary lines are needed;
# * what carrying the engine's on/off mode as a second state buys, and how the fuel
#   converges as the SOC grid gets finer;
# * that the same call solves another topology (the parallel HEV).
#
# *Before*: lesson 1 (the backward model).
#
# The energy-management problem over a whole drive cycle is an optimal control problem:
#
# $$\min_{u_0 \dots u_{N-1}} \sum_{k=0}^{N-1} \dot m_f(u_k, k)\,\Delta t
#   \quad\text{s.t.}\quad \mathrm{SOC}_{k+1} = f_k(\mathrm{SOC}_k, u_k),\;
#   \mathrm{SOC}_0 = \mathrm{SOC}_{init},\; \mathrm{SOC}_N \in [\mathrm{SOC}_{lo}, \mathrm{SOC}_{hi}],$$
#
# every component limit at every step. If the whole cycle is known in advance (it is, on a
# regulatory test), **dynamic programming** (DP) finds the global optimum. It rests on
# **Bellman's principle of optimality**: whatever the first decision, the remaining
# decisions must be optimal for the state that the first one leads to. So the *cost-to-go*
# `J_k(x)`, the least fuel from step `k` and state `x` to the end, obeys
#
# $$J_N(x) = \begin{cases}0 & x \text{ in the final window}\\ \infty & \text{otherwise}\end{cases},\qquad
#   J_k(x) = \min_u \big[g_k(x, u) + J_{k+1}(f_k(x, u))\big].$$
#
# DP computes `J` backward on a grid of states, then runs forward from the initial state,
# picking at each step the `u` that minimises the bracket. Cost: (steps) x (state grid
# points) x (controls) model evaluations, instead of (controls)^(steps) sequences for a
# brute-force search.
#
# This lesson: Bellman's recursion on a tiny problem (checked against brute force), then DP
# on the Prius over the NEDC: SOC trajectory, engine on/off, the cost-to-go, the boundary
# lines of the final-SOC constraint, and the effect of the grid size.

# %%
import time

import numpy as np

import ems
from ems.dp import solve
from ems.dp.core import brute_force
from ems.report.lesson import plt, saver

save = saver("02_dynamic_programming")


# %% [markdown]
# ## 1. Bellman's principle on a tiny problem
#
# Five one-second steps with a power demand `d_k` [kW] (negative: braking energy to
# store). The state `x` is the energy in a small buffer [kJ], between 0 and 6; the control
# `u` the engine power [kW], a whole number from 0 to 6. The buffer takes the difference,
# `x_{k+1} = x_k + u_k - d_k`, and the engine burns `0.5 + 0.2 u + 0.03 u^2` [g] in a step
# where it runs (the constant is the cost of running at all: the part-load penalty of a
# real engine), nothing when off. Start and end with `x = 3`.
#
# The model is a plain vectorised function `model(x, u, k) -> (x_next, cost, infeasible)`:
# exactly what the generic solver `ems.dp.solve` takes (see also
# `studies/dp_custom_models.py`).

# %%
demand_kw = np.array([3.0, -2.0, 5.0, 1.0, 4.0])


def buffer_model(x, u, k):
    """One step of the toy problem: next buffer energy [kJ], fuel [g], infeasible mask."""
    p_e = u["engine"]
    x_next = x + p_e - demand_kw[k]
    fuel = np.where(p_e > 0, 0.5 + 0.2 * p_e + 0.03 * p_e ** 2, 0.0)
    return np.broadcast_arrays(x_next, fuel, (x_next < 0) | (x_next > 6))


x_grid = np.arange(0.0, 7.0)                       # states 0, 1, ..., 6 kJ
controls = {"engine": np.arange(0.0, 7.0)}          # engine power 0, 1, ..., 6 kW
sol = solve(buffer_model, x_grid, controls, n_steps=5, x0=3.0, x_final=(3.0, 3.0))
bf_cost, bf_x, bf_u = brute_force(buffer_model, controls, 5, 3.0, x_final=(3.0, 3.0))
n_seq = controls["engine"].size ** 5
print(f"DP:          cost {sol.cost:.4f} g, engine {sol.u['engine'].tolist()}, buffer {sol.x.tolist()}")
print(f"brute force: cost {bf_cost:.4f} g over all {n_seq} sequences, engine {[float(u['engine']) for u in bf_u]}")
print(f"DP evaluated {sol.cells} (state, control) pairs; the two costs agree: {np.isclose(sol.cost, bf_cost)}")

# %% [markdown]
# Both find the same least cost (where several sequences tie, they may pick different
# ones). The table of `J_k(x)` is the whole solution: from *any* state at *any* step it
# says what the rest costs, so it also gives the optimal feedback `u_k(x)`. `inf` marks
# states from which the end state cannot be reached.

# %%
print("cost-to-go J_k(x) [g]; rows k = 0..5, columns x = 0..6 kJ")
for k, row in enumerate(sol.cost_to_go):
    print(f"  k={k}: " + " ".join(f"{v:5.2f}" if np.isfinite(v) else "  inf" for v in row))

fig, ax = plt.subplots(figsize=(7, 3.8))
J = np.where(np.isfinite(sol.cost_to_go), sol.cost_to_go, np.nan)
im = ax.imshow(J.T, origin="lower", aspect="auto", cmap="viridis", extent=[-0.5, 5.5, -0.5, 6.5])
ax.plot(np.arange(6), sol.x, "w-o", label="optimal path from x = 3")
fig.colorbar(im, ax=ax, label="cost-to-go $J_k(x)$ [g]")
ax.set_xlabel("step k")
ax.set_ylabel("buffer energy x [kJ]")
ax.set_title("Bellman's table (white cells: the end state cannot be reached)")
ax.legend(loc="upper left", fontsize=8)
save(fig, "toy_cost_to_go")

# %% [markdown]
# ## 2. DP on the Prius over the NEDC
#
# `ems.DynamicProgramming` is the same recursion for the HEV, with the battery SOC as the
# state on a uniform grid over the battery window (`soc_points`, default 401), the
# topology's control grid (`control_points`, default 101 engine powers for the Prius), and
# the exact backward model of lesson 1 as `f_k` and `g_k`. Because engine starts cost fuel
# (`start_fuel_g` of the engine data), the engine's on/off mode is carried as a second,
# discrete state. The problem is charge-sustaining: start at SOC 0.6, end within +-0.001.

# %%
problem = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
dp = ems.DynamicProgramming()
res = dp.solve(problem)
s = res.summary()
print(res)
print(f"fuel {res.fuel_g:.1f} g = {res.fuel_l_per_100km:.3f} L/100 km ({res.co2_g_per_km:.1f} g CO2/km), "
      f"SOC {res.soc_init:.3f} -> {res.soc_final:.4f}")
print(f"engine starts {res.engine_starts} ({res.start_fuel_g:.1f} g start fuel), "
      f"on for {res.engine_on_time_s:.0f} s of {problem.cycle.duration_s:.0f} s; "
      f"regenerated {res.regenerated_energy_J / 1e3:.0f} kJ")
print(f"grid: {s['soc_points']} SOC points x {s['engine_modes']} engine modes x {s['control_points']} controls x "
      f"{problem.n_steps} steps = {s['grid_cells_nominal']:.3g} nominal cells, {s['grid_cells']:.3g} evaluated; "
      f"{res.computation_time_s:.2f} s")

# %%
ts = res.timeseries
fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
ax[0].plot(ts["time [s]"], ts["speed [km/h]"], "k")
ax[0].set_ylabel("speed [km/h]")
ax[0].set_title("DP on the Prius, NEDC, charge-sustaining")
ax[1].plot(ts["time [s]"], ts["battery_discharge_power [W]"] / 1e3, label="battery (> 0 discharging)")
ax[1].plot(ts["time [s]"], ts["engine_speed [rad/s]"] * ts["engine_torque [N m]"] / 1e3, label="engine")
ax[1].fill_between(ts["time [s]"], 0, 1, where=ts["engine_on [-]"] > 0, color="tab:orange", alpha=0.2,
                   transform=ax[1].get_xaxis_transform(), label="engine on")
ax[1].set_ylabel("power [kW]")
ax[1].legend(fontsize=8, ncol=3)
ax[2].plot(np.append(ts["time [s]"], problem.cycle.time_s[-1]), res.soc, "k")
ax[2].axhspan(*problem.final_window, color="tab:green", alpha=0.3)
ax[2].set_ylabel("SOC [-]")
ax[2].set_xlabel("time [s]")
save(fig, "dp_trajectory")

# %% [markdown]
# Here the optimum drives electrically in the slow urban parts, runs the engine in few, well
# loaded bursts (charging the battery with what the wheels do not need) and uses the
# EUDC's high load and final braking to return to the target SOC.
#
# ## 3. The cost-to-go and the boundary lines
#
# `dp.backward(problem)` returns the tables behind the solution: `cost_to_go[k, mode, i]`,
# the least fuel [g] from step `k`, engine mode and SOC grid point `i` to the end, and the
# **boundary lines**. Near the end, only a narrow SOC band can still reach the final window:
# above the upper line even the most charge-consuming control cannot bring the SOC down in
# time, below the lower line even the most charging one cannot bring it up. On a plain grid
# that band is resolved to one grid cell at best, and an infeasible (infinite) neighbour
# corrupts the interpolation of `J`. The boundary-line method (Sundström, Ambühl and
# Guzzella 2010) finds both lines exactly by a root search on the model and interpolates
# `J` against them. The cost-to-go is infinite outside.

# %%
tabs = dp.backward(problem)
b = tabs.boundary
lo_line, hi_line = b.lo[:, 0], b.hi[:, 0]           # the lines of the engine-off mode (one pair per mode)
J = np.min(tabs.cost_to_go, axis=1)                 # best over the engine modes
time_s = np.append(problem.demand.steps.time_s, problem.cycle.time_s[-1])
k_lo, k_hi = np.isfinite(lo_line), np.isfinite(hi_line)
print(f"cost-to-go table {tabs.cost_to_go.shape} (steps + 1, engine modes, SOC points)")
J0_off = tabs.cost_to_go[0, 0]                      # k = 0, engine off (as before the cycle)
print(f"J_0(SOC 0.6) = {np.interp(0.6, tabs.soc_grid, J0_off):.1f} g: the backward tables' prediction; the forward "
      f"pass from the exact SOC burns {res.fuel_g:.1f} g (start fuel included); the difference: interpolation, "
      "and where in the final window each ends")
print(f"J_0(SOC 0.5) = {np.interp(0.5, tabs.soc_grid, J0_off):.1f} g, J_0(SOC 0.7) = "
      f"{np.interp(0.7, tabs.soc_grid, J0_off):.1f} g: starting with more charge saves fuel")
print(f"lower boundary line active over the last {k_lo.sum()} samples, upper line over the last {k_hi.sum()}")
slope = float(np.interp(0.6, tabs.soc_grid, np.gradient(J0_off, tabs.soc_grid)))
print(f"marginal value of charge at k = 0, SOC 0.6: dJ/dSOC = {slope:.0f} g per unit SOC "
      "(lesson 3 turns this into the ECMS equivalence factor)")

# %%
fig, ax = plt.subplots(1, 2, figsize=(12, 4.2))
Jp = np.where(np.isfinite(J), J, np.nan)
im = ax[0].pcolormesh(time_s, tabs.soc_grid, Jp.T, shading="auto", cmap="viridis")
fig.colorbar(im, ax=ax[0], label="cost-to-go $J_k$(SOC) [g]")
ax[0].plot(time_s[k_lo], lo_line[k_lo], "r", lw=1.5, label="lower boundary line (engine off)")
ax[0].plot(time_s[k_hi], hi_line[k_hi], "m", lw=1.5, label="upper boundary line (engine off)")
ax[0].plot(time_s, res.soc, "w", lw=1.2, label="optimal SOC")
ax[0].set_xlabel("time [s]")
ax[0].set_ylabel("SOC [-]")
ax[0].set_title("cost-to-go (blank: final window unreachable)")
ax[0].legend(fontsize=7, loc="lower left")
for k in (0, 400, 800, 1100):
    ax[1].plot(tabs.soc_grid, Jp[k], label=f"k = {k} (t = {time_s[k]:.0f} s)")
ax[1].set_xlabel("SOC [-]")
ax[1].set_ylabel("$J_k$(SOC) [g]")
ax[1].set_title("cuts: more charge now, less fuel later")
ax[1].legend(fontsize=8)
save(fig, "dp_cost_to_go")

# zoom on the end of the cycle, where the boundary lines close in on the final window
fig, ax = plt.subplots(figsize=(7, 4))
last = time_s >= time_s[-1] - 150
ax.plot(time_s[last & k_lo], b.lo[last & k_lo], "r", label="lower boundary line")
ax.plot(time_s[last & k_hi], b.hi[last & k_hi], "m", label="upper boundary line")
ax.plot(time_s[last], res.soc[last], "k", label="optimal SOC")
ax.axhspan(*problem.final_window, color="tab:green", alpha=0.3, label="final window")
ax.set_ylim(0.45, 0.66)
ax.set_xlabel("time [s]")
ax.set_ylabel("SOC [-]")
ax.set_title(f"the last 150 s (SOC grid spacing {tabs.soc_grid[1] - tabs.soc_grid[0]:.4f})")
ax.legend(fontsize=8)
save(fig, "dp_boundary_lines")

# %% [markdown]
# ## 4. What the engine-mode state buys
#
# Without the second state DP cannot see that a start costs fuel; it is counted in the
# result anyway (the books of every strategy include the start fuel), so the plan with
# many short engine bursts is penalised afterwards.

# %%
plain = ems.DynamicProgramming(engine_state=False).solve(problem)
print(f"with the engine mode as a state: {res.fuel_g:.1f} g, {res.engine_starts} starts")
print(f"without it:                      {plain.fuel_g:.1f} g, {plain.engine_starts} starts "
      f"({plain.start_fuel_g:.1f} g of start fuel)")

# %% [markdown]
# ## 5. The effect of the grid size
#
# DP is exact only on its grid; between grid points it interpolates the cost-to-go. The
# fuel converges as the SOC grid gets finer, at a cost that grows linearly with it. (The
# final window is narrowed to +-0.0002 here so that where inside the window DP ends does
# not blur the comparison; what is left of that blur is the fuel value of the window's
# width, printed below from the cost-to-go slope.)

# %%
narrow = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6, soc_tolerance=0.0002)
rows = []
for n in (51, 101, 201, 401, 801):
    t0 = time.perf_counter()
    r = ems.DynamicProgramming(soc_points=n).solve(narrow)
    rows.append((n, r.fuel_g, r.fuel_l_per_100km, r.soc_final, time.perf_counter() - t0))
print(f"{'SOC points':>10} {'fuel [g]':>10} {'L/100km':>8} {'SOC end':>8} {'vs finest':>10} {'time [s]':>8}")
for n, fuel, l100, soc_end, dt in rows:
    print(f"{n:10d} {fuel:10.2f} {l100:8.4f} {soc_end:8.5f} {100 * (fuel / rows[-1][1] - 1):+9.3f}% {dt:8.2f}")
lo_w, hi_w = narrow.final_window
print(f"fuel value of the final window's width {hi_w - lo_w:.4f}: {abs(slope) * (hi_w - lo_w):.2f} g")

fig, ax = plt.subplots(figsize=(6, 3.5))
ax.semilogx([r[0] for r in rows], [r[1] for r in rows], "ko-")
ax.set_xlabel("SOC grid points")
ax.set_ylabel("DP fuel [g]")
ax.set_title("grid convergence (Prius, NEDC, 101 controls)")
save(fig, "dp_convergence")

# %% [markdown]
# ## 6. Another topology: the parallel HEV with a CVT
#
# Nothing changes for DP but the vehicle: the controls are now the engine power and the
# CVT ratio (the default grid keeps the engine on its optimal operating line).

# %%
par = ems.DynamicProgramming().solve(ems.Problem(vehicle="parallel_hev", cycle="NEDC", soc_init=0.6))
print(f"parallel_hev: {par.fuel_l_per_100km:.3f} L/100 km, {par.engine_starts} starts, SOC end {par.soc_final:.4f}; "
      f"Prius: {res.fuel_l_per_100km:.3f} L/100 km")

# %% [markdown]
# DP needs the whole cycle in advance, so it is a benchmark, not a controller you can put
# in a car. Lesson 3 shows how ECMS gets within a percent or so of it with an instantaneous
# decision, and how the DP cost-to-go slope is the "price of charge" that ECMS needs.
