"""Linear analysis of the driver loop (models.driver_analysis) against hand calculations.

The plant is ``F_max / (m_eq s + c)``, the PI driver ``Kp + Ki / s``; the closed loop's
characteristic polynomial is ``m_eq s^2 + (c + F_max Kp) s + F_max Ki``. Every figure the
analysis takes from python-control is recomputed here with numpy / scipy from that polynomial.
"""
from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import scipy.signal

import cycles
import models
from models.driver_analysis import driver_loop_analysis, plant_parameters, road_damping, tune_driver
from models.forward import ForwardModel, ForwardSettings

VEHICLES = models.vehicle_names()
V0 = 15.0
KP, KI = 0.3, 0.1  # the thesis gains (ForwardSettings defaults)


@cache
def vehicle(name):
    return models.load_vehicle(name)


@cache
def analysis(name, kp=KP, ki=KI, lag_s=0.0):
    return driver_loop_analysis(vehicle(name), speed_mps=V0, kp=kp, ki=ki, lag_s=lag_s)


def hand_plant(name):
    """m_eq, c and F_max computed here from the chassis data and the forward model's table."""
    veh = vehicle(name)
    ch = veh.chassis
    m = ch.mass_kg + ch.wheel_inertia_kgm2 / ch.wheel_radius_m ** 2
    c = (ch.air_density_kgpm3 * ch.drag_coefficient * ch.frontal_area_m2 * V0
         + ch.mass_kg * 9.81 * ch.rolling_speed_coefficient_spm)
    cyc = cycles.Cycle(name="cruise", time_s=np.array([0.0, 10.0]), speed_mps=np.array([V0, V0]))
    fm = ForwardModel(veh, cyc)
    f = float(np.interp(V0, fm._fmax_v, fm._fmax))
    return m, c, f


@pytest.mark.parametrize("name", VEHICLES)
@pytest.mark.slow
def test_plant_parameters_by_hand(name):
    a = analysis(name)
    m, c, f = hand_plant(name)
    assert a["equivalent_mass_kg"] == pytest.approx(m, rel=1e-12)
    assert a["road_damping_Ns_per_m"] == pytest.approx(c, rel=1e-12)
    assert a["max_force_N"] == pytest.approx(f, rel=1e-12)
    num, den = a["plant"].num[0][0], a["plant"].den[0][0]
    assert np.allclose(num / den[0], [f / m]) and np.allclose(den / den[0], [1.0, c / m])


@pytest.mark.parametrize("name", VEHICLES)
@pytest.mark.slow
def test_closed_loop_poles_are_the_roots_of_the_characteristic_polynomial(name):
    a = analysis(name)
    m, c, f = hand_plant(name)
    char = np.array([m, c + f * KP, f * KI])
    assert np.allclose(a["characteristic_polynomial"], char, rtol=1e-10)
    roots = np.sort_complex(np.roots(char))
    assert np.allclose(np.sort_complex(a["poles"]), roots, rtol=1e-9, atol=0)
    wn = np.sqrt(f * KI / m)
    zeta = (c + f * KP) / (2.0 * np.sqrt(m * f * KI))
    assert a["natural_frequency_rad_s"] == pytest.approx(wn, rel=1e-9)
    assert a["polynomial_damping"] == pytest.approx(zeta, rel=1e-12)
    if zeta < 1:  # complex pair: control.damp's damping is the polynomial's
        assert a["damping"] == pytest.approx(zeta, rel=1e-9)
        assert np.allclose(np.abs(roots), wn) and np.allclose(-roots.real / np.abs(roots), zeta)


@pytest.mark.parametrize("name", VEHICLES)
@pytest.mark.slow
def test_bandwidth_step_response_and_ramp_error_by_hand(name):
    a = analysis(name)
    m, c, f = hand_plant(name)
    num, den = np.array([f * KP, f * KI]), np.array([m, c + f * KP, f * KI])
    # -3 dB bandwidth: |T(j w_b)| = 1 / sqrt(2) (T(0) = 1)
    wb = a["bandwidth_rad_s"]
    t_jw = np.polyval(num, 1j * wb) / np.polyval(den, 1j * wb)
    assert abs(t_jw) == pytest.approx(10 ** (-3 / 20), rel=1e-3)
    # step response with scipy: overshoot and peak
    t = np.linspace(0.0, 60.0, 60001)
    _, y = scipy.signal.step(scipy.signal.lti(num, den), T=t)
    assert a["overshoot_pct"] == pytest.approx(100.0 * (y.max() - 1.0), rel=1e-3)
    rise = t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]
    assert a["rise_time_s"] == pytest.approx(rise, abs=0.03)  # the analysis samples 3001 points over 15 time constants
    # ramp of a: e_ss = a c / (F Ki) (type-1 loop), the error response E(s) = a (m s + c) / den
    acc = a["acceleration_mps2"]
    assert a["velocity_constant_per_s"] == pytest.approx(f * KI / c, rel=1e-12)
    assert a["ramp_error_ss_mps"] == pytest.approx(acc * c / (f * KI), rel=1e-12)
    _, e = scipy.signal.step(scipy.signal.lti(acc * np.array([m, c]), den), T=t)
    assert a["ramp_error_peak_mps"] == pytest.approx(e.max(), rel=1e-3)
    assert e[-1] == pytest.approx(a["ramp_error_ss_mps"], rel=1e-3)


@pytest.mark.parametrize("name", VEHICLES)
@pytest.mark.parametrize("lag_s", [0.0, 0.2])
@pytest.mark.slow
def test_thesis_gains_give_a_stable_loop_with_margins(name, lag_s):
    a = analysis(name, lag_s=lag_s)
    assert a["stable"] and np.all(a["poles"].real < 0)
    assert a["gain_margin"] > 1.0  # infinite: the phase never reaches -180 deg
    assert 45.0 < a["phase_margin_deg"] < 90.0
    assert a["gain_crossover_rad_s"] > 0
    assert 1.0 <= a["sensitivity_peak"] < 1.5
    # phase margin by hand: the phase of L at the gain crossover
    m, c, f = hand_plant(name)
    w = a["gain_crossover_rad_s"]
    s = 1j * w
    loop = (KP + KI / s) * f / (m * s + c) / (lag_s * s + 1.0)
    assert abs(loop) == pytest.approx(1.0, rel=1e-6)
    assert a["phase_margin_deg"] == pytest.approx(180.0 + np.degrees(np.angle(loop)), abs=1e-4)


def test_lag_adds_a_pole_to_the_characteristic_polynomial():
    name, tau = "reference_car", 0.2
    a = analysis(name, lag_s=tau)
    m, c, f = hand_plant(name)
    char = np.polyadd(np.polymul([tau, 1.0], [m, c, 0.0]), [f * KP, f * KI])
    assert np.allclose(a["characteristic_polynomial"], char, rtol=1e-10)
    assert np.allclose(np.sort_complex(a["poles"]), np.sort_complex(np.roots(char)), rtol=1e-9)
    assert np.isnan(a["polynomial_damping"])


@pytest.mark.parametrize("name", VEHICLES)
@pytest.mark.slow
def test_pi_alone_leaves_the_band_on_a_cycle_ramp(name):
    """The docstring's claim: PI alone, a 1.04 m/s^2 ramp (the ECE's steepest) gives a peak
    error beyond 2 km/h although the steady-state ramp error is small."""
    a = driver_loop_analysis(vehicle(name), speed_mps=V0, max_force_N=analysis(name)["max_force_N"],
                             acceleration_mps2=1.0416667)
    assert a["ramp_error_peak_mps"] * 3.6 > 2.0
    assert a["ramp_error_ss_mps"] * 3.6 < 0.2


@pytest.mark.slow
def test_feedforward_keeps_the_reference_car_in_the_band_on_ece():
    """The same claim on the forward model (reference car: no strategy to run)."""
    out = {}
    for ff in (True, False):
        fm = ForwardModel(vehicle("reference_car"), cycles.load("ECE"), ForwardSettings(feedforward=ff))
        out[ff] = fm.simulate(lambda t, state, demand: {}).tolerance_band_violation_s()
    assert out[True] == 0.0 and out[False] > 0.0


@pytest.mark.parametrize("name", VEHICLES)
@pytest.mark.parametrize("wn, zeta", [(0.5, 0.7)] + [pytest.param(*p, marks=pytest.mark.slow)
                                                    for p in [(1.0, 0.7), (2.0, 0.5), (0.8, 1.0), (1.5, 1.3)]])
def test_tune_driver_places_the_poles(name, wn, zeta):
    f = analysis(name)["max_force_N"]
    kp, ki = tune_driver(vehicle(name), bandwidth_rad_s=wn, damping=zeta, speed_mps=V0, max_force_N=f)
    assert kp >= 0 and ki > 0
    a = driver_loop_analysis(vehicle(name), speed_mps=V0, kp=kp, ki=ki, max_force_N=f)
    m = a["equivalent_mass_kg"]
    assert a["polynomial_damping"] == pytest.approx(zeta, rel=1e-9)
    assert np.allclose(a["characteristic_polynomial"] / m, [1.0, 2 * zeta * wn, wn ** 2], rtol=1e-9)
    assert np.allclose(np.abs(a["poles"]) if zeta <= 1 else np.prod(np.abs(a["poles"])) ** 0.5, wn, rtol=1e-6)
    if zeta < 1:
        assert a["natural_frequency_rad_s"] == pytest.approx(wn, rel=1e-9)
        assert a["damping"] == pytest.approx(zeta, rel=1e-9)


@pytest.mark.slow
def test_tune_driver_with_the_forward_models_table_and_a_name():
    veh = vehicle("prius")
    fm = ForwardModel(veh, cycles.load("ECE"))
    kp, ki = tune_driver(fm, bandwidth_rad_s=0.6, damping=0.8)
    a = driver_loop_analysis(fm, kp=kp, ki=ki)
    assert a["max_force_N"] == pytest.approx(fm.max_force(V0))
    assert a["damping"] == pytest.approx(0.8, rel=1e-9) and a["natural_frequency_rad_s"] == pytest.approx(0.6, rel=1e-9)
    assert tune_driver("prius", 0.6, 0.8, max_force_N=a["max_force_N"]) == pytest.approx((kp, ki), rel=1e-12)


def test_road_damping_with_speed_dependent_rolling_and_wind():
    ch = models.Chassis(mass_kg=1000.0, drag_coefficient=0.3, frontal_area_m2=2.0, rolling_coefficient=0.01,
                        wheel_radius_m=0.3, rolling_speed_coefficient_spm=2e-4, head_wind_mps=5.0)
    v, dv = 20.0, 1e-4
    num = (sum(ch.forces(v + dv, 0.0)[1:]) - sum(ch.forces(v - dv, 0.0)[1:])) / (2 * dv)
    assert road_damping(ch, v) == pytest.approx(float(num), rel=1e-7)


@pytest.mark.parametrize("kwargs, word", [({"speed_mps": 0.0}, "speed_mps"), ({"speed_mps": float("nan")}, "speed_mps"),
                                          ({"kp": -0.1}, "kp"), ({"ki": 0.0}, "ki"), ({"lag_s": -1.0}, "lag_s"),
                                          ({"max_force_N": 0.0}, "max_force_N")])
def test_bad_analysis_inputs_name_the_argument(kwargs, word):
    args = {"max_force_N": 3000.0, **kwargs}
    with pytest.raises(ValueError, match=word):
        driver_loop_analysis(vehicle("insight"), **args)


def test_tune_driver_rejects_a_bandwidth_below_the_road_damping():
    with pytest.raises(ValueError, match="bandwidth_rad_s"):
        tune_driver(vehicle("insight"), bandwidth_rad_s=1e-4, damping=0.7, max_force_N=3000.0)
    with pytest.raises(ValueError, match="damping"):
        tune_driver(vehicle("insight"), bandwidth_rad_s=1.0, damping=0.0, max_force_N=3000.0)


def test_speed_beyond_the_force_table_is_refused():
    fm = ForwardModel(vehicle("insight"), cycles.load("ECE"))
    with pytest.raises(ValueError, match="force table"):
        plant_parameters(fm, speed_mps=40.0)
