"""The toolbox's physics, written once: plain scalar functions compiled with numba.

Every formula of the backward model lives here and nowhere else. Each component class of
:mod:`models.components` builds a typed parameter **record** (a named tuple of floats and
arrays, :meth:`record`), and the functions of this package take that record and plain
floats:

* :mod:`.tables` : 1-D interpolation (``np.interp``) and the bilinear 2-D map;
* :mod:`.limits` : the infeasibility bits and the tolerances of every limit;
* :mod:`.engine`, :mod:`.machine`, :mod:`.battery`, :mod:`.driveline` : the components;
* :mod:`.conventional`, :mod:`.parallel`, :mod:`.series`, :mod:`.power_split` : each
  topology's operating point, one function composed of the component functions;
* :mod:`.evaluate` : the compiled loops that apply an operating point to whole grids of
  controls (what :meth:`models.Powertrain.evaluate` returns), to one step's row of
  controls, and the battery step to grids of SOC values.

Everything else (the numpy methods of the components, :meth:`Powertrain.evaluate`, dynamic
programming, ECMS, the rule-based strategies, the OCP's sampling and the forward model)
calls these functions. A new component model is a new record type and its functions,
registered with :func:`.machine.register_machine` (electric machines) or a new topology
record with :func:`.evaluate.register_topology`; no kernel changes.

With ``NUMBA_DISABLE_JIT=1`` the same code runs as plain Python.
"""
