"""A progress line while a mean-field solve runs longer than a second.

`solve(scene, progress=True)` (and `compare run --model smoluchowski` on a terminal) prints,
on stderr, once a second after the first second:

    mean field quick: t = 812.4 tau_f of at most 20000, 1480 steps, mass on the grid 99.9998 %

(on a terminal one line rewritten in place, otherwise a line each time). The time loop
reports between chunks of its compiled loop (`ndf.ndf_solve(progress=...)`); the clock is
a parameter, so tests can drive it.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

import numpy as np

__all__ = ["Progress"]


class Progress:
    """Prints where a solve stands once it has run `delay` seconds, at most every `every`
    seconds, on `stream` (default stderr), by `clock` (default time.monotonic)."""

    def __init__(self, label: str = "mean field", *, delay: float = 1.0, every: float = 1.0,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic):
        self.label = label
        self.delay = float(delay)
        self.every = float(every)
        self.stream = stream
        self.clock = clock
        self.lines = 0
        self._start = None
        self._last = None
        self._width = 0

    def start(self) -> "Progress":
        self._start = self.clock()
        self._last = None
        return self

    def _out(self) -> TextIO:
        return sys.stderr if self.stream is None else self.stream

    def _tty(self) -> bool:
        try:
            return bool(self._out().isatty())
        except (AttributeError, ValueError):
            return False

    def for_grid(self, x, total_mass: float, t_limit: float, grid_end: int | None = None):
        """The report function of one integration: report(t, steps, y) with y's first
        len(x) entries the concentrations on the pivots x."""
        x = np.asarray(x, float)
        K = x.size
        where = f" (grid to size {grid_end})" if grid_end is not None else ""

        def report(t: float, steps: int, y) -> None:
            if self._start is None:
                self.start()
            now = self.clock()
            if now - self._start < self.delay:
                return
            if self._last is not None and now - self._last < self.every:
                return
            self._last = now
            n = np.asarray(y)[:K]
            mass = float(x @ n) / total_mass if total_mass > 0 else float("nan")
            self.show(f"{self.label}: t = {t:.4g} tau_f of at most {t_limit:g}, {steps} "
                      f"steps, mass on the grid {100 * mass:.4f} %{where}")

        return report

    def show(self, line: str) -> None:
        out = self._out()
        try:
            if self._tty():
                out.write("\r" + line.ljust(self._width))
                self._width = len(line)
            else:
                out.write(line + "\n")
            out.flush()
        except (OSError, ValueError):    # a closed stream: progress is never worth a failure
            return
        self.lines += 1

    def close(self) -> None:
        """End the line on a terminal (when one was written)."""
        if self.lines and self._tty():
            try:
                self._out().write("\n")
                self._out().flush()
            except (OSError, ValueError):
                pass
        self._width = 0
