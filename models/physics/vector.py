"""Apply a compiled scalar function of a record to broadcast numpy arrays.

The numpy methods of the components (``Engine.fuel_rate(w, T)`` on arrays of any shape)
call the compiled loop of the same scalar function (:mod:`models.physics`); this helper
broadcasts the inputs, flattens them to contiguous float arrays (one compiled
specialisation per loop), and shapes the outputs back.
"""
import numpy as np


def flat(a, dtype=float) -> np.ndarray:
    """``a`` as a contiguous, writeable 1-D array of ``dtype`` (copied only where needed), so
    that every call of a loop has the same compiled signature."""
    if (isinstance(a, np.ndarray) and a.ndim == 1 and a.dtype == dtype and a.flags.c_contiguous
            and a.flags.owndata and a.flags.writeable):
        return a  # the same object (callers may key a cache on it)
    return np.array(a, dtype=dtype, order="C").reshape(-1)


def record_array(a) -> np.ndarray:
    """A record's array field: a contiguous, writeable float copy of ``a`` (one compiled type)."""
    return np.array(a, dtype=float, order="C")


def apply(loop, record, *arrays, out_dtypes=(float,)):
    """``loop(record, *flat_inputs, *flat_outputs)`` on ``arrays`` broadcast together;
    returns one output (or a tuple), a numpy scalar for scalar inputs."""
    arrs = [np.asarray(a, dtype=float) for a in arrays]
    shape = arrs[0].shape if len(arrs) == 1 else np.broadcast_shapes(*(a.shape for a in arrs))
    ins = [flat(a if a.shape == shape else np.broadcast_to(a, shape)) for a in arrs]
    n = ins[0].size
    outs = [np.empty(n, dtype=d) for d in out_dtypes]
    loop(record, *ins, *outs)
    res = tuple(o.reshape(shape)[()] for o in outs)
    return res[0] if len(res) == 1 else res
