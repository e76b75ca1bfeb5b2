"""The command-line options the project's programs share, defined once: `compare` (the main
command line), `python -m reports.study`, the report and benchmark programs.

`Parser` gives one-line errors with exit status 2, like every other input error. The `add_*`
functions add an option with its checked type, leaving the help text to the program (it says
what the option means there and what its default is).
"""

from __future__ import annotations

import argparse
import re


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2): `TOOL: error: PROG: message`, TOOL the
    program's name (`compare`, or the module of `python -m MODULE ...`)."""

    def error(self, message):
        words = self.prog.split()
        tool = words[2] if words[:2] == ["python", "-m"] and len(words) > 2 else words[0]
        self.exit(2, f"{tool}: error: {self.prog}: {' '.join(message.split())} (see "
                     f"{self.prog} --help)\n")


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def positive_float(text: str) -> float:
    """A number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be positive")
    return value


def scheduler_address(text: str) -> str:
    """A dask scheduler address: PROTOCOL://HOST:PORT (e.g. tcp://10.0.0.5:8786) or
    HOST:PORT."""
    if not re.fullmatch(r"([a-z][a-z0-9+]*://)?[^\s:/]+:\d+/?", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a dask scheduler address: must be "
                                         f"like tcp://HOST:8786 (what `dask scheduler` prints)")
    return text


SET_HELP = ("change one field of the scene, e.g. --set aggregates.gamma=9 or --set "
            "aggregates.rule=erosion; repeat for more; values are TOML (numbers, true/false, "
            "quoted or bare words); `compare show SCENE` lists every field (default: none)")


def add_set(p: argparse.ArgumentParser, help: str = SET_HELP) -> None:
    """--set SECTION.FIELD=VALUE, repeatable."""
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help=help)


def add_realizations(p: argparse.ArgumentParser, help: str) -> None:
    """--realizations R (>= 1; default None: the scene's run.realizations)."""
    p.add_argument("--realizations", type=positive_int, default=None, metavar="R", help=help)


def add_out(p: argparse.ArgumentParser, help: str) -> None:
    """--out FOLDER (default None: the program's own folder)."""
    p.add_argument("--out", metavar="FOLDER", default=None, help=help)


def add_quiet(p: argparse.ArgumentParser, help: str = "no progress (default: shown)") -> None:
    """--quiet: no progress bars or lines."""
    p.add_argument("--quiet", action="store_true", help=help)


def add_fast(p: argparse.ArgumentParser, help: str) -> None:
    """--fast: a program's few-minute plan instead of its full one."""
    p.add_argument("--fast", action="store_true", help=help)


def add_cluster(p: argparse.ArgumentParser, *, scheduler_help: str,
                workers_help: str | None = None) -> None:
    """--scheduler ADDRESS (a running dask scheduler) and, with workers_help, --workers N
    (the local cluster's workers)."""
    p.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_address,
                   help=scheduler_help)
    if workers_help is not None:
        p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                       help=workers_help)


__all__ = ["Parser", "positive_int", "positive_float", "scheduler_address", "SET_HELP",
           "add_set", "add_realizations", "add_out", "add_quiet", "add_fast", "add_cluster"]
