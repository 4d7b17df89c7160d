"""Reading component maps (CSV with units in the header) and interpolating them fast.

File formats (all in ``models/data/maps``, provenance in ``models/data/PROVENANCE.md``):

* wide 2-D map: the first header cell is ``"<row axis> [unit] \\ <column axis> [unit]"``,
  the rest of the header holds the column breakpoints, the first column holds the row
  breakpoints. Rows are speeds [rad/s] and columns torques [N m] in every shipped map.
* table: one column per quantity, header ``name [unit]``.

Interpolation is bilinear on the rectilinear grid and clamps at the edges (flat
extrapolation; :mod:`models.physics.tables`); callers that need another extrapolation
extend the grid first.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import VehicleDataError
from .physics.tables import MapRecord, map2d_array, map_record
from .physics.vector import apply


@dataclass(frozen=True)
class Map2D:
    """A function z(x, y) given on a rectilinear grid, interpolated bilinearly.

    Parameters
    ----------
    x, y : numpy.ndarray
        Strictly increasing breakpoints of the rows and the columns.
    z : numpy.ndarray
        Values, shape ``(len(x), len(y))``.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    record: MapRecord = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        x, y, z = (np.asarray(a, dtype=float) for a in (self.x, self.y, self.z))
        if z.shape != (x.size, y.size):
            raise VehicleDataError(f"map values have shape {z.shape}, expected {(x.size, y.size)}")
        for name, a in (("row", x), ("column", y)):
            if a.size < 2 or np.any(np.diff(a) <= 0):
                raise VehicleDataError(f"map {name} breakpoints must increase strictly: {a}")
        if not np.all(np.isfinite(z)):
            raise VehicleDataError("map values must be finite")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "record", map_record(x, y, z))

    def __call__(self, xq, yq) -> np.ndarray:
        """Interpolate at query points (broadcast together); clamps outside the grid
        (:func:`models.physics.tables.map2d`)."""
        return apply(map2d_array, self.record, xq, yq)


def _unit_of(header_cell: str, where: str = "") -> tuple[str, str]:
    cell = header_cell.strip()
    if "[" not in cell or not cell.endswith("]"):
        raise VehicleDataError(f"{where}header cell {cell!r} has no unit in brackets")
    name, unit = cell[:-1].split("[", 1)
    return name.strip(), unit.strip()


def read_wide_csv(path: Path, row_unit: str, col_unit: str) -> Map2D:
    """Read a wide 2-D map and check the units of its axes.

    Parameters
    ----------
    path : pathlib.Path
        CSV file in the wide format described in the module docstring.
    row_unit, col_unit : str
        Units the file must state for the row and the column axis (e.g. ``"rad/s"``).
    """
    rows = list(csv.reader(Path(path).read_text().splitlines()))
    head = rows[0][0].split("\\")
    if len(head) != 2:
        raise VehicleDataError(f"map file '{path}', line 1: first cell {rows[0][0]!r} "
                               f"must read 'row [unit] \\ column [unit]'")
    where = f"map file '{path}', line 1: "
    units = (_unit_of(head[0], where)[1], _unit_of(head[1], where)[1])
    if units != (row_unit, col_unit):
        raise VehicleDataError(f"map file '{path}', line 1: axis units {units}, expected {(row_unit, col_unit)}")
    try:
        y = np.array([float(v) for v in rows[0][1:]])
        x = np.array([float(r[0]) for r in rows[1:]])
        z = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    except ValueError as e:
        raise VehicleDataError(f"map file '{path}': non-numeric cell ({e})") from None
    return Map2D(x, y, z)


def read_table_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a table CSV into ``{"name [unit]": array}`` (header cells kept verbatim)."""
    rows = list(csv.reader(Path(path).read_text().splitlines()))
    header = [h.strip() for h in rows[0]]
    for h in header:
        _unit_of(h, f"table file '{path}', line 1: ")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:] if r])
    except ValueError as e:
        raise VehicleDataError(f"table file '{path}': non-numeric cell ({e})") from None
    return {h: data[:, i] for i, h in enumerate(header)}
