"""Interpolation in the component data: 1-D curves and 2-D maps.

* 1-D: :func:`interp`, ``np.interp`` at one point (piecewise linear, flat outside the
  breakpoints): numpy's algorithm, ``slope (x - x_j) + y_j`` in the cell ``j`` that
  ``searchsorted`` gives (:func:`cell`), so compiled and numpy results are the same floats
  (numba's own ``np.interp`` gives them too, but allocates on every call: five times slower).
* 2-D: :func:`map2d`, bilinear on a rectilinear grid, clamped at the edges (flat
  extrapolation). In the cell ``(i, j)`` of the query with weights ``tx, ty`` in [0, 1]:
  ``z = (1 - tx) ((1 - ty) z_ij + ty z_i,j+1) + tx ((1 - ty) z_i+1,j + ty z_i+1,j+1)``; the
  cell is the largest ``i <= n - 2`` with ``x_i <= clip(x_q)``. A NaN query gives NaN.
"""

import numpy as np

from ..jit import noalloc
from .record import record
from .vector import record_array

#: a 2-D map: breakpoints ``x`` (rows), ``y`` (columns), values ``z`` (len(x) x len(y))
MapRecord = record("MapRecord", "x y z")


def map_record(x, y, z) -> MapRecord:
    """A :class:`MapRecord` of contiguous float arrays."""
    f = record_array
    return MapRecord(f(x), f(y), f(z))


@noalloc
def cell(a, x):
    """The largest ``i <= n - 2`` with ``a[i] <= x``, for ``a[0] <= x <= a[n - 1]`` (what
    ``searchsorted(a, x, "right") - 1`` gives there): guessed from a uniform spacing and
    corrected by stepping, exact for any increasing breakpoints."""
    n = a.size
    i = int((x - a[0]) * ((n - 1) / (a[n - 1] - a[0])))
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    while i > 0 and a[i] > x:
        i -= 1
    while i < n - 2 and a[i + 1] <= x:
        i += 1
    return i


@noalloc
def interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` at one point (numpy's algorithm and rounding)."""
    n = xp.size
    if n == 1:
        return fp[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    j = cell(xp, x)
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if r != r:  # inf - inf: numpy's fallbacks
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if r != r and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


@noalloc
def slope_at(x, xp, fp):
    """The slope of the piecewise-linear ``(xp, fp)`` at ``x``: that of the segment holding
    ``x`` (the last one at the last breakpoint), 0 outside the breakpoints (where
    :func:`interp` is flat)."""
    n = xp.size
    if n == 1 or x != x or x < xp[0] or x > xp[n - 1]:
        return 0.0
    j = min(cell(xp, x), n - 2)
    return (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])


@noalloc
def locate(a, q):
    """Cell ``i`` and weight ``t`` of query ``q`` on breakpoints ``a`` (module docstring)."""
    qc = min(max(q, a[0]), a[a.size - 1])
    i = cell(a, qc)
    return i, (qc - a[i]) / (a[i + 1] - a[i])


@noalloc
def map2d(m, xq, yq):
    """The map ``m`` (:class:`MapRecord`) at ``(xq, yq)``, bilinear and clamped."""
    if xq != xq or yq != yq:
        return np.nan
    i, tx = locate(m.x, xq)
    j, ty = locate(m.y, yq)
    z = m.z
    return (1 - tx) * ((1 - ty) * z[i, j] + ty * z[i, j + 1]) + tx * ((1 - ty) * z[i + 1, j] + ty * z[i + 1, j + 1])


@noalloc
def map2d_array(m, xq, yq, out):
    """:func:`map2d` at every point of the flat arrays ``xq``, ``yq`` into ``out``."""
    for k in range(out.size):
        out[k] = map2d(m, xq[k], yq[k])
