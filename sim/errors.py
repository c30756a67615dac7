"""Errors of the drive simulator, each under the right :mod:`shared.errors` class (the truth
files' errors are the contract's, :mod:`shared.truth`)."""

from __future__ import annotations

from shared.errors import ConfigError, UnavailableError


class SimConfigError(ConfigError):
    """A simulator parameter out of range or inconsistent (exit code 2)."""


class RenderUnavailableError(UnavailableError):
    """The OpenGL (EGL) rasterizer cannot be started on this machine (exit code 5)."""
