"""Energy management strategies for hybrid electric vehicles, and the ``ems`` command line.

This release carries the command line listings and the report helpers; the strategies
(dynamic programming, ECMS, thermostat, rules) build on :mod:`models`' backward model.
"""
__version__ = "0.1.0"
