"""The study's data as the page reads it: the rows by point, variant and closure, with
their estimates."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from compare.analysis import observables as ob
from compare.base import names
from compare.base.scene import Scene
from reports.study.definition import (
    Point,
    Study,
)
from reports.study.rows import ran_away, study_edges
from reports.study.store import (
    Store,
)


@dataclass
class PointView:
    """What `reports.paper.findings` and the figures read of a point, from the data."""

    scene: Scene
    alpha_particle: ob.Estimate | None
    tau_particle: ob.Estimate | None
    alpha_meanfield: ob.Estimate | None
    tau_meanfield: ob.Estimate | None
    edges: np.ndarray
    dist_particle: np.ndarray | None
    dist_meanfield: np.ndarray | None
    particle: list                    # per realization: fragments-per-event Dataset
    runaway: int = 0                  # realizations stopped by runaway growth (not in the above)


def _fragments_dataset(s: dict):
    import xarray as xr

    return xr.Dataset({names.FRAGMENTS_PER_EVENT: (names.FRAGMENTS, s["fragment_events"])},
                      coords={names.FRAGMENTS: np.asarray(s["fragments"], np.int64)})


class Data:
    """The study's data, indexed by point: particle rows per seed, mean-field rows per
    closure (only the planned rows; others are counted as stale)."""

    def __init__(self, study: Study, folder: Path | None = None):
        self.study = study
        store = Store(folder or study.folder)
        rows, sums = store.rows(), store.summaries()
        self.points = study.points()
        self.by_key = {p.key: p for p in self.points}
        self.by_group = {(p.variant.name, g, v): p for p in self.points for g, v in p.groups}
        planned = study.rows()
        self.planned = planned
        keys = {r.key for r in planned}
        self.rows = {k: rows[k] for k in keys if k in rows and k in sums}
        self.sums = {k: sums[k] for k in self.rows}
        self.stale = {k: rows[k] for k in sorted(set(rows) - keys)}
        self.missing = [r for r in planned if r.key not in self.rows]

    def point(self, variant: str, **coords) -> Point | None:
        """The point of a variant at the base, or at one group's value (`point("uniform",
        N0=25_000)`), as the study planned it (run length included)."""
        if len(coords) > 1:
            raise TypeError(f"a point is looked up by one group's value, not {coords}")
        group, value = next(iter(coords.items()), ("base", None))
        return self.by_group.get((variant, group, value))

    def particle_rows(self, p: Point) -> list[tuple[dict, dict]]:
        out = []
        for s in self.study.seeds:
            k = self.study.particle_row(p, s).key
            if k in self.rows:
                out.append((self.rows[k], self.sums[k]))
        return out

    def meanfield_row(self, p: Point, closure: str) -> tuple[dict, dict] | None:
        k = self.study.meanfield_row(p, closure).key
        return (self.rows[k], self.sums[k]) if k in self.rows else None

    def view(self, p: Point | None, closure: str) -> PointView | None:
        if p is None:
            return None
        prs = self.particle_rows(p)
        # a realization that ran away is left out of the estimates, which are then not steady
        steady = all(r["steady"] for r, _ in prs)
        runaway = sum(ran_away(r) for r, _ in prs)
        prs = [(r, s) for r, s in prs if not ran_away(r)]
        edges = study_edges(p.scene)
        ap = tp = dp = None
        if prs:
            a = np.array([r["alpha_inf"] for r, _ in prs])
            t = np.array([r["tau_inf"] for r, _ in prs])
            R = len(prs)
            a_se = a.std(ddof=1) / np.sqrt(R) if R > 1 else prs[0][0]["alpha_inf_se"]
            t_se = t.std(ddof=1) / np.sqrt(R) if R > 1 else prs[0][0]["tau_inf_se"]
            ap = ob.Estimate(float(a.mean()), float(a_se), R, steady)
            tp = ob.Estimate(float(t.mean()), float(t_se), R, steady)
            dp = np.mean([s["distribution"] for _, s in prs], axis=0)
        am = tm = dm = None
        m = self.meanfield_row(p, closure)
        if m is not None:
            r, s = m
            am = ob.Estimate(r["alpha_inf"], 0.0, 1, r["steady"], deterministic=True)
            tm = ob.Estimate(r["tau_inf"], 0.0, 1, r["steady"], deterministic=True)
            dm = s["distribution"] if r["steady"] else None
        return PointView(p.scene, ap, tp, am, tm, edges, dp, dm,
                         [_fragments_dataset(s) for _, s in prs], runaway)


def estimate_text(e: ob.Estimate | None, spec=".4g", runaway: int = 0) -> str:
    """A value ± its standard error (realizations), "(1)" for one; `runaway` realizations
    stopped by runaway growth are named beside the others' estimate."""
    away = f"{runaway} ran away" if runaway else ""
    if e is None:
        return away or "-"
    if not math.isfinite(e.value):
        return "no steady state" + (f" ({away})" if away else "")
    if e.n > 1 or e.stderr > 0:
        return f"{e} ({e.n}{'; ' + away if away else ''})"
    return f"{e.value:{spec}}" + (f" ({away})" if away else "")


def change_text(a: ob.Estimate | None, b: ob.Estimate | None) -> str:
    """b against a as a signed percentage ("+12.3%"), "-" where either is missing."""
    if a is None or b is None or not (math.isfinite(a.value) and math.isfinite(b.value)):
        return "-"
    return f"{b.value / a.value - 1:+.1%}"


def primary_closure(study: Study) -> str:
    """The closure the study's pages lead with: the base scene's, where the study solves it,
    else its last."""
    c = study.base.meanfield.closure
    return c if c in study.closures else study.closures[-1]


MIN_SWEEP_POINTS = 3   # a sweep's finding needs at least this many points of a rule


def sweep_views(data: Data, variants: dict, group: str, closure: str, model: str) -> dict:
    """{rule: [(value, PointView)]} over a group: the points with `model`'s data (rules
    with fewer than MIN_SWEEP_POINTS of them left out)."""
    out = {}
    values = next(v for g, _, v in data.study.groups if g == group)
    for rule, var in variants.items():
        pts = []
        for value in values:
            v = data.view(data.point(var, **{group: value}), closure)
            if v is not None and getattr(v, f"alpha_{model}") is not None:
                pts.append((value, v))
        if len(pts) >= MIN_SWEEP_POINTS:
            out[rule] = pts
    return out
