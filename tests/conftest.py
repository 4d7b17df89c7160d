"""Shared by the tests: bit-for-bit comparison of two forward runs; the ``slow`` marker for
tests that cannot carry it themselves."""
from dataclasses import fields

import numpy as np
import pytest


def _same(a, b) -> bool:
    return bool(np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True))


@pytest.fixture
def assert_same_run():
    """``assert_same_run(fast, ref)``: two :class:`models.forward.ForwardRun` equal to the last
    bit (every time series, the SOC, the books and every other field)."""
    def check(fast, ref):
        for k in ref.data:
            if k == "engine_state":
                assert list(fast.data[k]) == list(ref.data[k])
            else:
                assert _same(fast.data[k], ref.data[k]), k
        assert _same(fast.soc, ref.soc)
        assert fast.books == ref.books
        for f in fields(type(ref)):
            if f.name not in ("data", "soc", "books", "settings"):
                assert getattr(fast, f.name) == getattr(ref, f.name), f.name

    return check


# ``python -m pytest -m "not slow"`` is the quick run. Most slow tests carry the marker in their
# module (``pytestmark``) or as a decorator; these get it here: the doctests in the packages,
# which cannot carry a marker, and tests in modules being rewritten with the physics kernels
# (to move into those modules once the rewrite has landed). Module paths and test names are
# relative to the repository root, without parameters (every parametrization is marked).
SLOW_MODULES = {
    "tests/ems/test_ecms_policy_speed.py",  # closed-loop compiled policies against the reference
    "tests/models/test_forward_speed_equivalence.py",  # closed loops, every vehicle
    "tests/models/test_evaluate_speed_equivalence.py",  # searches against all candidates, whole NEDC
    "tests/models/test_jit_cache.py",  # fresh processes that compile the kernels
    "tests/ems/test_validate_once.py",  # every strategy solved and validated in closed loop
    "tests/models/test_user_component.py",  # a user machine compiled and run under every strategy
}
SLOW_TESTS = {
    "ems/ocp.py::ems.ocp",
    "ems/dp/hev.py::ems.dp.hev.DynamicProgramming",
    "ems/validate.py::ems.validate.validate",
    "ems/ecms.py::ems.ecms",
    "ems/rules.py::ems.rules",
    "ems/thermostat.py::ems.thermostat",
    "tests/models/test_forward.py::test_closed_loop_results_are_insensitive_to_the_step_size",
    "tests/models/test_forward.py::test_energy_books_close_on_ece_under_dp",
    "tests/models/test_forward.py::test_prius_engine_is_braked_to_rest_by_mg1",
    "tests/models/test_forward.py::test_a_held_engine_power_above_full_load_gives_the_full_load",
    "tests/models/test_forward.py::test_a_braked_stop_ends_while_the_battery_is_at_its_discharge_limit",
    "tests/models/test_forward.py::test_rule_based_controllers_are_judged_at_equal_battery_energy",
    "tests/models/test_forward.py::test_coast_down_follows_the_closed_form",
    "tests/models/test_forward.py::test_series_hev_agreement_and_what_cranking_costs",
    "tests/models/test_forward.py::test_fuel_is_insensitive_to_the_step_size",
    "tests/models/test_forward.py::test_books_hold_the_engines_actual_rotational_energy",
    "tests/models/test_forward.py::test_backward_forward_agreement_under_dp_on_ece",
    "tests/models/test_forward.py::test_planetary_speeds_follow_willis_at_every_step",
    "tests/models/test_forward.py::test_ring_speed_is_the_wheel_speed_through_the_final_drive",
    "tests/models/test_forward.py::test_planetary_torques_balance_at_every_step",
    "tests/models/test_forward.py::test_insight_upshift_on_the_hwfet_under_dp_stays_physical",
    "tests/models/test_forward_dc_machine.py::test_a_fast_controller_approaches_the_quasi_static_machine",
    "tests/models/test_forward_dc_machine.py::test_closed_loop_current_follows_the_first_order_response",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module, _, name = item.nodeid.partition("::")
        if module in SLOW_MODULES or f"{module}::{name.split('[')[0]}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
