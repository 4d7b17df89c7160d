"""Every topology's operating point behind one function, and the compiled loops over it.

A topology's record type is registered with its point function
``point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out)`` (:func:`register_topology`):
``w_wheel`` [rad/s], ``t_wheel`` [N m] at the driven wheels (the vehicle's: body and wheels),
``dw_wheel`` [rad/s^2] their angular acceleration (the parts geared to them are accelerated
too, :func:`.driveline.geared_torque`), ``a`` the engine (or genset)
power [W], ``b`` the explicit control of ``mode`` 1 (CVT ratio or gear, engine speed,
engine torque) or the equivalence factor of ``MODE_EQUIVALENT`` (:mod:`.point`: the power
split's engine speed, the CVT's ratio chosen on equivalent fuel), ``gear`` the step's
gear; the point's fields go into ``out`` (``N_OUT`` floats, :mod:`.point`).
:func:`operating_point` dispatches on the record's type at compile time, so the loops here
serve every registered topology.
"""
from numba.extending import overload

from ..jit import noalloc, point_loop
from . import conventional, parallel, power_split, series
from .driveline import book_brake_share, brake_kept, brake_split

_POINTS = {}


@noalloc
def _no_tables(rec, a, fuel, order, ok):
    pass


def register_topology(record_class, point, prepare=None, point_tabled=None, table_width=None):
    """Register the compiled point function of a topology's record type (module docstring),
    and, for a topology whose point searches an inner choice over candidates (the power
    split's engine speed), the search's tables per control: ``prepare(rec, a, fuel, order,
    ok)`` fills them for control ``a``, ``point_tabled(rec, mode, w_wheel, t_wheel, dw_wheel,
    a, b, gear, fuel, order, ok, out)`` is ``point`` with them, ``table_width(rec)`` their length
    (:func:`prepared_point`)."""
    _POINTS[record_class] = (point, prepare or _no_tables, point_tabled or _untabled, table_width or _one)


def _registered(rec):
    cls = getattr(rec, "instance_class", None) or type(rec)
    if cls not in _POINTS:
        raise TypeError(f"no topology registered for record type {cls.__name__} "
                        f"(models.physics.evaluate.register_topology)")
    return _POINTS[cls]


def _point_of(rec):
    return _registered(rec)[0]


def table_width(rec) -> int:
    """Length of a row of the candidate tables of :func:`prepare_point` for record ``rec``."""
    return _registered(rec)[3](rec)


def prepare_point(rec, a, fuel, order, ok):
    """Fill the candidate tables (``fuel`` float, ``order`` int64, ``ok`` bool, each
    :func:`table_width` long) of control ``a`` (an engine or genset power): what
    :func:`prepared_point` needs to evaluate it at any step without searching its candidates
    again (nothing to fill for a topology without such a search)."""
    return _registered(rec)[1](rec, a, fuel, order, ok)


def prepared_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out):
    """:func:`operating_point` with the candidate tables of ``a`` from :func:`prepare_point`
    (the same point to the bit)."""
    return _registered(rec)[2](rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out)


@overload(prepare_point)
def _prepare_point(rec, a, fuel, order, ok):
    fn = _registered(rec)[1]
    return lambda rec, a, fuel, order, ok: fn(rec, a, fuel, order, ok)


@overload(prepared_point)
def _prepared_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out):
    fn = _registered(rec)[2]
    return lambda rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out: fn(
        rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out)


def operating_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """The operating point of the topology of record ``rec`` into ``out`` (module docstring)."""
    return _point_of(rec)(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out)


@overload(operating_point)
def _operating_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    fn = _point_of(rec)
    return lambda rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out: fn(rec, mode, w_wheel, t_wheel, dw_wheel, a,
                                                                                b, gear, out)


@noalloc
def _untabled(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, fuel, order, ok, out):
    operating_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out)


def _one(rec) -> int:
    return 1


register_topology(conventional.ConventionalRecord, conventional.point)
register_topology(parallel.ParallelRecord, parallel.point)
register_topology(series.SeriesRecord, series.point)
register_topology(power_split.PowerSplitRecord, power_split.point, power_split.prepare, power_split.point_tabled,
                  power_split.table_width)


@point_loop
def points(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """:func:`operating_point` at every point of the flat arrays into ``out[k]``."""
    for k in range(w_wheel.size):
        operating_point(rec, mode, w_wheel[k], t_wheel[k], dw_wheel[k], a[k], b[k], gear[k], out[k])


@noalloc
def point_into(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out):
    """:func:`operating_point` at one point (the forward model's step)."""
    operating_point(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, out)


@noalloc
def row(rec, w_wheel, t_wheel, dw_wheel, gear, powers, out):
    """The default operating point (mode 0) at each power of ``powers`` at one step."""
    for j in range(powers.size):
        operating_point(rec, 0, w_wheel, t_wheel, dw_wheel, powers[j], 0.0, gear, out[j])


@noalloc
def prepare_rows(rec, a, fuel, order, ok):
    """:func:`prepare_point` for each control of ``a`` into row ``j`` of the tables."""
    for j in range(a.size):
        prepare_point(rec, a[j], fuel[j], order[j], ok[j])


@noalloc
def decision_row(rec, mode, w_wheel, t_wheel, dw_wheel, a, b, gear, share, parent, index, fuel, order, ok, out):
    """Every column ``j`` of a decision grid at one step into ``out[j]``: :func:`prepared_point`
    at ``a[j]``, ``b[j]``, ``gear[j]`` with the candidate tables of row ``index[j]`` (those of
    ``a[j]``, :func:`prepare_rows`) and the friction brakes taking the share ``share[j]`` of a
    braking wheel torque (:func:`.driveline.brake_split`, and of the geared parts'; the wheel power stays
    ``t_wheel w_wheel``, the brakes' part is added to the friction-brake power). Where the
    wheels do not brake a share column repeats its column at share 0, ``parent[j]`` (an
    earlier one): copied."""
    for j in range(a.size):
        if share[j] != 0 and not t_wheel < 0 and parent[j] < j:
            for c in range(out.shape[1]):
                out[j, c] = out[parent[j], c]
            continue
        t, extra = brake_split(t_wheel, w_wheel, share[j])
        i = index[j]
        dw = dw_wheel * brake_kept(t_wheel, share[j])
        prepared_point(rec, mode, w_wheel, t, dw, a[j], b[j], gear[j], fuel[i], order[i], ok[i], out[j])
        book_brake_share(out[j], t_wheel, w_wheel, dw_wheel, extra)
