"""Errors a user can cause (bad files, bad options), each with its CLI exit code.

Library code raises these with a message that names the file, line and field; the CLI
prints the message on one line and exits with ``exit_code`` (no traceback).
"""

from __future__ import annotations

__all__ = ["GateposeError", "InputError", "ConfigError", "MissingDependencyError"]


class GateposeError(Exception):
    """Base of the errors a user can fix; ``exit_code`` is what the CLI returns."""

    exit_code = 1


class InputError(GateposeError, ValueError):
    """A data file is missing or malformed (message names file, line, field)."""

    exit_code = 2


class ConfigError(GateposeError, ValueError):
    """An option or config file is invalid."""

    exit_code = 3


class MissingDependencyError(GateposeError, ImportError):
    """An optional dependency (an extra) is not installed; the message says which extra."""

    exit_code = 4

