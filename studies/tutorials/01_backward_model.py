# %% [markdown]
# # Lesson 1: the backward (quasi-static) model
#
# **What you will learn**
#
# * how a drive cycle is loaded (`cycles.load`) and which road-load forces and energies it
#   asks of a car (`models.road_load`), with the energy identity that closes them;
# * how the backward model turns the cycle into a demand at the wheels
#   (`Powertrain.demand`) and evaluates a whole grid of controls and SOC values in one call
#   (`Powertrain.evaluate`): fuel rate, battery power, and the reasons a control is
#   infeasible (`models.reasons`);
# * how to read an engine's fuel map (BSFC) and its optimal operating line;
# * how to evaluate a whole control trajectory (`models.evaluate_trajectory`) and check
#   that its energy books close.
#
# *Before*: Python with numpy and matplotlib, and the forces on a moving car. No lesson
# before this one; every later lesson builds on it.
#
# Every energy-management strategy in this toolbox (dynamic programming, ECMS, the
# thermostat, the rules) asks one question over and over: *if the vehicle follows the drive
# cycle exactly during this one interval, and the controller chooses u, how much fuel does
# the engine burn and how much power does the battery give?* The **backward model** answers
# it. "Backward" because it starts at the wheels, from the speed the cycle prescribes, and
# works back through the drivetrain to the engine and the battery; nothing is simulated
# forward in time except the battery's state of charge.
#
# This lesson walks down that chain:
#
# 1. the drive cycle (NEDC) and the road-load forces and energies it asks for;
# 2. the demand at the wheels of a Toyota Prius;
# 3. one call of `Powertrain.evaluate` over a whole grid of controls and SOC values at one
#    time step: fuel rate, battery power, and why some controls are infeasible;
# 4. the engine's fuel map (BSFC) and its optimal operating line;
# 5. the energy books of a whole trajectory, which must close.
#
# **Sign convention** (one for the whole toolbox): power is positive in the direction of
# propulsion. Battery power and current are > 0 when the battery *discharges*; a machine
# torque is > 0 when it motors, < 0 when it generates; the wheel force is > 0 when it
# propels the car. SI units inside, units in every name (`mass_kg`, `"fuel_rate [g/s]"`).
#
# Run it as a script (`python studies/tutorials/01_backward_model.py`) or open the notebook
# `studies/tutorials/01_backward_model.ipynb` (the same cells: Jupytext pairs the two files;
# in the script the `# %%` lines are the cell markers). Figures are shown in a notebook and
# written to `$EMS_TUTORIAL_OUT` (default `out/tutorials/01_backward_model`, relative to the
# folder the script or the kernel runs in: start it from the repository root).

# %%
from collections import Counter

import numpy as np

import cycles
import models
from ems.report.lesson import plt, saver

save = saver("01_backward_model")


# %% [markdown]
# ## 1. The drive cycle
#
# A drive cycle is a speed trace `v(t)` sampled at 1 s. The New European Driving Cycle
# (NEDC) is four urban ECE-15 segments (up to 50 km/h) and one extra-urban segment (EUDC,
# up to 120 km/h). `cycles.load` reads it with its provenance; `cycles.names()` lists what
# is shipped.

# %%
cyc = cycles.load("NEDC")
print(f"{cyc.name}: {cyc.duration_s:.0f} s, {cyc.distance_km:.3f} km, "
      f"mean speed {cyc.distance_km / (cyc.duration_s / 3600):.1f} km/h, "
      f"top speed {np.max(cyc.speed_mps) * 3.6:.0f} km/h")
print("shipped cycles:", ", ".join(cycles.names()))

# %% [markdown]
# ## 2. Road load: the forces the cycle asks for
#
# The backward model discretises each 1 s interval `[t_k, t_k+1]` *quasi-statically*: it
# uses the mean speed `v = (v_k + v_k+1)/2` and the forward-difference acceleration
# `a = (v_k+1 - v_k)/dt`. The force the wheels must put on the road is
#
# $$F = \underbrace{(m + J_w/r^2)\,a}_{\text{inertia}}
#      + \underbrace{\tfrac12 \rho c_d A v^2}_{\text{aero}}
#      + \underbrace{m g c_r}_{\text{rolling}} \quad [\mathrm{N}],$$
#
# with the wheel power `P_w = F v` [W] (> 0 propelling, < 0 braking). Over the cycle the
# energies obey an exact identity: the traction energy minus the braking energy equals
# what aerodynamic drag and rolling resistance dissipate plus the change of kinetic energy
# (zero for a cycle that starts and ends at rest). The braking energy is what a hybrid can
# hope to recuperate.

# %%
veh = models.load_vehicle("prius")
ch = veh.chassis
print(f"{veh.name}: {veh.description}")
print(f"  mass {ch.mass_kg:.0f} kg (+ wheel inertia: {ch.equivalent_mass_kg:.0f} kg equivalent), "
      f"c_d A = {ch.drag_coefficient * ch.frontal_area_m2:.3f} m^2, c_r = {ch.rolling_coefficient}")
rl = models.road_load(ch, cyc)
books = rl.energy_breakdown()
for key, value in books.items():
    print(f"  {key:12s} {value / 3.6e6:7.4f} kWh")
lhs = books["traction_J"] - books["braking_J"]
rhs = books["aero_J"] + books["rolling_J"] + books["grade_J"] + books["inertia_J"]
print(f"traction - braking = {lhs / 3.6e6:.6f} kWh; aero + rolling + grade + inertia = {rhs / 3.6e6:.6f} kWh "
      f"(difference {abs(lhs - rhs):.2e} J)")
print(f"share of the traction energy that the brakes must absorb: {books['braking_J'] / books['traction_J']:.0%}")

# %%
t = rl.time_s
fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
ax[0].plot(cyc.time_s, cyc.speed_mps * 3.6, "k")
ax[0].set_ylabel("speed [km/h]")
ax[0].set_title(f"{cyc.name}: the speed trace and the road load of the {veh.name}")
ax[1].plot(t, rl.inertia_N, label="inertia")
ax[1].plot(t, rl.aero_N, label="aero")
ax[1].plot(t, rl.rolling_N, label="rolling")
ax[1].plot(t, rl.force_N, "k", lw=0.8, label="total")
ax[1].set_ylabel("force [N]")
ax[1].legend(ncol=4, fontsize=8)
ax[2].fill_between(t, rl.power_W / 1e3, where=rl.power_W > 0, color="tab:red", label="traction")
ax[2].fill_between(t, rl.power_W / 1e3, where=rl.power_W < 0, color="tab:green", label="braking")
ax[2].set_ylabel("wheel power [kW]")
ax[2].set_xlabel("time [s]")
ax[2].legend(fontsize=8)
save(fig, "road_load")

fig, ax = plt.subplots(figsize=(6, 3.5))
names = ["aero_J", "rolling_J", "braking_J"]
ax.bar([n.replace("_J", "") for n in names], [books[n] / 3.6e6 for n in names],
       color=["tab:blue", "tab:orange", "tab:green"])
ax.axhline(books["traction_J"] / 3.6e6, color="k", ls="--", label="traction energy")
ax.set_ylabel("energy over the cycle [kWh]")
ax.set_title("where the traction energy goes")
ax.legend()
save(fig, "energy_breakdown")

# %% [markdown]
# ## 3. The demand on the powertrain
#
# `veh.powertrain` is the topology's backward model (here the Prius power split:
# engine, generator MG1 and motor MG2 on a planetary gear). `powertrain.demand(cycle)`
# precomputes, for every interval, the wheel speed `w = v/r` [rad/s] and wheel torque
# `T = F r` [N m]; the topology adds its gear choice where it has one.

# %%
pt = veh.powertrain
demand = pt.demand(cyc)
steps = demand.steps
print(f"{demand.n_steps} intervals; controls of the {pt.kind} powertrain: {pt.control_names}")
print(f"largest wheel power {np.max(steps.wheel_power_W) / 1e3:.1f} kW at t = "
      f"{steps.time_s[np.argmax(steps.wheel_power_W)]:.0f} s; "
      f"engine max power {veh.engine.max_power_W / 1e3:.1f} kW")

# %% [markdown]
# ## 4. One interval, a whole grid of controls and SOC values
#
# DP and ECMS need the model at *many* controls at once, so `evaluate` is vectorised: the
# control arrays and the SOC array broadcast against each other. For the Prius the control
# is the engine brake power `P_e` [W] (0 = engine off; the engine speed is chosen on the
# least-fuel line that the planetary allows). Given the SOC, the battery is stepped too:
#
# $$I = \frac{V_{oc} - \sqrt{V_{oc}^2 - 4 R P_b}}{2R}, \qquad
#   \mathrm{SOC}_{k+1} = \mathrm{SOC}_k - \frac{\eta\, I\, \Delta t}{3600\, Q}$$
#
# with the terminal power `P_b` > 0 discharging, `Q` [A h] the capacity and `eta` the
# coulombic efficiency (when charging, else 1). Every combination gets a bit mask of what it
# violates; `models.reasons(mask)` turns it into words.
#
# We take the hardest interval of the cycle, the acceleration to 120 km/h in the EUDC.

# %%
k = int(np.argmax(steps.wheel_power_W))
step = demand[k]
p_e = pt.control_grid(41)["engine_power_W"]           # 0 ... max engine power
socs = np.array([0.40, 0.45, 0.60, 0.75, 0.80])       # the battery's window is [0.4, 0.8]
op = pt.evaluate(step, {"engine_power_W": p_e[:, None]}, soc=socs[None, :])
print(f"interval k = {k} (t = {float(step.time_s):.0f} s): {float(step.speed_mps) * 3.6:.1f} km/h, "
      f"{float(step.acceleration_mps2):.2f} m/s^2, wheel power {float(step.wheel_power_W) / 1e3:.1f} kW")
print(f"evaluated {op.fuel_rate_g_s.size} (control, SOC) pairs in one call; arrays of shape {op.fuel_rate_g_s.shape}")
count = Counter(r for m in op.infeasible.ravel() for r in models.reasons(m))
print("infeasibility reasons over the grid:", dict(count))
for j in (0, 10, 20, 30, 40):
    row = op.infeasible[j]
    print(f"  P_e = {p_e[j] / 1e3:5.1f} kW: fuel {op.fuel_rate_g_s[j, 2]:.3f} g/s, battery "
          f"{op.bus_power_W[j, 2] / 1e3:+6.1f} kW; "
          + "; ".join(f"SOC {s:.2f}: {', '.join(models.reasons(m)) or 'feasible'}" for s, m in zip(socs, row)
                      if s in (0.40, 0.60, 0.80)))

# %%
fig, ax = plt.subplots(1, 3, figsize=(12, 3.8))
ax[0].plot(p_e / 1e3, op.fuel_rate_g_s[:, 2], "k.-")
ax[0].set_xlabel("engine power $P_e$ [kW]")
ax[0].set_ylabel("fuel rate [g/s]")
ax[0].set_title("fuel rate (SOC-independent)")
ax[1].plot(p_e / 1e3, op.bus_power_W[:, 2] / 1e3, "k.-")
ax[1].axhline(0, color="grey", lw=0.5)
ax[1].set_xlabel("engine power $P_e$ [kW]")
ax[1].set_ylabel("battery power $P_b$ [kW] (> 0 discharging)")
ax[1].set_title("the battery covers the rest")
seen = {r for m in op.infeasible.ravel() for r in models.reasons(m)}
labels = [f.name.lower() for f in models.Infeasible if f.name.lower() in seen]  # component limits first
img = np.zeros(op.infeasible.shape)
for i in reversed(range(len(labels))):  # the first reason of a cell wins
    img[(op.infeasible & models.Infeasible[labels[i].upper()].value) > 0] = i + 1
cmap = plt.get_cmap("tab10", len(labels) + 1)
im = ax[2].imshow(img.T, aspect="auto", origin="lower", cmap=cmap, vmin=-0.5, vmax=len(labels) + 0.5,
                  extent=[p_e[0] / 1e3, p_e[-1] / 1e3, -0.5, len(socs) - 0.5])
ax[2].set_yticks(range(len(socs)), [f"{s:.2f}" for s in socs])
ax[2].set_xlabel("engine power $P_e$ [kW]")
ax[2].set_ylabel("SOC at the start of the interval")
ax[2].set_title("feasibility (first reason per cell)")
cb = fig.colorbar(im, ax=ax[2], ticks=range(len(labels) + 1))
cb.ax.set_yticklabels(["feasible"] + labels, fontsize=7)
save(fig, "one_step_grid")

# %% [markdown]
# Reading the plots: with the engine off the motor must deliver the whole wheel power
# printed above, beyond its torque and what the battery can give (power and current
# limits); at SOC 0.40 any discharge leaves the SOC window, at SOC 0.80 any charge does.
# Between these, the controller trades fuel now (left plot) against battery energy
# (middle plot). That trade is the whole subject of
# energy management.
#
# ## 5. The engine map and its optimal operating line
#
# The engine is a quasi-static fuel map `mdot_f(w, T)` [g/s] (ADVISOR data). Its brake
# efficiency is `eta = T w / (mdot_f LHV)` and its brake-specific fuel consumption
# `BSFC = 3.6e6 mdot_f / (T w)` [g/kWh]. For every brake power there is one speed at which
# that power costs the least fuel: the **optimal operating line**. A CVT or the Prius'
# planetary gear lets the engine run on it; a manual gearbox does not.

# %%
eng = veh.engine
RPM = np.pi / 30
w = np.linspace(eng.min_speed_rad_s, eng.max_speed_rad_s, 120)
tq = np.linspace(1.0, float(np.max(eng.max_torque_Nm)), 100)
W, TQ = np.meshgrid(w, tq)
bsfc = np.where(TQ <= eng.max_torque(W), eng.bsfc(W, TQ), np.nan)
p_ool, w_ool, t_ool, f_ool = eng.optimal_operating_line()
eta_ool = eng.efficiency(w_ool, t_ool)
j_best = int(np.nanargmax(eta_ool))
print(f"engine {eng.name}: {eng.max_power_W / 1e3:.1f} kW, best efficiency on the line {eta_ool[j_best]:.3f} "
      f"at {p_ool[j_best] / 1e3:.1f} kW, {w_ool[j_best] / RPM:.0f} rpm, {t_ool[j_best]:.0f} N m "
      f"(BSFC {float(eng.bsfc(w_ool[j_best], t_ool[j_best])):.0f} g/kWh)")

fig, ax = plt.subplots(figsize=(7, 4.5))
cs = ax.contour(W / RPM, TQ, bsfc, levels=[220, 225, 230, 240, 250, 260, 280, 300, 350, 400, 500], cmap="viridis_r")
ax.clabel(cs, fmt="%d", fontsize=7)
ax.plot(w / RPM, eng.max_torque(w), "k", lw=3, label="full load")
ax.plot(w_ool / RPM, t_ool, "r--", lw=2, label="optimal operating line")
for p_kw in (5, 10, 20, 30, 40):
    ax.plot(w / RPM, p_kw * 1e3 / w, color="grey", lw=0.5, ls=":")
ax.plot(w_ool[j_best] / RPM, t_ool[j_best], "r*", ms=12, label="best efficiency")
ax.set_ylim(0, float(np.max(eng.max_torque_Nm)) * 1.05)
ax.set_xlabel("engine speed [rpm]")
ax.set_ylabel("brake torque [N m]")
ax.set_title(f"BSFC [g/kWh] of {eng.name} (dotted: 5, 10, 20, 30, 40 kW)")
ax.legend(loc="lower right", fontsize=8)
save(fig, "bsfc_map")

# %% [markdown]
# ## 6. A whole trajectory and its energy books
#
# `models.evaluate_trajectory(vehicle, demand, controls, soc_init)` evaluates one control
# value per interval and steps the battery from interval to interval. As a first "strategy"
# take a naive load follower: whenever the wheels ask for more than 3 kW the engine gives
# 1.4 times the wheel power plus the 0.7 kW of auxiliaries (a margin for the losses and for
# recharging), and it is off otherwise, so that the battery drives the slow parts and takes
# what braking regenerates. (The numbers were found by trial: try others.)
#
# The books must close, interval by interval:
#
# $$P_{fuel} + P_{batt,stored} = P_{wheel} + P_{geared} + P_{brakes} + P_{aux} + \sum P_{loss},$$
#
# where `P_batt,stored = eta V_oc I` is the rate of change of stored energy, `P_wheel < 0`
# while braking, `P_geared = J w dw/dt` the power into the parts geared to the wheels (for the
# Prius MG2 and the final drive, `J` constant: it sums to zero from rest to rest), and the
# losses are those of the engine, machines, transmission and battery (resistive `R I^2` and
# coulombic).

# %%
follower = np.where(steps.wheel_power_W > 3e3,
                    np.minimum(1.4 * steps.wheel_power_W + veh.aux_electrical_W, eng.max_power_W), 0.0)
traj = models.evaluate_trajectory(veh, demand, {"engine_power_W": follower}, soc_init=0.6)
e = traj.energy()
print(f"load follower: fuel {traj.fuel_g:.1f} g ({traj.fuel_g / eng.fuel_density_g_per_L / cyc.distance_km * 100:.2f} "
      f"L/100 km, starts not counted), SOC 0.600 -> {traj.soc[-1]:.3f}, feasible: {traj.feasible}")
if not traj.feasible:
    print("  first violations:", traj.violations()[:2])
terms = ["fuel_power_J", "battery_stored_power_J", "wheel_power_J", "driveline_kinetic_J", "friction_brake_power_J",
         "aux_power_J", "engine_loss_J", "motor_loss_J", "generator_loss_J", "transmission_loss_J", "battery_loss_J",
         "battery_coulombic_loss_J"]
for term in terms:
    print(f"  {term:26s} {e[term] / 1e3:10.1f} kJ")
print(f"  residual {e['residual_J']:.2e} J, relative {e['relative_residual']:.1e}: the books close")

# %%
inputs = {"fuel": e["fuel_power_J"], "battery (net)": max(e["battery_stored_power_J"], 0.0)}
outputs = {"wheels (net)": e["wheel_power_J"] + e["driveline_kinetic_J"],
           "friction brakes": e["friction_brake_power_J"],
           "auxiliaries": e["aux_power_J"], "engine loss": e["engine_loss_J"],
           "machine losses": e["motor_loss_J"] + e["generator_loss_J"],
           "transmission": e["transmission_loss_J"],
           "battery losses": e["battery_loss_J"] + e["battery_coulombic_loss_J"]}
if e["battery_stored_power_J"] < 0:
    outputs["battery (net charge)"] = -e["battery_stored_power_J"]
fig, ax = plt.subplots(figsize=(7, 4))
bottom = 0.0
for name, value in inputs.items():
    ax.bar("in", value / 1e3, bottom=bottom, label=name)
    bottom += value / 1e3
bottom = 0.0
for name, value in outputs.items():
    ax.bar("out", value / 1e3, bottom=bottom, label=name)
    bottom += value / 1e3
ax.set_ylabel("energy over the NEDC [kJ]")
ax.set_title(f"energy books of the load follower (residual {e['relative_residual']:.0e})")
ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
save(fig, "energy_books")

fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
ax[0].plot(traj.time_s, follower / 1e3, label="engine power")
ax[0].plot(traj.time_s, traj.operation.bus_power_W / 1e3, label="battery power (> 0 discharging)")
ax[0].set_ylabel("power [kW]")
ax[0].legend(fontsize=8)
ax[1].plot(np.append(traj.time_s, traj.time_s[-1] + traj.dt_s[-1]), traj.soc, "k")
ax[1].set_ylabel("SOC [-]")
ax[1].set_xlabel("time [s]")
save(fig, "load_follower")

# %% [markdown]
# The load follower ends with a different SOC than it started with, so its fuel cannot be
# compared with another strategy's as it is: the battery energy it borrowed or stored has
# a fuel value. The next lessons find the controls that minimise the fuel *and* bring the
# SOC back (charge-sustaining): dynamic programming (lesson 2), ECMS (lesson 3) and simple
# rules (lesson 4). All of them use exactly the `evaluate` call of section 4.
