"""The lab's state behind the page: vehicles, cycles and problems (cached), runs in the
background with their progress, and the history of finished runs.

Nothing here knows about the web page; :mod:`ems.lab.app` calls it. Every input goes through
the toolbox's own loaders and checks (``models.load_vehicle`` with overrides,
``cycles.load``, ``ems.Problem``, ``ems.strategy``), so a bad input gets the message the
CLI gives (a ``ValueError``), raised before anything runs.

A run is solved in a worker thread (:meth:`Lab.start`): the page polls :meth:`Lab.job` for
its progress. The compiled kernels release no GIL-bound work to Python while they run, so
the web server stays responsive. DP's recursion is one compiled call, so its progress is an
estimate: the run's nominal grid cells (stages x SOC points x controls x engine modes) over
the cell rate of the DP runs this lab has finished (``DP_CELLS_PER_S`` before the first).
"""
from __future__ import annotations

import base64
import binascii
import hashlib
import itertools
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

#: nominal DP cells per second assumed before the lab has timed a DP run of its own
DP_CELLS_PER_S = 2.0e8
#: most runs the history keeps (the oldest go first)
MAX_RUNS = 60

#: the vehicle parameters the lab lets a user change: (key, label with unit, override key
#: or a rule of :func:`overrides_for`). Each becomes an ordinary override (``models.load_vehicle``), so it
#: is checked as one.
PARAMETERS = (
    ("mass_kg", "mass [kg]", "chassis.mass_kg"),
    ("drag_coefficient", "drag coefficient Cd [-]", "chassis.drag_coefficient"),
    ("frontal_area_m2", "frontal area A [m²]", "chassis.frontal_area_m2"),
    ("battery_modules", "battery modules in series [-]", "battery.n_series"),
    ("engine_scale", "engine power scale [-]", "engine scale"),
    ("motor_scale", "motor torque scale [-]", "motor.torque_scale"),
    ("final_drive", "final drive ratio [-]", "final drive"),
)


def decode_upload(contents: str, filename: str, kinds: tuple[str, ...]) -> bytes:
    """The bytes of a browser upload (``data:...;base64,...``); a file whose name does not end
    in one of ``kinds`` or that cannot be decoded raises ``ValueError`` naming it."""
    if not str(filename).lower().endswith(kinds):
        raise ValueError(f"upload {filename!r}: expected a {' or '.join(kinds)} file")
    try:
        return base64.b64decode(str(contents).split(",", 1)[1], validate=True)
    except (IndexError, binascii.Error) as e:
        raise ValueError(f"upload {filename!r}: cannot read the file ({e})") from None


@dataclass
class LabRun:
    """One finished run: what was asked and what came out."""

    id: int
    label: str
    vehicle: str
    vehicle_key: tuple
    cycle: str
    strategy: str
    settings: dict
    soc_init: float
    result: object                       # ems.Result
    forward: object = None               # ems.ForwardResult when validated
    summary: dict = field(default_factory=dict)
    electric: tuple | None = None        # the electric-mode button's window [s], or None

    @property
    def short(self) -> str:
        """``#n strategy``: the run's name in legends."""
        return f"#{self.id} {self.strategy}"

    @property
    def timeseries(self) -> pd.DataFrame:
        return self.result.timeseries

    def kpis(self) -> dict:
        """The headline numbers shown on the page, units in the keys."""
        s = self.summary
        k = {"fuel [L/100km]": s.get("fuel [L/100km]"), "SOC-corrected fuel [L/100km]": s.get(
            "fuel_soc_corrected [L/100km]"), "CO2 [g/km]": s.get("CO2 [g/km]"), "final SOC [-]": s.get("soc_final [-]"),
             "engine starts [-]": s.get("engine_starts [-]"), "computation time [s]": s.get("computation_time [s]")}
        if self.forward is not None and self.forward.run is not None:
            k["forward fuel [L/100km]"] = self.forward.fuel_l_per_100km
            k["forward speed error max [km/h]"] = self.forward.speed_error_max_kmh
            k["forward verdict"] = "passed" if self.forward.passed else "failed: " + "; ".join(self.forward.reasons)
        return k

    def download(self, model: str = "backward") -> pd.DataFrame:
        """The run's time series for download: the backward run's (one row per cycle step)
        or, for a validated run, the forward model's (one row per forward time step)."""
        if model == "forward":
            if self.forward is None or self.forward.run is None:
                raise ValueError(f"run {self.label}: no forward run (tick 'validate on the forward model' and run)")
            return self.forward.timeseries
        return self.timeseries


@dataclass
class Job:
    """A run in progress (or just finished): polled by the page."""

    id: int
    what: str
    estimate_s: float
    started: float = field(default_factory=time.perf_counter)
    phase: str = "starting"
    done: bool = False
    error: str | None = None
    run_id: int | None = None

    def progress(self) -> float:
        """Fraction done, from the elapsed time over the estimate (capped below 1 until done)."""
        if self.done:
            return 1.0
        return min(0.95, (time.perf_counter() - self.started) / max(self.estimate_s, 1e-3))


class Lab:
    """Caches, jobs and the run history of one lab server (shared by its browser tabs)."""

    def __init__(self, upload_dir: str | Path | None = None):
        self._lock = threading.Lock()
        self._vehicles: OrderedDict = OrderedDict()
        self._problems: OrderedDict = OrderedDict()
        self._cycles: dict = {}
        self.runs: OrderedDict[int, LabRun] = OrderedDict()
        self.jobs: dict[int, Job] = {}
        self._ids = itertools.count(1)
        self._dp_rate = DP_CELLS_PER_S
        self._upload_dir = Path(upload_dir or tempfile.mkdtemp(prefix="ems-lab-"))
        self._names: dict[str, str] = {}  # uploaded file's path -> the name the user gave it
        self.warming = False

    # -- inputs --------------------------------------------------------------------------
    def upload(self, contents: str, filename: str, kinds: tuple[str, ...]) -> str:
        """Keep an uploaded file under a name of its content's hash; returns its path."""
        data = decode_upload(contents, filename, kinds)
        suffix = Path(filename).suffix.lower()
        path = self._upload_dir / f"{Path(filename).stem[:40]}-{hashlib.sha1(data).hexdigest()[:10]}{suffix}"
        if not path.exists():
            self._upload_dir.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(path.suffix + ".part")
            tmp.write_bytes(data)
            tmp.replace(path)
        self._names[str(path)] = str(filename)
        return str(path)

    def _load(self, loader, source: str, *args):
        """``loader(source, *args)``; an error about an uploaded file names the file as the
        user named it, not the lab's copy."""
        try:
            return loader(source, *args)
        except ValueError as e:
            if source in self._names:
                raise type(e)(str(e).replace(source, self._names[source])) from None
            raise

    def vehicle(self, source: str, overrides: dict | None = None):
        """``models.load_vehicle(source, overrides)``, cached (a vehicle is immutable)."""
        import models

        key = (source, tuple(sorted((overrides or {}).items())))
        with self._lock:
            if key in self._vehicles:
                self._vehicles.move_to_end(key)
                return self._vehicles[key]
        v = self._load(models.load_vehicle, source, dict(overrides or {}) or None)
        with self._lock:
            self._vehicles[key] = v
            while len(self._vehicles) > 24:
                self._vehicles.popitem(last=False)
        return v

    def cycle(self, source: str):
        """``cycles.load(source)`` (a shipped name or a CSV path), cached."""
        import cycles

        if source not in self._cycles:
            self._cycles[source] = self._load(cycles.load, source)
        return self._cycles[source]

    def problem(self, vehicle_source: str, overrides: dict, cycle_source: str, soc_init: float,
                electric: tuple | None = None):
        """The problem (cached with its demand and control tables, which every strategy shares);
        ``electric``: the time window ``(t0, t1)`` [s] of the driver's electric-mode button
        (:mod:`ems.electric`), or None."""
        import ems

        electric = None if electric is None else (float(electric[0]), float(electric[1]))
        key = (vehicle_source, tuple(sorted((overrides or {}).items())), cycle_source, float(soc_init), electric)
        with self._lock:
            if key in self._problems:
                self._problems.move_to_end(key)
                return self._problems[key], key[:2]
        p = ems.Problem(vehicle=self.vehicle(vehicle_source, overrides), cycle=self.cycle(cycle_source),
                        soc_init=soc_init, electric_request=None if electric is None else {"time_s": [list(electric)]})
        with self._lock:
            self._problems[key] = p
            while len(self._problems) > 12:
                self._problems.popitem(last=False)
        return p, key[:2]

    # -- runs ----------------------------------------------------------------------------
    def start(self, vehicle_source: str, overrides: dict, cycle_source: str, strategy: str, settings: dict,
              soc_init: float = 0.6, validate: bool = False, electric: tuple | None = None) -> Job:
        """Check everything, then solve in a worker thread; returns the job to poll.

        Raises ``ValueError`` (the toolbox's message) for a bad vehicle, cycle, SOC or
        setting before any work starts."""
        import ems

        problem, vkey = self.problem(vehicle_source, overrides, cycle_source, soc_init, electric)
        strat = ems.strategy(strategy, **settings)  # SettingsError before the thread starts
        estimate = self._estimate(problem, strat)
        job = Job(id=next(self._ids), what=f"{strategy} on {problem.vehicle.name} / {problem.cycle.name}",
                  estimate_s=estimate)
        self.jobs[job.id] = job

        def work():
            try:
                job.phase = ("solving" if strategy != "dp" else
                             f"dynamic programming: {self._cells(problem, strat):.2e} nominal grid cells")
                if validate:
                    fwd = ems.validate(strat, problem)
                    res = fwd.backward
                else:
                    fwd, res = None, strat.solve(problem)
                if res.trajectory is None:
                    raise ValueError(f"{strategy}: no result ({res.status}: {res.message})")
                summary = res.summary()
                if strategy == "dp" and summary.get("computation_time [s]"):
                    cells = summary.get("grid_cells_nominal") or self._cells(problem, strat)
                    self._dp_rate = cells / max(summary["computation_time [s]"], 1e-3)
                run = LabRun(id=job.id, label=self._label(job.id, strategy, settings, problem),
                             vehicle=problem.vehicle.name, vehicle_key=vkey, cycle=problem.cycle.name,
                             strategy=strategy, settings=dict(settings), soc_init=float(soc_init), result=res,
                             forward=fwd, summary=summary, electric=problem_electric(problem))
                with self._lock:
                    self.runs[run.id] = run
                    while len(self.runs) > MAX_RUNS:
                        self.runs.popitem(last=False)
                job.run_id = run.id
            except Exception as e:  # shown in the page; the lab goes on
                job.error = f"{type(e).__name__}: {e}" if not isinstance(e, ValueError) else str(e)
            finally:
                job.done = True

        threading.Thread(target=work, daemon=True, name=f"ems-lab-job-{job.id}").start()
        return job

    def job(self, job_id) -> Job | None:
        return self.jobs.get(int(job_id)) if job_id is not None else None

    @staticmethod
    def _cells(problem, strat) -> float:
        s = strat.settings
        return float(problem.n_steps * s["soc_points"] * s["control_points"] * (2 if problem.has_battery else 1))

    def _estimate(self, problem, strat) -> float:
        if strat.name == "dp":
            return 0.3 + self._cells(problem, strat) / self._dp_rate
        return 0.5

    @staticmethod
    def _label(n: int, strategy: str, settings: dict, problem) -> str:
        extra = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in settings.items())
        ev = problem_electric(problem)
        button = "" if ev is None else f" · electric button {ev[0]:g}-{ev[1]:g} s"
        return (f"#{n} {strategy} · {problem.vehicle.name} · {problem.cycle.name}{button}"
                + (f" ({extra})" if extra else ""))

    def compare_table(self, ids) -> pd.DataFrame:
        """Fuel, SOC-corrected fuel and the gap to DP of runs ``ids`` (DP: the best DP run of
        the same vehicle, overrides, cycle, initial SOC and electric-mode button in the history)."""
        rows = []
        runs = [self.runs[i] for i in ids if i in self.runs]
        for r in runs:
            dps = [d.summary["fuel_soc_corrected [L/100km]"] for d in self.runs.values()
                   if d.strategy == "dp" and d.vehicle_key == r.vehicle_key and d.cycle == r.cycle
                   and d.soc_init == r.soc_init and d.electric == r.electric]
            fc = r.summary.get("fuel_soc_corrected [L/100km]", np.nan)
            best = min(dps) if dps else np.nan
            rows.append({"run": r.label, "strategy": r.strategy, "vehicle": r.vehicle, "cycle": r.cycle,
                         "fuel [L/100km]": r.summary.get("fuel [L/100km]", np.nan),
                         "SOC-corrected fuel [L/100km]": fc,
                         "above DP [%]": 100.0 * (fc - best) / best if dps else np.nan,
                         "final SOC [-]": r.summary.get("soc_final [-]", np.nan),
                         "engine starts [-]": r.summary.get("engine_starts [-]", np.nan),
                         "forward speed error max [km/h]": (r.forward.speed_error_max_kmh
                                                            if r.forward is not None and r.forward.run is not None
                                                            else np.nan)})
        return pd.DataFrame(rows)

    # -- warm-up -------------------------------------------------------------------------
    def warm_up(self, vehicle: str = "prius"):
        """Compile (or load from the cache) the kernels of the strategies the lab starts with,
        in the background, so that the first run after an install does not wait for them."""
        from ..warmup import warm_up

        def work():
            self.warming = True
            try:
                warm_up([vehicle], [("thermostat", "thermostat", {}), ("ecms", "ecms", {"equivalence_factor": 2.5}),
                                    ("dp", "dp", {"soc_points": 51, "control_points": 21})], progress=False)
            except Exception:  # a warm-up that fails costs only the first run's time
                pass
            finally:
                self.warming = False

        threading.Thread(target=work, daemon=True, name="ems-lab-warm-up").start()


def problem_electric(problem) -> tuple | None:
    """The electric-mode button's time window ``(t0, t1)`` [s] of a lab problem, or None."""
    req = problem.electric_request
    return None if req is None else tuple(float(x) for x in req["time_s"][0])


def parameter_values(vehicle) -> dict:
    """The current values of :data:`PARAMETERS` for ``vehicle`` (None where it has no such
    part: no battery, no motor, a fixed reduction ...)."""
    c = vehicle.chassis
    d = vehicle.data
    return {"mass_kg": c.mass_kg, "drag_coefficient": c.drag_coefficient, "frontal_area_m2": c.frontal_area_m2,
            "battery_modules": d.get("battery", {}).get("n_series"),
            "engine_scale": 1.0,
            "motor_scale": 1.0 if vehicle.motor is not None and "motor" in d else None,
            "final_drive": _final_drive(d)[1]}


def _final_drive(data: dict):
    dt = data.get("drivetrain", {})
    for k in ("final_drive_ratio", "reduction_ratio"):
        if k in dt:
            return f"drivetrain.{k}", dt[k]
    return None, None


def overrides_for(vehicle, values: dict) -> dict:
    """The overrides that give ``vehicle`` the lab's parameter ``values`` (only those that
    differ from the vehicle's own; scales are relative to the shipped file's)."""
    base = parameter_values(vehicle)
    d = vehicle.data
    out = {}
    for key, _, target in PARAMETERS:
        v = values.get(key)
        if v is None or base.get(key) is None or v == base[key]:
            continue
        if target == "engine scale":
            eng = d.get("engine", {})
            if "target_power_kW" in eng:
                out["engine.target_power_kW"] = float(eng["target_power_kW"]) * float(v)
            else:
                out["engine.power_scale"] = float(eng.get("power_scale", 1.0)) * float(v)
        elif target == "motor.torque_scale":
            out[target] = float(d.get("motor", {}).get("torque_scale", 1.0)) * float(v)
        elif target == "final drive":
            out[_final_drive(d)[0]] = v
        elif target == "battery.n_series":
            if float(v) != int(v):
                raise ValueError(f"battery modules in series = {v}: give a whole number")
            out[target] = int(v)
        else:
            out[target] = float(v)
    return out
