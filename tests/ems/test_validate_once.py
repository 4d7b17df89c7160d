"""A solve carries its policy: ``Result.controller()`` is built from the solve's own work,
``ems.validate(result)`` runs the forward model without solving again, and
``ems.validate(strategy, problem)`` runs the algorithm once."""
import pytest

import ems


@pytest.fixture(scope="module")
def problem():
    return ems.Problem(vehicle="prius", cycle="ECE", soc_init=0.6)


@pytest.mark.parametrize("name", ["dp", "ecms", "aecms", "thermostat", "rules"])
def test_validate_solves_once_and_equals_validating_the_result(problem, name, monkeypatch, assert_same_run):
    strategy = ems.strategy(name)
    calls = []
    cls = type(strategy)
    original = cls._solve
    monkeypatch.setattr(cls, "_solve", lambda self, p: calls.append(1) or original(self, p))
    fwd = ems.validate(strategy, problem)
    assert len(calls) == 1
    res = strategy.solve(problem)
    assert len(calls) == 2
    again = ems.validate(res)
    assert len(calls) == 2  # no second solve
    assert fwd.passed == again.passed
    assert_same_run(fwd.run, again.run)


def test_controller_of_a_result_is_fresh_each_call(problem):
    res = ems.Thermostat().solve(problem)
    assert res.controller() is not res.controller()


def test_validate_arguments_are_checked(problem):
    res = ems.Thermostat().solve(problem)
    with pytest.raises(TypeError, match="takes no problem"):
        ems.validate(res, problem)
    with pytest.raises(TypeError, match="give the problem"):
        ems.validate(ems.Thermostat())
