"""Backward (quasi-static) models of the four topologies, one class each."""
from .base import Demand, Infeasible, Operation, Powertrain, StepDemand, balance_residual, reasons
from .conventional import Conventional
from .parallel import Parallel
from .power_split import PowerSplit
from .series import Series

POWERTRAINS = {"conventional": Conventional, "series": Series, "parallel": Parallel, "power_split": PowerSplit}


def powertrain_class(topology: str):
    """The :class:`Powertrain` subclass of a topology name."""
    return POWERTRAINS[topology]


__all__ = ["Conventional", "Series", "Parallel", "PowerSplit", "Powertrain", "Demand", "StepDemand", "Operation",
           "Infeasible", "balance_residual", "reasons", "powertrain_class", "POWERTRAINS"]
