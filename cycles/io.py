"""Reading and writing drive-cycle CSV files with units in the header.

File format
-----------
A comma-separated text file (UTF-8, an optional byte-order mark is tolerated). Lines
whose first non-blank character is ``#`` are comments; blank lines are skipped. The
first other line is the header; each column is ``name [unit]``:

=========  ======================  ========  =========================================
column     units                   required  meaning
=========  ======================  ========  =========================================
``time``   ``s``, ``min``, ``h``   yes       sample time, strictly increasing
``speed``  ``m/s``, ``km/h``,      yes       vehicle speed, >= 0
           ``mph``
``grade``  ``-``, ``%``, ``rad``   no        road grade: rise/run, percent, or angle
``gear``   ``-`` (or no unit)      no        integer >= 0, 0 = neutral / clutch open
=========  ======================  ========  =========================================

Names and units are matched case-insensitively and spaces are ignored
(``Speed[KM/H]`` and ``speed [ km/h ]`` both work). Other columns are ignored. Every
problem raises :class:`~cycles.errors.CycleError` with a message that names the file,
the 1-based line number, the column, the offending value and what was expected.

The cycle files shipped in ``cycles/data`` use this format and are read by
:func:`read_csv`.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from .cycle import Cycle
from .errors import CycleError

__all__ = ["read_csv", "write_csv", "TIME_UNITS", "SPEED_UNITS", "GRADE_UNITS"]

#: Time units: factor to s.
TIME_UNITS: dict[str, float] = {"s": 1.0, "min": 60.0, "h": 3600.0}
#: Speed units: factor to m/s.
SPEED_UNITS: dict[str, float] = {"m/s": 1.0, "km/h": 1.0 / 3.6, "mph": 0.44704}
#: Grade units (rise/run, percent, angle in rad).
GRADE_UNITS: tuple[str, ...] = ("-", "%", "rad")
GEAR_UNITS: tuple[str, ...] = ("-", "")

_REQUIRED = ("time [s|min|h]", "speed [m/s|km/h|mph]")
_UNITS: dict[str, tuple[str, ...]] = {
    "time": tuple(TIME_UNITS),
    "speed": tuple(SPEED_UNITS),
    "grade": GRADE_UNITS,
    "gear": GEAR_UNITS,
}
_HEADER_RE = re.compile(r"^(?P<name>[^\[\]]*?)\s*(?:\[(?P<unit>[^\[\]]*)\])?\s*$")


def _norm(s: str) -> str:
    return re.sub(r"\s+", "", s).lower()


class _Where:
    """Formats error messages for one file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def err(self, msg: str, line: int | None = None) -> CycleError:
        at = f", line {line}" if line is not None else ""
        return CycleError(f"cycle file '{self.path}'{at}: {msg}")


def read_csv(path: str | os.PathLike[str], name: str | None = None) -> Cycle:
    """Read a drive cycle from a CSV file with units in the header.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file (format in the module docstring).
    name : str, optional
        Name of the cycle; default: the file name without its extension.

    Returns
    -------
    Cycle
        Time converted to s, speed to m/s, grade to rise/run (``%`` / 100, ``rad`` ->
        tan), gear as integers.

    Raises
    ------
    CycleError
        Missing, unreadable or empty file; missing required column (the message lists
        the columns found and the ones required); unknown unit (lists the allowed ones);
        duplicated column; wrong number of cells; non-numeric, non-finite or negative
        speed; time not strictly increasing; non-integer or negative gear; fewer than 2
        data rows.
    """
    p = Path(path)
    w = _Where(p)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise w.err("file not found") from None
    except IsADirectoryError:
        raise w.err("is a directory, not a file") from None
    except OSError as exc:
        raise w.err(f"cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise w.err(f"is not UTF-8 text (byte {exc.start} is not valid UTF-8)") from None

    lines = text.splitlines()
    header_line = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s and not s.startswith("#"):
            header_line = i
            break
    if header_line is None:
        raise w.err(
            "the file is empty (no header line; expected a header such as 'time [s],speed [km/h]')",
            line=len(lines) + 1 if lines else 1,
        )
    hl = header_line + 1
    header_cells = [c.strip() for c in lines[header_line].split(",")]

    cols: dict[str, tuple[int, str]] = {}  # kind -> (column index, unit)
    for j, cell in enumerate(header_cells):
        m = _HEADER_RE.match(cell)
        if not m:
            continue
        kind = _norm(m.group("name"))
        if kind not in _UNITS:
            continue
        unit = _norm(m.group("unit")) if m.group("unit") is not None else ""
        allowed = _UNITS[kind]
        if unit not in allowed:
            allowed_txt = ", ".join(u for u in allowed if u)
            what = "has no unit" if unit == "" else f"has unknown unit '{m.group('unit').strip()}'"
            raise w.err(f"column '{cell}' {what} (allowed units for {kind}: {allowed_txt})", line=hl)
        if kind in cols:
            raise w.err(
                f"column '{cell}' duplicates column '{header_cells[cols[kind][0]]}' (each column may appear once)",
                line=hl,
            )
        cols[kind] = (j, unit)
    missing = [r for r in _REQUIRED if r.split()[0] not in cols]
    if missing:
        found = ", ".join(f"'{c}'" for c in header_cells)
        raise w.err(
            f"missing required column {' and '.join(repr(m) for m in missing)}; found columns {found}; "
            f"required: {', '.join(repr(r) for r in _REQUIRED)} (optional: 'grade [-|%|rad]', 'gear [-]')",
            line=hl,
        )

    ncols = len(header_cells)
    values: dict[str, list[float]] = {k: [] for k in cols}
    line_of_row: list[int] = []
    prev_t: tuple[float, str] | None = None
    for i in range(header_line + 1, len(lines)):
        s = lines[i].strip()
        if not s or s.startswith("#"):
            continue
        ln = i + 1
        cells = [c.strip() for c in lines[i].split(",")]
        if len(cells) != ncols:
            raise w.err(f"{len(cells)} cells, but the header (line {hl}) has {ncols} columns", line=ln)
        for kind, (j, unit) in cols.items():
            cell = cells[j]
            label = f"{kind} [{unit}]" if unit else kind
            if cell == "":
                raise w.err(f"{label} is empty (a number is required)", line=ln)
            try:
                x = float(cell)
            except ValueError:
                raise w.err(f"{label} '{cell}' is not a number", line=ln) from None
            if not math.isfinite(x):
                raise w.err(f"{label} '{cell}' is not finite (values must be finite numbers)", line=ln)
            u = f" {unit}" if unit and unit != "-" else ""
            if kind == "speed" and x < 0:
                raise w.err(f"speed {cell}{u} is negative (speed must be >= 0)", line=ln)
            if kind == "gear" and (x < 0 or x != math.floor(x)):
                raise w.err(f"gear '{cell}' is not an integer >= 0 (0 = neutral, 1, 2, ... = gear)", line=ln)
            if kind == "time":
                if prev_t is not None and not x > prev_t[0]:
                    raise w.err(
                        f"time {cell}{u} is not after the previous {prev_t[1]}{u} (time must increase strictly)",
                        line=ln,
                    )
                prev_t = (x, cell)
            values[kind].append(x)
        line_of_row.append(ln)

    if len(line_of_row) < 2:
        last = line_of_row[-1] if line_of_row else hl
        raise w.err(f"{len(line_of_row)} data row(s); at least 2 are needed", line=last)

    t = np.asarray(values["time"]) * TIME_UNITS[cols["time"][1]]
    v = np.asarray(values["speed"]) * SPEED_UNITS[cols["speed"][1]]
    if cols["time"][1] != "s":
        # conversion could in principle merge two very close times
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise w.err("time is not after the previous one after conversion to s", line=line_of_row[k])
    grade = None
    if "grade" in cols:
        g = np.asarray(values["grade"])
        gu = cols["grade"][1]
        grade = g / 100.0 if gu == "%" else (np.tan(g) if gu == "rad" else g)
    gear = np.asarray(values["gear"]).astype(np.int64) if "gear" in cols else None
    _check_plausible_units(p, cols["speed"][1], cols["time"][1], t, v)
    try:
        return Cycle(name if name is not None else p.stem, t, v, grade=grade, gear=gear, source=f"file '{p}'")
    except CycleError as exc:  # pragma: no cover - every case is caught above
        raise w.err(str(exc)) from None


#: a road vehicle's cycle stays below these (the regulatory cycles: 131 km/h, 3.8 m/s^2)
PLAUSIBLE_MAX_SPEED_KMH = 200.0
PLAUSIBLE_MAX_ACCELERATION_MPS2 = 5.0


class CycleUnitWarning(UserWarning):
    """A cycle file's numbers look like another unit than its header says."""


def _check_plausible_units(path, speed_unit: str, time_unit: str, t, v) -> None:
    """Warn (:class:`CycleUnitWarning`) where the speed or the acceleration is beyond what a
    road vehicle drives, naming the unit the numbers more likely are in."""
    import warnings

    v_max_kmh = float(np.max(v)) * 3.6
    a = np.diff(v) / np.diff(t)
    a_max = float(np.max(np.abs(a))) if a.size else 0.0
    if v_max_kmh > PLAUSIBLE_MAX_SPEED_KMH:
        likely = {"m/s": "km/h", "mph": "km/h"}.get(speed_unit, "m/s")
        warnings.warn(f"cycle file '{path}': top speed {v_max_kmh:.0f} km/h (the column says {speed_unit}) is above "
                      f"{PLAUSIBLE_MAX_SPEED_KMH:.0f} km/h; are the speeds in {likely}?", CycleUnitWarning,
                      stacklevel=3)
    elif a_max > PLAUSIBLE_MAX_ACCELERATION_MPS2:
        hint = "min" if time_unit == "s" else "s"
        warnings.warn(f"cycle file '{path}': acceleration up to {a_max:.1f} m/s^2 is above "
                      f"{PLAUSIBLE_MAX_ACCELERATION_MPS2:.0f} m/s^2; is the time in {hint} or the speed in another "
                      f"unit than {speed_unit}?", CycleUnitWarning, stacklevel=3)


def _fmt(x: float) -> str:
    """Shortest text that reads back as exactly the same float."""
    x = float(x)
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def write_csv(cycle: Cycle, path: str | os.PathLike[str], speed_unit: str = "m/s") -> Path:
    """Write a cycle to a CSV file that :func:`read_csv` reads back.

    Parameters
    ----------
    cycle : Cycle
        The cycle to write.
    path : str or os.PathLike
        Output file (overwritten).
    speed_unit : {"m/s", "km/h", "mph"}, optional
        Unit of the speed column. With the default ``"m/s"`` the file reads back to
        exactly the same arrays; other units round-trip to within a few ulp.

    Returns
    -------
    pathlib.Path
        The file written.

    Notes
    -----
    Columns: ``time [s]``, ``speed [<unit>]``, then ``grade [-]`` (rise/run) and
    ``gear [-]`` if the cycle has them. Numbers are written with the shortest
    representation that round-trips (``repr``).
    """
    unit = _norm(speed_unit)
    if unit not in SPEED_UNITS:
        raise CycleError(f"write_csv: unknown speed unit {speed_unit!r} (allowed: {', '.join(SPEED_UNITS)})")
    p = Path(path)
    v = cycle.speed_mps / SPEED_UNITS[unit] if unit != "m/s" else cycle.speed_mps
    header = ["time [s]", f"speed [{unit}]"]
    cols = [cycle.time_s, v]
    if cycle.grade is not None:
        header.append("grade [-]")
        cols.append(cycle.grade)
    rows = [",".join(header)]
    for k in range(len(cycle)):
        cells = [_fmt(c[k]) for c in cols]
        if cycle.gear is not None:
            cells.append(str(int(cycle.gear[k])))
        rows.append(",".join(cells))
    if cycle.gear is not None:
        rows[0] += ",gear [-]"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8", newline="\n")
    return p
