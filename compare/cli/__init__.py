"""The `compare` command line: its commands are `compare.cli.texts.USAGE` (the start of
`compare --help`).

Errors in the user's input are one line on stderr and exit status 2, never a traceback; a
run that cannot go on (runaway growth, a corrupt checkpoint, a full disk, Ctrl-C) is one line
naming the cause and what to do, exit status 1 (130 for Ctrl-C). Each is a
`compare.base.errors.ProjectError`, told apart by its type. Any other exception is a fault
of the code: one line, exit status 70, and its traceback with `compare --debug ...`.
"""

from __future__ import annotations

import os
import sys
import warnings

from compare.base.errors import ProjectError
from compare.cli.commands import note_defaults, parse_overrides
from compare.cli.parser import build_parser

__all__ = ["main", "build_parser", "configure", "note_defaults", "parse_overrides",
           "show_warning"]


def show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line each: no source line, no path of the installed package."""
    text = " ".join(str(message).split())
    print(f"compare: warning: {text}", file=sys.stderr if file is None else file, flush=True)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def configure(args) -> None:
    """The process settings this entry point makes, before any work: how idle OpenMP threads
    wait, and for commands that solve the mean field its (bounded) compilation cache."""
    from compare.base.threads import set_wait_policy

    set_wait_policy()
    if args.command not in ("scenes", "show") and getattr(args, "model", "") != "particle":
        from smoluchowski_model.cache import enable_compilation_cache

        enable_compilation_cache()


def main(argv: list[str] | None = None) -> int:
    from compare.base.io import os_message

    parser = build_parser()
    args = parser.parse_args(argv)
    configure(args)
    shown = warnings.showwarning
    warnings.showwarning = show_warning
    try:
        code = args.func(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # the reader went away (`compare show paper | head -1`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except FileNotFoundError as exc:
        print(f"compare: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except ProjectError as exc:        # UsageError 2, RunError and the others 1, Ctrl-C 130
        print(f"compare: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        print(f"compare: error: {os_message(exc, f'running compare {args.command}')}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("compare: interrupted: results finished so far are kept; run the same command "
              "again to go on", file=sys.stderr)
        return 130
    except Exception as exc:           # a fault of the code: its traceback with --debug
        if args.debug:
            raise
        print(f"compare: internal error: {type(exc).__name__}: {_one_line(exc)} (run again "
              f"with --debug for the traceback)", file=sys.stderr)
        return 70
    finally:
        warnings.showwarning = shown

