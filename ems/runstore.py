"""A study's results on disk: one record per run, written so that they survive anything.

Layout of a study's output folder ``DIR``::

    DIR/runs/<id>.json               one record per finished run: its specification and result row
    DIR/timeseries/<name>.<id8>.parquet   its time series (backward; ``...forward.<id8>.parquet``)
    DIR/results.parquet, results.csv one row per run of the study (rebuilt from the records)
    DIR/report.html, *.png

A run's **identity** is the SHA-256 of its specification (:func:`run_id`): the vehicle data
after overrides, the cycle (name and the hash of its data), the strategy and its settings,
the problem's SOC settings, the forward settings, the package version and the hash of the
sources and data a result depends on (:func:`code_stamp`). A record is written only after
the run's time series, each file by writing a temporary file in the same folder and
renaming it (:func:`atomic_write`, atomic on POSIX and Windows), so a study killed at any
moment leaves complete files and at most a stray ``.tmp-*`` file, which the next run
removes. A run is complete when its record and its time series exist; running the same
study into the same ``DIR`` again computes only the runs that are not.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import pandas as pd

RUNS = "runs"
TIMESERIES = "timeseries"
TMP_PREFIX = ".tmp-"

#: the parts of the toolbox whose sources or data a run's result depends on (reports, the
#: command line and the study machinery do not change a result)
_RESULT_FREE = ("ems/report", "ems/cli.py", "ems/study.py", "ems/sweep.py", "ems/runstore.py", "ems/executor.py",
                "ems/warmup.py")


@functools.cache
def code_stamp() -> str:
    """Hash of every source and data file of ``cycles``, ``models`` and ``ems`` a result
    depends on (all but reports, the command line and the study machinery)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pkg in ("cycles", "models", "ems"):
        for f in sorted((root / pkg).rglob("*")):
            rel = f.relative_to(root).as_posix()
            if not f.is_file() or "__pycache__" in rel or rel.startswith(_RESULT_FREE):
                continue
            if f.suffix not in (".py", ".toml", ".csv", ".json"):
                continue
            h.update(rel.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _canonical(obj, sort: bool = True):
    """JSON-ready form of a specification (``sort``: dict keys sorted, so order-independent)."""
    if isinstance(obj, dict):
        keys = sorted(obj, key=str) if sort else list(obj)
        return {str(k): _canonical(obj[k], sort) for k in keys}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v, sort) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return obj.item()
    return obj


def run_id(spec: dict) -> str:
    """The identity of a run: SHA-256 (hex, 20 characters) of its canonical specification."""
    text = json.dumps(_canonical(spec), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def atomic_write(path: Path, write) -> Path:
    """Write ``path`` by ``write(tmp_path)`` into a temporary file beside it, then rename it
    over ``path`` (so ``path`` is either the old complete file or the new complete one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def write_frame(path: Path, df: pd.DataFrame) -> Path:
    """A DataFrame as Parquet (``.parquet``) or CSV (``.csv``), atomically."""
    if Path(path).suffix == ".parquet":
        return atomic_write(path, lambda p: df.to_parquet(p, index=False))
    return atomic_write(path, lambda p: df.to_csv(p, index=False))


class RunStore:
    """The records and time series of the runs of a study folder (module docstring)."""

    def __init__(self, out):
        self.out = Path(out)
        self.runs = self.out / RUNS
        self.timeseries = self.out / TIMESERIES

    def clean(self) -> None:
        """Remove the temporary files (and staging folders) a killed study may have left."""
        for folder in (self.out, self.runs, self.timeseries):
            if folder.is_dir():
                for f in folder.glob(TMP_PREFIX + "*"):
                    if f.is_dir():
                        shutil.rmtree(f, ignore_errors=True)
                    else:
                        with contextlib.suppress(OSError):
                            f.unlink()

    def record(self, rid: str) -> dict | None:
        """The record of run ``rid`` if it is complete (record and time series present), else None."""
        f = self.runs / f"{rid}.json"
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError):
            return None
        if not all((self.timeseries / name).is_file() for name in rec.get("timeseries", [])):
            return None
        return rec

    def save(self, rid: str, spec: dict, row: dict, series: dict[str, pd.DataFrame], stem: str) -> dict:
        """Write a finished run: its time series first (``series``: suffix -> DataFrame, e.g.
        ``{"": backward, "forward": forward}``), then its record; returns the record."""
        names = []
        for suffix, df in series.items():
            name = f"{stem}{'_' + suffix if suffix else ''}.{rid[:8]}.parquet"
            write_frame(self.timeseries / name, df)
            names.append(name)
        rec = {"id": rid, "spec": _canonical(spec), "row": _canonical(row, sort=False), "timeseries": names}
        write_text(self.runs / f"{rid}.json", json.dumps(rec, allow_nan=True, indent=1))
        return rec
