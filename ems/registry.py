"""Strategies by name: ``ems.strategy("dp", soc_points=401)``.

Registered: ``"dp"`` (:class:`ems.DynamicProgramming`), ``"ecms"`` (:class:`ems.ECMS`),
``"aecms"`` (:class:`ems.AdaptiveECMS`), ``"thermostat"`` (:class:`ems.Thermostat`),
``"rules"`` (:class:`ems.RuleBased`) and ``"ocp"`` (:class:`ems.OptimalControl`).
"""
from __future__ import annotations

from models.settings import closest

from .errors import SettingsError

_REGISTRY: dict = {}


def register(cls):
    """Class decorator: register a :class:`ems.Strategy` subclass under ``cls.name``."""
    if not cls.name or cls.name in _REGISTRY:
        raise ValueError(f"strategy name {cls.name!r} is empty or taken")
    _REGISTRY[cls.name] = cls
    return cls


def strategy_names() -> list[str]:
    """Names of the registered strategies."""
    return list(_REGISTRY)


def strategy_class(name: str):
    """The class registered as ``name``."""
    try:
        return _REGISTRY[name]
    except KeyError:
        names = strategy_names()
        low = {n.lower(): n for n in names}
        if str(name).lower() in low:  # names are case-insensitive
            return _REGISTRY[low[str(name).lower()]]
        raise SettingsError(f"unknown strategy {name!r}{closest(str(name).lower(), names)}; "
                            f"the strategies are {names}") from None


def strategy(name: str, **settings):
    """A strategy by its registry name, with settings.

    Examples
    --------
    >>> import ems
    >>> ems.strategy("dp", soc_points=201).settings["soc_points"]
    201
    """
    return strategy_class(name)(**settings)
