"""The error a user's own input raises: a scene value, a name (report, sweep, scale) or a
command-line form that is not allowed. The message names what was given and what is
allowed; the command line prints it without a traceback."""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(ValueError):
    """The user asked for something that is not allowed; the message says what is."""
