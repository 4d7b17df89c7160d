"""Compile (or load from the cache) the kernels a study needs before its runs start.

The first run after an install, or after any change of the toolbox's sources, compiles the
numba kernels (:mod:`models.jit`): about a minute on a 2-core machine, during which nothing
else moves. :func:`warm_up` does that work first, behind a progress bar that says what is
happening, by solving every (vehicle, strategy) of a study once on the short ECE cycle; the
study's own runs then report computation times without compilation.
"""
from __future__ import annotations

import time

from tqdm import tqdm

from .problem import Problem
from .registry import strategy

WARM_UP_CYCLE = "ECE"


def warm_up(vehicles, strategies, soc_init: float = 0.6, progress: bool = True, validate: bool = False) -> float:
    """Solve each vehicle under each strategy once on the ECE (and with ``validate`` run it
    on the forward model too); returns the seconds it took.

    ``strategies``: ``(label, registry name, settings)`` as :class:`ems.study.Study` has
    them; a strategy swept over several settings is warmed up once (the kernels depend on
    the types of the data, not on the values). With warm kernels this takes a few seconds.
    """
    from .validate import validate as run_forward

    t0 = time.perf_counter()
    first = {}
    for _, name, settings in strategies:
        first.setdefault(name, settings)
    jobs = [(v, name, settings) for v in vehicles for name, settings in first.items()]
    bar = tqdm(jobs, desc="compiling kernels (first run after an install or a change)", disable=not progress,
               leave=False)
    for v, name, settings in bar:
        try:
            res = strategy(name, **settings).solve(Problem(vehicle=v, cycle=WARM_UP_CYCLE, soc_init=soc_init))
            if validate and res.trajectory is not None:
                run_forward(res)
        except Exception:  # noqa: S110 (only compiling here: the study's own run reports what fails)
            continue
    return time.perf_counter() - t0
