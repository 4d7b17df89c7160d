"""The searches of the backward model give what the straightforward algorithms give
(oracles written here, independently of :mod:`models.physics`).

* :class:`models.maps.Map2D` (the compiled map) equals the plain bilinear formula with
  ``searchsorted``, bit for bit.
* Power split without an engine speed: the least-fuel search with its early stop equals
  evaluating every candidate speed explicitly and taking the least cost
  ``fuel + 1e-12 P_bus`` (the first on ties), on every NEDC step, also with a fuel map
  full of ties (where the bus-power term decides).
* Parallel CVT without a ratio: the engine-off ratio equals evaluating all nine ratios
  explicitly and keeping the first of least feasible bus power.
"""
from __future__ import annotations

from dataclasses import fields, replace
from functools import cache

import numpy as np
import pytest

import cycles
import models
from models.maps import Map2D
from models.topologies.base import Operation, StepDemand

N_CONTROLS = 11  # coarse grid: every NEDC step x 11 controls (x 25 speeds for the reference)


@cache
def nedc(name):
    """(powertrain, NEDC demand) of a shipped vehicle."""
    pt = models.load_vehicle(name).powertrain
    return pt, pt.demand(cycles.load("NEDC"))


def column(steps) -> StepDemand:
    """Step fields shaped (n_steps, 1), as dynamic programming evaluates them."""
    return StepDemand(**{f.name: np.asarray(getattr(steps, f.name))[:, None] for f in fields(StepDemand)})


def assert_same_operation(new, ref):
    """Every field equal within 1e-9 relative; masks, flags and gears identical."""
    for f in fields(Operation):
        a, b = getattr(new, f.name), getattr(ref, f.name)
        assert (a is None) == (b is None), f.name
        if a is None:
            continue
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape, f"{f.name}: shape {a.shape} != {b.shape}"
        if a.dtype.kind in "biu":
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=0.0, equal_nan=True, err_msg=f.name)


# -- Map2D -----------------------------------------------------------------------------

def bilinear_reference(m, xq, yq):
    """Bilinear interpolation with ``searchsorted`` (the former Map2D implementation)."""
    xq, yq = np.broadcast_arrays(np.asarray(xq, dtype=float), np.asarray(yq, dtype=float))
    x, y, z = m.x, m.y, m.z
    xc, yc = np.clip(xq, x[0], x[-1]), np.clip(yq, y[0], y[-1])
    i = np.clip(np.searchsorted(x, xc, side="right") - 1, 0, x.size - 2)
    j = np.clip(np.searchsorted(y, yc, side="right") - 1, 0, y.size - 2)
    tx = (xc - x[i]) / (x[i + 1] - x[i])
    ty = (yc - y[j]) / (y[j + 1] - y[j])
    return (1 - tx) * ((1 - ty) * z[i, j] + ty * z[i, j + 1]) + tx * ((1 - ty) * z[i + 1, j] + ty * z[i + 1, j + 1])


def hard_queries(a, rng):
    """Breakpoints, their floating-point neighbours, random points, out of range, inf, NaN."""
    near = np.concatenate([a, np.nextafter(a, -np.inf), np.nextafter(a, np.inf)])
    far = [a[0] - 1e9, a[-1] + 1e9, -np.inf, np.inf, np.nan]
    return np.concatenate([near, rng.uniform(a[0] - 1.0, a[-1] + 1.0, 100), far])


@pytest.mark.parametrize("name", ["prius", "insight", "series_hev"])
def test_map2d_equals_plain_bilinear_on_shipped_maps(name):
    veh = models.load_vehicle(name)
    rng = np.random.default_rng(1)
    maps = [veh.engine._ext_map] + [c.loss_map for c in (veh.motor, getattr(veh, "generator", None))
                                    if hasattr(c, "loss_map")]
    for m in maps:
        xq, yq = hard_queries(m.x, rng), hard_queries(m.y, rng)
        X, Y = np.meshgrid(xq, yq, indexing="ij")
        np.testing.assert_array_equal(m(X, Y), bilinear_reference(m, X, Y))
        np.testing.assert_array_equal(m(xq[:, None], yq[None, :]), bilinear_reference(m, X, Y))  # broadcast
        assert m(float(xq[3]), float(yq[5])) == bilinear_reference(m, xq[3], yq[5])  # scalars


# -- power split -----------------------------------------------------------------------

def power_split_cases(pt, d):
    """(step, engine power) pairs of the shapes the strategies use."""
    p = np.asarray(pt.control_grid(N_CONTROLS)["engine_power_W"])
    return [(column(d.steps), p[None, :]),                         # DP / ECMS precompute
            (d[300], p),                                            # one step, a grid
            (d.steps, np.resize(p, d.n_steps)),                     # a trajectory
            (column(d.steps), np.float64(12e3)),                    # every step, one power
            (d[700], np.float64(0.0))]                              # one step, engine off


def power_split_reference(pt, step, p):
    """Every candidate speed evaluated explicitly at every point of the default's output,
    the least cost ``fuel + 1e-12 P_bus`` among the feasible ones (``argmin``: the first on
    ties, the first where none is feasible); unfuelled points (no candidate matters) as
    evaluated."""
    default = pt.evaluate(step, {"engine_power_W": p})
    _, w, t, dw, pw, _, _ = pt._point_args(step, {"engine_power_W": p})  # wheel speed, torque, acceleration, power
    w, t, dw, pw = (np.ascontiguousarray(a, dtype=float).reshape(-1, 1) for a in np.broadcast_arrays(w, t, dw, pw))
    shape = default.fuel_rate_g_s.shape
    n = w.shape[0]
    flat = StepDemand(time_s=np.zeros((n, 1)), dt_s=np.ones((n, 1)), speed_mps=np.zeros((n, 1)),
                      acceleration_mps2=np.zeros((n, 1)), wheel_speed_rad_s=w, wheel_torque_Nm=t,
                      gear=np.zeros((n, 1), dtype=int), wheel_acceleration_rad_s2=dw)
    pp = pw
    op = pt.evaluate(flat, {"engine_power_W": pp, "engine_speed_rad_s": pt.speed_candidates})
    cost = np.where(op.infeasible == 0, op.fuel_rate_g_s + 1e-12 * op.bus_power_W, np.inf)
    best = np.argmin(cost, axis=-1)[:, None]
    pick = lambda a: np.take_along_axis(np.broadcast_to(a, cost.shape), best, axis=-1)[:, 0].reshape(shape)
    on = pp[:, 0].reshape(shape) > 0
    return Operation(**{f.name: None if getattr(op, f.name) is None
                        else np.where(on, pick(getattr(op, f.name)), getattr(default, f.name))
                        for f in fields(Operation)})


def test_power_split_least_fuel_equals_all_candidates_on_nedc():
    pt, d = nedc("prius")
    for step, p in power_split_cases(pt, d):
        assert_same_operation(pt.evaluate(step, {"engine_power_W": p}), power_split_reference(pt, step, p))


@pytest.mark.parametrize("flat_below", [0.6, 1.0])
def test_power_split_with_fuel_ties_lets_the_bus_power_decide(flat_below):
    """Fuel map flat below a quantile of its values (constant when 1.0): candidates tie on
    fuel exactly there, and the bus power decides."""
    _, d = nedc("prius")
    pt = models.load_vehicle("prius").powertrain
    m = pt.engine.fuel_map
    pt.engine = replace(pt.engine, fuel_map=Map2D(m.x, m.y, np.maximum(m.z, np.quantile(m.z, flat_below))))
    vars(pt).pop("record", None)  # the powertrain's record is built from its engine
    for step, p in power_split_cases(pt, d)[:2]:
        assert_same_operation(pt.evaluate(step, {"engine_power_W": p}), power_split_reference(pt, step, p))


def test_power_split_bus_floor_bounds_every_feasible_candidate():
    pt, d = nedc("prius")
    s = column(d.steps)
    p = np.asarray(pt.control_grid(N_CONTROLS)["engine_power_W"])
    s3 = StepDemand(**{f.name: np.asarray(getattr(s, f.name))[..., None] for f in fields(StepDemand)})
    op = pt.evaluate(s3, {"engine_power_W": p[None, :, None], "engine_speed_rad_s": pt.speed_candidates})
    ok = op.infeasible == 0
    assert ok.any() and np.min(op.bus_power_W[ok]) > pt._bus_floor_W


# -- parallel CVT ----------------------------------------------------------------------

def parallel_reference(pt, step, p):
    """The engine-off ratio by evaluating all nine ratios at every point (fuelled points
    keep their line ratio); the first of least feasible bus power wins."""
    w, tx = step.wheel_speed_rad_s, pt.transmission
    w_out = np.asarray(w) * pt.final_drive.ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        r_on = np.clip(pt.ool_speed(p) / np.where(w_out > 0, w_out, np.nan), tx.ratio_min, tx.ratio_max)
    r_on = np.where(np.isfinite(r_on), r_on, tx.ratio_max)  # the line ratio; the largest at standstill
    best, best_score = None, None
    for rc in np.linspace(tx.ratio_min, tx.ratio_max, 9):
        op = pt.evaluate(step, {"engine_power_W": p, "cvt_ratio": np.where(p <= 0, rc, r_on)})
        score = np.where(op.infeasible == 0, op.bus_power_W, np.inf)
        if best is None:
            best, best_score = op, score
            continue
        better = score < best_score
        best = Operation(**{f.name: None if getattr(op, f.name) is None
                            else np.where(better, getattr(op, f.name), getattr(best, f.name))
                            for f in fields(Operation)})
        best_score = np.where(better, score, best_score)
    return best


def test_parallel_engine_off_ratio_equals_all_ratios_on_nedc():
    pt, d = nedc("parallel_hev")
    p = np.asarray(pt.control_grid(N_CONTROLS)["engine_power_W"])
    cases = [(column(d.steps), p[None, :]), (d[300], p), (d.steps, np.resize(p, d.n_steps)), (d[1000], np.float64(0.0))]
    for step, pw in cases:
        assert_same_operation(pt.evaluate(step, {"engine_power_W": pw}), parallel_reference(pt, step, pw))


# -- 1-D interpolation -------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 7, 30])
def test_compiled_interp_equals_numpy_interp(n):
    """:func:`models.physics.tables.interp` (one point, compiled) against ``np.interp``, bit
    for bit, at breakpoints, their neighbours, outside, inf and NaN."""
    from models.physics.tables import interp

    rng = np.random.default_rng(n)
    xp = np.unique(rng.normal(size=n) * 100.0)
    fp = rng.normal(size=xp.size) * 1e3
    for x in hard_queries(xp, rng) if xp.size > 1 else [xp[0], xp[0] + 1.0, np.nan, -np.inf]:
        a, b = np.interp(x, xp, fp), interp(float(x), xp, fp)
        assert a == b or (np.isnan(a) and np.isnan(b)), (x, a, b)
