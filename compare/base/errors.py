"""The project's expected failures, one type per cause, all `ProjectError`s: the command line
shows one as a single line (its message names what was given and what to change) and exits
with its `exit_code`; any other exception is a fault of the code and shows a traceback.

- `UsageError`: the user asked for something not allowed (a scene value, a name, a
  command-line form); exit status 2.
- `RunError`: a run that cannot go on for a reason the user can act on (raised by
  `compare.analysis.runner` and the modules beside it); exit status 1.
- `NotSteady`: no steady state was reached where the answer needs one.
- `MassBeyondGrid`: the mean field's mass passes its grid's end (`meanfield.max_size`).
- `RunawayGrowth`: aggregates grow about as large as the box.
- `DamagedResult`: a stored result or checkpoint cannot be read.
- `Interrupted`: Ctrl-C stopped a run at a step boundary; exit status 130.
"""

from __future__ import annotations

__all__ = ["DamagedResult", "Interrupted", "MassBeyondGrid", "NotSteady", "ProjectError",
           "RunError", "RunawayGrowth", "UsageError"]


class ProjectError(Exception):
    """An expected failure whose type says its cause and whose message says what to do."""

    exit_code = 1


class UsageError(ProjectError, ValueError):
    """The user asked for something that is not allowed; the message says what is."""

    exit_code = 2


class RunError(ProjectError, RuntimeError):
    """A run that cannot go on for a reason the user can act on; the message is one line
    that names the cause and what to do."""

    exit_code = 1


class NotSteady(ProjectError, ValueError):
    """No steady state within the run: alpha_inf, tau_inf and what depends on them are not
    defined."""


class MassBeyondGrid(ProjectError, RuntimeError):
    """Mass of the mean field passes the end of its size grid (meanfield.max_size)."""


class RunawayGrowth(ProjectError, RuntimeError):
    """The aggregates outgrow the periodic box: most of the mass in box-sized aggregates."""


class DamagedResult(ProjectError, RuntimeError):
    """A stored result or checkpoint that cannot be read; the message says which file."""


class Interrupted(RunError):
    """Ctrl-C: the running realization stopped at the end of a step, its progress in its
    checkpoint; the same command resumes it."""

    exit_code = 130
