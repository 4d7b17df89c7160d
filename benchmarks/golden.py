"""Golden table: every figure of the backward and forward matrices, to check a refactor to 1e-9.

Records, through the public API only (``ems``, ``models``), one row per run:

* backward model: every vehicle (``models.vehicle_names()``) x strategy (dp, ecms, aecms,
  thermostat, rules, ocp) x cycle (NEDC, WLTC3b, UDDS, HWFET), charge-sustaining from SOC 0.6
  (``ems.strategy(name).solve(ems.Problem(vehicle=v, cycle=c, soc_init=0.6))``): fuel [g], final
  SOC [-], engine starts [-] and fuel [L/100km];
* forward model: the matrix of ``benchmarks/forward_validation.py`` at its defaults (cycles NEDC,
  WLTC3b; strategies dp, ecms, thermostat; every vehicle; ``ems.validate(strategy, problem)`` at
  the default forward step): fuel, final SOC, ``passed``, the speed error and every figure of
  ``ForwardResult.summary()``.

Columns: ``model`` ("backward" / "forward"), ``vehicle``, ``cycle``, ``strategy`` (the key of a
row); ``status``: "ok" when the solve / validation returned, else ``"ExceptionClass: message"``
(each run is caught on its own, so one failure does not stop the table); ``result_status``: the
status of the backward ``ems.Result`` ("ok", "soc_target_missed", "infeasible",
"cycle_infeasible", "no_solution"; for a forward row that of its backward prediction); then the
figures. Text columns (``reasons``, ``deficit``, ``fuel_judged``, ``message``) are recorded for
reading but compared only with ``--text``; wall times (``wall_time [s]``, ``computation_time
[s]``) are never compared.

Commands (from the repository root)::

    python benchmarks/golden.py record --out golden.csv [--vehicles ...] [--cycles ...]
                                       [--strategies ...] [--forward-cycles NEDC WLTC3b]
                                       [--forward-strategies dp ecms thermostat] [--no-forward]
    python benchmarks/golden.py compare BASELINE.csv [--rtol 1e-9] [--out NEW.csv]
    python benchmarks/golden.py compare BASELINE.csv NEW.csv [--rtol 1e-9]

``compare`` with one file recomputes the rows of BASELINE (the same keys) at the code as it is
now; with two files it compares them. ``--vehicles``, ``--cycles``, ``--strategies`` and
``--model`` restrict the compared rows (in both files) to a subset. It prints every row and
column whose numeric value differs by more than ``rtol`` relative (``|a - b| > max(rtol *
max(|a|, |b|), 1e-12)``; NaN equals NaN), whose status, result status or verdict differs, or
that is missing from one side, then "N of M rows identical"; exit code 1 if any differ.

The recorded baseline of commit 7687ceb is ``benchmarks/golden/baseline_7687ceb.csv``
(a full recording took 17 minutes on two shared cores, numba compilation included; the OCP
runs are about half of it).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import pandas as pd  # noqa: E402

import ems  # noqa: E402
import models  # noqa: E402

STRATEGIES = ["dp", "ecms", "aecms", "thermostat", "rules", "ocp"]
CYCLES = ["NEDC", "WLTC3b", "UDDS", "HWFET"]
FORWARD_CYCLES = ["NEDC", "WLTC3b"]
FORWARD_STRATEGIES = ["dp", "ecms", "thermostat"]
SOC_INIT = 0.6

KEY = ["model", "vehicle", "cycle", "strategy"]
EXACT = ["status", "result_status", "passed"]  # compared as text, exactly
TEXT = ["message", "reasons", "deficit", "fuel_judged"]  # compared only with --text
IGNORED = ["wall_time [s]", "computation_time [s]"]  # timings: never compared
ABS_FLOOR = 1e-12


def _error(e: BaseException) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _text(x) -> str:
    """A text cell as a string ("" for a missing one: None or NaN)."""
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else str(x)


def backward_row(vehicle: str, cycle: str, strategy: str) -> dict:
    row = {"model": "backward", "vehicle": vehicle, "cycle": cycle, "strategy": strategy}
    t0 = time.perf_counter()
    try:
        res = ems.strategy(strategy).solve(ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=SOC_INIT))
        row.update({"status": "ok", "result_status": res.status, "message": " ".join(str(res.message).split()),
                    "fuel [g]": _num(res.fuel_g), "soc_final [-]": _num(res.soc_final),
                    "engine_starts [-]": _num(res.engine_starts), "fuel [L/100km]": _num(res.fuel_l_per_100km)})
    except Exception as e:  # noqa: BLE001 -- one failure must not stop the table
        row.update({"status": _error(e), "result_status": ""})
    row["wall_time [s]"] = time.perf_counter() - t0
    return row


def forward_row(vehicle: str, cycle: str, strategy: str) -> dict:
    row = {"model": "forward", "vehicle": vehicle, "cycle": cycle, "strategy": strategy}
    t0 = time.perf_counter()
    try:
        f = ems.validate(ems.strategy(strategy), ems.Problem(vehicle=vehicle, cycle=cycle, soc_init=SOC_INIT))
        row.update({"status": "ok", "result_status": f.backward.status,
                    "message": " ".join(str(f.backward.message).split()), "passed": bool(f.passed),
                    "fuel [g]": _num(f.fuel_g), "soc_final [-]": _num(f.soc_final),
                    "engine_starts [-]": _num(f.run.engine_starts) if f.run is not None else float("nan"),
                    "fuel [L/100km]": _num(f.fuel_l_per_100km), "speed_error_max [km/h]": _num(f.speed_error_max_kmh)})
        for k, v in f.summary().items():
            if k in ("vehicle", "cycle", "strategy", "passed"):
                continue
            if k in TEXT:
                row[k] = " ".join(str(v).split())
            elif k not in IGNORED:
                row[k] = _num(v)
    except Exception as e:  # noqa: BLE001
        row.update({"status": _error(e), "result_status": ""})
    row["wall_time [s]"] = time.perf_counter() - t0
    return row


def run_keys(keys, out: str = "") -> pd.DataFrame:
    """Compute the rows of ``keys`` ((model, vehicle, cycle, strategy) tuples), one at a time,
    printing a progress line per run; written to ``out`` (CSV) when given."""
    rows, t_all = [], time.perf_counter()
    for i, (model, v, c, s) in enumerate(keys, 1):
        row = (forward_row if model == "forward" else backward_row)(v, c, s)
        rows.append(row)
        figs = (f"fuel {row['fuel [L/100km]']:7.4f} L/100km  SOC {row['soc_final [-]']:.5f}  "
                f"starts {row['engine_starts [-]']:3.0f}" if "fuel [L/100km]" in row else "")
        if model == "forward" and "passed" in row:
            figs += f"  {'PASS' if row['passed'] else 'FAIL'}  v err {row['speed_error_max [km/h]']:.2f} km/h"
        print(f"[{i:3d}/{len(keys)}] {model:8s} {v:13s} {c:7s} {s:10s} {row['wall_time [s]']:6.1f} s  "
              f"{row['status'][:100]:s}  {row['result_status']:s}  {figs}", flush=True)
    df = pd.DataFrame(rows)
    front = [c for c in KEY + EXACT + ["fuel [g]", "soc_final [-]", "engine_starts [-]", "fuel [L/100km]",
                                       "speed_error_max [km/h]"] if c in df.columns]
    df = df[front + [c for c in df.columns if c not in front]]
    if out:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        df.to_csv(out, index=False)
    print(f"{len(df)} rows in {time.perf_counter() - t_all:.0f} s: {int((df['status'] == 'ok').sum())} ok, "
          f"{int((df['status'] != 'ok').sum())} raised" + (f"; written to {out}" if out else ""), flush=True)
    return df


def read(path: str) -> pd.DataFrame:
    df = pd.read_csv(path, keep_default_na=False, na_values=[""],
                     dtype={c: str for c in KEY + EXACT + TEXT})
    for c in KEY + EXACT + TEXT:
        if c in df.columns:
            df[c] = df[c].fillna("")
    return df


def _select(df: pd.DataFrame, a) -> pd.DataFrame:
    for col, vals in (("vehicle", a.vehicles), ("cycle", a.cycles), ("strategy", a.strategies), ("model", a.model)):
        if vals:
            df = df[df[col].isin(vals)]
    return df


def _same(a, b, rtol: float) -> bool:
    x, y = _num(a), _num(b)
    if math.isnan(x) or math.isnan(y):
        return math.isnan(x) and math.isnan(y)
    if math.isinf(x) or math.isinf(y):
        return x == y
    return abs(x - y) <= max(rtol * max(abs(x), abs(y)), ABS_FLOOR)


def diff(base: pd.DataFrame, new: pd.DataFrame, rtol: float = 1e-9, text: bool = False) -> int:
    """Print the differences of ``new`` from ``base``; returns the number of rows that differ."""
    b = {tuple(r[k] for k in KEY): r for r in base.to_dict("records")}
    n = {tuple(r[k] for k in KEY): r for r in new.to_dict("records")}
    keys = list(b) + [k for k in n if k not in b]
    exact = EXACT + (TEXT if text else [])
    bad = 0
    for key in keys:
        name = " ".join(key)
        if key not in n or key not in b:
            print(f"{name}: only in the {'baseline' if key in b else 'new table'}")
            bad += 1
            continue
        rb, rn = b[key], n[key]
        lines = []
        for col in [c for c in rb if c not in KEY] + [c for c in rn if c not in rb]:
            if col in IGNORED or (col in TEXT and not text):
                continue
            vb, vn = rb.get(col, ""), rn.get(col, "")
            if col in exact:
                if _text(vb) != _text(vn):
                    lines.append(f"    {col}: {vb!r} -> {vn!r}")
            elif not _same(vb, vn, rtol):
                x, y = _num(vb), _num(vn)
                rel = (abs(x - y) / max(abs(x), abs(y), ABS_FLOOR) if not (math.isnan(x) or math.isnan(y))
                       else float("nan"))
                lines.append(f"    {col}: {x!r} -> {y!r}  (relative {rel:.3g})")
        if lines:
            bad += 1
            print(f"{name}:")
            print("\n".join(lines))
    print(f"{len(keys) - bad} of {len(keys)} rows identical (rtol {rtol:g}, absolute floor {ABS_FLOOR:g})", flush=True)
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="compute the table and write it")
    rec.add_argument("--out", required=True)
    rec.add_argument("--vehicles", nargs="+", default=None, help="default: models.vehicle_names()")
    rec.add_argument("--cycles", nargs="+", default=CYCLES)
    rec.add_argument("--strategies", nargs="+", default=STRATEGIES)
    rec.add_argument("--forward-cycles", nargs="+", default=FORWARD_CYCLES)
    rec.add_argument("--forward-strategies", nargs="+", default=FORWARD_STRATEGIES)
    rec.add_argument("--no-forward", action="store_true", help="the backward rows only")
    cmp = sub.add_parser("compare", help="compare a baseline with the code now, or with a second table")
    cmp.add_argument("baseline")
    cmp.add_argument("new", nargs="?", default="")
    cmp.add_argument("--rtol", type=float, default=1e-9)
    cmp.add_argument("--out", default="", help="write the recomputed table here (one-file form)")
    cmp.add_argument("--vehicles", nargs="+", default=None)
    cmp.add_argument("--cycles", nargs="+", default=None)
    cmp.add_argument("--strategies", nargs="+", default=None)
    cmp.add_argument("--model", nargs="+", default=None, choices=["backward", "forward"])
    cmp.add_argument("--text", action="store_true", help="also compare the text columns (messages, reasons)")
    a = ap.parse_args(argv)

    if a.cmd == "record":
        vehicles = a.vehicles or models.vehicle_names()
        keys = [("backward", v, c, s) for v in vehicles for s in a.strategies for c in a.cycles]
        if not a.no_forward:  # the order of benchmarks/forward_validation.py
            keys += [("forward", v, c, s) for c in a.forward_cycles for v in vehicles for s in a.forward_strategies]
        run_keys(keys, a.out)
        return 0

    base = _select(read(a.baseline), a)
    if a.new:
        new = _select(read(a.new), a)
    else:
        new = run_keys([tuple(k) for k in base[KEY].itertuples(index=False)], a.out)
        if a.out:
            new = read(a.out)  # through the CSV, like the baseline
        else:
            for c in KEY + EXACT + TEXT:
                if c in new.columns:
                    new[c] = new[c].map(_text)
    return 1 if diff(base, new, a.rtol, a.text) else 0


if __name__ == "__main__":
    raise SystemExit(main())
