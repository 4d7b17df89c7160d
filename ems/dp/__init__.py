"""Dynamic programming: a generic solver (DPM-style, one or two states, any number of
controls, boundary lines) and the HEV strategy built on it with a compiled fast path."""
from .core import DPSolution, solve
from .hev import DynamicProgramming

__all__ = ["DPSolution", "solve", "DynamicProgramming"]
