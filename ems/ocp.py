"""Whole-cycle fuel-optimal control as a nonlinear program (CasADi + IPOPT): a continuous
optimum that certifies dynamic programming, and the Pontryagin view of it.

DP is only as good as its grids (SOC points, control values). This strategy solves the
same problem with continuous controls and a continuous SOC, by direct transcription over
the backward model's intervals ``k = 0 .. N-1`` (length ``dt_k``):

    min   sum_k  m_k(u_k)                                        fuel [g]
    s.t.  SOC_{k+1} = SOC_k - (eta(I_k) I_k + I_leak) dt_k / (3600 Q)   charge balance
          (V_oc - R_d I_leak) I_k - (R + eta R_d) I_k^2 = P_bus,k(u_k)   terminal power (Rint)
          u_lo,k <= u_k <= u_hi,k                                 the powertrain's limits at step k
          -I_chg <= I_k <= I_dis,  SOC_min <= SOC_k <= SOC_max,   SOC_N in the final window

``u`` is the topology's one continuous control (``engine_power_W`` of the parallel HEV,
the Insight and the Prius, ``genset_power_W`` of the series HEV; the conventional car has
none), ``m_k`` the fuel over the interval [g], ``P_bus,k`` the battery terminal power [W]
(> 0 discharging), ``I`` the current [A] (> 0 discharging), ``Q`` the capacity [Ah],
``eta`` the coulombic efficiency (``eta_c`` on charge, 1 on discharge), ``I_leak`` the
self-discharge current, ``R_d`` the drift resistance of :mod:`models.physics.battery` (the
OCV's change within the interval). The current is a
variable with the power balance as an equality (no square root in the NLP); its bounds
``|I| <= 80 A`` lie far below ``V_oc / 2R``, so the solution is the physical root.

Smooth fits (what CasADi differentiates) -- the same physics as the backward model:

* **Powertrain, per interval.** For every interval with the engine on, the exact backward
  model is sampled across the control's feasible range at that interval (the engine fuel
  map on the least-fuel speed, the machine loss maps, the transmission, the planetary
  gear: whatever the topology does for that ``u`` at that speed and wheel torque), and
  ``m_k`` and ``P_bus,k`` are piecewise-linear interpolants through ``fit_points`` knots
  whose convex corners are exact and whose concave corners are rounded from above
  (:class:`ConvexCornerLinear`): the convex part is the maximum of its pieces, taken by
  one epigraph variable per interval and function (``t_k >= a_l + b_l u_k`` for every
  piece ``l``; ``t_k`` sits on the maximum, as less fuel and less bus power are better).
  So the fits are the exact model at every knot and never below the interpolant; the
  kinks of the exact functions where DP's controls often sit (zero motor torque: motoring
  slope ``-1/eta``, generating ``-eta``) cost nothing at a knot, and started from DP's
  controls (a knot) the NLP can only improve on the exact model, up to the fits' error
  between knots. Knots are dropped where the chord stays above the data by less than
  ``1e-4 g/s`` or ``3 W`` (fewer pieces, a smaller NLP). The feasible range is the
  contiguous run of feasible samples around DP's control, shifted so that DP's control is
  a knot; a solution that touches a limit between samples is moved back towards DP's
  control (:meth:`PowertrainFit.repair`). The power split picks its engine speed among 97
  candidates at the knots and runs it linearly in ``u`` between them (the candidates'
  switching makes the fuel a saw-tooth in ``u``, whose teeth between knots an interpolant
  cuts below); these speeds are passed to the exact model as the control
  ``engine_speed_rad_s`` (:meth:`OptimalControl.powertrain`,
  :meth:`PowertrainFit.engine_speed`). What was tried and left: fitting the component maps
  (a fuel polynomial in speed and torque, machine losses ``a(w) + b(w) T + c T^2``: with
  the engine speed free the NLP ran to the full-load edge of the fitted maps, where fits
  and maps disagree, and IPOPT cycled); per-interval polynomials (1.2 kW of bus-power error
  at the motor's motoring/generating kink); cubic splines through the kink (their
  undershoot, which the NLP exploits, cost 0.2 % of fuel on the exact model); smooth
  interpolants with every corner rounded by softplus over a tenth of the knot spacing
  (above the data by ``eps ln2 |slope change|`` at every convex
  corner, so DP's point looked 0.1-0.3 % too expensive and the NLP left it for points
  worse on the exact model: it ended 0.1-0.4 % above DP at DP's own engine pattern).
* **Battery.** ``V_oc``, ``R_dis`` and ``R_chg`` over the SOC window by polynomials of
  degree 6; the switch between charge and discharge resistance and coulombic efficiency is
  blended over ``|I| < 0.5 A`` (``w = (1 + tanh(I / 0.5 A)) / 2``).

:meth:`OptimalControl.fit_report` gives every fit's RMS and largest error against the exact
model. Engine on/off is combinatorial; it is **fixed from a DP solution** (default grids),
and the NLP optimises the continuous part, warm-started from DP. Fit errors leave the
exact final SOC slightly off the NLP's; after each solve the NLP's SOC change over every
interval is corrected by the exact model's at that solution (a constant per interval,
:meth:`Transcription.soc_correction`) and the NLP solved again (``soc_iterations``), until
the exact model ends inside the window, within 2 % of its width of the NLP's aim just
above the window's bottom. The solution is evaluated on the exact backward model (by the
:class:`~ems.base.Strategy` base), so its fuel compares with DP's.

Pontryagin. The multipliers ``nu_k`` of the charge-balance constraints are the discrete
co-state: perturbing ``SOC_{k+1}`` by ``eps`` changes the optimal fuel by ``-nu_k eps``, so
``lambda_{k+1} = dJ*/dSOC_{k+1} = -nu_k`` [g per unit SOC] (< 0: charge saves fuel). The
Hamiltonian ``H = mdot + lambda dSOC/dt`` with ``dSOC/dt = -P_stored / (3600 Q V_oc)`` is
ECMS's equivalent fuel ``mdot + s P_stored / LHV`` for

    s(t) = -lambda(t) LHV / (3600 Q V_oc(SOC(t)))

(:mod:`ems.ecms`, stored battery power). Columns ``costate [g/SOC]`` and
``equivalence_factor [-]`` hold both per interval; where no SOC limit is active the
co-state is nearly constant, which is why a constant-``s`` ECMS comes close to the optimum.

Limits. It is a *local* optimum with DP's engine pattern: at that pattern it never ends
above DP (it certifies DP's grid error at a fixed pattern), but it is no lower bound, as a DP
on a finer grid may find a better pattern. The measured figures (gap to DP per grid, the
NLP's prediction of the exact fuel, solve time) are in ``docs/defaults.md``, from
``python studies/ocp_certification.py`` and ``python benchmarks/ocp_solve.py``.

Examples
--------
>>> import ems
>>> p = ems.Problem(vehicle="parallel_hev", cycle="ECE", soc_init=0.6)
>>> res = ems.strategy("ocp").solve(p)
>>> res.status, res.info["ipopt_status"]
('ok', 'Solve_Succeeded')
>>> dp = ems.DynamicProgramming().solve(p)
>>> abs(res.fuel_g / dp.fuel_g - 1) < 0.015
True
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .base import Plan, Strategy, check_setting
from .ecms import ECMS
from .errors import SettingsError
from .registry import register

#: Width of the blend between charge and discharge battery parameters [A].
CURRENT_BLEND_A = 0.5
#: Degree of the battery polynomials in SOC.
BATTERY_DEGREE = 6
#: Knots of the powertrain fits are dropped where the interpolant moves by less than this
#: (fuel rate [g/s], bus power [W]; :class:`ConvexCornerLinear`).
FUEL_TOL_G_S = 1e-4
BUS_TOL_W = 3.0


def _poly_fit(x, y, degree):
    """Least-squares polynomial coefficients (ascending powers) of ``y(x)``."""
    return np.polynomial.polynomial.polyfit(np.asarray(x, float), np.asarray(y, float), degree)


def _horner(coef, x):
    """``sum_j coef[j] x^j`` for ``x`` numpy or a CasADi expression."""
    out = float(coef[-1])
    for c in coef[-2::-1]:
        out = out * x + float(c)
    return out


class BatteryFit:
    """Smooth battery: ``V_oc``, ``R_dis``, ``R_chg`` polynomials in the normalised SOC
    ``z = (SOC - SOC_min) / (SOC_max - SOC_min)``, blended charge/discharge (module docstring)."""

    def __init__(self, battery):
        self.battery = battery
        self.lo, self.hi = float(battery.soc_min), float(battery.soc_max)
        soc = np.linspace(self.lo, self.hi, 401)
        z = self._z(soc)
        self.c_ocv = _poly_fit(z, battery.ocv(soc), BATTERY_DEGREE)
        self.c_rdis = _poly_fit(z, battery.resistance(soc, True), BATTERY_DEGREE)
        self.c_rchg = _poly_fit(z, battery.resistance(soc, False), BATTERY_DEGREE)
        self.eta_c = float(battery.coulombic_efficiency)
        self.q_As = 3600.0 * float(battery.capacity_Ah)
        self.leak_A = float(battery.leakage_current_A)
        # the largest terminal-voltage error of the fits at the current limits [V]: the
        # voltage window is imposed that much inside its limits, so that the exact model's
        # terminal voltage stays within them
        i_max = max(float(battery.max_discharge_current_A), float(battery.max_charge_current_A))
        self.voltage_margin = float(
            np.max(np.abs(_horner(self.c_ocv, z) - battery.ocv(soc)))
            + i_max * max(np.max(np.abs(_horner(c, z) - battery.resistance(soc, d)))
                          for c, d in ((self.c_rdis, True), (self.c_rchg, False))))

    def _z(self, soc):
        return (soc - self.lo) / (self.hi - self.lo)

    def ocv(self, soc):
        return _horner(self.c_ocv, self._z(soc))

    def ocv_slope(self, soc):
        """``dV_oc/dSOC`` of the fit [V] (for the drift resistance of
        :func:`models.physics.battery.drift_resistance`)."""
        c = self.c_ocv
        return _horner([j * c[j] for j in range(1, len(c))], self._z(soc)) / (self.hi - self.lo)

    def parts(self, soc, current, tanh):
        """``(V_oc, R, eta)`` at ``soc`` and ``current`` [A]; ``tanh`` of numpy or CasADi."""
        z = self._z(soc)
        w = 0.5 * (1.0 + tanh(current / CURRENT_BLEND_A))
        r = w * _horner(self.c_rdis, z) + (1.0 - w) * _horner(self.c_rchg, z)
        return _horner(self.c_ocv, z), r, w + (1.0 - w) * self.eta_c

    def report(self) -> list[dict]:
        soc = np.linspace(self.lo, self.hi, 2001)
        rows = []
        for q, exact, fit, unit in (("open-circuit voltage", self.battery.ocv(soc),
                                     _horner(self.c_ocv, self._z(soc)), "V"),
                                    ("discharge resistance", self.battery.resistance(soc, True),
                                     _horner(self.c_rdis, self._z(soc)), "ohm"),
                                    ("charge resistance", self.battery.resistance(soc, False),
                                     _horner(self.c_rchg, self._z(soc)), "ohm")):
            err = fit - exact
            rows.append({"component": f"battery {self.battery.name}", "quantity": q, "unit": unit,
                         "rms_error": float(np.sqrt(np.mean(err ** 2))), "max_error": float(np.max(np.abs(err))),
                         "max_relative_error [-]": float(np.max(np.abs(err) / np.abs(exact))), "points": soc.size})
        return rows


def silu(z, m=np):
    """``z / (1 + exp(-z))`` as ``z (1 + tanh(z / 2)) / 2``: ``0`` at ``z = 0``, at most
    ``0.279`` below ``max(z, 0)`` and never above it (``m``: numpy or casadi)."""
    return 0.5 * z * (1 + m.tanh(0.5 * z))


class ConvexCornerLinear:
    """Piecewise-linear interpolants through samples ``y[i, j]`` at knots ``knots[i, j]``
    (increasing along each row; default ``j / (m - 1)``), one row per function, with their
    **convex corners exact** and their concave corners rounded from above:

        f_i(x) = max_l (a_il + b_il x)  +  sum_{j concave} c_ij eps_ij silu((x - x_ij) / eps_ij)

    ``c_ij`` is the slope change at knot ``j`` (> 0 convex); the first part is the
    interpolant's convex part ``y_i0 + d_i0 (x - x_i0) + sum_{j convex} c_ij max(x - x_ij, 0)``
    written as the maximum of its pieces, which the NLP takes by an epigraph variable
    ``t_i >= a_il + b_il x_i`` (:meth:`lines`; ``t_i`` sits on the maximum wherever less of
    the function is better: fuel, and the bus power, whose every watt costs charge). The
    second rounds each concave corner over ``eps_ij = SMOOTHING`` times the shorter knot
    spacing beside it with ``silu(z) = z / (1 + e^-z)``, which is ``max(z, 0)`` at ``z = 0``
    and at most ``0.279`` below it (:func:`silu`): at a concave corner, too, the fit is the
    data, and near it above the interpolant by at most ``0.279 eps |c|``. So the fit is
    the data at every knot (up to ``4.5e-4 eps |c|`` from a concave corner one knot away)
    and never below the interpolant: where the data are convex it never undershoots them,
    and a point where the exact function has a kink, being a knot, is exact (a softplus
    rounding of every corner put DP's controls, often at such kinks, 0.1-0.3 % of fuel too
    high, and the NLP away from them).

    ``tol`` (one value per row, or None): knots are dropped (the data replaced by the chord
    of the kept neighbours) where that chord lies above every dropped knot's data by at
    most ``tol``, never below (so the fit stays at or above the data at every knot), except
    where ``keep`` (a mask like ``y``) is set; fewer corners make a smaller NLP."""

    SMOOTHING = 0.1

    def __init__(self, y, knots=None, tol=None, keep=None):
        self.y = np.array(y, float)
        n, m = self.y.shape
        self.x = (np.broadcast_to(np.linspace(0.0, 1.0, m), (n, m)) if knots is None
                  else np.asarray(knots, float)).copy()
        if tol is not None:
            self._simplify(np.broadcast_to(np.asarray(tol, float), (n,)),
                           np.zeros((n, m), bool) if keep is None else np.asarray(keep, bool))
        h = np.diff(self.x, axis=1)
        d = np.diff(self.y, axis=1) / h
        c = np.diff(d, axis=1)
        c[np.abs(c) <= 1e-9 * (np.abs(d).max(axis=1, keepdims=True) + 1e-300)] = 0.0  # rounding, no corner
        convex = c > 0
        # the concave corners (flat: row, position, width, slope change)
        eps = self.SMOOTHING * np.fmin(h[:, :-1], h[:, 1:])
        row, j = np.nonzero(c < 0)
        self.cc_row, self.cc_x, self.cc_eps, self.cc = row, self.x[row, j + 1], eps[row, j], c[row, j]
        # the convex part's pieces: a break at each convex corner; piece l of row i is the line
        # through (x_ij, cvx(x_ij)) with slope d_i0 + (convex slope changes left of it)
        slope = d[:, :1] + np.concatenate([np.zeros((n, 1)), np.cumsum(np.where(convex, c, 0.0), axis=1)], axis=1)
        cvx = self.y[:, :1] + np.concatenate([np.zeros((n, 1)), np.cumsum(slope * h, axis=1)], axis=1)
        start = np.concatenate([np.ones((n, 1), bool), convex], axis=1)  # knot j starts a piece
        row, j = np.nonzero(start)
        self.line_row = row
        self.line_b = slope[row, j]
        self.line_a = cvx[row, j] - self.line_b * self.x[row, j]

    def _simplify(self, tol, keep):
        """Drop knots in place (class docstring): a greedy pass along each row."""
        n, m = self.y.shape
        for i in range(n):
            x, y = self.x[i], self.y[i]
            last, run = 0, []
            for j in range(1, m - 1):
                run.append(j)
                idx = np.array(run)
                chord = y[last] + (y[j + 1] - y[last]) * (x[idx] - x[last]) / (x[j + 1] - x[last])
                gap = chord - y[idx]  # >= 0: the chord above the data (conservative)
                if keep[i, j] or gap.max() > tol[i] or gap.min() < -1e-12 * tol[i]:
                    if len(run) > 1:  # the run before j goes; j stays
                        r = idx[:-1]
                        y[r] = y[last] + (y[j] - y[last]) * (x[r] - x[last]) / (x[j] - x[last])
                    last, run = j, []
            if run:
                r = np.array(run)
                y[r] = y[last] + (y[m - 1] - y[last]) * (x[r] - x[last]) / (x[m - 1] - x[last])

    def convex_part(self, x):
        """``max_l (a_il + b_il x_i)`` (numpy, one ``x`` per row, or a row of values per row)."""
        x = np.asarray(x, float)
        if x.ndim == 1:
            return self.convex_part(x[:, None])[:, 0]
        out = np.full(x.shape, -np.inf)
        np.maximum.at(out, self.line_row, self.line_a[:, None] + self.line_b[:, None] * x[self.line_row])
        return out

    def concave_part(self, x, m=np):
        """The rounded concave corners (numpy: one ``x`` per row, or a row of values per row;
        or a CasADi column ``x``, one entry per row)."""
        if m is np:
            x = np.asarray(x, float)
            if x.ndim == 1:
                return self.concave_part(x[:, None])[:, 0]
            out = np.zeros(x.shape)
            z = (x[self.cc_row] - self.cc_x[:, None]) / self.cc_eps[:, None]
            np.add.at(out, self.cc_row, (self.cc * self.cc_eps)[:, None] * silu(z))
            return out
        import casadi as ca

        if self.cc.size == 0:
            return ca.DM.zeros(x.shape[0], 1)
        z = (x[self.cc_row.tolist()] - ca.DM(self.cc_x)) / ca.DM(self.cc_eps)
        terms = ca.DM(self.cc * self.cc_eps) * silu(z, ca)
        rows = ca.DM(ca.Sparsity.triplet(x.shape[0], self.cc.size, self.cc_row.tolist(), list(range(self.cc.size))),
                     1.0)
        return ca.mtimes(rows, terms)

    def __call__(self, x):
        """Values at ``x`` (numpy): one value per row, or a row of values per row."""
        return self.convex_part(x) + self.concave_part(x)

    def lines(self):
        """``(row, a, b)``: the convex part's pieces ``a + b x`` of row ``row`` (flat arrays)."""
        return self.line_row, self.line_a, self.line_b


class PowertrainFit:
    """Per-interval smooth fits of fuel rate [g/s] and bus power [W] against the control
    over its feasible range, for the intervals in ``on`` (module docstring).

    The feasible range ``[u_lo, u_hi]`` of interval ``k`` is the contiguous run of feasible
    (and fuelled) values around DP's control on a grid of ``points`` values over the
    control's whole range; the exact model is then sampled on ``2 points - 1`` values across
    it: the even samples are the knots of :class:`ConvexCornerLinear` (DP's control one of
    them), the odd ones (half-way) measure the fit error where the fit is worst. The power
    split's engine speed is its least-fuel candidate at the knots and linear in between
    (``speed``, :meth:`engine_speed`; None for the other topologies)."""

    def __init__(self, problem, pt, name: str, u_dp: np.ndarray, on: np.ndarray, points: int):
        self.pt = pt
        u_max = float(np.asarray(pt.control_grid(2)[name], float)[-1])
        index = np.flatnonzero(on)
        m = int(points)
        coarse = np.concatenate([np.linspace(u_max / (m - 1), u_max, m - 1)[None, :] * np.ones((index.size, 1)),
                                 u_dp[index, None]], axis=1)
        coarse.sort(axis=1)
        self.index, self.speed = index, None
        ok = self._evaluate(problem, name, index, coarse)[2]
        lo, hi = np.empty(index.size), np.empty(index.size)
        for i in range(index.size):
            j = int(np.searchsorted(coarse[i], u_dp[index[i]]))
            a = b = min(j, coarse.shape[1] - 1)
            while a > 0 and ok[i, a - 1] and ok[i, a]:
                a -= 1
            while b < coarse.shape[1] - 1 and ok[i, b + 1] and ok[i, b]:
                b += 1
            lo[i], hi[i] = coarse[i, a], coarse[i, b]
        free = hi > lo + 1e-6 * u_max
        self.index = index[free]
        self.lo, self.hi = lo[free], hi[free]
        # shift and shrink each range so that DP's control is a knot of a uniform grid of m knots
        # (DP's controls often sit on a kink of the exact functions, such as zero motor torque,
        # which the smoothing rounds off between knots; the NLP then starts from DP's exact point)
        ud = np.clip(u_dp[self.index], self.lo, self.hi)
        h0 = (self.hi - self.lo) / (m - 1)
        a = np.clip(np.floor((ud - self.lo) / h0 + 1e-9), 0, m - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            h = np.fmin(np.where(a > 0, (ud - self.lo) / a, np.inf),
                        np.where(a < m - 1, (self.hi - ud) / (m - 1 - a), np.inf))
        self.lo, self.hi = ud - a * h, ud + (m - 1 - a) * h
        x = np.linspace(0.0, 1.0, 2 * m - 1)
        u = self.control(x[None, :])
        self.speed = None
        if pt.speed_candidates is not None:
            # the engine speed: the powertrain's least-fuel candidate at the knots, linear in the
            # control between them (the candidates' switching makes the fuel a saw-tooth in u,
            # whose concave teeth between knots the interpolants would cut below)
            fuel, bus, ok = (np.empty(u.shape) for _ in range(3))
            fuel[:, ::2], bus[:, ::2], ok[:, ::2], self.speed = self._evaluate(problem, name, self.index, u[:, ::2],
                                                                              speed=True)
            fuel[:, 1::2], bus[:, 1::2], ok[:, 1::2] = self._evaluate(
                problem, name, self.index, u[:, 1::2], speed=0.5 * (self.speed[:, :-1] + self.speed[:, 1:]))[:3]
            ok = ok.astype(bool)
        else:
            fuel, bus, ok = self._evaluate(problem, name, self.index, u)[:3]
        bad = ~ok.all(axis=1)
        if bad.any():  # a gap inside the run at the fine grid: keep those intervals at DP's control
            self.index, self.lo, self.hi = self.index[~bad], self.lo[~bad], self.hi[~bad]
            fuel, bus = fuel[~bad], bus[~bad]
            if self.speed is not None:
                self.speed = self.speed[~bad]
            a = a[~bad]
        keep = np.arange(m) == a[:, None]  # DP's control stays a knot
        self.fuel = ConvexCornerLinear(fuel[:, ::2], tol=FUEL_TOL_G_S, keep=keep)
        self.bus = ConvexCornerLinear(bus[:, ::2], tol=BUS_TOL_W, keep=keep)
        mid = x[1::2]
        self.fuel_err = _midpoint_error(self.fuel, fuel[:, 1::2], mid)
        self.bus_err = _midpoint_error(self.bus, bus[:, 1::2], mid)

    def _evaluate(self, problem, name, index, u, speed=None):
        """``(fuel rate, bus power, ok, engine speed)`` of the exact model at the controls
        ``u`` (a row per interval of ``index``), with the engine speeds ``speed`` where given
        (an array like ``u``; ``True``: the powertrain's own, returned; None: the speeds of
        :meth:`engine_speed` where the fits have them)."""
        from dataclasses import fields

        from models.topologies.base import StepDemand

        s = problem.demand[index]
        s = StepDemand(**{f.name: np.asarray(getattr(s, f.name))[:, None] for f in fields(StepDemand)})
        controls = {name: u}
        if speed is None and getattr(self, "speed", None) is not None:
            speed = self.engine_speed(u, np.searchsorted(self.index, index))
        if speed is not None and speed is not True:
            controls["engine_speed_rad_s"] = speed
        op = self.pt.evaluate(s, controls)
        ok = (np.broadcast_to(op.infeasible, u.shape) == 0) & np.broadcast_to(op.engine_on, u.shape)
        return (np.broadcast_to(op.fuel_rate_g_s, u.shape), np.broadcast_to(op.bus_power_W, u.shape), ok,
                np.broadcast_to(op.engine_speed_rad_s, u.shape))

    def engine_speed(self, u, rows=None):
        """The power split's engine speed [rad/s] at controls ``u`` of the fitted intervals
        ``rows`` (positions in ``index``, default all; one value per row, or a row of values per
        row): linear between the knots (None for the other topologies)."""
        if self.speed is None:
            return None
        rows = np.arange(self.index.size) if rows is None else np.asarray(rows)
        u = np.asarray(u, float)
        lo, hi = self.lo[rows], self.hi[rows]
        if u.ndim == 2:
            lo, hi = lo[:, None], hi[:, None]
        t = np.clip((u - lo) / (hi - lo), 0.0, 1.0) * (self.speed.shape[1] - 1)
        j = np.minimum(np.floor(t).astype(int), self.speed.shape[1] - 2)
        r = rows[:, None] if u.ndim == 2 else rows
        w0, w1 = self.speed[r, j], self.speed[r, j + 1]
        return w0 + (t - j) * (w1 - w0)

    def control(self, x):
        """Control values [control's unit] of the normalised ``x`` in [0, 1] (one per row, or
        a row of values per row); ``x`` clipped to [0, 1] (IPOPT relaxes bounds by ~1e-8, which
        at the top of the range would put the engine 1e-8 beyond its full load)."""
        x = np.clip(np.asarray(x, float), 0.0, 1.0)
        lo, hi = (v if x.ndim < 2 else v[:, None] for v in (self.lo, self.hi))
        return np.clip(lo + x * (hi - lo), lo, hi)

    def repair(self, problem, name, u, u_safe, steps: int = 40):
        """``u`` of the fitted intervals, each moved towards the feasible ``u_safe`` (DP's
        control) by bisection where the exact model flags it: the feasible range is known
        at the samples only, and between two feasible samples a limit can still be touched
        (the series genset's operating line grazes the full-load curve; 1e-3 N m beyond it
        has been seen)."""
        u = np.asarray(u, float).copy()
        i = np.flatnonzero(~self._evaluate(problem, name, self.index, u[:, None])[2][:, 0])
        if i.size:
            good, bad = np.asarray(u_safe, float)[i].copy(), u[i].copy()
            for _ in range(steps):  # the bracket [good, bad] halves; good stays feasible
                trial = 0.5 * (good + bad)
                ok = self._evaluate(problem, name, self.index[i], trial[:, None])[2][:, 0]
                good = np.where(ok, trial, good)
                bad = np.where(ok, bad, trial)
            u[i] = good
        return u

    def normalised(self, u):
        """The inverse of :meth:`control` (one value per row), clipped to [0, 1]."""
        return np.clip((np.asarray(u, float) - self.lo) / (self.hi - self.lo), 0.0, 1.0)

    def report(self, vehicle) -> list[dict]:
        n = self.index.size
        return [{"component": f"powertrain {vehicle.name} (per interval, engine on)", "quantity": q, "unit": unit,
                 "rms_error": float(np.sqrt(np.mean(e ** 2))) if n else 0.0,
                 "max_error": float(np.max(e)) if n else 0.0,
                 "max_relative_error [-]": float(np.max(e / scale)) if n else 0.0, "points": int(e.size)}
                for q, e, unit, scale in (("fuel rate, half-way between knots", self.fuel_err, "g/s",
                                           np.maximum(np.abs(self.fuel.y).max(axis=1, keepdims=True), 1e-9)),
                                          ("bus power, half-way between knots", self.bus_err, "W",
                                           np.maximum(np.abs(self.bus.y).max(axis=1, keepdims=True), 1.0)))]


def _midpoint_error(fit: ConvexCornerLinear, exact_mid, mid):
    """|fit - exact| at the half-way samples, per interval and point."""
    return np.abs(fit(np.broadcast_to(mid, exact_mid.shape)) - exact_mid)


@register
class OptimalControl(Strategy):
    """Fuel-optimal control of the whole cycle as an NLP (CasADi, IPOPT), engine on/off
    from DP, continuous control and SOC (equations in the module docstring).

    Settings
    --------
    dp_soc_points, dp_control_points : int
        Grids of the DP run that fixes the engine on/off pattern and warm-starts the NLP
        (defaults 401, 101).
    fit_points : int
        Knots of the per-interval powertrain fits across the feasible range (default 41;
        the exact model is sampled at twice as many points, the half-way ones measuring the
        fit error).
    speed_candidates : int
        Engine speeds among which the power split's fits pick the least-fuel one (default
        97; the backward model's own choice uses 25; :meth:`powertrain`).
    soc_iterations : int
        Most NLP solves, each after the first with its SOC changes corrected by the exact
        model's at the previous solution (default 4; module docstring).
    ipopt_max_iter : int
        IPOPT's iteration limit (default 300).
    tol : float
        IPOPT's tolerance (default 1e-8).
    print_level : int
        IPOPT's print level 0..12 (default 0: silent).

    ``info``: ``nlp_fuel_g`` (the NLP's own objective, on the fits, starts included),
    ``ipopt_status``, ``ipopt_iterations``, ``nlp_solves``, ``nlp_time_s`` (the IPOPT solves with the exact
    evaluation after each), ``setup_time_s`` (DP, fits and building the NLP with its derivatives),
    ``dp_fuel_g``, ``free_intervals`` (intervals with a continuous control),
    ``equivalence_factor`` (mean of ``s(t)`` over the cycle), ``costate_final_g_per_soc``.
    Columns ``costate [g/SOC]``, ``equivalence_factor [-]``.
    """

    name = "ocp"
    defaults = {"dp_soc_points": 401, "dp_control_points": 101, "fit_points": 41, "speed_candidates": 97,
                "soc_iterations": 4, "ipopt_max_iter": 300, "tol": 1e-8, "print_level": 0}

    def _check_settings(self, s):
        for k in self.defaults:
            if s[k] is None:
                raise SettingsError(f"setting {k} = None must be a number")
        check_setting(s, "dp_soc_points", low=11, high=100_001, integer=True)
        check_setting(s, "dp_control_points", low=3, high=100_001, integer=True)
        check_setting(s, "fit_points", low=5, high=10_000, integer=True)
        check_setting(s, "speed_candidates", low=2, high=10_000, integer=True)
        check_setting(s, "soc_iterations", low=1, high=50, integer=True)
        check_setting(s, "ipopt_max_iter", low=1, high=100_000, integer=True)
        check_setting(s, "tol", low=1e-14, high=1e-2)
        check_setting(s, "print_level", low=0, high=12, integer=True)

    # -- the pieces -------------------------------------------------------------------
    def _dp(self, problem):
        from .dp import DynamicProgramming

        st = self._settings
        return DynamicProgramming(soc_points=st["dp_soc_points"], control_points=st["dp_control_points"],
                                  decide_gear=False)._solve(problem)  # one continuous control: the engine power

    def powertrain(self, problem):
        """The powertrain the fits sample: the vehicle's, except that the power split picks
        its least-fuel engine speed among ``speed_candidates`` speeds (the backward model's
        25 make the fuel a saw-tooth in the engine power, which a smooth NLP cannot use);
        the chosen speeds are passed to the exact model as the control
        ``engine_speed_rad_s``, so the exact evaluation reproduces them."""
        pt = problem.vehicle.powertrain
        return pt.with_speed_candidates(self._settings["speed_candidates"])

    @staticmethod
    def exact_controls(problem, pt, name, u) -> dict:
        """Controls for the exact backward model that reproduce ``pt`` at ``u`` (the power
        split's engine speed added, see :meth:`powertrain`)."""
        controls = {name: np.asarray(u, float)}
        if pt is not problem.vehicle.powertrain:
            controls["engine_speed_rad_s"] = np.asarray(pt.evaluate(problem.demand.steps, controls).engine_speed_rad_s)
        return controls

    def fits(self, problem, dp_controls: dict | None = None):
        """``(BatteryFit, PowertrainFit, name, u_dp, traj)`` for ``problem``: the fits, the
        control's name and DP's values, and DP's controls evaluated on the exact model
        (DP solved if its controls are not given)."""
        from models.backward import evaluate_trajectory

        if dp_controls is None:
            plan = self._dp(problem)
            if plan.controls is None:
                raise ValueError(f"ocp: the DP that fixes the engine pattern found no solution: {plan.message}")
            dp_controls = plan.controls
        (name, u_dp), = dp_controls.items()
        u_dp = np.asarray(u_dp, float)
        pt = self.powertrain(problem)
        traj = evaluate_trajectory(problem.vehicle, problem.demand, self.exact_controls(problem, pt, name, u_dp),
                                   problem.soc_init)
        on = np.asarray(traj.operation.engine_on, bool)
        ptf = PowertrainFit(problem, pt, name, u_dp, on, self._settings["fit_points"])
        return BatteryFit(problem.vehicle.battery), ptf, name, u_dp, traj

    def fit_report(self, problem) -> pd.DataFrame:
        """RMS and largest error of every fit against the exact model (units in ``unit``)."""
        if not problem.has_battery:
            return pd.DataFrame()
        bf, ptf, *_ = self.fits(problem)
        return pd.DataFrame(bf.report() + ptf.report(problem.vehicle))

    # -- the NLP ----------------------------------------------------------------------
    def transcription(self, problem, dp_controls: dict | None = None) -> Transcription:
        """The NLP of ``problem`` (DP run for the engine pattern unless its controls are
        given), ready to solve for any final-SOC window (:class:`Transcription`)."""
        bf, ptf, name, u_dp, traj = self.fits(problem, dp_controls)
        st = self._settings
        opts = {"ipopt.print_level": st["print_level"], "print_time": False, "ipopt.max_iter": st["ipopt_max_iter"],
                "ipopt.tol": st["tol"], "ipopt.sb": "yes", "ipopt.mu_init": 1e-4, "ipopt.bound_push": 1e-6,
                "ipopt.bound_frac": 1e-6}
        return Transcription(problem, bf, ptf, traj, name, u_dp, opts)

    def _solve(self, problem) -> Plan:
        if not problem.has_battery:  # nothing to control: the conventional car
            table = problem.table(2)
            return Plan(controls={k: v[np.zeros(problem.n_steps, int)] for k, v in table.controls.items()},
                        policy=functools.partial(_ecms_policy, problem, None))
        t0 = time.perf_counter()
        plan = self._dp(problem)
        if plan.controls is None:
            return Plan(None, status="no_solution", message=f"the DP that fixes the engine pattern found no solution: "
                                                             f"{plan.message}")
        tr = self.transcription(problem, plan.controls)
        t_setup = time.perf_counter() - t0
        lo, hi = problem.final_window
        # the cheapest end is the window's bottom (where DP ends too); the NLP aims a little above
        # it, and its SOC changes are corrected by the exact model's after each solve
        # (Transcription.soc_correction) until the exact end is inside the window, near the aim
        aim, close = lo + 0.002 * (hi - lo), 0.02 * (hi - lo)
        corr, iters, solves, best, sol = None, 0, 0, None, None
        t1 = time.perf_counter()
        for _ in range(self._settings["soc_iterations"]):
            sol = tr.solve((aim, hi), start=sol, soc_correction=corr)
            solves += 1
            iters += sol.iterations
            if not sol.success:
                break
            controls, exact = tr.evaluate(sol)
            inside = lo - 1e-12 <= exact.soc[-1] <= hi + 1e-12
            # keep the least fuel inside the window (or, while none is inside, the latest)
            if best is None or (inside and (not best[3] or exact.fuel_g < best[2].fuel_g)) or not best[3]:
                best = (sol, controls, exact, inside)
            if inside and abs(exact.soc[-1] - sol.soc[-1]) <= close:
                break
            corr = tr.soc_correction(sol, exact)
        t_nlp = time.perf_counter() - t1
        if best is None:
            return Plan(None, status="no_solution", message=f"IPOPT: {sol.status} after {iters} iterations")
        good, controls, exact, _ = best
        engine = problem.vehicle.engine
        steps = problem.demand.steps
        info = {"nlp_fuel_g": good.fuel_g + _starts(exact.operation.engine_on) * engine.start_fuel_g,
                "ipopt_status": good.status, "ipopt_iterations": iters, "nlp_solves": solves, "nlp_time_s": t_nlp,
                "setup_time_s": t_setup,
                "dp_fuel_g": tr.traj.fuel_g + _starts(tr.traj.operation.engine_on) * engine.start_fuel_g,
                "free_intervals": int(tr.ptf.index.size),
                "equivalence_factor": float(np.sum(good.equivalence_factor * steps.dt_s) / np.sum(steps.dt_s)),
                "costate_final_g_per_soc": float(good.costate[-1])}
        msg = "" if good.status == "Solve_Succeeded" else f"IPOPT: {good.status}"
        s_mean = info["equivalence_factor"]
        return Plan(controls=controls, message=msg, info=info,
                    columns={"costate [g/SOC]": good.costate, "equivalence_factor [-]": good.equivalence_factor},
                    policy=functools.partial(_ecms_policy, problem, s_mean))

    def controller(self, problem):
        """A causal policy from the OCP: ECMS at the OCP's mean equivalence factor (the
        Pontryagin link, module docstring), tracking its own planned SOC trajectory
        (:meth:`ems.ECMS.controller`)."""
        return self.solve(problem).controller()


def _ecms_policy(problem, equivalence_factor):
    """The OCP's causal policy: ECMS at its mean equivalence factor (module docstring)."""
    return ECMS(equivalence_factor=equivalence_factor).controller(problem)


@dataclass(frozen=True)
class NlpSolution:
    """One IPOPT solve of a :class:`Transcription`.

    ``fuel_g`` the NLP's objective (on the fits, without start fuel) [g]; ``x`` the
    normalised controls of the fitted intervals, ``soc`` (``N + 1`` values), ``current_A``;
    ``costate`` ``lambda_{k+1} = -nu_k`` per interval [g per unit SOC]; ``equivalence_factor``
    ``s_k = -lambda LHV / (3600 Q V_oc(SOC_k))`` [-]; IPOPT's ``status``, ``success``,
    ``iterations``; ``lam_g`` all multipliers (for a warm start); ``w`` all variables
    (normalised controls, the epigraph variables of fuel [g/s] and bus power [kW], SOC,
    current / 100 A); ``soc_correction`` the one it was solved with."""

    fuel_g: float
    x: np.ndarray
    soc: np.ndarray
    current_A: np.ndarray
    costate: np.ndarray
    equivalence_factor: np.ndarray
    status: str
    success: bool
    iterations: int
    lam_g: np.ndarray
    w: np.ndarray
    soc_correction: np.ndarray


class Transcription:
    """The NLP of one problem (module docstring): fits and DP's engine pattern fixed, the
    final-SOC window free to choose per solve (:meth:`solve`)."""

    def __init__(self, problem, bf: BatteryFit, ptf: PowertrainFit, traj, name: str, u_dp, options: dict):
        import casadi as ca

        self.problem, self.bf, self.ptf, self.traj, self.name = problem, bf, ptf, traj, name
        self.u_dp = np.asarray(u_dp, float)
        n = problem.n_steps
        dt = np.asarray(problem.demand.steps.dt_s, float)
        op = traj.operation
        b = problem.vehicle.battery
        k = ptf.index
        self.n, self.nf = n, k.size
        # the other intervals keep DP's control: their exact fuel and bus power are constants
        fuel_fixed = np.asarray(op.fuel_rate_g_s, float) * dt
        bus_fixed = np.asarray(op.bus_power_W, float).copy()
        fuel_fixed[k] = 0.0
        # a fitted interval keeps the start energy the fixed engine pattern books there
        bus_fixed[k] = np.asarray(op.engine_start_loss_W, float)[k]
        nf = self.nf
        x = ca.SX.sym("x", nf)         # normalised control of the fitted intervals, in [0, 1]
        tf = ca.SX.sym("tf", nf)       # epigraph of the fuel fits' convex parts [g/s]
        tb = ca.SX.sym("tb", nf)       # epigraph of the bus-power fits' convex parts [kW]
        soc = ca.SX.sym("soc", n + 1)
        cur = ca.SX.sym("i", n)        # battery current / 100 A
        bus_fit = 1e3 * tb + ptf.bus.concave_part(x, ca) if nf else 0
        bus = ca.DM(bus_fixed) + (ca.mtimes(ca.DM(np.eye(n)[:, k]), bus_fit) if nf else 0)
        i_a = 100.0 * cur
        v, r, eta = bf.parts(soc[:-1], i_a, ca.tanh)
        r_d = 0.5 * bf.ocv_slope(soc[:-1]) * ca.DM(dt) / bf.q_As  # the OCV's change within the step
        corr = ca.SX.sym("corr", n)    # per-interval SOC correction (the exact model's, see solve)
        g_dyn = soc[1:] - soc[:-1] + (eta * i_a + bf.leak_A) * ca.DM(dt) / bf.q_As - corr  # charge balance (co-state)
        v_e, r_e = v - r_d * bf.leak_A, r + eta * r_d  # what the current meets (physics.battery.step_tables)
        g_pow = (v_e * i_a - r_e * i_a * i_a - bus) / 1e3               # Rint power balance [kW]
        g = [g_dyn, g_pow]
        if nf:  # t_i >= a_il + b_il x_i for every piece l of the convex parts (>= 0)
            for t, fit, scale in ((tf, ptf.fuel, 1.0), (tb, ptf.bus, 1e3)):
                row, a, slope = fit.lines()
                g.append(t[row.tolist()] - (ca.DM(slope / scale) * x[row.tolist()] + ca.DM(a / scale)))
        u_term = v_e - r_e * i_a  # terminal voltage window (>= 0, in 100 V), where the data give one
        if np.isfinite(b.max_voltage_V):
            g.append((b.max_voltage_V - bf.voltage_margin - u_term) / 100.0)
        if b.min_voltage_V > 0:
            g.append((u_term - b.min_voltage_V - bf.voltage_margin) / 100.0)
        self.n_epigraph = sum(int(gi.shape[0]) for gi in g[2:])  # the rows >= 0 (after the two balances)
        f = (ca.sum1((tf + ptf.fuel.concave_part(x, ca)) * ca.DM(dt[k])) if nf else 0) + float(np.sum(fuel_fixed))
        self.solver = ca.nlpsol("ocp", "ipopt", {"x": ca.vertcat(x, tf, tb, soc, cur), "p": corr, "f": f,
                                                    "g": ca.vertcat(*g)},
                                options)
        x0 = ptf.normalised(self.u_dp[k])
        self.w0 = np.concatenate([x0, ptf.fuel.convex_part(x0), ptf.bus.convex_part(x0) / 1e3, traj.soc,
                                  np.asarray(op.battery_current_A, float) / 100])
        lo_soc, hi_soc = np.full(n + 1, b.soc_min), np.full(n + 1, b.soc_max)
        lo_soc[0] = hi_soc[0] = problem.soc_init
        free = np.full(2 * nf, np.inf)
        self.lbx = np.concatenate([np.zeros(nf), -free, lo_soc, np.full(n, -b.max_charge_current_A / 100.0)])
        self.ubx = np.concatenate([np.ones(nf), free, hi_soc, np.full(n, b.max_discharge_current_A / 100.0)])
        self.ubg = np.concatenate([np.zeros(2 * n), np.full(self.n_epigraph, np.inf)])
        self.i_soc = 3 * nf  # where SOC starts in the variables

    def solve(self, final_window, start: NlpSolution | None = None, soc_correction=None) -> NlpSolution:
        """Solve with ``SOC_N`` in ``final_window`` (lo, hi), warm-started from ``start`` or
        from DP; ``soc_correction`` (``n`` values, default 0) is added to each interval's SOC
        change (:meth:`soc_correction`)."""
        nf, n, i0 = self.nf, self.n, self.i_soc
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[i0 + n], ubx[i0 + n] = final_window
        corr = np.zeros(n) if soc_correction is None else np.asarray(soc_correction, float)
        kw = dict(x0=self.w0 if start is None else start.w, lbx=lbx, ubx=ubx, lbg=0.0, ubg=self.ubg, p=corr)
        if start is not None:
            kw["lam_g0"] = start.lam_g
        sol = self.solver(**kw)
        st = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        soc = w[i0:i0 + n + 1]
        lam = -lam_g[:n]  # lambda_{k+1} = dJ*/dSOC_{k+1} = -nu_k, held over interval k
        s = -lam * self.problem.vehicle.engine.lhv_J_per_g / (self.bf.q_As * self.bf.ocv(soc[:-1]))
        return NlpSolution(fuel_g=float(sol["f"]), x=w[:nf], soc=soc, current_A=100.0 * w[i0 + n + 1:], costate=lam,
                           equivalence_factor=s, status=st["return_status"], success=bool(st["success"]),
                           iterations=int(st["iter_count"]), lam_g=lam_g, w=w, soc_correction=corr)

    @staticmethod
    def soc_correction(sol: NlpSolution, exact) -> np.ndarray:
        """The correction that makes the NLP's SOC changes those of the exact model at
        ``sol`` (``exact`` its :meth:`evaluate` trajectory): the fits' error per interval
        (battery polynomials, charge/discharge blend, powertrain fits) taken out."""
        return sol.soc_correction + np.diff(np.asarray(exact.soc, float)) - np.diff(sol.soc)

    def evaluate(self, sol: NlpSolution):
        """``(controls, trajectory)``: the solution's controls for the exact backward model
        (repaired where a limit is touched between samples) and their exact evaluation."""
        from models.backward import evaluate_trajectory

        u = self.u_dp.copy()
        k = self.ptf.index
        u[k] = self.ptf.repair(self.problem, self.name, self.ptf.control(sol.x), self.u_dp[k])
        controls = OptimalControl.exact_controls(self.problem, self.ptf.pt, self.name, u)
        if self.ptf.speed is not None:  # the fits' engine speeds (PowertrainFit.engine_speed)
            w = controls["engine_speed_rad_s"]  # (an interval the repair turned off keeps its unfuelled speed)
            w[k] = np.where(u[k] > 0, self.ptf.engine_speed(u[k]), w[k])
        return controls, evaluate_trajectory(self.problem.vehicle, self.problem.demand, controls, self.problem.soc_init)


def _starts(on) -> int:
    """Engine starts of an on/off sequence (off before the cycle)."""
    on = np.asarray(on, bool)
    return int(np.count_nonzero(on & ~np.concatenate([[False], on[:-1]])))
