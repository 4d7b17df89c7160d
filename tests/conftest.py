"""Shared by the tests: bit-for-bit comparison of two forward runs."""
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
