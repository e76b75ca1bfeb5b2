"""The particle rows' alpha_inf and tau_inf under the steady-window rule of
`compare.analysis.observables.steady_window`, recomputed from the stored <a>(t), and how much the
rule moved them (`rewindow.csv`, which the page summarises).

A row stores <a>(t) as block means over 1/200 of the run (2.5 tau_f at t_end = 500, half the
running-mean window), so the new window's mean is a mean of whole blocks, as exact as the
full series'. tau_inf (Eq. 24) depends on the window only through alpha_inf:
tau = T - I / alpha with I = int_0^T <a>_running dt, and I = alpha (T - tau) of the stored
values is the full-resolution integral (the block means give it to 2e-4), so
tau_new = T - I / alpha_new exactly. The steady distributions stay those of the window the
row was computed with (the snapshots are not stored).
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np

from compare.analysis import observables as ob
from compare.base.io import atomic_open
from compare.base.scene import Scene
from reports.study.rows import ran_away
from reports.study.store import Store

REWINDOW_NAME = "rewindow.csv"
COLUMNS = ("key", "point", "variant", "seed", "alpha_before", "alpha_after",
           "tau_before", "tau_after", "steady_before", "steady_after", "start_after",
           "tail_mean")
TAIL = 0.4     # the "last part of the run" the page compares alpha_inf with


def rewindowed(row: dict, summary: dict) -> dict | None:
    """The row's alpha_inf, tau_inf, their errors and steady flag under the current rule
    (None for a row without a series: a mean-field solve or a realization that ran away)."""
    if row["model"] != "particle" or ran_away(row) or len(summary["time"]) < 2:
        return None
    t, y = np.asarray(summary["time"]), np.asarray(summary["mean_size"])
    scene = Scene.from_json(summary["scene"])
    T = float(row["t_end"])
    integral = row["alpha_inf"] * (T - row["tau_inf"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        w = ob.steady_window(t, y, window=scene.run.window)
    alpha = w.mean
    return {"alpha_inf": alpha, "alpha_inf_se": w.stderr, "tau_inf": T - integral / alpha,
            "tau_inf_se": abs(integral) / alpha**2 * w.stderr, "steady": bool(w.steady),
            "start": w.start, "tail_mean": float(y[t >= (1 - TAIL) * T].mean())}


def read_changes(folder: Path) -> list[dict]:
    path = Path(folder) / REWINDOW_NAME
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        out = []
        for r in csv.DictReader(fh):
            out.append({c: (r[c] == "true" if c.startswith("steady") else
                            r[c] if c in ("key", "point", "variant") else float(r[c]))
                        for c in COLUMNS})
        return out


def rewindow(folder: Path) -> list[dict]:
    """Recompute every particle row of `folder` under the current rule, update points.csv
    and record the change in rewindow.csv. A row already recorded keeps its first
    "before" values, so running it again changes nothing."""
    folder = Path(folder)
    store = Store(folder)
    before = {c["key"]: c for c in read_changes(folder)}
    changes = []

    def update(rows, sums):
        for key in sorted(rows):
            row = rows[key]
            new = rewindowed(row, sums[key]) if key in sums else None
            if new is None or not math.isfinite(row["alpha_inf"]):
                continue
            old = before.get(key, {"alpha_before": row["alpha_inf"],
                                   "tau_before": row["tau_inf"],
                                   "steady_before": bool(row["steady"])})
            changes.append({"key": key, "point": row["point"], "variant": row["variant"],
                            "seed": row["seed"], "alpha_before": old["alpha_before"],
                            "alpha_after": new["alpha_inf"], "tau_before": old["tau_before"],
                            "tau_after": new["tau_inf"],
                            "steady_before": old["steady_before"],
                            "steady_after": new["steady"], "start_after": new["start"],
                            "tail_mean": new["tail_mean"]})
            row.update({k: new[k] for k in ("alpha_inf", "alpha_inf_se", "tau_inf",
                                            "tau_inf_se", "steady")})
    store._write(update)
    with atomic_open(folder / REWINDOW_NAME, newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for c in changes:
            w.writerow(["true" if v is True else "false" if v is False else
                        repr(float(v)) if isinstance(v, (float, np.floating)) else v
                        for v in (c[k] for k in COLUMNS)])
    return changes


def summary_lines(changes: list[dict], keys=None) -> list[str]:
    """The page's account of how the rule moved the rows (`keys`: the planned ones)."""
    rows = [c for c in changes if keys is None or c["key"] in keys]
    if not rows:
        return []
    da = np.array([c["alpha_after"] / c["alpha_before"] - 1 for c in rows])
    dt = np.array([c["tau_after"] / c["tau_before"] - 1 for c in rows])
    tail_b = np.array([c["alpha_before"] / c["tail_mean"] - 1 for c in rows])
    tail_a = np.array([c["alpha_after"] / c["tail_mean"] - 1 for c in rows])
    lost = sum(c["steady_before"] and not c["steady_after"] for c in rows)
    found = sum(c["steady_after"] and not c["steady_before"] for c in rows)
    ia, it = int(np.argmax(np.abs(da))), int(np.argmax(np.abs(dt)))
    return [
        f"The particle rows' alpha_inf and tau_inf are those of the steady-window rule of "
        f"`compare.analysis.observables.steady_window` (start by the marginal standard error, "
        f"then no trend, no start transient and no offset from the run's last part within the "
        f"noise), recomputed from the stored <a>(t) of {len(rows)} realizations "
        f"(`{REWINDOW_NAME}`; `python -m reports.study rewindow`). Against the earlier "
        f"half-against-half rule:",
        f"- alpha_inf moved by {np.mean(da):+.2%} on average (mean |change| "
        f"{np.mean(np.abs(da)):.2%}, worst {da[ia]:+.1%} at `{rows[ia]['key']}`); "
        f"{np.count_nonzero(np.abs(da) > 0.02)} rows by more than 2 %.",
        f"- tau_inf moved by {np.mean(dt):+.2%} on average (mean |change| "
        f"{np.mean(np.abs(dt)):.2%}, worst {dt[it]:+.1%} at `{rows[it]['key']}`).",
        f"- alpha_inf against the mean of the last {TAIL:.0%} of the same run: "
        f"{np.mean(tail_b):+.2%} on average before ({np.count_nonzero(tail_b < -0.06)} rows "
        f"more than 6 % below it), {np.mean(tail_a):+.2%} now "
        f"({np.count_nonzero(tail_a < -0.06)} rows).",
        f"- {lost} realizations that had a steady window under the earlier rule have none "
        f"now (\"not steady\": their points' estimates are flagged), and {found} that had "
        f"none have one now.",
        "- tau_inf = T - I / alpha_inf (Eq. 24, I the integral of the running mean) moves "
        "by (T - tau_inf) / tau_inf times alpha_inf's relative change: a run long against "
        "its relaxation (T = 500-2000, tau_inf ~ 20-200) turns a 1 % change of alpha_inf "
        "into several % of tau_inf.",
    ]
