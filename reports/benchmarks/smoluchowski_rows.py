"""The mean-field accuracy study's rows read back: each row's error and run time, the
cheapest row within a target and the rows on the front of time against error, shared by
the study (`smoluchowski_accuracy`), its page and the benchmark report."""

from __future__ import annotations

from reports.benchmarks import accuracy

TARGETS = accuracy.TARGETS
FLOOR = 1e-9          # errors below this are drawn at it
WHATS = accuracy.WHATS


def row_error(row, what):
    """A row's error of `what` (alpha, tau, distribution or all)."""
    return row[{"alpha": "e_alpha", "tau": "e_tau", "distribution": "tv",
                "all": "e_all"}[what]]


def run_seconds(row):
    """A row's run time, its cost."""
    return row["run_s"]


def cheapest(rows, what, X):
    """The fastest steady row whose error of `what` is at most X, or None."""
    return accuracy.cheapest([r for r in rows if r["steady"]], lambda r: row_error(r, what), X,
                             cost=run_seconds)


def pareto(rows, what):
    """Rows not dominated in (run time, error of `what`), cheapest first."""
    return accuracy.pareto(rows, lambda r: row_error(r, what), cost=run_seconds)
