"""Thread settings of the compiled kernels (:mod:`models.jit`): ``EMS_NUM_THREADS``, the
OpenMP wait policy, and the grid evaluations cut into pieces."""
from __future__ import annotations

import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from models import jit


def _python(code, **env):
    full = {**os.environ, **env}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=120)


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5", str(numba.config.NUMBA_NUM_THREADS + 1)])
def test_bad_thread_count_names_the_variable_and_the_range(monkeypatch, value):
    monkeypatch.setenv("EMS_NUM_THREADS", value)
    with pytest.raises(ValueError, match=rf"EMS_NUM_THREADS = '{value}' must be a whole number from 1 to "
                                         rf"{numba.config.NUMBA_NUM_THREADS}"):
        jit.env_threads()


def test_thread_count_unset_or_given(monkeypatch):
    monkeypatch.delenv("EMS_NUM_THREADS", raising=False)
    assert jit.env_threads() is None
    monkeypatch.setenv("EMS_NUM_THREADS", " 1 ")
    assert jit.env_threads() == 1 and jit.pool_threads() == 1


def test_thread_count_applies_at_import_and_a_bad_one_stops_it():
    code = "import models, numba; from models.jit import pool_threads; print(numba.get_num_threads(), pool_threads())"
    ok = _python(code, EMS_NUM_THREADS="1")
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.split() == ["1", "1"]
    bad = _python(code, EMS_NUM_THREADS="many")
    assert bad.returncode != 0 and "EMS_NUM_THREADS = 'many' must be a whole number" in bad.stderr


def test_omp_wait_policy_passive_unless_set():
    code = "import os, models; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.stdout.strip() == "PASSIVE", out.stderr
    assert _python(code, OMP_WAIT_POLICY="ACTIVE").stdout.strip() == "ACTIVE"


def test_grid_evaluation_in_pieces_equals_one_loop():
    """A grid evaluation cut into pieces on the pool gives what one loop over all points gives."""
    from models.physics import evaluate
    from models.physics.point import N_OUT
    from models.vehicle import load_vehicle

    pt = load_vehicle("parallel_hev").powertrain
    n = jit.PARALLEL_MIN_POINTS * 3 + 17
    rng = np.random.default_rng(0)
    w, t, dw = rng.uniform(0, 150, n), rng.uniform(-1500, 1500, n), rng.uniform(-10, 10, n)
    a, b, g = rng.uniform(0, 40e3, n), np.zeros(n), np.zeros(n, np.int64)
    one, cut = np.empty((n, N_OUT)), np.empty((n, N_OUT))
    evaluate.points(pt.record, 0, w, t, dw, a, b, g, one)
    jit.run_threaded(evaluate.points, (pt.record, 0, w, t, dw, a, b, g, cut), per_point=(2, 3, 4, 5, 6, 7, 8))
    assert np.array_equal(one, cut, equal_nan=True)
