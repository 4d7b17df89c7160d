"""Errors raised by the models. Each names the thing, the value and the limit."""
from __future__ import annotations

from .settings import SettingsError


class ModelError(ValueError):
    """Base class for errors in vehicle data or model evaluation."""


class VehicleDataError(ModelError, SettingsError):
    """A vehicle or component file, field or override is invalid.

    The message names the file or field, the value given and what is allowed.
    """


class CycleInfeasibleError(ModelError):
    """The vehicle cannot follow the drive cycle.

    Attributes
    ----------
    time_s : float
        Start of the first interval the vehicle cannot follow [s].
    power_asked_W : float
        Wheel power the cycle asks for in that interval [W].
    power_available_W : float
        Largest wheel power the powertrain can deliver there [W].
    """

    def __init__(self, message: str, time_s: float, power_asked_W: float, power_available_W: float):
        super().__init__(message)
        self.time_s = time_s
        self.power_asked_W = power_asked_W
        self.power_available_W = power_available_W
