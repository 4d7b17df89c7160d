"""Exceptions of the :mod:`cycles` package."""

from __future__ import annotations

__all__ = ["CycleError"]


class CycleError(ValueError):
    """Invalid drive cycle data, a malformed cycle file or an unknown cycle name.

    Subclasses :class:`ValueError`. The message says what is wrong, where (file and
    1-based line number for files) and what was expected.
    """
