"""Errors of the strategies layer; all are ``ValueError`` so the command line reports them
in one line with exit code 2."""
import models.settings


class ProblemError(ValueError):
    """An impossible problem definition (SOC outside the window, bad final window, ...)."""


class SettingsError(models.settings.SettingsError):
    """A strategy setting that does not exist or has an impossible value."""
