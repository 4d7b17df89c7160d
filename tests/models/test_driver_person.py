"""The forward model's driver with a reaction delay and a preview of the cycle."""
import numpy as np
import pytest

import cycles
import models
from models.forward import ForwardModel, ForwardSettings
from models.settings import SettingsError

#: at rest for 10 s, then a ramp at 1 m/s^2 to 15 m/s, held
RAMP = cycles.Cycle(name="ramp", time_s=np.array([0.0, 10.0, 25.0, 40.0]), speed_mps=np.array([0.0, 0.0, 15.0, 15.0]))


def _run(**opts):
    """The ramp driven by the reference car, without the geared inertia: with it (its engine's
    226 kg of equivalent mass in 1st gear) the car falls just below the 1st/2nd no-lugging speed
    during the 1-2 shift at 13.4 s and the shift starts again twice (the clutch open 2 s, a
    speed error up to 6.5 km/h), which would hide the driver's own timing."""
    veh = models.load_vehicle("reference_car")
    return ForwardModel(veh, RAMP, ForwardSettings(**{"rotating_inertia": False, **opts})).simulate(
        lambda t, s, d: {}, 0.6)


def _first_push(run):
    """The first time [s] the driver presses the accelerator."""
    return float(run.time_s[np.argmax(run.data["pedal [-]"] > 1e-6)])


def test_no_delay_and_no_preview_is_the_drivers_of_old_to_the_bit():
    a, b = _run(), _run(driver_delay_s=0.0, driver_preview_s=0.0)
    np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
    np.testing.assert_array_equal(a.data["pedal [-]"], b.data["pedal [-]"])


def test_the_delay_holds_the_reaction_back_and_the_preview_brings_it_forward():
    t0 = _first_push(_run())
    assert t0 == pytest.approx(10.0, abs=0.1 + 1e-9)  # the feed-forward pushes as the ramp starts
    assert _first_push(_run(driver_delay_s=0.5)) == pytest.approx(t0 + 0.5, abs=1e-9)
    assert _first_push(_run(driver_delay_s=0.5, driver_preview_s=1.5)) == pytest.approx(t0 - 1.0, abs=1e-9)


def test_a_late_driver_lags_and_one_who_looks_ahead_makes_up_for_it():
    def rms(run):
        return float(np.sqrt(np.mean(run.speed_error_kmh() ** 2)))

    err = {k: rms(_run(**o)) for k, o in {"none": {}, "delay": {"driver_delay_s": 0.5},
                                           "both": {"driver_delay_s": 0.5, "driver_preview_s": 0.5}}.items()}
    assert err["delay"] > 1.5 * err["none"]  # measured 1.70 against 0.84 km/h
    assert err["both"] < 1.3 * err["none"]  # a preview as long as the delay: 1.06 km/h


def test_bad_driver_settings_are_refused():
    with pytest.raises(SettingsError, match="driver_delay_s = -0.1 is below its lower limit 0"):
        ForwardSettings(driver_delay_s=-0.1)
    with pytest.raises(SettingsError, match="driver_preview_s"):
        ForwardSettings(driver_preview_s=float("nan"))
