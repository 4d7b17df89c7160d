"""Gear stages, gearbox, planetary gear."""
from __future__ import annotations

import numpy as np
import pytest

from models.components.transmission import CVT, Gearbox, GearStage, PlanetaryGear, stage_input_torque
from models.errors import VehicleDataError


def test_stage_input_torque_driving_and_braking():
    assert stage_input_torque(100.0, 4.0, 0.95) == pytest.approx(100 / (4 * 0.95), rel=1e-14)   # 26.316 N m
    assert stage_input_torque(-100.0, 4.0, 0.95) == pytest.approx(-100 * 0.95 / 4, rel=1e-14)   # -23.75 N m
    assert stage_input_torque(0.0, 4.0, 0.95) == 0.0
    np.testing.assert_allclose(GearStage(3.0, 0.9).input_torque(np.array([90.0, -90.0])),
                               [90 / 2.7, -90 * 0.9 / 3.0], rtol=1e-14)


def test_stage_loss_never_negative():
    rng = np.random.default_rng(0)
    t_out = rng.uniform(-500, 500, 1000)
    w_out = rng.uniform(0.0, 200, 1000)
    ratio = rng.uniform(0.5, 15, 1000)
    eta = rng.uniform(0.8, 1.0, 1000)
    t_in = stage_input_torque(t_out, ratio, eta)
    loss = t_in * ratio * w_out - t_out * w_out
    assert np.all(loss >= -1e-9)
    # and equals the hand value: |T_out w_out| (1/eta - 1) driving, |T_out w_out| (1 - eta) braking
    p = np.abs(t_out * w_out)
    np.testing.assert_allclose(loss, np.where(t_out >= 0, p * (1 / eta - 1), p * (1 - eta)), rtol=1e-9, atol=1e-9)


def test_gearbox_ratios():
    gb = Gearbox((3.545, 1.904, 1.310, 0.969, 0.815), efficiency=0.97)
    assert gb.n_gears == 5
    np.testing.assert_array_equal(gb.ratio(np.array([1, 3, 5])), [3.545, 1.310, 0.815])
    assert np.isnan(gb.ratio(0))
    with pytest.raises(VehicleDataError, match="gear 7 does not exist"):
        gb.ratio(7)
    with pytest.raises(VehicleDataError, match="gear -1 does not exist"):
        gb.ratio(np.array([2, -1]))


@pytest.mark.parametrize("ratios", [(3.5, 3.5, 1.0), (1.0, 2.0), (3.0, -1.0), ()])
def test_gearbox_rejects_bad_ratios(ratios):
    with pytest.raises(VehicleDataError, match="ratios"):
        Gearbox(ratios)


def test_stage_and_cvt_errors():
    with pytest.raises(VehicleDataError, match="ratio = 0"):
        GearStage(0.0)
    with pytest.raises(VehicleDataError, match="efficiency = 1.2"):
        GearStage(4.0, 1.2)
    with pytest.raises(VehicleDataError, match="efficiency = 0"):
        Gearbox((3.0, 2.0), efficiency=0.0)
    with pytest.raises(VehicleDataError, match="ratio range"):
        CVT(2.0, 0.5)


@pytest.fixture
def psd():
    return PlanetaryGear(30, 78)


def test_planetary_willis(psd):
    assert psd.rho == pytest.approx(30 / 78)
    # hand: sun 300, ring 100 rad/s -> carrier (30*300 + 78*100)/108 = 155.556 rad/s
    assert psd.carrier_speed(300.0, 100.0) == pytest.approx(16800 / 108, rel=1e-14)
    assert psd.sun_speed(16800 / 108, 100.0) == pytest.approx(300.0, rel=1e-14)
    # ring locked (vehicle at rest): sun turns 108/30 = 3.6 times the carrier
    assert psd.sun_speed(200.0, 0.0) == pytest.approx(720.0, rel=1e-14)
    rng = np.random.default_rng(3)
    ws, wr = rng.uniform(-600, 600, 100), rng.uniform(-50, 500, 100)
    wc = psd.carrier_speed(ws, wr)
    np.testing.assert_allclose(psd.sun_speed(wc, wr), ws, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(108 * wc, 30 * ws + 78 * wr, rtol=1e-12)


def test_planetary_torque_split_and_power_balance(psd):
    ts, tr = psd.carrier_torque_split(108.0)
    assert ts == pytest.approx(30.0) and tr == pytest.approx(78.0)
    rng = np.random.default_rng(4)
    tc = rng.uniform(-50, 120, 200)
    ws, wr = rng.uniform(-600, 600, 200), rng.uniform(-50, 500, 200)
    ts, tr = psd.carrier_torque_split(tc)
    np.testing.assert_allclose(ts + tr, tc, rtol=1e-12)
    np.testing.assert_allclose(tr / ts, 78 / 30, rtol=1e-12)
    wc = psd.carrier_speed(ws, wr)
    np.testing.assert_allclose(tc * wc, ts * ws + tr * wr, rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize("sun, ring", [(78, 30), (30, 30), (0, 78)])
def test_planetary_errors(sun, ring):
    with pytest.raises(VehicleDataError, match="sun_teeth"):
        PlanetaryGear(sun, ring)
