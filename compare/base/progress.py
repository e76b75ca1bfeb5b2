"""Progress of long runs: a tqdm bar on a terminal, plain lines elsewhere.

A bar redraws itself with carriage returns, which a log file keeps as one long line per
refresh. When the stream is not a terminal, `bar` writes instead one line at each tenth of
the work (and at the end), with the count and the time so far, e.g.

    sweep aggregates.gamma: 3/10 points, 41 s
"""

from __future__ import annotations

import sys
import time

__all__ = ["bar", "LineProgress"]


class LineProgress:
    """tqdm's update, set_postfix(_str) and close, written as a line at each tenth of `total`."""

    def __init__(self, total: int, *, initial: int = 0, desc: str = "", unit: str = "it",
                 file=None, steps: int = 10):
        self.total, self.n, self.desc, self.unit = int(total), int(initial), desc, unit
        self.file = sys.stderr if file is None else file
        self._start = time.perf_counter()
        self._every = max(1, self.total // steps)
        self._next = (self.n // self._every + 1) * self._every
        self._postfix = ""
        self._closed = False

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.n >= self._next and self.n < self.total:
            self._line()
            self._next = (self.n // self._every + 1) * self._every

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self._postfix = text

    def set_postfix(self, refresh: bool = True, **values) -> None:
        self._postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self._closed and self.total:
            self._line()
        self._closed = True

    def _line(self) -> None:
        took = time.perf_counter() - self._start
        extra = f", {self._postfix}" if self._postfix else ""
        head = f"{self.desc}: " if self.desc else ""
        print(f"{head}{self.n}/{self.total} {self.unit}s, {took:.0f} s{extra}",
              file=self.file, flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Silent:
    n = 0

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        pass

    def set_postfix(self, refresh: bool = True, **values) -> None:
        pass

    def close(self) -> None:
        pass


def bar(total: int, *, initial: int = 0, desc: str = "", unit: str = "it",
        disable: bool = False, file=None):
    """A progress bar: nothing when `disable`, tqdm's when `file` (default stderr) is a
    terminal, else a `LineProgress`."""
    if disable:
        return _Silent()
    stream = sys.stderr if file is None else file
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm.auto import tqdm

        return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=stream)
    return LineProgress(total, initial=initial, desc=desc, unit=unit, file=stream)
