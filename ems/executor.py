"""Running a study's runs: in this process, or as tasks on ``dask.distributed``.

Each run is a *task*: a plain dict (vehicle name and overrides, cycle, SOC settings,
strategy and settings, forward settings) that :func:`execute` turns into a result row and
time series in whatever process runs it. A run's own failure (an infeasible cycle, a
strategy that raises) comes back as a row with ``status = "error"`` and the message; the
study goes on.

Where the runs go (:func:`run_tasks`):

* ``workers=1``: in this process, one run after another (for debugging; the same results).
* ``workers=N`` (default: one per core): a local Dask cluster of ``N`` worker processes with
  one thread each.
* ``scheduler="tcp://host:8786"``: an existing Dask cluster (``dask scheduler`` on one
  machine, ``dask worker tcp://host:8786 --nworkers auto --nthreads 1`` on each machine, the
  toolbox installed in the same version on all of them).

Threading: inside a Dask worker each task sets numba's threads to one
(:func:`numba.set_num_threads`), since the workers already use every core (one process per
core); in-process runs keep numba's default (every core) for the DP kernels.
"""
from __future__ import annotations

import collections
import contextlib
import functools
import json
import logging
import math
import os
import time

import numpy as np

_PROBLEMS: collections.OrderedDict = collections.OrderedDict()  # a few problems per process, demand tables cached
_KEEP = 2
CONNECT_TIMEOUT = "10s"  # to an existing scheduler


def _problem_key(task: dict) -> str:
    """Which problem a task runs on: its vehicle, overrides (the design), cycle and SOC settings."""
    return json.dumps([task["vehicle"], task["overrides"], task["cycle"], task["problem"]], sort_keys=True)


def _problem(task: dict):
    from .problem import Problem

    key = _problem_key(task)
    if key in _PROBLEMS:
        _PROBLEMS.move_to_end(key)
        return _PROBLEMS[key]
    import models

    veh = models.load_vehicle(task["vehicle"], overrides=task["overrides"] or None)
    p = Problem(vehicle=veh, cycle=task["cycle"], **task["problem"])
    _PROBLEMS[key] = p
    while len(_PROBLEMS) > _KEEP:
        _PROBLEMS.popitem(last=False)
    return p


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker

        get_worker()
        return True
    except (ImportError, ValueError):
        return False


def result_row(res, fwd, problem) -> dict:
    """The results-table row of one run (units in the column names)."""
    s = res.summary()
    veh = problem.vehicle
    row = {"cycle": problem.cycle.name, "status": res.status,
           "fuel [L/100km]": s.get("fuel [L/100km]", np.nan), "fuel [g]": s.get("fuel [g]", np.nan),
           "CO2 [g/km]": s.get("CO2 [g/km]", np.nan), "soc_final [-]": s.get("soc_final [-]", np.nan),
           "fuel_soc_corrected [L/100km]": s.get("fuel_soc_corrected [L/100km]", np.nan),
           "engine_starts [-]": s.get("engine_starts [-]", np.nan),
           "engine_on_time [s]": s.get("engine_on_time [s]", np.nan),
           "battery_throughput [Ah]": s.get("battery_throughput [Ah]", np.nan),
           "vehicle_mass [kg]": veh.chassis.mass_kg,
           "battery_capacity [kWh]": veh.battery.energy_capacity_Wh / 1e3 if veh.battery is not None else np.nan,
           "computation_time [s]": res.computation_time_s, "message": res.message}
    if fwd is not None:
        f = fwd.summary()
        row.update({"forward_passed": fwd.passed, "forward_fuel [L/100km]": fwd.fuel_l_per_100km,
                    "forward_fuel_error [%]": 100 * f["fuel_error [-]"],
                    "forward_soc_corrected_fuel_error [%]": 100 * f["soc_corrected_fuel_error [-]"],
                    "forward_fuel_judged": f["fuel_judged"], "forward_soc_final [-]": f["soc_final_forward [-]"],
                    "forward_soc_error [-]": f["soc_error [-]"], "speed_error_max [km/h]": f["speed_error_max [km/h]"],
                    "time_outside_band [s]": f["time_outside_band [s]"],
                    "forward_time [s]": fwd.computation_time_s - res.computation_time_s,
                    "forward_reasons": f["reasons"], "deficit": f["deficit"]})
    return row


def execute(task: dict) -> dict:
    """Run one task in this process: ``{"row": dict, "series": {suffix: DataFrame}}``
    (``series``: ``""`` the backward time series, ``"forward"`` the closed loop's)."""
    from . import registry
    from .validate import validate

    if _in_dask_worker():
        from models import jit  # (not "from models.jit import": this module compiles nothing)

        jit.set_threads(1)
    t0 = time.perf_counter()
    try:
        problem = _problem(task)
        strat = registry.strategy(task["strategy"], **task["settings"])
        if task["validate"]:
            fwd = validate(strat, problem, **task["forward"])
            res = fwd.backward
        else:
            fwd, res = None, strat.solve(problem)
    except Exception as e:  # recorded with its message; the study goes on
        return {"row": {"status": "error", "message": f"{type(e).__name__}: {e}",
                        "computation_time [s]": time.perf_counter() - t0}, "series": {}}
    series = {}
    if task["timeseries"] and res.trajectory is not None:
        series[""] = res.timeseries
        if fwd is not None and fwd.run is not None:
            series["forward"] = fwd.timeseries
    return {"row": result_row(res, fwd, problem), "series": series}


def execute_chunk(tasks: list[dict]) -> list[dict]:
    """:func:`execute` for runs of one problem (vehicle, design, cycle) one after another in
    one process, so that they share its demand and tables as in-process runs do."""
    return [execute(t) for t in tasks]


def _lost(e: BaseException) -> dict:
    """The row of a run whose worker was lost (not a result of the run: not stored, so a
    resumed study runs it again)."""
    return {"row": {"status": "error", "message": f"worker lost: {type(e).__name__}: {e}"}, "series": {},
            "lost": True}


@functools.cache
def _cycle_seconds(name: str) -> float:
    import cycles

    return float(cycles.load(name).duration_s)


def _cost(task: dict) -> float:
    """A rough relative cost of a run, to order them (not a result): the cycle's length,
    more for the optimisations (DP, the OCP), twice with a forward validation."""
    return (_cycle_seconds(task["cycle"]) * (4.0 if task["strategy"] in ("dp", "ocp") else 1.0)
            * (2.0 if task["validate"] else 1.0))


def _chunks(tasks: list[dict], n_workers: int) -> list[list[int]]:
    """Indices of ``tasks`` grouped by problem (consecutive runs of one vehicle, design and
    cycle), each group cut into pieces of at most ``len(tasks) / (3 n_workers)`` runs so that
    every worker has work to the end (a study of one problem still runs in parallel)."""
    cap = max(1, math.ceil(len(tasks) / (3 * max(1, n_workers))))
    out, last = [], None
    for i, t in enumerate(tasks):
        key = _problem_key(t)
        if key != last or len(out[-1]) >= cap:
            out.append([])
            last = key
        out[-1].append(i)
    return out


def run_tasks(tasks: list[dict], on_result, workers: int | None = None, scheduler: str | None = None,
              progress: bool = True, desc: str = "runs", warm=None) -> float | None:
    """Run ``tasks`` (module docstring for where) and call ``on_result(index, output)`` in
    this process as each finishes (in the order they finish), behind a progress bar with
    the count done and failed and the time left. Runs of one problem go to one worker
    together (:func:`execute_chunk`). ``warm``: a function run first in every process that
    runs tasks (compiling or loading the kernels, :mod:`ems.warmup`); returns the seconds
    the slowest took, or None without ``warm``."""
    from tqdm import tqdm

    if not tasks:
        return None
    in_process = scheduler is None and (workers == 1 or len(tasks) == 1)
    t_warm = None
    with contextlib.ExitStack() as stack:
        client = None if in_process else stack.enter_context(_client(workers, scheduler, len(tasks)))
        if warm is not None:
            t_warm = _warm_everywhere(client, warm, progress)
        bar = stack.enter_context(tqdm(total=len(tasks), desc=desc, unit="run", disable=not progress, smoothing=0.1))
        failed = 0

        def done(i, out):
            nonlocal failed
            failed += out["row"].get("status") == "error"
            on_result(i, out)
            bar.update()
            if failed:
                bar.set_postfix(failed=failed)

        if client is None:
            for i, t in enumerate(tasks):
                done(i, execute(t))
            return t_warm
        from distributed import as_completed

        # the longest first, so that no worker is left with a long one at the end
        groups = sorted(_chunks(tasks, len(client.scheduler_info()["workers"])),
                        key=lambda g: -sum(_cost(tasks[i]) for i in g))
        futures = client.map(execute_chunk, [[tasks[i] for i in g] for g in groups],
                             key=[f"ems-runs-{tasks[g[0]]['id']}-{len(g)}" for g in groups], pure=False)
        index = {f.key: g for f, g in zip(futures, groups)}
        for fut in as_completed(futures):
            try:
                outs = fut.result()
            except Exception as e:  # the worker died (out of memory, killed): the study goes on
                outs = [_lost(e)] * len(index[fut.key])
            for i, out in zip(index[fut.key], outs):
                done(i, out)
            fut.release()
    return t_warm


def _warm_everywhere(client, warm, progress: bool) -> float:
    """Run ``warm`` in this process (no client) or once on every worker of ``client``, behind
    a progress bar; the seconds the slowest took."""
    from tqdm import tqdm

    if client is None:
        return warm()
    from distributed import as_completed

    workers = list(client.scheduler_info()["workers"])
    futures = [client.submit(_single_threaded, warm, workers=[w], allow_other_workers=False, pure=False)
               for w in workers]
    slowest = 0.0
    with tqdm(total=len(workers), desc=f"compiling or loading the kernels on {len(workers)} workers",
              disable=not progress, leave=False) as bar:
        for fut in as_completed(futures):
            slowest = max(slowest, fut.result())
            bar.update()
    return slowest


@contextlib.contextmanager
def _environ(values: dict):
    """``os.environ`` with ``values`` set for the duration (restored after)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _single_threaded(warm):
    """``warm`` with the calling thread's kernels on one thread (as :func:`execute` runs them
    in a Dask worker)."""
    from models import jit

    jit.set_threads(1)
    return warm()


class _client:
    """A Dask client on a local cluster of ``workers`` processes (one thread each), or on the
    cluster at ``scheduler``; closes what it started."""

    def __init__(self, workers, scheduler, n_tasks):
        self.workers, self.scheduler, self.n_tasks = workers, scheduler, n_tasks
        self.cluster = self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, ValueError, TypeError) as e:
                raise ValueError(f"--scheduler {self.scheduler!r}: no Dask scheduler answers there ({e}); start one "
                                 f"with 'dask scheduler' and give the address it prints (tcp://host:8786)") from None
            return self.client
        import dask

        n = min(self.workers or os.cpu_count() or 1, self.n_tasks)
        env = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        # no dashboard, so none of the sampling that feeds it: the statistical profiler walks the
        # running task's stack every 10 ms (taking the GIL from it), the system monitor every 0.5 s
        quiet = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.interval": "60s"}
        # the workers inherit this process's environment when they are spawned: set there, the
        # thread counts hold even where a worker imports numba before the nanny's ``env`` applies
        # (multiprocessing imports the calling script, and so the toolbox, first)
        with dask.config.set(quiet), _environ(env):
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                        silence_logs=logging.CRITICAL, env=env)
        self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False
