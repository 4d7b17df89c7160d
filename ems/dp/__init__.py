"""Dynamic programming: a generic solver (DPM-style) for one state and any number of controls."""
from .core import DPSolution, solve

__all__ = ["DPSolution", "solve"]
