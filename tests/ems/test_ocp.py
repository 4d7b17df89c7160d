"""The CasADi/IPOPT optimal-control strategy: fits, agreement with DP, the co-state.

ECE (195 s) keeps the NLPs small; the NEDC / WLTC3b acceptance runs are in
``studies/ocp_certification.py``."""
import numpy as np
import pytest

import ems
from ems.errors import SettingsError
from ems.ocp import ConvexCornerLinear, OptimalControl

pytestmark = pytest.mark.slow  # CasADi/IPOPT solves


@pytest.fixture(scope="module")
def ece():
    return {v: ems.Problem(vehicle=v, cycle="ECE", soc_init=0.6) for v in ("parallel_hev", "prius")}


@pytest.fixture(scope="module")
def solved(ece):
    # DP on the OCP's decisions: the engine power alone (no engine speed or brake-share choice)
    return {v: (OptimalControl().solve(p), ems.DynamicProgramming(decide_gear=False).solve(p)) for v, p in ece.items()}


def test_convex_corners_are_exact_and_concave_ones_rounded_from_above():
    # a convex kink (the motor's motoring/generating switch), a concave one, a wavy function
    x = np.linspace(0, 1, 41)
    y = np.vstack([np.abs(x - 0.375), -np.abs(x - 0.625), np.sin(7 * x)])
    f = ConvexCornerLinear(y)
    # at the knots: the data (a concave corner one knot away adds 4.5e-4 eps |slope change|)
    assert np.all(np.abs(f(np.tile(x, (3, 1))) - y) <= 5e-4 * 0.1 / 40 * np.abs(np.diff(y, 2, axis=1) * 40 ** 2).max()
                  + 1e-14)
    assert np.abs(f(np.array([0.375, 0.625, 0.5])) - [0.0, 0.0, np.sin(3.5)]).max() < 1e-12
    dense = np.linspace(0, 1, 2001)
    chord = np.vstack([np.interp(dense, x, r) for r in y])
    err = f(np.tile(dense, (3, 1))) - chord
    assert np.all(err >= -1e-12)  # never below the interpolant: nothing for the NLP to exploit
    assert err[0].max() < 1e-12  # convex: the interpolant itself (the epigraph's maximum)
    assert err[1].max() <= 0.279 * f.SMOOTHING / 40 * 2 + 1e-12  # concave: rounded over a tenth of a knot
    # the pieces of the convex part, and the CasADi expression of the concave part
    row, a, b = f.lines()
    assert np.bincount(row).tolist()[0] == 2  # |x - 0.375|: two pieces
    import casadi as ca

    xs = ca.SX.sym("x", 3)
    fc = ca.Function("f", [xs], [f.concave_part(xs, ca)])
    pts = np.array([0.123, 0.63, 0.5])
    assert np.allclose(np.asarray(fc(pts)).ravel(), f.concave_part(pts), rtol=1e-12, atol=1e-15)
    # dropping knots keeps the chord above the data, by at most tol, and keeps the kept knots
    g = ConvexCornerLinear(y, tol=1e-3, keep=np.tile(np.arange(41) == 20, (3, 1)))
    at = g(np.tile(x, (3, 1))) - y
    assert np.all(at >= -5e-4 * 0.1 / 40 * 2 * 49 - 1e-12) and at.max() <= 1e-3 + 1e-12
    assert np.abs(at[:, 20]).max() < 1e-6
    assert g.line_row.size + g.cc.size < f.line_row.size + f.cc.size


@pytest.mark.parametrize("vehicle", ["parallel_hev", "prius"])
def test_fit_report_errors(ece, vehicle):
    rep = OptimalControl().fit_report(ece[vehicle]).set_index("quantity")
    assert rep.loc["open-circuit voltage", "max_relative_error [-]"] < 1e-3
    assert rep.loc["discharge resistance", "max_relative_error [-]"] < 0.01
    assert rep.loc["charge resistance", "max_relative_error [-]"] < 0.01
    fuel = rep.loc["fuel rate, half-way between knots"]
    assert fuel["rms_error"] < 0.01 and fuel["max_error"] < 0.06  # g/s, against 0.2-2 g/s when on
    bus = rep.loc["bus power, half-way between knots"]
    assert bus["rms_error"] < 100.0 and bus["max_error"] < 1500.0  # W


@pytest.mark.parametrize("vehicle", ["parallel_hev", "prius"])
def test_ocp_agrees_with_dp_on_the_exact_model(solved, vehicle):
    ocp, dp = solved[vehicle]
    assert ocp.status == "ok" and ocp.success, ocp.message
    assert ocp.info["ipopt_status"] == "Solve_Succeeded"
    # the acceptance tolerance; measured 0.1-0.4 % on ECE
    assert abs(ocp.fuel_g / dp.fuel_g - 1) < 0.015
    # started from DP's controls (knots, where the fits are exact) at DP's engine pattern, the
    # OCP only improves on the exact model: measured 0.19 % (parallel) and 1.07 % (Prius) below
    assert ocp.fuel_g <= dp.fuel_g
    # the NLP's own objective (on the fits) predicts the exact fuel
    assert ocp.info["nlp_fuel_g"] == pytest.approx(ocp.fuel_g, rel=0.01)
    lo, hi = ocp.problem.final_window
    assert lo <= ocp.soc_final <= hi


def test_costate_is_the_derivative_of_the_optimal_fuel(ece):
    """The co-state from IPOPT's multipliers against finite differences: re-solve the same
    NLP from the same solution with the final SOC moved by +-delta. The co-state is the
    derivative of the local optimum's fuel, so delta must keep the solution on its branch:
    the fits' convex corners give J* kinks, and nearby local optima of nearly the same fuel
    lie close by (on this ECE case the warm-started solve above jumps to another at
    delta = 1e-5: one-sided differences 594 and 502 g/SOC about a co-state of 502.4; at 5e-6
    they are 502.2 and 502.0; measured after the CVT's input shaft left the parts geared to the
    wheels, before which 1e-5 gave 502.1 and 500.3)."""
    tr = OptimalControl().transcription(ece["parallel_hev"])
    mid, d = 0.6, 5e-6
    base = tr.solve((mid, mid))
    up = tr.solve((mid + d, mid + d), start=base)
    down = tr.solve((mid - d, mid - d), start=base)
    assert base.success and up.success and down.success
    # dJ*/d(final SOC target) [g per unit SOC], from above and from below
    above, below = (up.fuel_g - base.fuel_g) / d, (base.fuel_g - down.fuel_g) / d
    assert above > 0 and below > 0  # ending with more charge costs fuel
    # SOC given to the end for free saves what a higher target costs: lambda_N = -dJ*/dtarget < 0
    assert base.costate[-1] == pytest.approx(-above, rel=0.02)
    assert base.costate[-1] == pytest.approx(-below, rel=0.02)


def test_pontryagin_factor_is_close_to_the_tuned_ecms_factor(solved, ece):
    for v, (ocp, _) in solved.items():
        s = ocp.timeseries["equivalence_factor [-]"].to_numpy()
        assert np.all(np.isfinite(s)) and np.all(s > 0)
        tuned = ems.ECMS().solve(ece[v]).info["equivalence_factor"]
        # the OCP decides the engine power alone, ECMS also the engine speed and the brake
        # share (which change the value of charge a little): measured 10.5 % apart (Prius)
        assert ocp.info["equivalence_factor"] == pytest.approx(tuned, rel=0.15)
        # no SOC limit active on the ECE: the co-state is nearly constant
        lam = ocp.timeseries["costate [g/SOC]"].to_numpy()
        assert np.ptp(lam) < 0.1 * abs(np.mean(lam))


def test_conventional_car_and_errors(ece):
    ref = ems.Problem(vehicle="reference_car", cycle="ECE", soc_init=0.6)
    assert OptimalControl().solve(ref).fuel_g == pytest.approx(ems.DynamicProgramming().solve(ref).fuel_g, rel=1e-12)
    with pytest.raises(SettingsError, match="fit_points = 2 is below its lower limit 5"):
        OptimalControl(fit_points=2)
    with pytest.raises(SettingsError, match="tol = 0.0 is below"):
        OptimalControl(tol=0.0)
    with pytest.raises(SettingsError, match="unknown setting"):
        OptimalControl(degree=3)
    # an unreachable SOC target: DP (which fixes the engine pattern) has no solution, and says so
    far = ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.42, soc_final=0.79)
    r = OptimalControl().solve(far)
    assert r.status == "no_solution" and "DP that fixes the engine pattern" in r.message
