"""Apply a compiled scalar function of a record to broadcast numpy arrays.

The numpy methods of the components (``Engine.fuel_rate(w, T)`` on arrays of any shape)
call the compiled loop of the same scalar function (:mod:`models.physics`); this helper
broadcasts the inputs, flattens them to contiguous float arrays (one compiled
specialisation per loop), and shapes the outputs back.
"""
import numpy as np


def apply(loop, record, *arrays, out_dtypes=(float,)):
    """``loop(record, *flat_inputs, *flat_outputs)`` on ``arrays`` broadcast together;
    returns one output (or a tuple), a numpy scalar for scalar inputs."""
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    shape = arrs[0].shape
    flat = [np.ascontiguousarray(a).reshape(-1) for a in arrs]
    outs = [np.empty(flat[0].size, dtype=d) for d in out_dtypes]
    loop(record, *flat, *outs)
    res = tuple(o.reshape(shape)[()] for o in outs)
    return res[0] if len(res) == 1 else res
