# %% [markdown]
# # Lesson 4: the thermostat, rule-based mode logic and SOC-corrected fuel
#
# **What you will learn**
#
# * how the thermostat's SOC hysteresis and the rule-based mode logic decide, and what
#   their SOC trajectories look like against DP's;
# * why runs that end at different states of charge cannot be compared on their raw fuel;
# * how to correct them: the energy method, the regression method (`ems.soc_correction`)
#   and, with no assumption at all, DP solved to the same final SOC; and where each
#   correction can mislead.
#
# *Before*: lessons 1 and 2 (lesson 3 helps).
#
# Before DP and ECMS, and still in many production cars, energy management is a set of
# **rules**: simple, causal, easy to calibrate and to certify. This lesson looks at the two
# rule-based strategies of the toolbox, against the DP optimum of lesson 2, and at the
# question every comparison of hybrids runs into: *how do you compare the fuel of two runs
# that end at different states of charge?*
#
# 1. the **thermostat** (on/off SOC controller): the engine runs at its best-efficiency
#    point while the SOC is low and stops when it is high, with hysteresis;
# 2. **rule-based mode logic** (the 2004 thesis's strategy): electric at low speed and load,
#    engine alone in the middle, motor assist at high load, regeneration when braking, a
#    charge mode when the SOC is low;
# 3. their SOC trajectories against DP's;
# 4. **SOC-corrected fuel**: the energy method and the regression method
#    (`ems.soc_correction`), and the honest alternative, DP solved to the same final SOC.

# %%
import numpy as np
from matplotlib.patches import Patch

import ems
from ems.report.lesson import plt, saver

save = saver("04_thermostat_and_rules")


problem = ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6)
t_end = problem.cycle.time_s[-1]
dp = ems.DynamicProgramming().solve(problem)
print(f"reference: {dp}")

# %% [markdown]
# ## 1. The thermostat
#
# Hysteresis on the SOC `s_k` at the start of each step (`h` is the engine request):
#
# $$h_k = \begin{cases}\text{on} & s_k < \mathrm{SOC}_{on}\\ \text{off} & s_k > \mathrm{SOC}_{off}\\
#   h_{k-1} & \text{otherwise}\end{cases},\qquad P_{e,k} = \begin{cases}P_{wp} & h_k\\ 0 & \text{otherwise}\end{cases}$$
#
# `P_wp` is the engine's best-efficiency point (on the optimal operating line of lesson 1).
# The battery covers the difference to the demand (`P_b` > 0 discharging): it charges
# while the engine gives more than the wheels need. The band between the thresholds keeps
# the engine from chattering on and off. On braking steps the engine is unfuelled and the
# motor regenerates. Where the request is infeasible (the battery alone cannot meet a
# steep acceleration, or cannot take the surplus), the nearest feasible engine power is
# used ("forced", "limited").

# %%
thermo = ems.Thermostat().solve(problem)
info = thermo.info
print(f"thermostat: SOC_on = {info['soc_on [-]']:.2f}, SOC_off = {info['soc_off [-]']:.2f}; working point "
      f"{info['working_point_engine_power [W]'] / 1e3:.1f} kW at {info['working_point_engine_speed [rpm]']:.0f} rpm, "
      f"efficiency {info['working_point_engine_efficiency [-]']:.3f}")
print(f"  {thermo.fuel_l_per_100km:.3f} L/100 km, SOC {thermo.soc_init:.3f} -> {thermo.soc_final:.4f} "
      f"({thermo.status}), {thermo.engine_starts} starts")
print("  steps per rule outcome:", thermo.timeseries["mode_rule"].value_counts().to_dict())

narrow = ems.Thermostat(soc_on=0.57, soc_off=0.62).solve(problem)
print(f"narrow band 0.57/0.62: {narrow.fuel_l_per_100km:.3f} L/100 km, SOC end {narrow.soc_final:.4f}, "
      f"{narrow.engine_starts} starts")

# %%
ts = thermo.timeseries
tt = np.append(ts["time [s]"], t_end)
fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
ax[0].plot(ts["time [s]"], ts["speed [km/h]"], "k")
ax[0].set_ylabel("speed [km/h]")
ax[0].set_title("thermostat on the Prius, NEDC")
ax[1].plot(ts["time [s]"], ts["engine_speed [rad/s]"] * ts["engine_torque [N m]"] / 1e3, label="engine")
ax[1].plot(ts["time [s]"], ts["battery_discharge_power [W]"] / 1e3, label="battery (> 0 discharging)")
ax[1].fill_between(ts["time [s]"], 0, 1, where=ts["thermostat_state [-]"].astype(bool), color="tab:orange",
                   alpha=0.2, transform=ax[1].get_xaxis_transform(), label="request on")
ax[1].set_ylabel("power [kW]")
ax[1].legend(fontsize=8, ncol=3)
ax[2].plot(tt, thermo.soc, "tab:orange", label="thermostat")
ax[2].plot(tt, narrow.soc, "tab:purple", label="narrow band 0.57/0.62")
ax[2].plot(tt, dp.soc, "k", lw=0.8, label="DP")
for y in (info["soc_on [-]"], info["soc_off [-]"]):
    ax[2].axhline(y, color="tab:orange", ls="--", lw=0.8)
ax[2].set_ylabel("SOC [-]")
ax[2].set_xlabel("time [s]")
ax[2].legend(fontsize=8)
save(fig, "thermostat")

# %% [markdown]
# The default band (a quarter of the battery window inside each edge) lets the SOC swing
# across the whole band: the engine charges at its best point from `SOC_on` up to
# `SOC_off`, then the car drives electrically down again. Where the cycle ends within that
# swing decides the final SOC, and the final deceleration regenerates on top of it. A
# narrower band swings faster and ends elsewhere, but not at the start either: a
# thermostat is not charge-sustaining over one cycle, only on average over many. (Where
# the engine power is slightly negative the engine is off but dragged: at high speed the
# planetary gear makes it turn to keep MG1 within its speed limit.)
#
# ## 2. Rule-based mode logic
#
# The thesis's mixed strategy, first match wins: braking -> regenerate; standstill ->
# engine off; low SOC (a hysteresis `c_k` like the thermostat's) -> charge while driving;
# below 30 km/h or a small engine load -> electric; high load -> the engine at a fixed share
# of its power and the motor assists; otherwise the engine alone (battery idle). Its
# thresholds scale with the engine's maximum power.

# %%
rules = ems.RuleBased().solve(problem)
ri = rules.info
print(f"rules: electric below {ri['electric_speed [km/h]']:.0f} km/h or {ri['electric_power [W]'] / 1e3:.1f} kW, "
      f"assist above {ri['assist_power [W]'] / 1e3:.1f} kW, charge +{ri['charge_power [W]'] / 1e3:.1f} kW while "
      f"SOC < {ri['soc_charge_on [-]']:.2f} (until {ri['soc_charge_off [-]']:.2f})")
print(f"  {rules.fuel_l_per_100km:.3f} L/100 km, SOC end {rules.soc_final:.4f} ({rules.status}), "
      f"{rules.engine_starts} starts")
print("  steps per rule:", rules.timeseries["mode_rule"].value_counts().to_dict())

# %%
tr = rules.timeseries
names = sorted(set(tr["mode_rule"]) | set(dp.timeseries["mode"]))
colors = dict(zip(names, plt.get_cmap("tab10").colors))
fig, ax = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1, 2]})
ax[0].plot(tr["time [s]"], tr["speed [km/h]"], "k")
ax[0].set_ylabel("speed [km/h]")
ax[0].set_title("rule-based mode logic against DP")
for row, modes in enumerate((tr["mode_rule"], dp.timeseries["mode"])):
    for name in names:
        sel = (modes == name).to_numpy()
        if sel.any():
            ax[1].bar(tr["time [s]"][sel], 0.8, bottom=row - 0.4, width=1.0, color=colors[name])
ax[1].set_yticks([0, 1], ["rules", "DP"])
ax[1].legend(handles=[Patch(color=colors[n], label=n) for n in names], fontsize=7, loc="center left",
             bbox_to_anchor=(1.0, 0.5))
ax[2].plot(tt, rules.soc, "tab:green", label="rules")
ax[2].plot(tt, thermo.soc, "tab:orange", label="thermostat")
ax[2].plot(tt, dp.soc, "k", label="DP")
ax[2].set_ylabel("SOC [-]")
ax[2].set_xlabel("time [s]")
ax[2].legend(fontsize=8)
save(fig, "rules_vs_dp")

# %% [markdown]
# ## 3. Comparing runs that end at different SOCs
#
# Neither rule-based run ends at its initial SOC, so their raw fuel cannot be compared with
# DP's. Two usual corrections (SAE J1711 and UN ECE R101 use the same ideas):
#
# **Energy method** (one run): the net stored energy taken from the battery
# `dE = sum eta V_oc I dt` [J] (> 0 when depleted) would cost `dE / (eta LHV)` grams of fuel
# to put back, with `eta` a fuel-to-battery efficiency (by default the run's own mean engine
# efficiency times 0.9 for the electrical path):
#
# $$m_{corr} = m_f + \frac{\Delta E}{\eta\,LHV}.$$
#
# **Regression method** (several runs of one strategy, here from different initial SOCs):
# fit `m_f = a + b dE` by least squares; `a` is the fuel at zero battery energy change and
# `-1/(b LHV)` the marginal efficiency the runs reveal.
#
# **DP at the same final SOC**: the cleanest comparison of all solves DP again with the
# rule-based run's own final SOC as the target.

# %%
rows = []
for r in (dp, thermo, narrow, rules):
    eta = ems.soc_correction.mean_engine_efficiency(r) * ems.soc_correction.ELECTRICAL_PATH_EFFICIENCY
    same = ems.DynamicProgramming().solve(ems.Problem(vehicle="prius", cycle="NEDC", soc_init=0.6,
                                                      soc_final=r.soc_final, soc_tolerance=0.0002))
    rows.append((r, eta, same))
label = {id(dp): "DP", id(thermo): "thermostat", id(narrow): "thermostat 0.57/0.62", id(rules): "rules"}
print(f"{'strategy':22s} {'SOC end':>8} {'dE [kJ]':>8} {'fuel [g]':>9} {'eta':>6} {'corrected [g]':>13} "
      f"{'DP same SOC [g]':>15} {'over DP':>8}")
for r, eta, same in rows:
    print(f"{label[id(r)]:22s} {r.soc_final:8.4f} {r.battery_energy_J / 1e3:8.1f} {r.fuel_g:9.1f} {eta:6.3f} "
          f"{r.soc_corrected_fuel():13.1f} {same.fuel_g:15.1f} {r.fuel_g / same.fuel_g:8.3f}")

# %%
socs0 = (0.50, 0.55, 0.60, 0.65, 0.70)
fits = {}
fig, ax = plt.subplots(figsize=(7, 4.2))
for name, make, color in (("rules", ems.RuleBased, "tab:green"), ("thermostat", ems.Thermostat, "tab:orange")):
    runs = [make().solve(ems.Problem(vehicle="prius", cycle="NEDC", soc_init=x)) for x in socs0]
    fit = ems.soc_correction.regression(runs)
    fits[name] = fit
    de = np.array([r.battery_energy_J for r in runs]) / 1e3
    ax.plot(de, [r.fuel_g for r in runs], "o", color=color, label=f"{name}, SOC_init {socs0[0]}..{socs0[-1]}")
    line = np.linspace(de.min(), de.max(), 2)
    ax.plot(line, fit["intercept_g"] + fit["slope_g_per_J"] * line * 1e3, "-", color=color,
            label=f"fit: {fit['intercept_g']:.1f} g at dE = 0, eta = {fit['marginal_efficiency']:.2f}")
    print(f"{name}: regression fuel at zero battery energy change {fit['intercept_g']:.1f} g, marginal efficiency "
          f"{fit['marginal_efficiency']:.3f}, r^2 {fit['r2']:.4f}; corrected runs "
          + ", ".join(f"{c:.1f}" for c in fit["corrected_g"]))
ax.axhline(dp.fuel_g, color="k", ls="--", lw=0.8, label="DP, charge-sustaining")
ax.axvline(0, color="grey", lw=0.5)
ax.set_xlabel("net battery energy taken, dE [kJ] (> 0 depleted)")
ax.set_ylabel("fuel [g]")
ax.set_title("the regression method (Prius, NEDC)")
ax.legend(fontsize=7)
save(fig, "soc_correction")
print(f"best engine efficiency on the map: {1 / ems.ecms.nominal_equivalence_factor(problem.vehicle):.3f}")

# %% [markdown]
# Read the marginal efficiencies with care. For the rules the runs differ almost only in
# how much they charged, and the fit reveals a plausible fuel-to-battery efficiency; the
# corrected runs agree to within a few grams. For the thermostat a run that starts lower
# keeps the engine on longer, and the engine then also drives the wheels directly instead
# of through the battery, so the slope mixes two effects and the "efficiency" can exceed
# what any engine achieves (compare the map's best, printed last). A correction is only as
# good as the assumption behind it; DP solved to the same final SOC needs none.
