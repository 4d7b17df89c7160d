"""Declarative studies: a TOML file says what to run, ``ems study FILE --out DIR`` runs it.

Two kinds of study:

``kind = "matrix"`` (the default): vehicles x cycles x strategies (x settings sweeps), each
run on the backward model and, with ``validate = true``, in closed loop on the forward model
(:func:`ems.validate`). Writes ``results.csv`` (one row per run, units in the column
names), ``timeseries/VEHICLE_CYCLE_LABEL.csv`` and ``report.html`` with the tables, bar
charts of fuel per cycle (runs failing their forward validation hatched), the verdicts
and, where ``parallel_hev`` and ``prius`` are both in the study, their fuel ratio per
cycle and strategy (the 2004 thesis's open question)::

    title = "Topology comparison"
    kind = "matrix"
    vehicles = ["reference_car", "series_hev", "parallel_hev", "prius", "insight"]
    cycles = ["NEDC", "WLTC3b", "UDDS", "HWFET"]     # shipped names or CSV paths (relative to the file)
    soc_init = 0.6                                    # optional: soc_final, soc_tolerance
    validate = true                                   # forward validation of every run
    timeseries = true                                 # write each run's time series

    [[strategies]]
    name = "dp"                                       # a registry name (ems strategies)
    settings = { soc_points = 401 }                   # fixed settings (optional)
    sweep = { control_points = [51, 101] }            # settings swept: one run per combination
    label = "dp"                                      # optional; made from name + sweep otherwise

    [forward]                                         # optional ForwardSettings fields
    dt_s = 0.1

``kind = "fuel-soc"``: the fuel-versus-SOC report of :mod:`ems.report.fuel_soc` for one
``vehicle`` and ``cycle`` (optional ``soc_init``).

Every key is checked before anything runs: an unknown key, vehicle, cycle, strategy or
setting raises :class:`StudyError` naming the file, the key and the allowed values (with
the closest match), so a typo costs nothing.
"""
from __future__ import annotations

import contextlib
import itertools
import shutil
import tempfile
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import pandas as pd

from models.settings import SettingsError, check_keys, check_value, closest

KINDS = ("matrix", "fuel-soc")
COMMON_KEYS = {"title": str, "description": str, "kind": str}
MATRIX_KEYS = {"vehicles": list, "cycles": list, "strategies": list, "soc_init": float, "soc_final": float,
               "soc_tolerance": float, "validate": bool, "timeseries": bool, "forward": dict, "overrides": dict}
FUEL_SOC_KEYS = {"vehicle": str, "cycle": str, "soc_init": float}
STRATEGY_KEYS = {"name": str, "settings": dict, "sweep": dict, "label": str}


class StudyError(SettingsError):
    """A study file that cannot be run (names the file, the key, the value and what is allowed)."""


@dataclass(frozen=True)
class Run:
    """One (vehicle, cycle, strategy with settings) of a matrix study."""

    vehicle: str
    cycle: str
    label: str
    strategy: str
    settings: dict


@dataclass(frozen=True)
class Study:
    """A parsed, checked study file (:func:`load`)."""

    path: Path
    title: str
    kind: str
    description: str = ""
    vehicles: tuple = ()
    cycles: tuple = ()
    strategies: tuple = ()          # (label, name, settings) for every sweep combination
    problem: dict = field(default_factory=dict)
    validate: bool = False
    timeseries: bool = True
    forward: dict = field(default_factory=dict)
    overrides: dict = field(default_factory=dict)  # vehicle data overrides, 'section.field' = value

    def vehicle(self, name: str):
        """The vehicle ``name`` with the study's overrides."""
        import models

        return models.load_vehicle(name, overrides=self.overrides or None)

    def problems(self) -> dict:
        """Every ``(vehicle, cycle)`` problem of a matrix study, built (and so checked: SOC
        windows, overrides, cycles) before any run; raises :class:`StudyError` naming the file."""
        from .problem import Problem

        out = {}
        for v in self.vehicles:
            try:
                veh = self.vehicle(v)
            except ValueError as e:
                raise StudyError(f"study {self.path}: vehicle {v!r} with the overrides {self.overrides}: {e}") from None
            for c in self.cycles:
                try:
                    out[v, c] = Problem(vehicle=veh, cycle=c, **self.problem)
                except ValueError as e:
                    raise StudyError(f"study {self.path}: vehicle {v!r} on cycle {c!r}: {e}") from None
        return out

    def runs(self) -> list[Run]:
        """Every run of a matrix study, vehicles outermost."""
        return [Run(v, c, label, name, settings) for v in self.vehicles for c in self.cycles
                for label, name, settings in self.strategies]


def _check_keys(where: str, table: dict, allowed: dict, file) -> None:
    check_keys(table, allowed, f"study {file}, {where}", error=StudyError)
    for k, v in table.items():
        want = allowed[k]
        ok = isinstance(v, want) and not (want is not bool and isinstance(v, bool))
        if want is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        if not ok:
            raise StudyError(f"study {file}: key {k!r} in {where} = {v!r} must be a {want.__name__}")


def _check_name(file, key, value, allowed) -> None:
    check_value(key, value, f"study {file}", choices=sorted(allowed), error=StudyError)


def _cycle(file: Path, name: str) -> str:
    """A shipped cycle name, or a CSV path relative to the study file (checked by loading it)."""
    import cycles

    if name in cycles.names():
        return name
    path = (file.parent / name) if not Path(name).is_absolute() else Path(name)
    if path.suffix == ".csv" and path.exists():
        cycles.load(path)  # a broken file raises CycleError naming line and column
        return str(path)
    raise StudyError(f"study {file}: cycle {name!r} is neither a shipped cycle "
                     f"{cycles.names()}{closest(name, cycles.names())} nor an existing CSV file")


def _strategies(file, entries) -> tuple:
    from . import registry

    if not entries:
        raise StudyError(f"study {file}: no [[strategies]]; add at least one, e.g. [[strategies]] name = \"dp\"")
    out, labels = [], set()
    for i, e in enumerate(entries):
        where = f"[[strategies]] entry {i + 1}"
        if not isinstance(e, dict):
            raise StudyError(f"study {file}: {where} must be a table with a name, got {e!r}")
        _check_keys(where, e, STRATEGY_KEYS, file)
        if "name" not in e:
            raise StudyError(f"study {file}: {where} has no name; one of {registry.strategy_names()}")
        name = e["name"]
        _check_name(file, f"{where}: strategy", name, registry.strategy_names())
        cls = registry.strategy_class(name)
        fixed, sweep = dict(e.get("settings", {})), dict(e.get("sweep", {}))
        check_keys(list(fixed) + list(sweep), cls.defaults, f"study {file}, {where}: strategy {name!r}", "setting",
                   error=StudyError)
        for k, v in sweep.items():
            if not isinstance(v, list) or not v:
                raise StudyError(f"study {file}: {where}: sweep {k} = {v!r} must be a non-empty list of values")
        keys = list(sweep)
        for combo in itertools.product(*(sweep[k] for k in keys)) if keys else [()]:
            settings = {**fixed, **dict(zip(keys, combo))}
            try:
                cls(**settings)  # SettingsError names the setting and its limit
            except ValueError as err:
                raise StudyError(f"study {file}: {where}: {err}") from None
            label = e.get("label", name)
            if keys:
                label += " " + " ".join(f"{k}={v}" for k, v in zip(keys, combo))
            if label in labels:
                raise StudyError(f"study {file}: {where}: the label {label!r} is used twice; "
                                 f"give each entry its own label")
            labels.add(label)
            out.append((label, name, settings))
    return tuple(out)


def load(path) -> Study:
    """Read and check a study file (see the module docstring); raises :class:`StudyError`.

    Examples
    --------
    >>> import ems.study, pathlib, tempfile
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
    >>> _ = f.write_text('title = "t"\\nvehicles = ["prius"]\\ncycles = ["ECE"]\\n[[strategies]]\\nname = "dp"\\n'
    ...                  '[[strategies]]\\nname = "ecms"\\nsweep = {equivalence_factor = [2.4, 2.6]}\\n')
    >>> [r.label for r in ems.study.load(f).runs()]
    ['dp', 'ecms equivalence_factor=2.4', 'ecms equivalence_factor=2.6']
    >>> _ = f.write_text('title = "t"\\nvehicle = ["prius"]\\n')
    >>> ems.study.load(f)  # doctest: +NORMALIZE_WHITESPACE
    Traceback (most recent call last):
    ...
    ems.study.StudyError: study ...s.toml, the top level: unknown key 'vehicle' (did you mean 'vehicles'?);
    the keys are [...]
    """
    import models

    file = Path(path)
    try:
        data = tomllib.loads(file.read_text())
    except FileNotFoundError:
        raise StudyError(f"study {file}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise StudyError(f"study {file}: not valid TOML: {e}") from None
    kind = data.get("kind", "matrix")
    _check_name(file, "kind", kind, KINDS)
    allowed = {**COMMON_KEYS, **(MATRIX_KEYS if kind == "matrix" else FUEL_SOC_KEYS)}
    _check_keys("the top level", data, allowed, file)
    title = data.get("title", file.stem)
    if kind == "fuel-soc":
        for k in ("vehicle", "cycle"):
            if k not in data:
                raise StudyError(f"study {file}: a fuel-soc study needs {k!r}")
        _check_name(file, "vehicle", data["vehicle"], models.vehicle_names())
        return Study(path=file, title=title, kind=kind, description=data.get("description", ""),
                     vehicles=(data["vehicle"],), cycles=(_cycle(file, data["cycle"]),),
                     problem={"soc_init": float(data.get("soc_init", 0.6))})
    for k in ("vehicles", "cycles", "strategies"):
        if not data.get(k):
            raise StudyError(f"study {file}: a matrix study needs a non-empty {k!r}")
    for v in data["vehicles"]:
        _check_name(file, "vehicle", v, models.vehicle_names())
    cyc = tuple(_cycle(file, c) for c in data["cycles"])
    from models.forward import ForwardSettings

    fwd = dict(data.get("forward", {}))
    check_keys(fwd, [f.name for f in fields(ForwardSettings)], f"study {file}, [forward]", error=StudyError)
    try:
        ForwardSettings(**fwd)
    except ValueError as e:
        raise StudyError(f"study {file}, [forward]: {e}") from None
    problem = {k: float(data[k]) for k in ("soc_init", "soc_final", "soc_tolerance") if k in data}
    problem.setdefault("soc_init", 0.6)
    st = Study(path=file, title=title, kind=kind, description=data.get("description", ""),
               vehicles=tuple(data["vehicles"]), cycles=cyc, strategies=_strategies(file, data["strategies"]),
               problem=problem, validate=bool(data.get("validate", False)),
               timeseries=bool(data.get("timeseries", True)), forward=fwd, overrides=dict(data.get("overrides", {})))
    st.problems()  # every vehicle, override, SOC window and cycle checked before anything runs
    return st


# -- running ---------------------------------------------------------------------------------

def _row(run: Run, res, fwd, problem) -> dict:
    s = res.summary()
    row = {"vehicle": run.vehicle, "cycle": problem.cycle.name, "strategy": run.label, "status": res.status,
           "fuel [L/100km]": s.get("fuel [L/100km]", np.nan), "fuel [g]": s.get("fuel [g]", np.nan),
           "CO2 [g/km]": s.get("CO2 [g/km]", np.nan), "soc_final [-]": s.get("soc_final [-]", np.nan),
           "fuel_soc_corrected [L/100km]": s.get("fuel_soc_corrected [L/100km]", np.nan),
           "engine_starts [-]": s.get("engine_starts [-]", np.nan),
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


def run_matrix(study: Study, out, progress=None) -> pd.DataFrame:
    """Run every (vehicle, cycle, strategy) of a matrix study; writes the time series."""
    from . import registry
    from .validate import validate

    out = Path(out)
    ts_dir = out / "timeseries"
    if study.timeseries:
        ts_dir.mkdir(parents=True, exist_ok=True)
    runs = study.runs()
    problems = study.problems()  # checked before the first run
    rows, last = [], None
    for run in (progress(runs) if progress else runs):
        key = (run.vehicle, run.cycle)
        if last is not None and key != last:
            problems.pop(last, None)  # done with it (runs are ordered by vehicle and cycle): free its tables
        problem, last = problems[key], key  # one problem per vehicle and cycle: its demand and tables are cached
        strat = registry.strategy(run.strategy, **run.settings)
        try:
            if study.validate:
                fwd = validate(strat, problem, **study.forward)
                res = fwd.backward
            else:
                fwd, res = None, strat.solve(problem)
        except Exception as e:  # recorded with its message; the study goes on
            rows.append({"vehicle": run.vehicle, "cycle": problem.cycle.name, "strategy": run.label,
                         "status": "error", "message": f"{type(e).__name__}: {e}"})
            continue
        rows.append(_row(run, res, fwd, problem))
        if study.timeseries and res.trajectory is not None:
            stem = f"{run.vehicle}_{problem.cycle.name}_{run.label}".replace(" ", "_").replace("=", "")
            res.timeseries.to_csv(ts_dir / f"{stem}.csv", index=False)
            if fwd is not None and fwd.run is not None:
                fwd.timeseries.to_csv(ts_dir / f"{stem}_forward.csv", index=False)
    return pd.DataFrame(rows)


def fuel_bars(df: pd.DataFrame, cycle: str):
    """Bar chart of SOC-corrected fuel by vehicle and strategy on one cycle (runs that fail
    their forward validation hatched, runs without a feasible result left out)."""
    import matplotlib.pyplot as plt

    from .report.style import strategy_color

    sub = df[(df["cycle"] == cycle) & df["status"].isin(["ok", "soc_target_missed"])]
    vehicles = list(dict.fromkeys(sub["vehicle"]))
    labels = list(dict.fromkeys(sub["strategy"]))
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / max(1, len(labels))
    for j, lab in enumerate(labels):
        for i, v in enumerate(vehicles):
            r = sub[(sub["vehicle"] == v) & (sub["strategy"] == lab)]
            if not len(r):
                continue
            r = r.iloc[0]
            failed = "forward_passed" in r and not bool(r["forward_passed"])
            ax.bar(i + (j - (len(labels) - 1) / 2) * width, r["fuel_soc_corrected [L/100km]"], width,
                   color=strategy_color(lab), hatch="//" if failed else None, edgecolor="k" if failed else None)
    from matplotlib.patches import Patch

    ax.legend([Patch(color=strategy_color(lab)) for lab in labels], labels, fontsize=8,
              ncol=min(5, max(1, len(labels))))
    ax.set_xticks(range(len(vehicles)), vehicles)
    ax.set_ylabel("SOC-corrected fuel [L/100 km]")
    ax.set_title(f"{cycle}" + (" (hatched: forward validation failed)" if "forward_passed" in sub else ""))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def parallel_vs_prius(df: pd.DataFrame) -> pd.DataFrame | None:
    """SOC-corrected fuel of ``parallel_hev`` and ``prius`` per cycle and strategy, and their
    ratio (None unless both are in the study)."""
    ok = df[df["status"].isin(["ok", "soc_target_missed"])]
    col = "fuel_soc_corrected [L/100km]"
    a = ok[ok["vehicle"] == "parallel_hev"].set_index(["cycle", "strategy"])[col]
    b = ok[ok["vehicle"] == "prius"].set_index(["cycle", "strategy"])[col]
    if not len(a) or not len(b):
        return None
    t = pd.concat({"parallel_hev [L/100km]": a, "prius [L/100km]": b}, axis=1).dropna().reset_index()
    t["parallel / prius [-]"] = t["parallel_hev [L/100km]"] / t["prius [L/100km]"]
    return t


#: short headers of the report's table of every run
_HEADERS = {"fuel_soc_corrected [L/100km]": "SOC-corrected [L/100km]", "soc_final [-]": "final soc [-]",
            "engine_starts [-]": "starts", "computation_time [s]": "time [s]", "forward_passed": "forward passed",
            "forward_fuel_error [%]": "forward fuel [%]",
            "forward_soc_corrected_fuel_error [%]": "forward fuel, SOC-corrected [%]",
            "forward_soc_error [-]": "forward soc error [-]", "speed_error_max [km/h]": "speed error [km/h]"}


def report_matrix(study: Study, df: pd.DataFrame, out, elapsed_s: float, warm_up_s: float | None = None) -> Path:
    """Write ``report.html`` (and PNG figures) for a matrix study's results."""
    import matplotlib.pyplot as plt

    from .report import HtmlReport, compare

    rep = HtmlReport(study.title)
    if study.description:
        rep.text(study.description)
    rep.text(f"Study file {study.path.name}: {len(study.vehicles)} vehicle(s) x {len(study.cycles)} cycle(s) x "
             f"{len(study.strategies)} strategy setting(s), from SOC {study.problem['soc_init']}"
             + (f" to {study.problem['soc_final']}" if "soc_final" in study.problem else " (charge-sustaining)")
             + ". Fuel from the exact backward model; SOC-corrected fuel by the energy method (ems.soc_correction)."
             + (" Every run also driven in closed loop on the forward model (ems.validate): speed within 2 km/h of "
                "the +-1 s band, fuel within 3 % and final SOC within 0.01 of the backward run (the rule-based "
                "strategies, which steer to no final SOC: fuel within 3 % at equal battery energy)."
                if study.validate else ""))
    has_dp = "dp" in set(df["strategy"])
    if has_dp:
        df = compare.with_gap(df)
        rep.heading("Headline: how far each strategy is from the optimum")
        rep.text(compare.headline(df))
        rep.table(compare.gap_table(df), caption="DP's SOC-corrected fuel and each strategy's fuel above it")
    main_cols = [c for c in ("vehicle", "cycle", "strategy", "status", "fuel [L/100km]", "CO2 [g/km]", "soc_final [-]",
                             "fuel_soc_corrected [L/100km]", "above DP [%]", "engine_starts [-]",
                             "computation_time [s]") if c in df]
    fwd_cols = [c for c in ("vehicle", "cycle", "strategy", "forward_passed", "forward_fuel_error [%]",
                            "forward_soc_corrected_fuel_error [%]", "forward_soc_error [-]", "speed_error_max [km/h]",
                            "forward_time [s]") if c in df]
    cycles_in = list(dict.fromkeys(df["cycle"]))
    for c in cycles_in:
        fig = compare.gap_bars(df, c) if has_dp else fuel_bars(df, c)
        rep.figure(fig, f"fuel_{c}", caption=f"{c}: SOC-corrected fuel above DP's per vehicle" if has_dp
                   else f"SOC-corrected fuel on {c}")
        plt.close(fig)
    rep.heading("Every run")
    rep.text(compare.STATUS_NOTE)
    rep.table(df[main_cols].rename(columns=_HEADERS), caption="every run (results.csv has every column)")
    pvp = parallel_vs_prius(df)
    if pvp is not None:
        rep.heading("Is the parallel HEV more fuel-efficient than the Prius?")
        mean = pvp["parallel / prius [-]"].mean()
        rep.text(f"Ratio of SOC-corrected fuel, parallel HEV (CVT) / Prius power split, per cycle and strategy; "
                 f"below 1 the parallel HEV uses less. Mean over the table {mean:.3f}.")
        rep.table(pvp)
    if study.validate:
        rep.heading("Forward validation")
        rep.text("Each run's controller driven in closed loop on the forward model, against its backward run: the "
                 "fuel difference, raw and at equal battery energy, the final SOC difference and the largest speed "
                 "error.")
        rep.table(df[fwd_cols].rename(columns=_HEADERS), caption="every run on the forward model")
        v = df.pivot_table(index="vehicle", columns=["cycle", "strategy"], values="forward_passed", aggfunc="first")
        rep.table(v.map(lambda x: "pass" if x is True else "FAIL" if x is False else "").reset_index(),
                  caption="pass / FAIL per run")
        bad = df[df["forward_passed"] == False]  # noqa: E712  (pandas element-wise)
        if len(bad):
            rep.table(bad[["vehicle", "cycle", "strategy", "forward_reasons", "deficit"]], caption="why runs failed")
    bad = df[~df["status"].isin(["ok", "soc_target_missed"])]
    if len(bad):
        rep.heading("Runs without a feasible backward result", 3)
        rep.table(bad[["vehicle", "cycle", "strategy", "status", "message"]])
    rep.text(f"Total run time {elapsed_s:.1f} s" + (f", after {warm_up_s:.1f} s of compiling (or loading from the "
                                                   f"cache) the kernels, which the computation times above leave out."
                                                   if warm_up_s is not None else "."))
    return rep.write(out)


def run(study: Study | str | Path, out, progress=None) -> tuple[pd.DataFrame, Path]:
    """Run a study (a :class:`Study` or a file path) into ``out``; returns its table and the
    path of ``report.html``."""
    import matplotlib

    matplotlib.use("Agg")
    if not isinstance(study, Study):
        study = load(study)
    out = Path(out)
    t0 = time.perf_counter()
    with staged(out) as stage:
        if study.kind == "fuel-soc":
            from .report import fuel_soc

            df = fuel_soc.build(study.vehicles[0], study.cycles[0], stage, soc_init=study.problem["soc_init"],
                                progress=progress)
        else:
            from .warmup import warm_up

            t_warm = warm_up(study.vehicles, study.strategies, study.problem["soc_init"], progress is not None,
                             study.validate)
            t0 = time.perf_counter()
            df = run_matrix(study, stage, progress)
            df.to_csv(stage / "results.csv", index=False)
            report_matrix(study, df, stage, time.perf_counter() - t0, t_warm)
    return df, out / "report.html"


@contextlib.contextmanager
def staged(out: Path):
    """A fresh folder to write a study's outputs into; on success its contents move into
    ``out`` (replacing files and folders of the same name), on any failure it is removed,
    so that ``out`` holds either the complete outputs or nothing new."""
    stage = Path(tempfile.mkdtemp(prefix="hev-ems-study-"))
    try:
        yield stage
        out.mkdir(parents=True, exist_ok=True)
        for item in stage.iterdir():
            target = out / item.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            shutil.move(str(item), str(target))
    finally:
        shutil.rmtree(stage, ignore_errors=True)
