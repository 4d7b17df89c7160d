"""Thermostat (on/off) SOC controller: the engine charges at a fixed working point between
two SOC thresholds (thesis sections 4.1.1 and 5.2).

The rule
--------
Hysteresis on the state of charge ``s_k`` at the start of step ``k`` (``h`` = the
thermostat's engine request)::

    h_k = True        if s_k < soc_on
    h_k = False       if s_k > soc_off
    h_k = h_{k-1}     otherwise                 (h_{-1} = False: the engine starts off)

    P_k = P_wp  if h_k  else 0                  (0 = engine off, unfuelled)

``P`` is the engine power control of the topology: the series HEV's genset electrical output
``genset_power_W`` (engine on the genset optimal operating line), the CVT parallel HEV's and
the Prius's engine brake power ``engine_power_W`` (engine on its optimal operating line
through the CVT / planetary), the Insight's engine brake power at the speed its prescribed
gear gives. The battery (terminal power ``P_bus``, > 0 discharging) covers the difference
between the demand and the engine: it is charged when ``P_wp`` exceeds the demand.

Braking. Series HEV: the genset is decoupled from the wheels, so it keeps running through
braking while ``h`` says on (no stop and restart per deceleration; regenerated and genset
power both go to the battery, the genset power is lowered where the battery cannot take
both). CVT parallel, Insight and Prius: on every braking step (wheel power < 0) the engine
is unfuelled (fuel cut-off: a fuelled engine would have to push its power through the motor
against the brakes) and the motor regenerates; ``h`` is kept, and the engine returns to the
working point when the wheels ask for traction again (mode ``"brake_off"``).

Feasibility (causal, every step). The request is checked on the backward model of the
step at the current SOC: every component limit, the battery's power and current limits and
its SOC window (``soc_min <= s_{k+1} <= soc_max``). Where it fails, the feasible candidate
whose power is nearest to the request is used instead (candidates: the topology's control
grid of ``control_points`` values from 0 to the largest engine / genset power, plus the
working point):

* request off, infeasible (the electric path alone cannot meet the demand: battery power or
  current limit, motor limit, or the SOC would leave the window): the least engine power
  of the grid that makes the step feasible, mode ``"forced"``;
* request on, infeasible (the battery cannot take the surplus, MG1 cannot hold the engine
  at standstill, or the demand exceeds the working point plus the battery): the feasible
  power nearest to ``P_wp``, mode ``"limited"``;
* nothing feasible: the candidate with the least battery-limit violation, mode ``"infeasible"``
  (the result then reports the violation).

Defaults per vehicle (``soc_on`` / ``soc_off`` = None). The thesis switched at 20 % / 80 %
for the series HEV, but that is exactly its battery window [0.2, 0.8] here: a threshold on
the window's edge would only act once the SOC has already left it. The defaults therefore
sit a quarter of the window inside each edge::

    soc_on  = soc_min + 0.25 (soc_max - soc_min)
    soc_off = soc_max - 0.25 (soc_max - soc_min)

series_hev and insight [0.2, 0.8]: 0.35 / 0.65; parallel_hev and prius [0.4, 0.8]:
0.50 / 0.70. The quarter-window margin below ``soc_on`` absorbs the demand above the
working point while the engine runs (EUDC at 120 km/h), the margin above ``soc_off``
takes regenerated energy. Explicit values must lie inside the vehicle's window
(:class:`ems.SettingsError` otherwise, raised when solving, since the window belongs to the
vehicle).

Working point.

* ``"best_efficiency"`` (default): the brake power of the engine's highest efficiency
  ``eta = P / (mdot_f LHV)`` on its optimal operating line (:func:`best_efficiency_power`;
  FC_PRIUS_JPN: 21.3 kW at about 2230 rpm, 91 N m, eta = 0.394, 21.1 kW for the Prius
  whose engine speed starts at 1200 rpm; FC_INSIGHT: 14.0 kW; both curves are flat, within
  about 1.5 % from 15 to 35 kW). For the series HEV that brake power is converted to the
  genset electrical output whose least-fuel point (engine and generator together) has that
  brake power (17.0 kW). The Insight's engine speed is the one its gear gives (its
  ``info`` speed, torque and efficiency of the working point are NaN).
* ``(speed_rpm, torque_Nm)``: an explicit engine point. Series HEV: applied as that engine
  speed and torque (controls ``engine_speed_rad_s``, ``engine_torque_Nm``; the grid
  candidates are the genset optimal line's points). Parallel and power split: their engine
  speed is set by the CVT / planetary, so the point is applied as its power ``T w``.
  Every vehicle: the point must lie within the engine's speed range and below its
  full-load torque (and, for the series HEV, within the generator's limits).
* ``working_power_W``: an engine brake power instead (series: converted to genset output as
  above).

**The thesis point** (105 N m at 1250 rpm, section 5.1) lies above the full-load torque of
FC_PRIUS_JPN at 1250 rpm (82.0 N m): the thesis's mean-value engine model allowed it, the
ADVISOR map used here does not (the backward model flags ``engine_torque``). By default
solving with it raises :class:`ems.SettingsError` naming the full-load torque at that
speed; with ``clip_working_point=True`` the torque is clipped to the full-load torque
(82.0 N m at 1250 rpm, 7.9 kW genset output), ``info["working_point_clipped"]`` is True
and the result's message says so.

Conventional car: no battery and no controls, nothing to decide (mode ``"engine"``).

Columns: ``mode_rule`` (``"off"``, ``"on"``, ``"brake_off"``, ``"forced"``, ``"limited"``,
``"infeasible"``), ``mode_requested`` (the rule before the feasibility check) and
``thermostat_state [-]`` (``h_k``). Info: thresholds, working point, step counts.

Examples
--------
>>> import ems
>>> from ems.thermostat import Thermostat
>>> res = Thermostat().solve(ems.Problem(vehicle="series_hev", cycle="ECE", soc_init=0.352))
>>> res.success, res.info["soc_on [-]"], res.info["soc_off [-]"]
(True, 0.35, 0.65)
>>> import numpy as np
>>> h = res.columns["thermostat_state [-]"]          # on below 0.35, off again above 0.65
>>> k_on, k_off = np.flatnonzero(np.diff(h.astype(int))) + 1
>>> bool(res.soc[k_on] < 0.35), bool(res.soc[k_off] > 0.65), res.engine_starts
(True, True, 1)
"""
from __future__ import annotations

import abc

from dataclasses import dataclass, fields

import numpy as np

from models.components.engine import RPM
from models.physics.point import O_BUS, O_FLAGS
from models.topologies.base import StepDemand

from .errors import SettingsError
from .registry import register
from .base import Plan, Strategy, check_setting

#: Fraction of the battery's SOC window kept between each window edge and the default thresholds.
DEFAULT_SOC_INSET = 0.25


# ---------------------------------------------------------------------------------------
# shared machinery of the rule-based strategies (thermostat.py and rules.py)
# ---------------------------------------------------------------------------------------
@dataclass
class _Candidates:
    """Candidate controls of a run of steps, evaluated on the SOC-independent backward model.

    ``power``, ``bus_W`` and ``infeasible`` are ``(n_steps, n_candidates)``: the candidate's
    power [W] (genset electrical output for the series HEV, engine brake power otherwise),
    the battery terminal power [W] (> 0 discharging) and the powertrain flags. The first
    ``n_grid`` columns are the control grid (column 0: engine off); ``columns`` names the
    strategy's own columns; ``controls`` holds each control's value per candidate; ``extra``
    per-step figures of the strategy (e.g. the engine-alone power); ``steps`` the steps.
    """

    power: np.ndarray
    bus_W: np.ndarray
    infeasible: np.ndarray
    controls: dict
    n_grid: int
    columns: dict
    extra: dict
    steps: StepDemand | None = None

    def step(self, i) -> StepDemand:
        """Step ``i`` as a run of one step."""
        return StepDemand(**{f.name: np.asarray(getattr(self.steps, f.name))[i:i + 1] for f in fields(StepDemand)})


def _as_steps(demand) -> StepDemand:
    """One interval (0-d fields) as a run of one step (1-d fields)."""
    return StepDemand(**{f.name: np.atleast_1d(np.asarray(getattr(demand, f.name))) for f in fields(StepDemand)})


def _soc_band(battery, lo_name, lo, hi_name, hi, lo_default, hi_default):
    """Resolve two SOC thresholds (None = default) and check them against the window."""
    if battery is None:
        return None, None
    w_lo, w_hi = battery.soc_min, battery.soc_max
    lo = round(float(lo_default if lo is None else lo), 12)
    hi = round(float(hi_default if hi is None else hi), 12)
    for name, v in ((lo_name, lo), (hi_name, hi)):
        if not w_lo <= v <= w_hi:
            raise SettingsError(f"setting {name} = {v!r} lies outside the SOC window [{w_lo}, {w_hi}] of battery "
                                f"{battery.name}")
    if not lo < hi:
        raise SettingsError(f"setting {lo_name} = {lo!r} must be below {hi_name} = {hi!r}")
    return lo, hi


class _Policy(abc.ABC):
    """Causal step policy shared by the rule-based strategies.

    Subclasses implement :meth:`request` (the rule: desired candidate and mode, updating the
    rule's own state), and may add candidate columns (:meth:`special_columns`), map grid
    columns to other controls (:meth:`grid_controls`) and override :meth:`override_mode`.
    The same :meth:`decide` serves ``_solve`` (candidates precomputed for the whole cycle)
    and the controller (candidates of the interval it is given, or the precomputed row when
    the interval is one of the problem's).
    """

    columns_names: tuple = ()

    def __init__(self, problem, settings):
        self.problem = problem
        self.vehicle = problem.vehicle
        self.pt = self.vehicle.powertrain
        self.engine = self.vehicle.engine
        self.battery = self.vehicle.battery
        self.s = dict(settings)
        self.series = self.pt.kind == "series"
        self.control_name = "genset_power_W" if self.series else "engine_power_W"
        self.control_points = int(self.s["control_points"])
        self.grid = np.asarray(self.pt.control_grid(self.control_points)[self.control_name], dtype=float)
        self.control_keys = (self.control_name,)
        self.message = ""
        self._fast = None
        self._times = None
        self.by_row = True  # one step's grid by Powertrain.row / point (False: Powertrain.evaluate)
        self.setup()

    # -- to override ---------------------------------------------------------------------
    def setup(self):
        """Resolve the vehicle-dependent settings (raise SettingsError where impossible)."""

    @abc.abstractmethod
    def request(self, c, i, soc, speed, wheel_power):
        """The rule: ``(power, column or None, mode)``; None = an off-grid power."""

    def special_columns(self, steps, power, bus, infeasible, extra) -> dict:
        """Extra candidates ``{label: {control: value or (n,) array}}`` of the steps, given the
        grid part (``(n, n_grid)`` arrays); per-step figures go into ``extra``."""
        return {}

    def grid_controls(self) -> dict:
        """Control values of the grid columns (``{name: (n_grid,) array}``)."""
        return {self.control_name: self.grid}

    def column_power(self, controls: dict, op) -> np.ndarray:
        """The candidate power [W] of an evaluated special column."""
        return np.asarray(controls[self.control_name], dtype=float)

    def override_mode(self, mode, power):
        """Mode of a step whose request was infeasible: ``"forced"`` (engine on though the
        rule asked for it off) or ``"limited"`` (another engine power than the rule's)."""
        return "limited" if power > 0 else "forced"

    def state_columns(self) -> dict:
        return {}

    def info(self) -> dict:
        return {}

    # -- candidates ----------------------------------------------------------------------
    def candidates(self, steps, table=None) -> _Candidates:
        """Candidates of every step of ``steps`` (1-d fields); ``table`` an
        :class:`ems.table.ControlTable` of the same grid to reuse."""
        pt, grid = self.pt, self.grid
        n, m = int(np.size(steps.time_s)), grid.size
        rows = self._compiled_row(steps) if table is None else None
        if table is not None:
            bus, inf = np.asarray(table.bus_power_W), np.asarray(table.infeasible)
        elif rows is not None:
            bus, inf = rows[None, :, O_BUS], rows[None, :, O_FLAGS].astype(np.int64)
        else:
            s2 = StepDemand(**{f.name: np.asarray(getattr(steps, f.name))[:, None] for f in fields(StepDemand)})
            op = pt.evaluate(s2, {self.control_name: grid[None, :]})
            bus = np.broadcast_to(op.bus_power_W, (n, m))
            inf = np.broadcast_to(op.infeasible, (n, m))
        power = np.broadcast_to(grid, (n, m))
        extra = {}
        specials = self.special_columns(steps, power, bus, inf, extra)
        cols = {}
        p_cols, b_cols, f_cols = [power], [bus], [inf]
        ctrl_cols = {k: [np.broadcast_to(np.asarray(v, dtype=float), (n, m))] for k, v in self.grid_controls().items()}
        for j, (label, ctrl) in enumerate(specials.items()):
            ctrl = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in ctrl.items()}
            op = self.evaluate(steps, {k: np.array(v) for k, v in ctrl.items()})
            cols[label] = m + j
            p_cols.append(np.broadcast_to(self.column_power(ctrl, op), (n,))[:, None])
            b_cols.append(np.broadcast_to(np.asarray(op.bus_power_W, dtype=float), (n,))[:, None])
            f_cols.append(np.broadcast_to(np.asarray(op.infeasible), (n,)).astype(np.int64)[:, None])
            for k in ctrl_cols:
                ctrl_cols[k].append(ctrl[k][:, None])
        return _Candidates(power=np.hstack(p_cols), bus_W=np.hstack(b_cols), infeasible=np.hstack(f_cols),
                           controls={k: np.hstack(v) for k, v in ctrl_cols.items()}, n_grid=m, columns=cols,
                           extra=extra, steps=steps)

    def _one_step(self, steps):
        """The step's ``(wheel speed, wheel torque, gear)`` where ``steps`` is one step and the
        grid is the powertrain's engine or genset power (then :meth:`Powertrain.point` and
        :meth:`Powertrain.row` evaluate it without the array overhead: the forward model calls
        the policy once a second), else None."""
        if not self.by_row or np.size(steps.time_s) != 1 or self.pt.power_control != self.control_name:
            return None
        g = np.ravel(np.asarray(steps.gear))
        return (float(np.ravel(steps.wheel_speed_rad_s)[0]), float(np.ravel(steps.wheel_torque_Nm)[0]),
                int(g[0]) if g.size else -1)

    def _compiled_row(self, steps):
        """The grid at one step by :meth:`Powertrain.row`, or None (:meth:`_one_step`)."""
        at = self._one_step(steps)
        return None if at is None else self.pt.row(*at, np.ascontiguousarray(self.grid, dtype=float))

    def evaluate(self, steps, controls):
        """``Powertrain.evaluate(steps, controls)``; at one step with the engine / genset power
        alone by :meth:`Powertrain.point` (:meth:`_one_step`)."""
        at = self._one_step(steps) if set(controls) == {self.control_name} else None
        if at is None:
            return self.pt.evaluate(steps, controls)
        return self.pt.point(*at, {self.control_name: float(np.ravel(controls[self.control_name])[0])})

    def fast(self) -> _Candidates:
        """Candidates over the problem's cycle (built once, on the problem's cached table)."""
        if self._fast is None:
            self._fast = self.candidates(self.problem.demand.steps, self.problem.table(self.control_points))
        return self._fast

    def _match(self, demand):
        """Index of the problem's step equal to ``demand``, else None."""
        steps = self.problem.demand.steps
        if self._times is None:
            self._times = {float(t): k for k, t in enumerate(np.asarray(steps.time_s))}
        if np.ndim(demand.time_s) != 0:
            return None
        k = self._times.get(float(demand.time_s))
        if k is None:
            return None
        for f in fields(StepDemand):
            if not np.array_equal(np.asarray(getattr(demand, f.name)), np.asarray(getattr(steps, f.name))[k]):
                return None
        return k

    # -- the decision ----------------------------------------------------------------------
    def _battery(self, soc, bus, dt):
        """Battery feasibility (power, current, SOC window) and next SOC of bus powers."""
        if self.battery is None:
            return np.ones(np.shape(bus), dtype=bool), np.full(np.shape(bus), soc)
        b = self.battery.step(soc, bus, dt)
        return ~(b.power_infeasible | b.current_infeasible | b.soc_infeasible), b.soc_next

    def _controls_of(self, c, i, j) -> dict:
        return {k: float(v[i, j]) for k, v in c.controls.items()}

    def decide(self, c, i, soc, dt, speed, wheel_power):
        """Controls, SOC at the end of the step, mode and requested mode of step ``i`` of ``c``."""
        p_des, col, mode = self.request(c, i, soc, speed, wheel_power)
        row_p, row_b, row_f = c.power[i], c.bus_W[i], c.infeasible[i]
        bat_ok, soc_next = self._battery(soc, row_b, dt)
        ok = (row_f == 0) & bat_ok
        if col is not None:
            if ok[col]:
                return self._controls_of(c, i, col), float(soc_next[col]), mode, mode
            target = float(row_p[col])
        else:  # off-grid power (series): bus power is linear in the genset output between grid points
            g = c.n_grid
            bus = float(np.interp(p_des, row_p[:g], row_b[:g]))
            j = int(np.clip(np.searchsorted(row_p[:g], p_des), 1, g - 1))
            one_ok, one_next = self._battery(soc, bus, dt)
            # the point itself within the limits too: between two operating-line points on full
            # load the interpolated speed can ask a little more than the full-load torque
            if (row_f[j - 1] | row_f[j]) == 0 and bool(one_ok) and (
                    c.steps is None or int(np.ravel(self.evaluate(c.step(i), {self.control_name: np.array([p_des])})
                                                    .infeasible)[0]) == 0):
                return {self.control_name: float(p_des)}, float(one_next), mode, mode
            target = float(p_des)
        if ok.any():
            idx = np.flatnonzero(ok)
            j = int(idx[np.lexsort((row_p[idx], np.abs(row_p[idx] - target)))[0]])
            return self._controls_of(c, i, j), float(soc_next[j]), self.override_mode(mode, target), mode
        mech = np.flatnonzero(row_f == 0)
        if mech.size and self.battery is not None:
            hi = float(self.battery.max_discharge_power(soc))
            lo = float(self.battery.max_charge_power(soc))
            viol = np.maximum(row_b[mech] - hi, 0.0) + np.maximum(lo - row_b[mech], 0.0)
            j = int(mech[np.argmin(viol)])
        elif col is not None:
            j = col
        else:
            j = int(np.argmin(np.abs(row_p[:c.n_grid] - target)))
        nxt = float(soc_next[j]) if np.isfinite(soc_next[j]) else soc
        return self._controls_of(c, i, j), nxt, "infeasible", mode

    # -- causal policy -------------------------------------------------------------------
    def __call__(self, t, state, demand):
        k = self._match(demand)
        if k is not None:
            c, i = self.fast(), k
        else:
            c, i = self.candidates(_as_steps(demand)), 0
        u, _, mode, _ = self.decide(c, i, float(state["soc"]), float(np.asarray(demand.dt_s)),
                                    float(np.asarray(demand.speed_mps)), float(np.asarray(demand.wheel_power_W)))
        self.last_mode = mode
        return u

    def run(self) -> Plan:
        """Run the policy over the problem's cycle on the backward model (exact SOC)."""
        c = self.fast()
        steps = self.problem.demand.steps
        dt = np.asarray(steps.dt_s, dtype=float)
        v = np.asarray(steps.speed_mps, dtype=float)
        pw = np.asarray(steps.wheel_power_W, dtype=float)
        n = dt.size
        ctrl = {k: np.empty(n) for k in c.controls}
        modes = np.empty(n, dtype=object)
        requested = np.empty(n, dtype=object)
        states = {}
        soc = self.problem.soc_init
        for k in range(n):
            u, soc_next, modes[k], requested[k] = self.decide(c, k, soc, dt[k], v[k], pw[k])
            for name, val in u.items():
                ctrl[name][k] = val
            for name, val in self.state_columns().items():
                states.setdefault(name, np.empty(n, dtype=type(val)))[k] = val
            soc = soc_next
        columns = {"mode_rule": modes, "mode_requested": requested, **states, **self.extra_columns(c)}
        info = {"control_points": self.control_points, **self.info()}
        for name in ("forced", "limited", "infeasible"):
            info[f"steps_{name} [-]"] = int(np.count_nonzero(modes == name))
        return Plan(controls=ctrl, columns=columns, info=info, message=self.message)

    def extra_columns(self, c) -> dict:
        return {}


class _ConventionalPolicy:
    """The conventional car has no controls: nothing to decide."""

    def __call__(self, t, state, demand):
        return {}


class _RuleStrategy(Strategy):
    """A strategy whose ``_solve`` runs its own causal policy on the backward model. It
    does not steer to the problem's final SOC (its SOC hysteresis decides where the battery
    ends): ``targets_final_soc = False``."""

    _policy_class = _Policy
    targets_final_soc = False

    def _policy(self, problem):
        if problem.vehicle.powertrain.kind == "conventional":
            return None
        return self._policy_class(problem, self._settings)

    def _solve(self, problem) -> Plan:
        pol = self._policy(problem)
        if pol is None:
            n = problem.n_steps
            return Plan(controls={}, columns={"mode_rule": np.full(n, "engine", dtype=object)},
                        info={"note": "conventional car: no battery and no controls, nothing to decide"})
        return pol.run()

    def controller(self, problem):
        """Causal policy ``u = policy(t, state, demand)``: ``state["soc"]`` [-] is read;
        the rule's own state (hysteresis) lives in the policy, so make one policy per run
        and call it once per interval, in time order. Intervals equal to the problem's use
        its precomputed candidates; any other interval is evaluated on the spot."""
        pol = self._policy(problem)
        return _ConventionalPolicy() if pol is None else pol


def _check_soc_pair(s, lo, hi):
    check_setting(s, lo, 0.0, 1.0)
    check_setting(s, hi, 0.0, 1.0)
    if s[lo] is not None and s[hi] is not None and not s[lo] < s[hi]:
        raise SettingsError(f"setting {lo} = {s[lo]!r} must be below {hi} = {s[hi]!r}")


def _check_control_points(s):
    check_setting(s, "control_points", 3, 1001, integer=True)
    if s["control_points"] is None:
        raise SettingsError("setting control_points = None must be a whole number between 3 and 1001")


def best_efficiency_power(engine, n: int = 300) -> tuple:
    """Brake power [W] of the engine's highest efficiency on its optimal operating line,
    with that point's speed [rad/s], torque [N m] and efficiency [-]."""
    p, w, t, f = engine.optimal_operating_line(n_power=n, n_speed=n)
    ok = np.isfinite(w) & (p > 0) & (f > 0)
    eta = np.where(ok, p / np.where(ok, f, 1.0) / engine.lhv_J_per_g, -np.inf)
    j = int(np.argmax(eta))
    return float(p[j]), float(w[j]), float(t[j]), float(eta[j])


# ---------------------------------------------------------------------------------------
# the thermostat
# ---------------------------------------------------------------------------------------
class _ThermostatPolicy(_Policy):
    def setup(self):
        s, e, pt = self.s, self.engine, self.pt
        b = self.battery
        width = b.soc_max - b.soc_min
        self.soc_on, self.soc_off = _soc_band(b, "soc_on", s["soc_on"], "soc_off", s["soc_off"],
                                              b.soc_min + DEFAULT_SOC_INSET * width,
                                              b.soc_max - DEFAULT_SOC_INSET * width)
        self.h = False
        self.clipped = False
        self.explicit = None  # (w, T) of an explicit series working point
        wp = s["working_point"]
        if s["working_power_W"] is not None:
            p_e = float(s["working_power_W"])
            self.kind = "power"
        elif isinstance(wp, str):
            p_e, w, t, eta = best_efficiency_power(e)
            self.kind = "best_efficiency"
        else:
            w, t = self._check_point(float(wp[0]) * RPM, float(wp[1]))
            p_e = w * t
            self.kind = "explicit"
        if self.series:
            if self.kind == "explicit":
                self.explicit = (w, t)
                op = pt.evaluate(self.problem.demand[0], {"engine_speed_rad_s": w, "engine_torque_Nm": t})
                self.p_wp = float(-np.asarray(op.generator_electric_power_W))
                # grid candidates as engine points (the genset optimal line's)
                g = pt.evaluate(self.problem.demand[0], {"genset_power_W": self.grid})
                self._grid_w = np.asarray(g.engine_speed_rad_s, dtype=float)
                self._grid_t = np.asarray(g.engine_torque_Nm, dtype=float)
                self.control_keys = ("engine_speed_rad_s", "engine_torque_Nm")
            else:
                self.p_wp = self._genset_power_for_brake(p_e)
        else:
            if not 0 < p_e <= e.max_power_W * (1 + 1e-9):
                raise SettingsError(f"setting working_power_W = {p_e!r} must lie in (0, {e.max_power_W:.1f}] W, the "
                                    f"maximum power of engine {e.name}")
            self.p_wp = p_e
        self.p_engine = p_e
        if self.kind == "explicit":
            self.w_wp, self.t_wp = w, t
        elif pt.kind == "parallel" and not pt.is_cvt:  # manual gearbox: the gear sets the speed
            self.w_wp = self.t_wp = float("nan")
        else:
            p, wl, tl, _ = e.optimal_operating_line(n_power=300, n_speed=300)
            ok = np.isfinite(wl)
            self.w_wp = float(np.interp(p_e, p[ok], wl[ok]))
            self.t_wp = p_e / self.w_wp
        self.eta_wp = float(e.efficiency(self.w_wp, self.t_wp)) if np.isfinite(self.w_wp) else float("nan")

    def _check_point(self, w, t):
        e = self.engine
        wp = self.s["working_point"]
        what = f"setting working_point = {tuple(wp)!r} [rpm, N m]"
        if not e.min_speed_rad_s * (1 - 1e-9) <= w <= e.max_speed_rad_s * (1 + 1e-9):
            raise SettingsError(f"{what}: {wp[0]:g} rpm lies outside the speed range "
                                f"{e.min_speed_rad_s / RPM:.0f}-{e.max_speed_rad_s / RPM:.0f} rpm of engine {e.name}")
        t_max = float(e.max_torque(w))
        if t > t_max + 1e-9:
            if not self.s["clip_working_point"]:
                raise SettingsError(
                    f"{what}: {t:g} N m lies above the full-load torque of engine {e.name} at {wp[0]:g} rpm, "
                    f"{t_max:.1f} N m (the thesis's point, 105 N m at 1250 rpm, exceeds this engine map); use a "
                    f"torque <= {t_max:.1f} N m, working_point='best_efficiency', or clip_working_point=True")
            self.clipped = True
            self.message = (f"working point {t:g} N m at {wp[0]:g} rpm clipped to the full-load torque "
                            f"{t_max:.1f} N m of engine {e.name}")
            t = t_max
        if self.series:
            g = self.vehicle.generator
            bad_s, bad_t = g.limit_violations(w, -t)
            if bool(bad_s) or bool(bad_t):
                raise SettingsError(f"{what}: generator {g.name} cannot hold {t:.1f} N m at {wp[0]:g} rpm "
                                    f"(its limit there is {-float(g.min_torque(w)):.1f} N m)")
        return w, t

    def _genset_power_for_brake(self, p_e):
        """Genset electrical output whose least-fuel point has engine brake power ``p_e``."""
        pl, wl, tl, _ = self.pt.genset_operating_line()
        ok = np.isfinite(wl)
        pl, br = pl[ok], (wl * tl)[ok]
        above = np.flatnonzero(br >= p_e)
        if p_e <= 0 or above.size == 0:
            raise SettingsError(f"setting working_power_W = {p_e!r} must lie in (0, {float(np.max(br)):.1f}] W, the "
                                f"largest engine power on the genset optimal operating line of "
                                f"'{self.vehicle.name}'")
        j = int(above[0])
        if j == 0:
            return float(pl[0])
        return float(np.interp(p_e, br[j - 1:j + 1], pl[j - 1:j + 1]))

    def grid_controls(self):
        if self.explicit is not None:
            return {"engine_speed_rad_s": self._grid_w, "engine_torque_Nm": self._grid_t}
        return {self.control_name: self.grid}

    def special_columns(self, steps, power, bus, infeasible, extra):
        if self.explicit is not None:
            return {"working_point": {"engine_speed_rad_s": self.explicit[0], "engine_torque_Nm": self.explicit[1]}}
        return {"working_point": {self.control_name: self.p_wp}}

    def column_power(self, controls, op):
        if self.explicit is not None:
            return -np.asarray(op.generator_electric_power_W, dtype=float)
        return np.asarray(controls[self.control_name], dtype=float)

    def request(self, c, i, soc, speed, wheel_power):
        if soc < self.soc_on:
            self.h = True
        elif soc > self.soc_off:
            self.h = False
        if not self.h:
            return 0.0, 0, "off"
        if wheel_power < 0 and not self.series:
            return 0.0, 0, "brake_off"
        return self.p_wp, c.columns["working_point"], "on"

    def state_columns(self):
        return {"thermostat_state [-]": self.h}

    def info(self):
        out = {"soc_on [-]": self.soc_on, "soc_off [-]": self.soc_off, "working_point": self.kind,
               "working_point_engine_power [W]": self.p_engine,
               "working_point_engine_speed [rpm]": self.w_wp / RPM, "working_point_engine_torque [N m]": self.t_wp,
               "working_point_engine_efficiency [-]": self.eta_wp, "working_point_clipped": self.clipped,
               "braking_rule": ("genset keeps running while the thermostat says on" if self.series else
                                "engine unfuelled on braking steps (fuel cut-off, regeneration)")}
        if self.series:
            out["working_point_genset_power [W]"] = self.p_wp
        return out


@register
class Thermostat(_RuleStrategy):
    """Thermostat SOC controller (see the module docstring for the rule and its sources).

    Parameters
    ----------
    soc_on, soc_off : float or None
        Engine on below ``soc_on``, off above ``soc_off`` [-]; inside the battery's SOC
        window. None: a quarter of the window inside each edge (series_hev, insight 0.35 /
        0.65; parallel_hev, prius 0.50 / 0.70).
    working_point : "best_efficiency" or (speed_rpm, torque_Nm)
        The engine's fixed point when on. A point above the full-load torque (the thesis's
        105 N m at 1250 rpm) raises :class:`ems.SettingsError` when solving, unless
        ``clip_working_point``.
    working_power_W : float or None
        An engine brake power [W] instead of ``working_point``.
    clip_working_point : bool
        Clip an explicit working point's torque to the full-load torque at its speed (and
        say so in the message and ``info["working_point_clipped"]``) instead of raising.
    control_points : int
        Values of the control grid the feasibility fallback chooses from (0 to the largest
        engine / genset power; default 21, 2.1 kW apart for the Prius engine).
    """

    name = "thermostat"
    defaults = {"soc_on": None, "soc_off": None, "working_point": "best_efficiency", "working_power_W": None,
                "clip_working_point": False, "control_points": 21}
    _policy_class = _ThermostatPolicy

    def _check_settings(self, s):
        _check_soc_pair(s, "soc_on", "soc_off")
        wp = s["working_point"]
        if isinstance(wp, str):
            check_setting(s, "working_point", choices=("best_efficiency",))
        else:
            try:
                pair = tuple(float(x) for x in wp)
            except (TypeError, ValueError):
                pair = ()
            if len(pair) != 2 or not all(np.isfinite(pair)) or min(pair) <= 0:
                raise SettingsError(f"setting working_point = {wp!r} must be 'best_efficiency' or "
                                    f"(speed_rpm, torque_Nm) with both > 0")
            s["working_point"] = pair
            if s["working_power_W"] is not None:
                raise SettingsError(f"settings working_point = {pair!r} and working_power_W = {s['working_power_W']!r} "
                                    f"both fix the working point; give one")
        check_setting(s, "working_power_W")
        if s["working_power_W"] is not None and s["working_power_W"] <= 0:
            raise SettingsError(f"setting working_power_W = {s['working_power_W']!r} must be > 0")
        if not isinstance(s["clip_working_point"], (bool, np.bool_)):
            raise SettingsError(f"setting clip_working_point = {s['clip_working_point']!r} must be True or False")
        _check_control_points(s)


__all__ = ["Thermostat", "best_efficiency_power", "DEFAULT_SOC_INSET"]
