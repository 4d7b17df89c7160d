"""One settings mechanism, one error format: strategy settings, forward settings, study files
and vehicle files all name the closest key and the allowed ones, or the limit."""
import dataclasses

import pytest

import ems
import ems.study
import models
from models.forward import ForwardSettings
from models.settings import SettingsError, check_keys, check_value


def test_unknown_key_names_the_closest_and_all_allowed():
    with pytest.raises(SettingsError, match=r"^where: unknown key 'soc_pionts' \(did you mean 'soc_points'\?\); "
                                            r"the keys are \['control_points', 'soc_points'\]$"):
        check_keys({"soc_pionts": 1}, ["soc_points", "control_points"], "where")


@pytest.mark.parametrize("kw, text", [
    (dict(value=5, high=2), "x = 5 is above its upper limit 2"),
    (dict(value=-1, low=0), "x = -1 is below its lower limit 0"),
    (dict(value=0.0, positive=True), "x = 0.0 must be > 0"),
    (dict(value=2.5, integer=True), "x = 2.5 must be a whole number"),
    (dict(value=float("nan")), "x = nan must be a finite number"),
    (dict(value=True), "x = True must be a finite number"),
    (dict(value="stord", choices=["stored", "chemical"]), "x = 'stord' must be one of ['stored', 'chemical'] "
                                                          "(did you mean 'stored'?)"),
])
def test_bad_value_names_the_limit(kw, text):
    with pytest.raises(SettingsError) as e:
        check_value("x", where="here", **kw)
    assert str(e.value) == f"here: {text}"


def test_every_settings_kind_uses_the_one_format():
    with pytest.raises(ems.SettingsError, match=r"strategy 'dp': unknown setting 'soc_pionts' "
                                                r"\(did you mean 'soc_points'\?\); the settings are \["):
        ems.strategy("dp", soc_pionts=11)
    with pytest.raises(SettingsError, match=r"ForwardSettings: unknown setting 'kpp' \(did you mean 'kp'\?\)"):
        ForwardSettings(kpp=0.3)
    with pytest.raises(SettingsError, match=r"ForwardSettings: unknown setting 'dtt_s'"):
        dataclasses.replace(ForwardSettings(), dtt_s=0.1)
    with pytest.raises(SettingsError, match=r"forward setting: dt_s = -0.1 must be > 0"):
        ForwardSettings(dt_s=-0.1)
    with pytest.raises(models.VehicleDataError, match=r"\[chassis\]: unknown field 'mas_kg' "
                                                      r"\(did you mean 'mass_kg'\?\); the fields are \["):
        models.load_vehicle("prius", overrides={"chassis.mas_kg": 1300.0})
    with pytest.raises(models.VehicleDataError, match=r"chassis.mass_kg = -5.0 must be > 0"):
        models.load_vehicle("prius", overrides={"chassis.mass_kg": -5.0})
    # all are SettingsErrors (and ValueErrors: the command line reports them in one line)
    assert issubclass(models.VehicleDataError, SettingsError) and issubclass(ems.SettingsError, SettingsError)
    assert issubclass(ems.study.StudyError, SettingsError) and issubclass(SettingsError, ValueError)


def test_vehicle_names_are_case_insensitive_and_typos_get_a_suggestion():
    assert models.load_vehicle("Prius").name == models.load_vehicle("prius").name
    assert models.load_vehicle("PARALLEL-HEV").name == models.load_vehicle("parallel_hev").name
    with pytest.raises(models.VehicleDataError, match=r"unknown vehicle 'pruis' \(did you mean 'prius'\?\)"):
        models.load_vehicle("pruis")
