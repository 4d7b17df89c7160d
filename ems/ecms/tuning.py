"""The constant equivalence factor: its nominal value and its tuning on the backward model."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .decision import EcmsModel
from .policy import BackwardRun, EcmsPolicy, run_table

#: Values of ``s`` run side by side in each round of :func:`tune`.
TUNE_LANES = 16
#: The first round of :func:`tune` spans ``s_init exp(+-TUNE_SPREAD)``.
TUNE_SPREAD = 0.5
#: The relative width ``(s_b - s_a) / s_b`` of a bracket at which :func:`tune` takes the final
#: SOC for a jump across the accepted interval and stops. On a discrete control grid the final
#: SOC is a step function of ``s``; a narrower bracket only finds steps narrower than this, a
#: factor to the seventh digit. (1e-9 took 8 rounds of 16 runs on the series HEV's UDDS and
#: HWFET, this takes 5, to the same kept runs: the same fuel and final SOC to the bit.)
JUMP_WIDTH = 1e-6


def nominal_equivalence_factor(vehicle) -> float:
    """A cycle-independent equivalence factor from the vehicle data: ``1 / eta_e`` [-].

    Paganelli et al. (2002) bound the charge-sustaining factor by the cost of electric
    energy on discharge and on charge: a joule taken from the battery gives ``eta_el`` J at
    the shaft and saves the ``eta_el / eta_e`` J of fuel the engine would have burnt, a
    joule put into it costs ``1 / (eta_el eta_e)`` J of fuel, so
    ``eta_el / eta_e <= s <= 1 / (eta_el eta_e)``. Their geometric mean is ``1 / eta_e``,
    independent of the electric path's efficiency ``eta_el``; ``eta_e`` is taken as the
    engine's best brake efficiency on its map (an ECMS moves the engine towards it).
    About 2.5 for the shipped engines (tuned values on the NEDC: 2.1 to 3.4).
    """
    e = vehicle.engine
    w = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, 60)
    tq = np.linspace(0.05, 1.0, 40)[:, None] * e.max_torque(w)[None, :]
    eta = float(np.nanmax(e.efficiency(np.broadcast_to(w, tq.shape), tq)))
    return 1.0 / eta


@dataclass(frozen=True)
class Tuning:
    """Outcome of :func:`tune`: the chosen ``s``, its run, the number of search rounds and
    of backward runs (values of ``s``), whether the final SOC was accepted, a message
    (empty when it was) and the history ``((s, SOC_end), ...)`` of every run."""

    s: float
    run: BackwardRun
    rounds: int
    runs: int
    converged: bool
    message: str
    history: tuple


def tune(problem, table, model: EcmsModel, grid: dict, s_init: float, s_min: float, s_max: float,
         tolerance: float, max_runs: int = 200, lanes: int = TUNE_LANES) -> Tuning:
    """Tune a constant ``s`` so that the backward ECMS run ends on the target SOC.

    ``f(s) = SOC_end(s) - SOC_aim`` rises with ``s`` (dearer electric energy, more
    charging). A final SOC is accepted in ``[max(lo, target - tol), min(hi, target + tol)]``
    (``lo, hi`` the problem's final window, ``tol = tolerance``); ``SOC_aim`` is the middle.

    A bracketing root search whose evaluations come ``lanes`` at a time (one backward pass
    carries ``lanes`` values of ``s`` side by side, for little more than the price of one):

    1. first round: ``lanes`` values log-spaced over ``s_init exp(+-0.5)`` (within
       ``[s_min, s_max]``);
    2. while ``f`` has the same sign in every run: expand, a round log-spaced from the
       outermost run to the bracket limit on the side of the root (``s_max`` when the SOC
       ends low, ``s_min`` when high); at the limit without a sign change it gives up;
    3. with a bracket (neighbouring runs with ``f(s_a) < 0 < f(s_b)``; of several, the one
       next to the run closest to the aim): a round of ``lanes`` values evenly inside it,
       which shrinks it ``lanes + 1`` times per round (a multi-point bisection; a secant
       or Brent step buys nothing on a step function).

    It stops at the first round with an accepted run (the one closest to the aim is kept).
    On a discrete control grid ``SOC_end(s)`` is a step function: each decision flips at a
    threshold of ``s`` and its effect propagates through the SOC. Where it jumps across the
    accepted interval the bracket shrinks onto the jump (width below ``JUMP_WIDTH s``) and the
    run closest to the aim is returned with a message saying so, as it is without a bracket
    or after ``max_runs`` runs.
    """
    target = problem.target_soc
    lo_w, hi_w = problem.final_window
    lo, hi = max(lo_w, target - tolerance), min(hi_w, target + tolerance)
    if lo > hi:  # the target outside the final window (not possible for a valid Problem)
        lo, hi = lo_w, hi_w
    aim = 0.5 * (lo + hi)
    hist_s, hist_f, runs = [], [], []
    rounds = 0

    def evaluate(ss):
        nonlocal rounds
        ss = np.unique(np.clip(np.asarray(ss, dtype=float), s_min, s_max))
        rounds += 1
        r = run_table(problem, table, EcmsPolicy(problem, model, grid, ss))
        for i, s in enumerate(ss):
            hist_s.append(float(s))
            hist_f.append(float(r.soc_final[i]) - aim)
            runs.append((r, i))

    def accepted():
        return [k for k, f in enumerate(hist_f) if lo - 1e-12 <= f + aim <= hi + 1e-12]

    def result(msg=""):
        good = accepted()
        k = min(good or range(len(hist_f)), key=lambda k: (abs(hist_f[k]), hist_s[k]))
        r, i = runs[k]
        return Tuning(hist_s[k], r.lane(i), rounds, len(hist_s), bool(good), "" if good else msg,
                      tuple(zip(hist_s, (f + aim for f in hist_f))))

    s_init = min(max(float(s_init), s_min), s_max)
    evaluate(s_init * np.exp(np.linspace(-TUNE_SPREAD, TUNE_SPREAD, lanes)))
    while not accepted():
        if len(hist_s) >= max_runs:
            return result(f"equivalence factor tuning stopped after {len(hist_s)} runs (tune_max_runs) with the final "
                          f"SOC outside [{lo:.4f}, {hi:.4f}]; the run closest to the target is kept")
        order = np.argsort(hist_s)
        s_sorted, f_sorted = np.asarray(hist_s)[order], np.asarray(hist_f)[order]
        change = np.flatnonzero((f_sorted[:-1] < 0) & (f_sorted[1:] > 0))
        if change.size == 0:
            if np.all(f_sorted < 0) and s_sorted[-1] < s_max:
                edge, limit = s_sorted[-1], s_max
            elif np.all(f_sorted > 0) and s_sorted[0] > s_min:
                edge, limit = s_sorted[0], s_min
            else:
                side = "below" if np.all(f_sorted < 0) else ("above" if np.all(f_sorted > 0) else "around")
                return result(f"equivalence factor tuning could not bracket the target: for s in [{s_min:g}, "
                              f"{s_max:g}] the final SOC stays {side} the target {aim:.4f} ({f_sorted.min() + aim:.4f} "
                              f"to {f_sorted.max() + aim:.4f}); the run closest to the target is kept")
            evaluate(edge * np.exp(np.log(limit / edge) * np.arange(1, lanes + 1) / lanes))
        else:
            best = int(np.argmin(np.abs(f_sorted)))
            c = int(change[np.argmin(np.abs(change + 0.5 - best))])
            a, b = s_sorted[c], s_sorted[c + 1]
            if b - a < JUMP_WIDTH * b:
                return result(f"the final SOC jumps across the accepted interval [{lo:.4f}, {hi:.4f}] at "
                              f"s = {a:.9g} on this control grid (from {f_sorted[c] + aim:.4f} to "
                              f"{f_sorted[c + 1] + aim:.4f}); the run closest to the target is kept")
            evaluate(a + (b - a) * np.arange(1, lanes + 1) / (lanes + 1))
    return result()


def plant_gain(problem, table, model: EcmsModel, s0: float, spread: float = 0.25, points: int = 9) -> tuple:
    """``dP_b/ds`` [W] and ``b = d(dSOC/dt)/ds`` [1/s], estimated from the control table.

    The ECMS choice is made for every step of the cycle at once at the target SOC
    (``p = 1``) for ``points`` values of ``s`` in ``s0 [1 - spread, 1 + spread]``; the
    time-weighted means over the cycle of the battery power and of the SOC rate are fitted
    with straight lines in ``s`` (least squares: on a discrete grid the response is a step
    function). Returns ``(dP_b/ds, b)``; ``b > 0`` (more ``s``, more charging).
    """
    b = model.battery
    soc = model.soc_target
    dt = table.dt_s[:, None]
    st = b.step(soc, table.bus_power_W, dt)
    ok = (table.infeasible == 0) & st.feasible
    pb = np.where(ok, st.stored_power_W if model.stored else st.chemical_power_W, 0.0)
    rate = np.where(ok, (st.soc_next - soc) / dt, 0.0)
    ss = s0 * np.linspace(1 - spread, 1 + spread, points)
    total = float(np.sum(table.dt_s))
    rows = np.arange(table.fuel_g.shape[0])
    p_mean, r_mean = [], []
    for s in ss:
        cost = np.where(ok, table.fuel_g + s * dt * pb / model.lhv_J_per_g, np.inf)
        j = np.argmin(cost, axis=1)
        good = np.isfinite(cost[rows, j])
        p_mean.append(np.sum(np.where(good, pb[rows, j], 0.0) * table.dt_s) / total)
        r_mean.append(np.sum(np.where(good, rate[rows, j], 0.0) * table.dt_s) / total)
    return float(np.polyfit(ss, p_mean, 1)[0]), float(np.polyfit(ss, r_mean, 1)[0])
