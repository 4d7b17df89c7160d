"""Reading component maps (CSV with units in the header) and interpolating them fast.

File formats (all in ``models/data/maps``, provenance in ``models/data/PROVENANCE.md``):

* wide 2-D map: the first header cell is ``"<row axis> [unit] \\ <column axis> [unit]"``,
  the rest of the header holds the column breakpoints, the first column holds the row
  breakpoints. Rows are speeds [rad/s] and columns torques [N m] in every shipped map.
* table: one column per quantity, header ``name [unit]``.

Interpolation is bilinear on the rectilinear grid and clamps at the edges (flat
extrapolation); callers that need another extrapolation extend the grid first.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import VehicleDataError


class _Axis:
    """Fast cell lookup on one strictly increasing breakpoint axis ``a`` (n >= 2 points).

    :meth:`locate` gives exactly the cell that ``searchsorted`` gives, without its binary
    search. A table holds the cell of each point ``s_b = a_0 + b h`` of a uniform grid of
    step ``h = min(diff(a)) / 4``. A query ``q`` looks up bucket
    ``b = max(floor((q - a_0) / h - 1/2), 0)``, so that ``q - 3h/2 < s_b < q`` (the half
    bucket absorbs rounding) and ``(s_b, q]`` holds at most one breakpoint: the table's
    cell is the query's cell or the one below, and one comparison with the next
    breakpoint settles it. Axes that would need more than ``MAX_BUCKETS`` buckets (very
    uneven breakpoints) use ``searchsorted``.
    """

    MAX_BUCKETS = 1 << 16

    def __init__(self, a: np.ndarray):
        self.a = a
        self.lo, self.hi = float(a[0]), float(a[-1])
        self.width = np.diff(a)  # a[i + 1] - a[i], exactly as the weights need it
        h = float(np.min(self.width)) / 4.0
        self.inv_h = 1.0 / h
        self.shift = self.lo + 0.5 * h
        n_buckets = np.ceil((self.hi - self.lo) / h) + 2
        self.cell_of_bucket = None
        if n_buckets <= self.MAX_BUCKETS:
            starts = self.lo + h * np.arange(int(n_buckets))
            self.cell_of_bucket = self._searchsorted(starts)
        # breakpoint above each cell; the last cell is closed above (clamped queries at a_n-1)
        self.next_edge = np.concatenate([a[1:-1], [np.inf]])

    def _searchsorted(self, q):
        """Cell of (clipped) queries by binary search: the largest ``i <= n-2`` with ``a_i <= q``."""
        return np.clip(np.searchsorted(self.a, q, side="right") - 1, 0, self.a.size - 2)

    def locate(self, q):
        """Cell ``i`` and weight ``t`` of queries ``q`` (array or scalar).

        ``qc = clip(q, a_0, a_n-1)``; ``i`` = the largest index <= n-2 with ``a_i <= qc``
        (``searchsorted(a, qc, "right") - 1`` clipped to the cells); ``t = (qc - a_i) /
        (a_i+1 - a_i)`` in [0, 1]. NaN queries give ``t = NaN``.
        """
        qc = np.clip(q, self.lo, self.hi)
        if self.cell_of_bucket is None:
            i = self._searchsorted(qc)
        else:
            b = np.fmax((qc - self.shift) * self.inv_h, 0.0).astype(np.intp)  # fmax also maps NaN to 0
            i = self.cell_of_bucket.take(b)
            i = i + (qc >= self.next_edge.take(i))
        return i, (qc - self.a.take(i)) / self.width.take(i)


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
    _x_axis: _Axis = field(init=False, repr=False, compare=False)
    _y_axis: _Axis = field(init=False, repr=False, compare=False)
    _corners: tuple = field(init=False, repr=False, compare=False)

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
        object.__setattr__(self, "_x_axis", _Axis(x))
        object.__setattr__(self, "_y_axis", _Axis(y))
        # corner values of every cell (i, j), flat at i * (ny - 1) + j: z00, z01, z10, z11
        corners = (z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:])
        object.__setattr__(self, "_corners", tuple(np.ascontiguousarray(c).ravel() for c in corners))

    def __call__(self, xq, yq) -> np.ndarray:
        """Interpolate at query points (broadcast together); clamps outside the grid.

        In cell ``(i, j)`` with weights ``tx, ty`` (see :meth:`_Axis.locate`):
        ``z = (1 - tx) ((1 - ty) z_ij + ty z_i,j+1) + tx ((1 - ty) z_i+1,j + ty z_i+1,j+1)``.
        """
        # each axis is located at its own shape (a step-only speed is located once per
        # step, not once per control); cell and weights then broadcast
        i, tx = self._x_axis.locate(np.asarray(xq, dtype=float))
        j, ty = self._y_axis.locate(np.asarray(yq, dtype=float))
        cell = i * (self.y.size - 1) + j
        z00, z01, z10, z11 = (c.take(cell) for c in self._corners)
        return (1 - tx) * ((1 - ty) * z00 + ty * z01) + tx * ((1 - ty) * z10 + ty * z11)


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
        raise VehicleDataError(f"map file '{path}', line 1: first cell {rows[0][0]!r} must read 'row [unit] \\ column [unit]'")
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
