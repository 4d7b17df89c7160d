"""The driven axle's dynamics (models.physics.axle) and the forward model's driveline options
(rotating_inertia, flexible_shaft, wheel_slip): against closed-form mechanics."""
import math

import numpy as np
import pytest

import cycles
import models
from models.components.axle import SURFACES, DrivenAxle, friction_coefficient
from models.errors import VehicleDataError
from models.forward import ForwardModel, ForwardSettings
from models.physics import axle as k
from models.settings import SettingsError


def _params(vehicle="reference_car", j_p=20.0, surface="dry", road=True):
    """The axle parameters the forward model builds, with ``j_p`` on the powertrain side
    (and no road load where ``road`` is False: a free two-inertia system)."""
    veh = models.load_vehicle(vehicle)
    cyc = cycles.load("ECE")
    fm = ForwardModel(veh, cyc, ForwardSettings(flexible_shaft=True, wheel_slip=True, road_surface=surface))
    p = fm.axle_parameters(j_p)
    if not road:
        p[k.P_AERO] = p[k.P_CR] = 0.0
    return veh, p


def _energy(p, mode, x):
    v, w_w, w_p, th = x
    e = 0.5 * p[k.P_MV] * v ** 2 + 0.5 * p[k.P_JW] * w_w ** 2 + 0.5 * p[k.P_JP] * w_p ** 2
    return e + (0.5 * p[k.P_K] * th ** 2 if mode & k.SHAFT else 0.0)


def _tip_in(p, t_pt=500.0, v0=10.0, duration=1.5, h=0.1, n_sub=50):
    """The shafts' twist after a torque step at a rolling speed (no slip), sampled every sub-step."""
    x = np.array([v0, v0 / p[k.P_R], v0 / p[k.P_R], 0.0])
    out = np.zeros(k.N_OUT)
    dt = h / n_sub
    twist = []
    for _ in range(int(round(duration / dt))):
        k.step(p, k.SHAFT, x, t_pt, 0.0, 0.0, dt, 1, out)
        x = out[:4].copy()
        twist.append(x[3])
    return np.arange(1, len(twist) + 1) * dt, np.array(twist)


def test_magic_formula_has_its_published_shape():
    for surface, (b, c, d, _e) in SURFACES.items():
        kappa = np.linspace(-1, 1, 20001)
        mu = friction_coefficient(kappa, surface)
        assert friction_coefficient(0.0, surface) == 0.0
        np.testing.assert_allclose(mu, -mu[::-1], atol=1e-12)  # odd
        assert mu.max() == pytest.approx(d, rel=1e-4)  # D is the peak friction coefficient
        slope = (friction_coefficient(1e-6, surface) - friction_coefficient(-1e-6, surface)) / 2e-6
        assert slope == pytest.approx(b * c * d, rel=1e-6)  # the slip stiffness B C D
    # the dry curve peaks at about 10 % slip (Pacejka's dry-tarmac shape)
    kappa = np.linspace(0, 0.5, 50001)
    assert 0.05 < kappa[np.argmax(friction_coefficient(kappa, "dry"))] < 0.2
    with pytest.raises(ValueError, match="'gravel'.*allowed"):
        friction_coefficient(0.1, "gravel")


def test_tip_in_oscillates_at_the_shafts_natural_frequency_and_decays_at_their_damping():
    veh, p = _params(j_p=20.0, road=False)
    j_wheel = p[k.P_JW] + p[k.P_MV] * p[k.P_R] ** 2  # rolling: wheels and vehicle one inertia
    w_n, zeta = veh.axle.shaft_mode(20.0, j_wheel)
    assert 0.05 < zeta < 0.2 and 2 * math.pi * 2 < w_n < 2 * math.pi * 8  # a 2-8 Hz shuffle mode
    t, th = _tip_in(p, n_sub=100)
    # the twist swings about its accelerating equilibrium k theta* = T J_wheel / (J_p + J_wheel)
    theta_eq = 500.0 * j_wheel / (20.0 + j_wheel) / p[k.P_K]
    x = th - theta_eq
    peaks = [i for i in range(1, len(x) - 1) if x[i] > x[i - 1] and x[i] >= x[i + 1] and x[i] > 0]
    period = np.mean(np.diff(t[peaks]))
    w_d = w_n * math.sqrt(1 - zeta ** 2)
    assert 2 * math.pi / period == pytest.approx(w_d, rel=0.01)
    decay = x[peaks[1]] / x[peaks[0]]
    assert decay == pytest.approx(math.exp(-2 * math.pi * zeta / math.sqrt(1 - zeta ** 2)), rel=0.02)


def test_the_integration_converges_at_second_order():
    _, p = _params(j_p=20.0)
    ref = _tip_in(p, duration=0.4, n_sub=1600)[1][-1]
    errors = [abs(_tip_in(p, duration=0.4, n_sub=n)[1][-1] - ref) for n in (25, 50, 100, 200)]
    ratios = [a / b for a, b in zip(errors, errors[1:])]
    assert all(3.0 < r < 5.0 for r in ratios), (errors, ratios)  # halving the step quarters the error


@pytest.mark.parametrize("mode", [k.SHAFT, k.SLIP, k.SHAFT | k.SLIP])
@pytest.mark.parametrize("surface", ["dry", "ice"])
def test_the_axles_energy_identity_closes(mode, surface):
    """Powertrain work - brake work = change of kinetic and spring energy + road, damper and
    slip work, over a launch at full torque, a cruise and a hard braking."""
    _, p = _params(j_p=5.0, surface=surface)
    x = np.zeros(4)
    out = np.zeros(k.N_OUT)
    e0, lhs, rhs, gross = _energy(p, mode, x), 0.0, 0.0, 0.0
    for t_pt, t_b, n in ((1500.0, 0.0, 30), (200.0, 0.0, 20), (0.0, 2500.0, 30)):
        for _ in range(n):
            k.step(p, mode, x, t_pt, t_b, 0.0, 0.1, 50, out)
            lhs += out[k.W_PT] - out[k.W_BRAKE_J]
            gross += out[k.W_PT] + out[k.W_BRAKE_J]
            rhs += out[k.W_ROAD] + out[k.W_DAMPER] + out[k.W_SLIP]
            x = out[:4].copy()
    rhs += _energy(p, mode, x) - e0
    assert gross > 5e4 and x[0] < 0.5 * 9.0  # it drove, and the brakes slowed it down
    assert abs(rhs - lhs) < 1e-5 * gross


def _run(vehicle, cycle, **opts):
    veh = models.load_vehicle(vehicle, overrides=opts.pop("overrides", None))
    cyc = cycle if isinstance(cycle, cycles.Cycle) else cycles.load(cycle)
    import ems

    prob = ems.Problem(vehicle=veh, cycle=cyc, soc_init=0.6)
    pol = (lambda t, s, d: {}) if veh.battery is None else ems.strategy("thermostat").controller(prob)
    return ForwardModel(veh, cyc, ForwardSettings(**opts), demand=prob.demand).simulate(pol, 0.6)


@pytest.mark.parametrize("vehicle", ["reference_car", "prius"])
def test_a_stiff_shaft_equals_the_rigid_driveline_with_the_same_inertia(vehicle):
    rigid = _run(vehicle, "ECE", rotating_inertia=True)
    stiff = _run(vehicle, "ECE", flexible_shaft=True, overrides={"driveline.shaft_stiffness_Nm_per_rad": 1e6})
    assert stiff.fuel_g == pytest.approx(rigid.fuel_g, rel=2e-3)
    assert np.abs(stiff.speed_mps - rigid.speed_mps).max() * 3.6 < 0.1  # km/h
    assert stiff.soc_final == pytest.approx(rigid.soc_final, abs=2e-4)


@pytest.mark.parametrize("vehicle", ["reference_car", "prius"])
def test_the_normal_cycle_slips_little_and_costs_no_fuel_worth_the_name(vehicle):
    base = _run(vehicle, "ECE", rotating_inertia=True)
    run = _run(vehicle, "ECE", flexible_shaft=True, wheel_slip=True)
    assert np.abs(run.data["wheel_slip [-]"]).max() < 0.03

    def energy_in(r):  # fuel and battery energy together (a hybrid may shift one into the other)
        return r.books["fuel_power_J"] + r.books["battery_stored_power_J"]

    # the tyres' slip and the shafts' damping cost 0.3-0.8 % of the ECE's energy (NEDC: 0.3-0.4 %)
    lost = run.books["tyre_slip_loss_J"] + run.books["shaft_damping_loss_J"]
    assert 0 < lost < 0.01 * energy_in(base)
    assert energy_in(run) == pytest.approx(energy_in(base), rel=1e-2)
    b = run.books
    assert abs(b["wheel_residual"]) < 2e-3 and abs(b["relative_residual"]) < 1e-9
    assert b["tyre_slip_loss_J"] > 0 and b["shaft_damping_loss_J"] > 0
    # the rigid model's books are those of old where every option is off
    assert set(run.data) > set(base.data)


def test_a_hard_launch_on_ice_spins_the_wheels_and_the_friction_limits_the_acceleration():
    launch = cycles.Cycle(name="launch", time_s=np.array([0.0, 1.0, 6.0, 10.0]),
                          speed_mps=np.array([0.0, 0.0, 30.0, 30.0]))
    veh = models.load_vehicle("reference_car")
    ax = veh.axle
    d = SURFACES["ice"][2]
    # front-wheel drive at its friction limit: m a = D m (g s - a h / L)
    a_max = d * 9.81 * ax.driven_axle_load_share / (1 + d * ax.cg_height_m / ax.wheelbase_m)
    ice = _run("reference_car", launch, wheel_slip=True, road_surface="ice")
    dry = _run("reference_car", launch, wheel_slip=True)
    t = ice.time_s
    moving = (t > 1.0) & (t < 4.0)
    a_ice = np.diff(ice.speed_mps)[moving[:-1]] / ice.settings.dt_s
    assert a_ice.mean() <= a_max * 1.01 and a_ice.mean() > 0.5 * a_max
    assert np.abs(ice.data["wheel_slip [-]"][moving]).max() > 0.1
    a_dry = np.diff(dry.speed_mps)[moving[:-1]] / dry.settings.dt_s
    assert a_dry.mean() > 3 * a_max  # the engine, not the road, limits it on a dry road
    assert np.abs(dry.data["wheel_slip [-]"][moving]).max() < 0.1


def test_bad_settings_and_data_are_refused_with_their_names():
    with pytest.raises(SettingsError, match="road_surface = 'mud' must be one of"):
        ForwardSettings(road_surface="mud")
    with pytest.raises(SettingsError, match="axle_substep_s"):
        ForwardSettings(axle_substep_s=0.0)
    veh = models.load_vehicle("prius")
    bare = models.vehicle.from_dict({k: v for k, v in veh.data.items() if k != "driveline"})
    with pytest.raises(ValueError, match="wheel_slip: vehicle prius has no \\[driveline\\] section"):
        ForwardModel(bare, cycles.load("ECE"), ForwardSettings(wheel_slip=True))
    ForwardModel(bare, cycles.load("ECE"), ForwardSettings(rotating_inertia=True))  # needs no axle data
    with pytest.raises(VehicleDataError, match="driveline.shaft_stiffness_Nm_per_rad = -1.0 must be"):
        models.load_vehicle("prius", overrides={"driveline.shaft_stiffness_Nm_per_rad": -1.0})
    with pytest.raises(VehicleDataError, match="driveline.cg_height_m = 3.0 must be below the wheelbase"):
        models.load_vehicle("prius", overrides={"driveline.cg_height_m": 3.0})
    with pytest.raises(VehicleDataError, match=r"\[driveline\] lacks \['wheelbase_m'\]"):
        DrivenAxle.from_section({n: 1.0 for n in DrivenAxle.__dataclass_fields__ if n != "wheelbase_m"})
