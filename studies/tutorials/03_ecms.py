# %% [markdown]
# # Lesson 3: ECMS, the equivalence factor
#
# **What you will learn**
#
# * ECMS's equivalent fuel, and one decision made by hand from it;
# * how the equivalence factor `s` sets the charge balance: a sweep of `s` (final SOC
#   against `s`; fuel against SOC change, with DP as the lower envelope);
# * how `ems.ECMS` tunes `s` to be charge-sustaining, and how close it comes to DP;
# * how to read DP's own equivalence factor off the slope of its cost-to-go (Pontryagin's
#   co-state);
# * how the adaptive ECMS (`ems.AdaptiveECMS`) sets `s` causally from the measured SOC, and
#   how `ems.run_policy` runs a causal policy step by step.
#
# *Before*: lessons 1 and 2.
#
# Dynamic programming (lesson 2) needs the whole cycle in advance. The **equivalent
# consumption minimisation strategy** (ECMS, Paganelli et al. 2002) decides each second on
# its own, by minimising an *equivalent* fuel that prices the battery energy in grams of
# fuel:
#
# $$u_k = \arg\min_u \Big[\dot m_f(u)\,\Delta t
#        + s\,p(\mathrm{SOC})\,\frac{P_b(u)\,\Delta t}{LHV}\Big]\quad[\mathrm{g}]$$
#
# * `mdot_f` the fuel rate [g/s], `LHV` the fuel's lower heating value [J/g] (42.6 kJ/g);
# * `P_b` the battery power [W], **> 0 discharging**: a discharging control is charged
#   `s P_b dt / LHV` grams of future fuel (that energy must be put back by the engine one
#   day), a charging control (`P_b < 0`) is credited as much. The toolbox uses the stored
#   power `eta V_oc I`, exactly the SOC rate in watts;
# * `s` the **equivalence factor** [-]: how many joules of fuel one joule of battery energy
#   is worth. It sits between `eta_el / eta_e` (what discharging saves) and
#   `1 / (eta_el eta_e)` (what charging costs), about 2 to 3.5 for a gasoline hybrid;
# * `p(SOC) = 1 - k_p ((SOC - SOC_target)/h)^3` a mild penalty that makes charge dearer
#   below the target and cheaper above it (keeps the SOC off the window's edges).
#
# Pontryagin's minimum principle says this is no heuristic: with the SOC as the state, the
# optimal control minimises the Hamiltonian `mdot_f + lambda dSOC/dt` at every instant, and
# `s = -lambda LHV / (3600 Q V_oc)`. The whole difficulty is that the right `s` depends on
# the cycle ahead. This lesson sweeps `s`, tunes it, compares with DP (and reads DP's own
# `s` off its cost-to-go) and then runs the causal, adaptive ECMS that needs no knowledge
# of the cycle.

# %%
import time

import numpy as np

import ems
import models
from ems.ecms import nominal_equivalence_factor
from ems.report.lesson import plt, saver

save = saver("03_ecms")


problem = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
veh = problem.vehicle
lhv = veh.engine.lhv_J_per_g
print(problem, f"; fuel LHV {lhv:.0f} J/g; battery {veh.battery.capacity_Ah:g} Ah, "
      f"V_oc(0.6) = {float(veh.battery.ocv(0.6)):.1f} V")
print(f"nominal equivalence factor 1 / eta_e,max from the engine map: {nominal_equivalence_factor(veh):.3f}")

# %% [markdown]
# ## 1. One decision, by hand
#
# At one interval the decision is a one-line minimisation over the control grid. Take a
# moderate acceleration in the urban part: the engine can run harder than the wheels need
# and charge, or stay off and let the battery drive. The equivalent fuel decides.

# %%
pt = veh.powertrain
k = 60
step = problem.demand[k]
grid = pt.control_grid(41)
op = pt.evaluate(step, grid, soc=0.6)
fuel_g = op.fuel_rate_g_s * float(step.dt_s)
stored_W = op.battery_stored_power_W                    # eta V_oc I, > 0 discharging
ok = op.infeasible == 0
print(f"t = {float(step.time_s):.0f} s: {float(step.speed_mps) * 3.6:.1f} km/h, wheel power "
      f"{float(step.wheel_power_W) / 1e3:.1f} kW; {ok.sum()} of {ok.size} engine powers feasible")
fig, ax = plt.subplots(figsize=(7, 4))
for s_try in (1.5, 2.6, 4.0):
    m_eq = np.where(ok, fuel_g + s_try * stored_W * float(step.dt_s) / lhv, np.nan)
    j = int(np.nanargmin(m_eq))
    print(f"  s = {s_try}: best P_e = {grid['engine_power_W'][j] / 1e3:5.1f} kW, fuel {fuel_g[j]:.3f} g, "
          f"battery {stored_W[j] / 1e3:+.1f} kW, equivalent fuel {m_eq[j]:.3f} g")
    ax.plot(grid["engine_power_W"] / 1e3, m_eq, ".-", label=f"s = {s_try}")
    ax.plot(grid["engine_power_W"][j] / 1e3, m_eq[j], "k*", ms=10)
ax.plot(grid["engine_power_W"] / 1e3, np.where(ok, fuel_g, np.nan), "k--", lw=0.8, label="fuel alone")
ax.set_xlabel("engine power $P_e$ [kW]")
ax.set_ylabel("equivalent fuel over 1 s [g]")
ax.set_title("the ECMS decision at one interval (star: the minimum)")
ax.legend(fontsize=8)
save(fig, "one_decision")

# %% [markdown]
# A small `s` makes battery energy cheap (electric drive, the SOC falls), a large `s` makes
# it dear (the engine charges, the SOC rises).
#
# ## 2. Sweeping the equivalence factor
#
# `ems.ECMS(equivalence_factor=s)` runs the decision over the whole cycle with a fixed `s`.
# The final SOC rises with `s`; only one narrow range of `s` is charge-sustaining. Raw fuel
# is meaningless across runs that end at different SOCs; the SOC-corrected fuel
# (`Result.soc_corrected_fuel()`, lesson 4) puts them on one footing.

# %%
factors = np.round(np.linspace(2.0, 3.2, 13), 3)
sweep = [ems.ECMS(equivalence_factor=float(s)).solve(problem) for s in factors]
print(f"{'s':>6} {'SOC end':>8} {'fuel [g]':>9} {'corrected [g]':>14} {'battery [kJ]':>13}")
for s, r in zip(factors, sweep):
    print(f"{s:6.2f} {r.soc_final:8.4f} {r.fuel_g:9.1f} {r.soc_corrected_fuel():14.1f} "
          f"{r.battery_energy_J / 1e3:13.1f}")

# DP solved to several final SOCs: the least fuel for each SOC change (the lower envelope)
dp_targets = (0.54, 0.57, 0.60, 0.63, 0.66)
dp_sweep = [ems.DynamicProgramming().solve(ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6, soc_final=x))
            for x in dp_targets]

# %%
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
ax[0].plot(factors, [r.soc_final for r in sweep], "o-")
ax[0].axhspan(*problem.final_window, color="tab:green", alpha=0.4, label="final window")
ax[0].set_xlabel("equivalence factor s [-]")
ax[0].set_ylabel("final SOC [-]")
ax[0].set_title("final SOC against s (start 0.6)")
ax[0].legend(fontsize=8)
ax[1].plot([r.soc_change for r in sweep], [r.fuel_g for r in sweep], "o-", label="ECMS, fixed s")
ax[1].plot([r.soc_change for r in dp_sweep], [r.fuel_g for r in dp_sweep], "ks--", label="DP, final SOC imposed")
for s, r in zip(factors[::3], sweep[::3]):
    ax[1].annotate(f"s={s:g}", (r.soc_change, r.fuel_g), fontsize=7, textcoords="offset points", xytext=(-34, 4))
ax[1].set_xlabel("SOC change over the cycle [-]")
ax[1].set_ylabel("fuel [g]")
ax[1].set_title("fuel against SOC change: DP is the lower envelope")
ax[1].legend(fontsize=8)
save(fig, "ecms_sweep")

# %% [markdown]
# ## 3. The tuned equivalence factor, compared with DP
#
# `ems.ECMS()` without a factor tunes `s` by a bracketing search over backward runs until
# the final SOC lands in the problem's window. This is still *not* causal: the tuning uses
# the whole cycle, like DP.

# %%
ecms = ems.ECMS().solve(problem)
dp = ems.DynamicProgramming()
dp_res = dp.solve(problem)
print(f"tuned s = {ecms.info['equivalence_factor']:.4f} after {ecms.info['tuning_runs']} backward runs "
      f"({ecms.info['tuning_time_s']:.2f} s)")
print(f"ECMS: {ecms.fuel_l_per_100km:.3f} L/100 km, SOC end {ecms.soc_final:.4f}, {ecms.engine_starts} starts")
print(f"DP:   {dp_res.fuel_l_per_100km:.3f} L/100 km, SOC end {dp_res.soc_final:.4f}, {dp_res.engine_starts} starts")
print(f"ECMS over DP, SOC-corrected: {ecms.soc_corrected_fuel() / dp_res.soc_corrected_fuel():.4f}")

# %% [markdown]
# **DP's own equivalence factor.** The slope of DP's cost-to-go, `dJ_k/dSOC` [g per unit
# SOC], is the costate `lambda` of Pontryagin's principle: the fuel that one unit of SOC is
# worth at step `k`. Converted with `s = -(dJ/dSOC) LHV / (3600 Q V_oc)`, it is the
# equivalence factor that DP "uses" along its optimal path. ECMS's effective factor is
# `s p(SOC)` (the penalty varies with the SOC).

# %%
tabs = dp.backward(problem)
soc_dp = dp_res.soc[:-1]
on_before = np.concatenate([[False], dp_res.timeseries["engine_on [-]"].to_numpy()[:-1] > 0])
mode = np.where(on_before, 1, 0) if tabs.n_modes > 1 else np.zeros(problem.n_steps, int)
g = tabs.soc_grid
i = np.clip(np.searchsorted(g, soc_dp) - 1, 0, g.size - 2)
kk = np.arange(problem.n_steps)
with np.errstate(invalid="ignore"):
    dJ = (tabs.cost_to_go[kk, mode, i + 1] - tabs.cost_to_go[kk, mode, i]) / (g[i + 1] - g[i])
s_dp = -dJ * lhv / (3600.0 * veh.battery.capacity_Ah * veh.battery.ocv(soc_dp))
ts = ecms.timeseries
s_eff = ts["equivalence_factor [-]"] * ts["soc_penalty [-]"]
print(f"DP's implied s along its path: median {np.nanmedian(s_dp):.3f} "
      f"(5-95 %: {np.nanpercentile(s_dp, 5):.3f}-{np.nanpercentile(s_dp, 95):.3f}); "
      f"ECMS's effective s p(SOC): {s_eff.min():.3f}-{s_eff.max():.3f}")

# %%
t = ts["time [s]"]
fig, ax = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
ax[0].plot(t, ts["speed [km/h]"], "k")
ax[0].set_ylabel("speed [km/h]")
ax[0].set_title("tuned ECMS against DP (Prius, NEDC)")
ax[1].plot(np.append(t, problem.cycle.time_s[-1]), dp_res.soc, "k", label="DP")
ax[1].plot(np.append(t, problem.cycle.time_s[-1]), ecms.soc, "tab:blue", label="ECMS (tuned s)")
ax[1].set_ylabel("SOC [-]")
ax[1].legend(fontsize=8)
ax[2].plot(t, s_dp, "k", label="DP: $-\\partial J/\\partial$SOC, as s")
ax[2].plot(t, s_eff, "tab:blue", label="ECMS: s p(SOC)")
ax[2].set_ylabel("equivalence factor [-]")
ax[2].set_xlabel("time [s]")
ax[2].legend(fontsize=8)
save(fig, "ecms_vs_dp")

fig, ax = plt.subplots(figsize=(8, 3.5))
ax.plot(t, dp_res.timeseries["fuel_cumulative [g]"], "k", label="DP")
ax.plot(t, ts["fuel_cumulative [g]"], "tab:blue", label="ECMS")
ax.set_xlabel("time [s]")
ax.set_ylabel("cumulative fuel [g]")
ax.legend(fontsize=8)
save(fig, "ecms_vs_dp_fuel")

# %% [markdown]
# DP's implied factor is nearly constant along its path: the battery's voltage and
# resistance change little over the SOC window, so the costate hardly moves, which is why
# one constant `s` does so well. (In the last minute it turns noisy: there the boundary
# lines squeeze the reachable band to a few grid cells, and the slope of `J` measures the
# final constraint rather than the price of charge.) ECMS's effective factor differs from
# DP's by the SOC penalty `p(SOC)`, which rises as its SOC falls below the target. The
# catch of all this: the right value depends on the cycle.
#
# ## 4. Adaptive ECMS: causal
#
# A real controller cannot tune `s` on the future. The adaptive ECMS (`ems.AdaptiveECMS`,
# registry name `"aecms"`) starts from the nominal `s0` (vehicle data only) and corrects
# it with a PI law on the SOC error:
#
# $$s(t) = s_0 + K_p\,(\mathrm{SOC}_{ref} - \mathrm{SOC}) + K_i \int (\mathrm{SOC}_{ref} - \mathrm{SOC})\,dt,$$
#
# with gains designed with python-control on the SOC loop, and a reference lowered by the
# SOC that braking from the present speed would regenerate (so it leaves room for the
# final deceleration). Its `controller(problem)` is a causal policy
# `u = policy(t, state, demand)`; `ems.run_policy` runs it step by step on the backward
# model, seeing only the present.

# %%
aecms = ems.AdaptiveECMS()
a_res = aecms.solve(problem)
print(f"A-ECMS: K_p = {a_res.info['proportional_gain']:.1f} per unit SOC, K_i = {a_res.info['integral_gain']:.3f} "
      f"per unit SOC and second, phase margin {a_res.info['phase_margin_deg']:.0f} deg; s0 = "
      f"{a_res.info['initial_equivalence_factor']:.3f} -> s_end = {a_res.info['final_equivalence_factor']:.3f}")
print(f"A-ECMS: {a_res.fuel_l_per_100km:.3f} L/100 km, SOC end {a_res.soc_final:.4f} ({a_res.status}); "
      f"SOC-corrected over DP {a_res.soc_corrected_fuel() / dp_res.soc_corrected_fuel():.4f}")
t0 = time.perf_counter()
controls = ems.run_policy(problem, aecms.controller(problem))   # the causal loop, one step at a time
traj = models.evaluate_trajectory(veh, problem.demand, controls, problem.soc_init)
print(f"causal loop with run_policy ({time.perf_counter() - t0:.1f} s): SOC end {traj.soc[-1]:.4f}, fuel "
      f"{traj.fuel_g:.1f} g without starts; largest SOC difference to solve(): "
      f"{np.max(np.abs(traj.soc - a_res.soc)):.1e}")

# %%
ta = a_res.timeseries
fig, ax = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
tt = np.append(ta["time [s]"], problem.cycle.time_s[-1])
ax[0].plot(tt, dp_res.soc, "k", label="DP")
ax[0].plot(tt, a_res.soc, "tab:red", label="A-ECMS")
ax[0].plot(ta["time [s]"], ta["soc_reference [-]"], "tab:red", ls=":", label="A-ECMS reference")
ax[0].set_ylabel("SOC [-]")
ax[0].legend(fontsize=8)
ax[0].set_title("adaptive ECMS: causal, s from a PI law on the SOC error")
ax[1].plot(ta["time [s]"], ta["equivalence_factor [-]"], "tab:red", label="A-ECMS s(t)")
ax[1].axhline(ecms.info["equivalence_factor"], color="tab:blue", ls="--", label="tuned constant s")
ax[1].set_ylabel("s [-]")
ax[1].set_xlabel("time [s]")
ax[1].legend(fontsize=8)
save(fig, "aecms")

# %% [markdown]
# The adaptive ECMS ends near, not exactly at, the target SOC: a causal controller cannot
# know the cycle is about to end. Its fuel must therefore be compared SOC-corrected; the
# next lesson looks at that correction and at the simplest causal strategies of all.
