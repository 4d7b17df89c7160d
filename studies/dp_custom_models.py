# %% [markdown]
# # Your own problem on the generic DP core
#
# `ems.dp.solve` is a generic dynamic-programming solver in the spirit of the DPM function
# (Sundström and Guzzella 2009): give it a vectorised model function
# `model(x, u, k) -> (x_next, stage_cost, infeasible)`, state and control grids, the number
# of steps, an initial state and a final-state window. It returns the optimal cost, the
# state and control trajectories (simulated on the exact state) and the cost-to-go.
#
# Two examples:
# 1. a textbook parallel HEV with a torque-split control, written as a plain function
#    (Guzzella and Sciarretta, *Vehicle Propulsion Systems*, 3rd ed., ch. 7: Willans engine,
#    constant-efficiency motor, internal-resistance battery), on the NEDC;
# 2. a problem that has nothing to do with vehicles: releasing water from a reservoir
#    to earn the most from time-varying electricity prices.
#
# Run: `python studies/dp_custom_models.py` (a few seconds).

# %%
import numpy as np

import cycles
import models
from ems.dp import solve

# %% [markdown]
# ## 1. A textbook parallel HEV
#
# Demand from the cycle: wheel power `P_w = F v` from the road load of a 1500 kg car.
# Control: the torque split `u = P_m / P_w` (share of the wheel power the motor gives;
# `u < 0` charges through the engine, `u = 1` drives electrically). Engine: Willans line
# `P_fuel = (P_e + P_0) / e` when on (e = 0.4, P_0 = 4 kW, P_e <= 70 kW), off when `P_e <= 0`.
# Motor: 90 % both ways, |P_m| <= 30 kW. Battery: `V_oc = 300 V`, `R = 0.3 ohm`, 6.5 Ah,
# `I = (V_oc - sqrt(V_oc^2 - 4 R P_b)) / (2 R)`, `SOC' = SOC - I dt / (3600 Q)`.
# Braking: the motor recovers what it can, the friction brakes the rest.

# %%
cyc = cycles.load("NEDC")
ch = models.Chassis(mass_kg=1500.0, drag_coefficient=0.32, frontal_area_m2=2.2, rolling_coefficient=0.009,
                    wheel_radius_m=0.3, wheel_inertia_kgm2=3.0, air_density_kgpm3=1.2)
rl = models.road_load(ch, cyc)
P_wheel = rl.wheel_torque_Nm * rl.wheel_speed_rad_s / 0.95  # 95 % transmission, traction side
P_wheel = np.where(P_wheel < 0, P_wheel * 0.95 ** 2, P_wheel)  # braking: the transmission loses both ways
LHV, E_W, P0, PE_MAX, ETA_M, PM_MAX = 42600.0, 0.40, 4000.0, 70e3, 0.9, 30e3
V_OC, R_B, Q_AH = 300.0, 0.3, 6.5


def textbook_hev(soc, u, k):
    """Parallel HEV torque split: fuel [g] over 1 s, next SOC, infeasible mask."""
    pw = P_wheel[k]
    split = u["split"]
    p_m = np.where(pw > 0, split * pw, np.maximum(pw, -PM_MAX))  # braking: recover up to the motor limit
    p_e = np.where(pw > 0, pw - p_m, 0.0)
    p_b = np.where(p_m >= 0, p_m / ETA_M, p_m * ETA_M)  # battery terminal power, > 0 discharging
    disc = V_OC ** 2 - 4 * R_B * p_b
    current = (V_OC - np.sqrt(np.maximum(disc, 0.0))) / (2 * R_B)
    soc_next = soc - current / (3600.0 * Q_AH)
    fuel = np.where(p_e > 0, (p_e + P0) / E_W / LHV, 0.0)
    bad = (disc < 0) | (np.abs(p_m) > PM_MAX) | (p_e > PE_MAX) | (soc_next < 0.4) | (soc_next > 0.8)
    shape = np.broadcast(soc, split).shape
    return soc_next, np.broadcast_to(fuel, shape), np.broadcast_to(bad, shape)


sol = solve(textbook_hev, np.linspace(0.4, 0.8, 401), {"split": np.linspace(-1.0, 1.0, 41)}, cyc.n_steps, 0.6,
            x_final=(0.599, 0.601))
fuel_l = sol.cost / 749.0 / cyc.distance_km * 100
print(f"textbook parallel HEV on the NEDC: {sol.cost:.1f} g = {fuel_l:.2f} L/100 km, SOC 0.6 -> {sol.x[-1]:.4f} "
      f"({sol.cells:.2e} grid cells)")
electric = np.mean(np.asarray(sol.u["split"])[P_wheel > 0] >= 1.0 - 1e-9)
print(f"  share of the traction steps driven electrically: {electric:.0%}")

# %% [markdown]
# ## 2. A reservoir and electricity prices (not a vehicle)
#
# State: stored water `x` [hm^3] in [0, 10]; control: release `u` [hm^3/h] in [0, 2]
# through a turbine that earns `price_k * 0.9 u` [k EUR]; inflow `w_k` [hm^3/h] from a
# forecast (the time-varying disturbance); spilling (`x` above 10) is infeasible. Minimise
# minus the revenue over 48 h and end at least as full as we started.

# %%
hours = np.arange(48)
price = 40 + 25 * np.sin(2 * np.pi * (hours - 8) / 24) + 10 * (hours % 24 >= 17) * (hours % 24 < 21)
inflow = 0.6 + 0.3 * np.exp(-((hours - 20) / 6.0) ** 2)


def reservoir(x, u, k):
    """Level after one hour, minus the revenue, spill/empty infeasible."""
    release = u["release"]
    x_next = x + inflow[k] - release
    return x_next, -price[k] * 0.9 * release, (x_next > 10.0) | (x_next < 0.0)


res = solve(reservoir, np.linspace(0.0, 10.0, 201), {"release": np.linspace(0.0, 2.0, 41)}, 48, 5.0,
            x_final=(5.0, 10.0))
print(f"reservoir: revenue {-res.cost:.0f} k EUR over 48 h; level 5.0 -> {res.x[-1]:.2f} hm^3; "
      f"mean price when releasing > 1 hm^3/h: {price[res.u['release'] > 1.0].mean():.1f} EUR/MWh "
      f"(all hours: {price.mean():.1f})")
