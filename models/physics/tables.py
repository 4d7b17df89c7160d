"""Interpolation in the component data: 1-D curves and 2-D maps.

* 1-D: ``np.interp`` (piecewise linear, flat outside the breakpoints); numba compiles
  numpy's own algorithm, so compiled and numpy results are the same floats.
* 2-D: :func:`map2d`, bilinear on a rectilinear grid, clamped at the edges (flat
  extrapolation). In the cell ``(i, j)`` of the query with weights ``tx, ty`` in [0, 1]:
  ``z = (1 - tx) ((1 - ty) z_ij + ty z_i,j+1) + tx ((1 - ty) z_i+1,j + ty z_i+1,j+1)``; the
  cell is the largest ``i <= n - 2`` with ``x_i <= clip(x_q)``. A NaN query gives NaN.
"""
from collections import namedtuple

import numpy as np

from ..jit import njit
from .vector import record_array

#: a 2-D map: breakpoints ``x`` (rows), ``y`` (columns), values ``z`` (len(x) x len(y))
MapRecord = namedtuple("MapRecord", "x y z")


def map_record(x, y, z) -> MapRecord:
    """A :class:`MapRecord` of contiguous float arrays."""
    f = record_array
    return MapRecord(f(x), f(y), f(z))


@njit
def interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` at one point."""
    return np.interp(x, xp, fp)


@njit
def locate(a, q):
    """Cell ``i`` and weight ``t`` of query ``q`` on breakpoints ``a`` (module docstring)."""
    n = a.size
    qc = min(max(q, a[0]), a[n - 1])
    i = np.searchsorted(a, qc, side="right") - 1
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, (qc - a[i]) / (a[i + 1] - a[i])


@njit
def map2d(m, xq, yq):
    """The map ``m`` (:class:`MapRecord`) at ``(xq, yq)``, bilinear and clamped."""
    if xq != xq or yq != yq:
        return np.nan
    i, tx = locate(m.x, xq)
    j, ty = locate(m.y, yq)
    z = m.z
    return (1 - tx) * ((1 - ty) * z[i, j] + ty * z[i, j + 1]) + tx * ((1 - ty) * z[i + 1, j] + ty * z[i + 1, j + 1])


@njit
def map2d_array(m, xq, yq, out):
    """:func:`map2d` at every point of the flat arrays ``xq``, ``yq`` into ``out``."""
    for k in range(out.size):
        out[k] = map2d(m, xq[k], yq[k])
