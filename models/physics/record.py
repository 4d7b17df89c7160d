"""Parameter records: the named tuples that the compiled physics takes.

A record is a :func:`collections.namedtuple` of floats, arrays and other records; numba
compiles it as a struct, so each field is read by name in the kernels. :func:`record`
makes such a class and gives it a fast argument typing: numba types a named tuple at every
call from Python by typing each field anew (tens of microseconds for a vehicle's record,
far more than a one-step kernel computes), so the type of each record instance is kept
(records are immutable and built once per component) and looked up by identity.
"""
import sys
from collections import namedtuple

from numba.core.typing.typeof import _typeof_tuple, typeof_impl

#: ``id(record) -> (record, purpose, numba type)``; cleared when it grows past ``_MAX``
_TYPES = {}
_MAX = 4096


def _typeof_record(val, c):
    hit = _TYPES.get(id(val))
    if hit is not None and hit[0] is val and hit[1] == c.purpose:
        return hit[2]
    t = _typeof_tuple(val, c)
    if t is not None:
        if len(_TYPES) >= _MAX:
            _TYPES.clear()
        _TYPES[id(val)] = (val, c.purpose, t)
    return t


def record(name: str, fields: str):
    """A named-tuple record class ``name`` with ``fields`` (space-separated), defined in the
    calling module, typed by numba once per instance (module docstring)."""
    cls = namedtuple(name, fields, module=sys._getframe(1).f_globals["__name__"])
    typeof_impl.register(cls)(_typeof_record)
    return cls
