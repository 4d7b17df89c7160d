"""SOC correction of fuel: comparing runs that end at different states of charge.

Two usual methods (SAE J1711 and UN ECE R101 / WLTP GTR 15 Annex 8 use the same ideas):

**Energy method** (one run). The net stored energy taken from the battery,
``dE = sum eta V_oc I dt = 3600 Q sum V_oc dSOC`` [J] (> 0 when the battery was depleted;
``eta`` the coulombic efficiency on charge, so ``dE = 0`` when the SOC returns), would have cost
``dE / (eta LHV)`` grams of fuel to put back, with ``eta`` the efficiency from fuel to
stored battery energy:

    m_corrected = m_fuel + dE / (eta * LHV)

``eta`` defaults to the run's own mean engine efficiency (engine brake energy over fuel
energy while fuelled) times 0.9 for the electrical path (generator, inverter and battery
charging); pass another value to use another assumption, and state it.

**Regression method** (several runs of one strategy from different initial SOCs, or with
different final-SOC targets): fit ``m_fuel = a + b dE`` by least squares; ``a`` is the fuel
at zero battery energy change, ``-1 / (b LHV)`` the marginal efficiency the runs reveal,
and each run corrects to ``m_i - b dE_i``.
"""
from __future__ import annotations

import numpy as np

ELECTRICAL_PATH_EFFICIENCY = 0.9


def mean_engine_efficiency(result) -> float:
    """Engine brake energy over fuel energy while the engine is fuelled [-] (NaN if never)."""
    op = result.trajectory.operation
    dt = result.trajectory.dt_s
    fuel = np.asarray(op.fuel_power_W) * dt
    brake = np.asarray(op.engine_torque_Nm) * np.asarray(op.engine_speed_rad_s) * dt
    fuelled = fuel > 0
    total = float(np.sum(fuel[fuelled]))
    return float(np.sum(np.maximum(brake[fuelled], 0.0)) / total) if total > 0 else float("nan")


def fuel_at_battery_energy(result, battery_energy_J: float, efficiency: float | None = None) -> float:
    """Fuel [g] of ``result`` corrected to a battery energy change of ``battery_energy_J``
    [J] (> 0 depleted) instead of its own, by the energy method of
    :func:`energy_corrected_fuel` (``battery_energy_J = 0``: that function)."""
    de = result.battery_energy_J - battery_energy_J
    if not np.isfinite(de) or de == 0.0:
        return result.fuel_g
    return result.fuel_g + de / (_efficiency(result, efficiency) * result.problem.vehicle.engine.lhv_J_per_g)


def _efficiency(result, efficiency):
    eta = efficiency
    if eta is None:
        eta = mean_engine_efficiency(result) * ELECTRICAL_PATH_EFFICIENCY
        if not np.isfinite(eta) or eta <= 0:
            eta = 0.3
    if not 0 < eta <= 1:
        raise ValueError(f"SOC-correction efficiency = {eta} must lie in (0, 1]")
    return eta


def energy_corrected_fuel(result, efficiency: float | None = None) -> float:
    """Fuel [g] of ``result`` corrected to zero battery energy change (energy method).

    Parameters
    ----------
    result : ems.Result
    efficiency : float, optional
        Fuel-to-stored-energy efficiency ``eta`` [-]; default: the run's mean engine
        efficiency times 0.9 (0.3 when the engine never ran).
    """
    return fuel_at_battery_energy(result, 0.0, efficiency)


def regression(results) -> dict:
    """Least-squares line of fuel against battery energy change over several runs.

    Returns a dict: ``intercept_g`` (fuel at zero battery energy change), ``slope_g_per_J``,
    ``marginal_efficiency`` (``-1 / (slope LHV)``), ``r2``, ``corrected_g`` (one per run)
    and ``n_runs``.

    Examples
    --------
    >>> class R:  # two made-up runs: 100 g less fuel for 1 MJ taken from the battery
    ...     def __init__(s, f, e): s.fuel_g, s.battery_energy_J, s.problem = f, e, P
    >>> class P: vehicle = type("V", (), {"engine": type("E", (), {"lhv_J_per_g": 42600.0})})
    >>> out = regression([R(200.0, 0.0), R(100.0, 1e6)])
    >>> round(out["intercept_g"], 6), round(out["marginal_efficiency"], 4)
    (200.0, 0.2347)
    """
    fuel = np.array([r.fuel_g for r in results], dtype=float)
    de = np.array([r.battery_energy_J for r in results], dtype=float)
    ok = np.isfinite(fuel) & np.isfinite(de)
    if np.count_nonzero(ok) < 2 or np.ptp(de[ok]) <= 0:
        raise ValueError(f"the regression needs at least two runs with different battery energy changes; "
                         f"got {np.count_nonzero(ok)} usable run(s)")
    b, a = np.polyfit(de[ok], fuel[ok], 1)
    pred = a + b * de[ok]
    ss = float(np.sum((fuel[ok] - fuel[ok].mean()) ** 2))
    r2 = 1.0 - float(np.sum((fuel[ok] - pred) ** 2)) / ss if ss > 0 else 1.0
    lhv = results[0].problem.vehicle.engine.lhv_J_per_g
    return {"intercept_g": float(a), "slope_g_per_J": float(b),
            "marginal_efficiency": float(-1.0 / (b * lhv)) if b != 0 else float("inf"), "r2": r2,
            "corrected_g": [float(f - b * e) for f, e in zip(fuel, de)], "n_runs": int(np.count_nonzero(ok))}
