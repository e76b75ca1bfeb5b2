"""The error a user's own input raises: a scene value, a name (report, sweep, scale) or a
command-line form that is not allowed. The message names what was given and what is
allowed; the command line prints it without a traceback. And the error of a run that
cannot go on for a reason the user can act on (`RunError`, raised by `compare.runner` and
the modules beside it)."""

from __future__ import annotations

__all__ = ["UsageError", "RunError"]


class UsageError(ValueError):
    """The user asked for something that is not allowed; the message says what is."""


class RunError(RuntimeError):
    """A run that cannot go on for a reason the user can act on; the message is one line
    that names the cause and what to do."""

    exit_code = 1
