"""Power-split hybrid (Toyota Prius, THS): engine on the planet carrier, generator MG1 on
the sun, motor MG2 and the final drive on the ring of one planetary gear.

Controls
--------
``engine_power_W`` : engine brake power [W], >= 0; 0 = engine unfuelled: the carrier at
    rest and MG1 turning freely at ``w_s = -(Nr/Ns) w_r``, or, where that would overspeed
    MG1, the engine spun by MG1 without fuel at the lowest speed that keeps MG1 in range
    (dragging with its closed-throttle torque), as the Prius does at high speed.
``engine_speed_rad_s`` (optional) : engine speed; with ``engine_power_W = 0`` the unfuelled
    engine held at that speed by MG1 against its closed-throttle drag (the forward model's
    braked stop). Without it the engine runs at the speed
    of least fuel for its power among ``n_speed`` candidates in its speed range that keep
    MG1 and the engine within their limits (the optimal operating line where the planetary
    allows it); ties go to the least battery power. Precisely: the candidate of least
    ``fuel + 1e-12 g/(s W) * P_bus`` among the feasible ones (the first on equal cost), or
    the first candidate where none is feasible (see :meth:`PowerSplit._least_fuel_operation`
    for how this is found without evaluating every candidate).

Equations (speeds [rad/s], torques [N m]; ``rho = Ns / Nr``)
-------------------------------------------------------------
``w_r = r_fd w_wheel``, ``T_r,req = stage(T_wheel, r_fd, eta_fd)``;
``w_g = ((Ns + Nr) w_e - Nr w_r) / Ns`` (Willis);
``T_g = -T_e Ns / (Ns + Nr)`` (MG1 holds the sun), ``T_m = T_r,req - T_e Nr / (Ns + Nr)``
(MG2 makes up the ring torque); with the engine off and braking, MG2 regenerates down to
its limit and ``max_regen_power``, the friction brakes take the rest.
Bus: ``P_bus = P_el,g(w_g, T_g) + P_el,m(w_r, T_m) + P_aux``.
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np

from ..components.transmission import stage_input_torque
from .base import Infeasible, Operation, Powertrain, make_operation, regen_clamp, regen_limit

BUS_TIE_WEIGHT = 1e-12  # [g/s per W]: candidate cost = fuel rate + BUS_TIE_WEIGHT * bus power
COST_ROUNDING = 1e-12  # relative margin for the rounding of the cost sums (far above 1 ulp)


class PowerSplit(Powertrain):
    """Planetary power-split device with two machines."""

    kind = "power_split"
    control_names = ("engine_power_W", "engine_speed_rad_s")

    def __init__(self, vehicle, n_speed: int = 25):
        super().__init__(vehicle)
        d = vehicle.drivetrain
        self.motor = vehicle.motor
        self.generator = vehicle.generator
        self.planetary = d["planetary"]
        self.final_drive = d["final_drive"]
        self.max_regen_power_W = self.regen_power_limit(float(d.get("max_regen_power_W", np.inf)))
        self.aux_elec_W = vehicle.aux_electrical_W
        e = self.engine
        self.speed_candidates = np.linspace(e.min_speed_rad_s, e.max_speed_rad_s, n_speed)
        # no feasible operating point draws less than this from the bus [W]
        self._bus_floor_W = self.aux_elec_W - _shaft_power_bound_W(self.generator) - _shaft_power_bound_W(self.motor)

    def control_grid(self, n: int = 21) -> dict:
        return {"engine_power_W": np.linspace(0.0, self.engine.max_power_W, n)}

    def _evaluate(self, step, controls):
        p = np.asarray(controls.get("engine_power_W", 0.0), dtype=float)
        if "engine_speed_rad_s" in controls:
            w_wheel, t_wheel = _wheel_arrays(step, np.ndim(p))
            w = np.asarray(controls["engine_speed_rad_s"], dtype=float)
            return self._evaluate_at(w_wheel, t_wheel, p, w, w_e_off=w)
        return self._least_fuel_operation(step, p)

    # -- the engine speed of least fuel --------------------------------------------------
    def _least_fuel_operation(self, step, p):
        """Operation at the candidate engine speed of least cost (module docstring), with
        the same result as evaluating every candidate (:meth:`_evaluate_reference`).

        The fuel of a fuelled candidate depends on the engine power and speed alone, so the
        candidates are ranked by fuel on the small (power x candidate) table. Each point is
        evaluated once, at its least-fuel candidate that passes a screen of necessary
        feasibility conditions (engine torque and speed, MG1 and MG2 speed). The full rule
        is applied, to the screened candidates only, where that candidate turns out
        infeasible or another one could still cost as little (:meth:`_settled`). Unfuelled
        points (``P_e <= 0``) do not depend on the candidate and take the first.
        """
        w_wheel, t_wheel, p = self._point_arrays(step, p)
        shape = np.broadcast_shapes(np.shape(w_wheel), np.shape(t_wheel), np.shape(p))
        fuel_pk, screen_pk = self._engine_table(p)
        screen_sk = self._kinematics_screen(w_wheel)
        k0, none = _least_fuel_screened(fuel_pk, screen_pk, screen_sk, shape)
        op = self._evaluate_at(w_wheel, t_wheel, p, self.speed_candidates[k0],
                               fuel_on=_take_last(np.broadcast_to(fuel_pk, shape + fuel_pk.shape[-1:]), k0))
        redo = np.flatnonzero(~(none | self._settled(op, fuel_pk)))
        if redo.size == 0:
            return op
        # the full rule on the screened candidates of the points not settled
        n_k = self.speed_candidates.size
        index = lambda a: _at(np.arange(np.size(a)).reshape(np.shape(a)), shape, redo)
        screen = screen_pk.reshape(-1, n_k)[index(p)] & screen_sk.reshape(-1, n_k)[index(w_wheel)]
        k_best = self._least_cost_candidate(*(_at(a, shape, redo) for a in (w_wheel, t_wheel, p)), screen)
        moved = k_best != _at(k0, shape, redo)
        if not np.any(moved):
            return op
        pts = redo[moved]
        sub = self._evaluate_at(*(_at(a, shape, pts) for a in (w_wheel, t_wheel, p)), self.speed_candidates[k_best[moved]])
        return _scatter(op, shape, pts, sub)

    def _settled(self, op, fuel_pk) -> np.ndarray:
        """Where the evaluated least-fuel screened candidate is certainly the least-cost one.

        It must be feasible, and no candidate of more fuel may cost as little: with ``g``
        the smallest fuel gap between candidates of that power and ``P_floor`` the least
        bus power of any feasible point, another candidate costs at least
        ``mdot_0 + g + w P_floor`` (``w = BUS_TIE_WEIGHT``), more than
        ``cost_0 = mdot_0 + w P_bus,0`` when ``g > w (P_bus,0 - P_floor)`` (plus a margin
        of ``COST_ROUNDING (1 + |cost_0|)`` for the rounding of the sums).
        """
        cost = _cost(op)
        gap = np.min(np.diff(np.sort(fuel_pk, axis=-1), axis=-1), axis=-1, initial=np.inf)
        window = BUS_TIE_WEIGHT * (op.bus_power_W - self._bus_floor_W) + COST_ROUNDING * (1.0 + np.abs(cost))
        return np.isfinite(cost) & (gap > window)

    def _point_arrays(self, step, p):
        """Wheel speed, wheel torque and engine power, broadcastable to the output shape.

        The output shape is that of the reference (a candidate axis appended to the power
        and, where the power has as many axes as the step, to the step; then removed).
        """
        w_wheel, t_wheel = _wheel_arrays(step, np.ndim(p) + 1)
        shape = np.broadcast_shapes(np.shape(w_wheel), np.shape(p) + (1,))
        if shape[-1] != 1:
            raise ValueError(f"power split: step fields of shape {np.shape(w_wheel)} do not broadcast "
                             f"with engine powers of shape {np.shape(p)} and the speed candidates")
        drop = lambda a: a[..., 0] if np.ndim(a) == len(shape) else a
        return drop(w_wheel), drop(t_wheel), p

    def _engine_table(self, p):
        """Fuel rate [g/s] of every power (array ``p`` [W]) at every candidate speed (last
        axis), fuelled (``T_e = P_e / w_k``, ``mdot = F(w_k, T_e)``, as :meth:`_evaluate_at`
        computes them), and the screen: fuelled (``P_e > 0``), within the engine's speed
        range and full-load torque."""
        e, w = self.engine, self.speed_candidates
        t_e = p[..., None] / w
        bad_speed, bad_torque = e.limit_violations(w, t_e)
        return e.fuel_rate(w, t_e), ~(bad_speed | bad_torque) & (p > 0)[..., None]

    def _kinematics_screen(self, w_wheel):
        """Per wheel speed [rad/s] and candidate (last axis): are MG1 (``w_g`` by Willis)
        and MG2 (``w_r = r_fd w_wheel``) within their speed ranges?"""
        w_r = np.asarray(w_wheel, dtype=float) * self.final_drive.ratio
        w_g = self.planetary.sun_speed(self.speed_candidates, w_r[..., None])
        bad_g, _ = self.generator.limit_violations(w_g, 0.0)
        bad_m, _ = self.motor.limit_violations(w_r, 0.0)
        return ~bad_g & ~bad_m[..., None]

    def _least_cost_candidate(self, w_wheel, t_wheel, p, screen):
        """Index of the candidate of least cost for points given as 1-D arrays, evaluating
        only the candidates that pass ``screen`` (points x candidates; the others are
        infeasible); ``np.argmin`` semantics, as in :meth:`_evaluate_reference`."""
        rows, ks = np.nonzero(screen)
        cost = np.full(screen.shape, np.inf)
        cost[rows, ks] = _cost(self._evaluate_at(w_wheel[rows], t_wheel[rows], p[rows], self.speed_candidates[ks]))
        return np.argmin(cost, axis=-1)

    def _evaluate_reference(self, step, p):
        """The least-cost candidate by evaluating all of them (slow; the specification of
        :meth:`_least_fuel_operation`, kept for the tests)."""
        w_wheel, t_wheel = _wheel_arrays(step, np.ndim(p) + 1)
        op = self._evaluate_at(w_wheel, t_wheel, p[..., None], self.speed_candidates)
        best = np.argmin(_cost(op), axis=-1)[..., None]
        pick = lambda a: np.take_along_axis(np.broadcast_to(a, op.infeasible.shape), best, axis=-1)[..., 0]
        return Operation(**{f.name: None if getattr(op, f.name) is None else pick(getattr(op, f.name)) for f in fields(Operation)})

    def _evaluate_at(self, w_wheel, t_wheel, p_e, w_e_on, fuel_on=None, w_e_off=None):
        """Operation at wheel speed [rad/s] and torque [N m], engine power [W] and engine
        speed when fuelled [rad/s] (all broadcast together, point by point). ``fuel_on``:
        the fuel rate ``F(w_e_on, p_e / w_e_on)`` [g/s] where the caller has it already.
        ``w_e_off``: the unfuelled engine's speed, held there by MG1 against its
        closed-throttle drag (default: the least speed MG1's range allows, below)."""
        e, g, m, pg, fd = self.engine, self.generator, self.motor, self.planetary, self.final_drive
        w_wheel = np.asarray(w_wheel, dtype=float)
        t_wheel = np.asarray(t_wheel, dtype=float)
        on = p_e > 0
        w_r = w_wheel * fd.ratio
        # unfuelled: carrier at rest, or spun by MG1 (fuel cut, closed-throttle drag) just
        # fast enough to keep MG1 within its speed range at high vehicle speed
        ns, nr = pg.sun_teeth, pg.ring_teeth
        w_spin = np.maximum(0.0, (nr * w_r + ns * g.min_speed_rad_s) / (ns + nr))
        w_off = w_spin if w_e_off is None else np.asarray(w_e_off, dtype=float)
        spun = ~on & (w_off > 0)
        w_e = np.where(on, w_e_on, w_off)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_e = np.where(on, p_e / np.where(w_e > 0, w_e, np.nan), np.where(spun, e.closed_throttle_torque(w_off), 0.0))
        t_r_req = stage_input_torque(t_wheel, fd.ratio, fd.efficiency)
        t_sun, t_ring = pg.carrier_torque_split(t_e)
        t_g = -t_sun
        w_g = pg.sun_speed(w_e, w_r)
        t_m_req = t_r_req - t_ring
        lim = regen_limit(m, w_r, self.max_regen_power_W)
        braking = ~on & (t_m_req < 0)
        t_m_cl, _ = regen_clamp(t_m_req, lim)
        t_m = np.where(braking, t_m_cl, t_m_req)
        t_m = np.where((w_r <= 0) & (t_m < 0), 0.0, t_m)

        fuel = np.where(on, e.fuel_rate(w_e, t_e) if fuel_on is None else fuel_on, 0.0)
        p_g = g.electric_power(w_g, t_g)
        p_m = m.electric_power(w_r, t_m)
        p_bus = p_g + p_m + self.aux_elec_W
        t_r_eff = t_ring + t_m
        t_wh_eff = fd.output_torque(t_r_eff)
        p_wheel = t_wheel * w_wheel
        p_brake = (t_wh_eff - t_wheel) * w_wheel
        p_fuel = fuel * e.lhv_J_per_g
        p_e_b = t_e * w_e

        bad_es, bad_et = e.limit_violations(w_e, t_e)
        bad_gs, bad_gt = g.limit_violations(w_g, t_g)
        bad_ms, bad_mt = m.limit_violations(w_r, t_m)
        flags = (np.where(p_e < 0, Infeasible.CONTROL_RANGE.value, 0)
                 | np.where((on & bad_es) | (spun & (w_e > e.max_speed_rad_s)), Infeasible.ENGINE_SPEED.value, 0) | np.where(on & bad_et, Infeasible.ENGINE_TORQUE.value, 0)
                 | np.where(bad_gs, Infeasible.GENERATOR_SPEED.value, 0) | np.where(bad_gt, Infeasible.GENERATOR_TORQUE.value, 0)
                 | np.where(bad_ms, Infeasible.MOTOR_SPEED.value, 0) | np.where(bad_mt, Infeasible.MOTOR_TORQUE.value, 0)
                 | np.where(p_brake < -1e-6 * (1.0 + np.abs(p_wheel)), Infeasible.MOTOR_TORQUE.value, 0))
        shape = np.broadcast_shapes(np.shape(p_bus), np.shape(fuel), np.shape(flags))
        return make_operation(
            shape, fuel_rate_g_s=fuel, engine_on=on, engine_speed_rad_s=w_e, engine_torque_Nm=t_e,
            motor_speed_rad_s=w_r, motor_torque_Nm=t_m, motor_electric_power_W=p_m, generator_speed_rad_s=w_g,
            generator_torque_Nm=t_g, generator_electric_power_W=p_g, bus_power_W=p_bus, ratio=np.nan,
            wheel_power_W=p_wheel, friction_brake_power_W=p_brake, engine_loss_W=p_fuel - p_e_b,
            motor_loss_W=p_m - t_m * w_r, generator_loss_W=p_g - t_g * w_g,
            transmission_loss_W=t_r_eff * w_r - t_wh_eff * w_wheel, aux_power_W=self.aux_elec_W + 0.0 * p_e,
            fuel_power_W=p_fuel, infeasible=np.broadcast_to(flags, shape).astype(np.int64))


def _wheel_arrays(step, control_ndim):
    """Wheel speed and torque of ``step``, with a trailing axis added where the controls
    have more axes (``control_ndim``) than the step fields (and these are not scalars)."""
    w_wheel = np.asarray(step.wheel_speed_rad_s, dtype=float)
    t_wheel = np.asarray(step.wheel_torque_Nm, dtype=float)
    if w_wheel.ndim and control_ndim > w_wheel.ndim:
        return w_wheel[..., None], t_wheel[..., None]
    return w_wheel, t_wheel


def _cost(op) -> np.ndarray:
    """Candidate cost ``fuel + BUS_TIE_WEIGHT * P_bus`` [g/s], infinite where infeasible."""
    return np.where(op.infeasible == 0, op.fuel_rate_g_s + BUS_TIE_WEIGHT * op.bus_power_W, np.inf)


def _take_last(a, index):
    """``a[..., index]`` point by point (``index`` has the shape of ``a`` less its last axis)."""
    return np.take_along_axis(a, index[..., None].astype(np.intp), axis=-1)[..., 0]


def _least_fuel_screened(fuel_pk, screen_pk, screen_sk, shape):
    """Per point of ``shape``: the candidate of least fuel (the first on equal fuel) among
    those that pass the screen (engine table ``screen_pk`` and kinematic table
    ``screen_sk``, both with the candidates on the last axis), and where none passes.

    Returns ``(k0, none)``; ``k0`` is 0 where none passes.
    """
    n_k = fuel_pk.shape[-1]
    order_pk = np.argsort(fuel_pk, axis=-1, kind="stable")
    rank_pk = np.where(screen_pk, np.argsort(order_pk, axis=-1), n_k).astype(np.int16)
    first = np.full(shape, n_k, dtype=np.int16)  # least fuel rank passing the screen
    for k in range(n_k):
        np.minimum(first, np.where(screen_sk[..., k], rank_pk[..., k], n_k), out=first)
    none = first == n_k
    k0 = _take_last(np.broadcast_to(order_pk, shape + (n_k,)), np.where(none, 0, first))
    return np.where(none, 0, k0), none


def _at(a, shape, flat_index) -> np.ndarray:
    """Values of ``a`` broadcast to ``shape`` at C-order flat indices (1-D), without
    materialising the broadcast array."""
    b = np.broadcast_to(a, shape)
    return b.reshape(-1)[flat_index] if b.ndim == 0 else b[np.unravel_index(flat_index, shape)]


def _scatter(op, shape, flat_index, sub):
    """``op`` (fields of ``shape``) with the points ``flat_index`` replaced by ``sub``
    (fields that ``sub`` leaves unchanged there are kept, not copied)."""
    out = {}
    for f in fields(Operation):
        a, new = getattr(op, f.name), getattr(sub, f.name)
        if a is not None and not np.array_equal(_at(a, shape, flat_index), new, equal_nan=True):
            a = np.array(np.broadcast_to(a, shape))
            a.reshape(-1)[flat_index] = new
        out[f.name] = a
    return Operation(**out)


def _shaft_power_bound_W(machine) -> float:
    """Bound on ``|T w|`` [W] over a machine's speed range and torque limits (twice the
    largest torque limit, sampled over the range, times the largest speed; the machine's
    loss is >= 0, so ``P_el >= -bound`` wherever it is within its limits)."""
    w_abs = max(abs(machine.min_speed_rad_s), abs(machine.max_speed_rad_s)) * (1 + 1e-9) + 1e-9
    w = np.linspace(machine.min_speed_rad_s, machine.max_speed_rad_s, 2001)
    t_abs = float(np.max(np.maximum(np.abs(machine.max_torque(w)), np.abs(machine.min_torque(w))))) + 1e-6
    return 2.0 * t_abs * w_abs
