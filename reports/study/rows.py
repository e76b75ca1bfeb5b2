"""One row of the study: a particle realization or a mean-field solve, measured."""

from __future__ import annotations

import functools
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from compare.analysis import observables as ob
from compare.base import names
from compare.base.scene import Scene
from reports.study.definition import (
    MEANFIELD_ERRORS,
    SAMPLES,
)

# the note of a particle row stopped by runaway growth begins with this (`ran_away`)
RUNAWAY_NOTE = "runaway growth"


# ------------------------------------------------------------------ computing one row
@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Package version + short git commit of the code that computes a row."""
    from reports.pages import git_version
    from smoluchowski_model.version import version

    return f"{version()}+{git_version()}"


def study_edges(scene: Scene) -> np.ndarray:
    """The radius bins of a point, shared by both models: `radius_bins` up to N0 (no
    aggregate can be larger), so they depend on (r1, df, N0) only."""
    p = scene.particles
    return ob.radius_bins(p.r1, scene.aggregates.df, p.N0)


def downsample(t, y, n: int = SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Block means of (t, y) in about n consecutive blocks (the mean of y is kept)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if t.size <= n:
        return t.copy(), y.copy()
    cut = np.linspace(0, t.size, n + 1).round().astype(int)
    return (np.add.reduceat(t, cut[:-1]) / np.diff(cut),
            np.add.reduceat(y, cut[:-1]) / np.diff(cut))


def _warning_note(caught) -> str:
    seen = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    return "; ".join(seen)[:300]


def compute_row(spec_json: str) -> tuple[dict, dict]:
    """Compute one row (on a dask worker): (measured columns, summary arrays)."""
    spec = json.loads(spec_json)
    scene = Scene.from_json(spec["scene"])
    if spec["model"] == "particle":
        return _particle_row(scene, int(spec["seed"]), spec.get("checkpoint") or None)
    return _meanfield_row(scene)


def ran_away(row: dict) -> bool:
    """Whether a particle row is a realization stopped by runaway growth (`_runaway_row`)."""
    return row["model"] == "particle" and str(row.get("note", "")).startswith(RUNAWAY_NOTE)


def _runaway_row(scene: Scene, stop, wall: float, resumed: bool) -> tuple[dict, dict]:
    """The row of a realization stopped by runaway growth (`stop`: its
    `particle_model.realization.Runaway`, either cause: most of the primaries in aggregates
    of radius >= L/4, or a box-sized aggregate that settles more than L/8 in a step): no
    steady state, and the facts of the stop in its note."""
    L = scene.flow.L
    edges = study_edges(scene)
    share = stop.largest / scene.particles.N0
    how = ("settles more than L/8 in one step" if stop.settling else
           f"{stop.share:.0%} of the primaries are in aggregates of radius >= "
           f"{stop.threshold:.3g} (L/4)")
    note = (f"{RUNAWAY_NOTE} at t = {stop.time:.4g}: the largest aggregate holds {share:.0%} "
            f"of the primaries (size {stop.largest}, radius {stop.radius:.3g}, L = {L:g}) "
            f"and {how}")
    measured = {"alpha_inf": math.nan, "alpha_inf_se": math.nan, "tau_inf": math.nan,
                "tau_inf_se": math.nan, "steady": False, "n_aggregates": math.nan,
                "wall_s": wall, "resumed": resumed, "version": code_version(), "note": note}
    summary = {"edges": edges, "distribution": np.full(edges.size - 1, np.nan),
               "fragments": np.zeros(0, np.int64), "fragment_events": np.zeros(0, np.int64),
               "time": np.zeros(0), "mean_size": np.zeros(0), "scene": scene.to_json()}
    return measured, summary


def _particle_row(scene: Scene, seed: int, checkpoint: str | None) -> tuple[dict, dict]:
    """Realization `seed` of the point `scene`, run as `compare run` runs it
    (`particle_model.realization.run_realization`): resumed from its checkpoint, a stale
    one replaced (a warning, in the note), a damaged one a failure of the row that names
    the file (never deleted here); runaway growth by the runner's rules is a row that says
    so, a step too long for the fastest aggregates (`TooLongStep`) a failure."""
    from compare.analysis.comparison import particle_steady_counts
    from particle_model.realization import (
        RunawayGrowth,
        StaleCheckpointReplaced,
        run_realization,
    )

    ckpt = Path(checkpoint) if checkpoint else None
    resumed = bool(ckpt is not None and ckpt.exists())
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as during:
        warnings.simplefilter("always", StaleCheckpointReplaced)
        try:
            ds = run_realization(scene, seed, checkpoint=ckpt)
        except RunawayGrowth as exc:
            replaced = any(issubclass(w.category, StaleCheckpointReplaced) for w in during)
            return _runaway_row(scene, exc.runaway, time.perf_counter() - start,
                                resumed and not replaced)
    wall = time.perf_counter() - start
    resumed = resumed and not any(issubclass(w.category, StaleCheckpointReplaced)
                                  for w in during)
    t = ds[names.TIME].values
    y = ds[names.MEAN_SIZE].values
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        alpha, alpha_se, tau, tau_se, win = ob.relaxation(t, y, window=scene.run.window)
        counts, _ = particle_steady_counts(ds, win)
    edges = study_edges(scene)
    _, dist = ob.distribution_by_radius(counts, scene.particles.r1, scene.aggregates.df, edges)
    n_agg = float(ds[names.N_AGGREGATES].values[: t.size][win.mask(t)].mean())
    ts, ys = downsample(t, y)
    measured = {"alpha_inf": alpha, "alpha_inf_se": alpha_se, "tau_inf": tau,
                "tau_inf_se": tau_se, "steady": bool(win.steady), "n_aggregates": n_agg,
                "wall_s": wall, "resumed": resumed, "version": code_version(),
                "note": _warning_note([*during, *caught])}
    summary = {"edges": edges, "distribution": dist,
               "fragments": ds[names.FRAGMENTS].values.astype(np.int64),
               "fragment_events": ds[names.FRAGMENTS_PER_EVENT].values.astype(np.int64),
               "time": ts, "mean_size": ys, "scene": scene.to_json()}
    return measured, summary


def _meanfield_row(scene: Scene) -> tuple[dict, dict]:
    import smoluchowski_model

    start = time.perf_counter()
    edges = study_edges(scene)
    summary = {"edges": edges, "distribution": np.full(edges.size - 1, np.nan),
               "fragments": np.zeros(0, np.int64), "fragment_events": np.zeros(0, np.int64),
               "time": np.zeros(0), "mean_size": np.zeros(0), "scene": scene.to_json()}
    measured = {"alpha_inf": math.nan, "alpha_inf_se": 0.0, "tau_inf": math.nan,
                "tau_inf_se": 0.0, "steady": False, "n_aggregates": math.nan,
                "resumed": False, "version": code_version()}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ds = smoluchowski_model.solve(scene)
        except MEANFIELD_ERRORS as exc:   # no steady state to report: a NaN row
            ds = None
            failure = f"{type(exc).__name__}: {exc}"
    measured["wall_s"] = time.perf_counter() - start
    note = _warning_note(caught)
    if ds is None:
        measured["note"] = (failure + ("; " + note if note else ""))[:300]
        return measured, summary
    steady = bool(int(ds.attrs.get("steady", 0)))
    measured.update(steady=steady, note=note)
    if steady:
        measured.update(alpha_inf=float(ds.attrs["alpha_inf"]),
                        tau_inf=float(ds.attrs["tau_inf"]))
    n_end = ds[names.STEADY_DISTRIBUTION].values
    measured["n_aggregates"] = float(n_end.sum())
    # per pivot (a whole section) on a sectional grid, as compare.analysis.comparison does
    _, dist = ob.distribution_by_radius(n_end, scene.particles.r1, scene.aggregates.df,
                                        edges, sizes=ds[names.SIZE].values)
    ts, ys = downsample(ds[names.TIME].values, ds[names.MEAN_SIZE].values)
    summary.update(distribution=dist, time=ts, mean_size=ys)
    return measured, summary

