"""The paper's study at the paper's own scale, kept as data: `reports/paper/`.

    python -m reports.study fill [--workers N] [--scheduler ADDR] [--limit K] [--only GROUP]
    python -m reports.study render
    python -m reports.study status
    python -m reports.study merge OTHER_FOLDER      (rows another machine computed)
    make report                                     (fill, then render)

The study (`full_study`): scene `paper` (gamma 8, N0 1e5, df 2, dt 0.01, W1 0.1, t_end 500,
ghost kernel) for four rule/reading variants -- large-scale, uniform, erosion with its own
zeta = 0.6 in Eq. 17, and erosion with the zeta-free threshold (aggregates.zeta_threshold = 0)
-- over the groups, in the order the work is done:

    base   the base point
    gamma  4, 6, 8, 10, 12
    df     1.5, 1.7, 1.9, 2.0, 2.1, 2.3
    N0     2.5e4, 5e4, 1e5, 2e5
    dt     0.01, 0.005, 0.0025        (dt convergence at the base point)
    W1     0.1, 0.052                 (the W1 that Eq. 3 gives, a sensitivity)

with 5 particle realizations (seeds 0-4) and a mean-field solve with each of the closures
formation, formation_renewal and formation_crossing at every point. A point shared by groups
(the base point is in all of them) is computed once.

Data (both committed):
- `points.csv`: one row per particle realization or mean-field solve (`COLUMNS`); `key` names
  the row, `point` the parameter point (the scene's content hash without [meanfield]), so the
  mean-field rows of a point sit beside its particle rows. Columns: the parameters of the
  scene run (`zeta_threshold` as in the scene, "rule" or a number, `zeta_break` the zeta Eq.
  17 then uses); `alpha_inf`, `tau_inf` of that one realization or solve with `alpha_inf_se`,
  `tau_inf_se` (a realization: from its block means; the mean field: 0); `steady` (false for a
  particle run: no steady window, its values from the last quarter of the run; for the mean
  field: no steady state, NaN); `n_aggregates` (steady mean per box); `wall_s` (a resumed
  particle run: since the resume, `resumed` true); `version` (package + git commit);
  `finished` (UTC); `note` (warnings, or the failure of a mean-field solve);
- `summaries.nc`: per row (dimension `row`, the key) the steady distribution on the shared
  radius bins (`compare.observables.radius_bins` up to N0), the fragments-per-event counts
  and <a>(t) as block means on about 200 times.

A row counts as done when it is in both files; `fill` computes the rows that are not, one
particle realization or mean-field solve per dask task, and the client (never a worker)
adds each finished row to both files at once: under a lock file, re-reading them first, each
written to a temporary file and renamed, so an interruption never leaves a half-written file
and several processes on one machine may fill at once (split the work with --only, or they
compute the same rows). A particle run checkpoints under reports/out/study/ and resumes from
there when interrupted. Two machines' data merge by key: copy the other machine's
points.csv and summaries.nc into a folder and run `python -m reports.study merge FOLDER`
(rows already here are kept).

`render` writes `report.md` and its figures beside the data from the data alone.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as _dt
import functools
import json
import math
import sys
import time
import warnings
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from compare import observables as ob
from compare.io import atomic_open
from compare.physics import names
from compare.scene import Scene, load_scene

FOLDER = Path("reports") / "paper"
CHECKPOINTS = Path("reports") / "out" / "study"
CSV_NAME, NC_NAME, LOCK_NAME, PAGE_NAME = "points.csv", "summaries.nc", ".points.lock", \
    "report.md"
GROUPS = ("base", "gamma", "df", "N0", "dt", "W1")
CLOSURES = ("formation", "formation_renewal", "formation_crossing")
SAMPLES = 200                       # <a>(t) is stored as block means on about this many times
COLUMNS = ("key", "point", "scene_hash", "model", "closure", "variant", "rule",
           "zeta_threshold", "zeta_break", "gamma", "N0", "df", "dt", "W1", "t_end", "seed",
           "alpha_inf", "alpha_inf_se", "tau_inf", "tau_inf_se", "steady", "n_aggregates",
           "wall_s", "resumed", "version", "finished", "note")
_FLOATS = ("zeta_break", "gamma", "df", "dt", "W1", "t_end", "alpha_inf", "alpha_inf_se",
           "tau_inf", "tau_inf_se", "n_aggregates", "wall_s")
_INTS = ("N0", "seed")
_BOOLS = ("steady", "resumed")
MEANFIELD_ERRORS = (RuntimeError, ValueError, ArithmeticError)  # solver failures: a NaN row


# ------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class Variant:
    """A fragmentation rule with a reading of Eq. 17."""

    name: str
    rule: str
    zeta_threshold: str | float
    label: str


VARIANTS = (
    Variant("large_scale", "large_scale", "rule", "large-scale"),
    Variant("uniform", "uniform", "rule", "uniform"),
    Variant("erosion", "erosion", "rule", "erosion (zeta 0.6 in Eq. 17)"),
    Variant("erosion_zeta0", "erosion", 0.0, "erosion, zeta-free threshold"),
)
# the two readings of Eq. 17 (docs/physics.md#two-readings-of-zeta): which erosion variant
# each one uses; large-scale and uniform have zeta = 0, so both readings share them
READINGS = {"rule": ("zeta in Eq. 17 (as derived)", "erosion"),
            "zeta_free": ("zeta-free threshold (zeta sizes the fragments only)",
                          "erosion_zeta0")}


@dataclass(frozen=True)
class Point:
    """One parameter point of one variant; `key` is its scene's hash without [meanfield]."""

    variant: Variant
    scene: Scene
    groups: tuple            # ((group, value), ...) in which it appears
    key: str


@dataclass(frozen=True)
class RowSpec:
    """One row to compute: a particle realization or a mean-field solve of a point."""

    point: Point
    model: str               # "particle" | "meanfield"
    seed: int | None
    closure: str
    scene: Scene             # the scene run (mean field: with its closure)
    key: str
    checkpoint: str = ""

    def label(self) -> str:
        g = self.point.groups[0]
        where = "base point" if g[0] == "base" else f"{g[0]} = {g[1]:g}"
        what = (f"seed {self.seed}" if self.model == "particle"
                else f"mean field {self.closure}")
        return f"{self.point.variant.name}, {where}, {what}"

    def static(self) -> dict:
        """The row's columns that do not depend on the result."""
        s = self.scene
        g = s.aggregates
        zt = g.zeta_threshold
        return {"key": self.key, "point": self.point.key,
                "scene_hash": s.content_hash(without=("meanfield",) if self.model ==
                                             "particle" else ()),
                "model": self.model, "closure": self.closure,
                "variant": self.point.variant.name, "rule": g.rule,
                "zeta_threshold": zt if isinstance(zt, str) else repr(float(zt)),
                "zeta_break": g.zeta_break, "gamma": g.gamma, "N0": s.particles.N0,
                "df": g.df, "dt": s.run.dt, "W1": s.particles.W1, "t_end": s.run.t_end,
                "seed": self.seed}


@dataclass(frozen=True)
class Study:
    """Base scene, groups of parameter values, variants, seeds and mean-field closures."""

    name: str
    base: Scene
    groups: tuple            # ((group, dotted parameter or None, values), ...) in work order
    seeds: tuple = (0, 1, 2, 3, 4)
    closures: tuple = CLOSURES
    variants: tuple = VARIANTS
    folder: Path = FOLDER
    checkpoints: Path = CHECKPOINTS

    def parameter(self, group: str) -> str | None:
        return next(p for g, p, _ in self.groups if g == group)

    def points(self) -> list[Point]:
        """Every point, each once, in the order of the groups (then the variants)."""
        seen: dict[str, Point] = {}
        order = []
        for group, param, values in self.groups:
            for value in values:
                for var in self.variants:
                    changes = {"aggregates.rule": var.rule,
                               "aggregates.zeta_threshold": var.zeta_threshold,
                               "name": f"{self.base.name}_{var.name}_{group}"
                                       + ("" if param is None else f"_{value:g}")}
                    if param is not None:
                        changes[param] = value
                    scene = self.base.updated(changes)
                    key = scene.content_hash(without=("meanfield",))
                    if key in seen:
                        p = seen[key]
                        seen[key] = replace(p, groups=p.groups + ((group, value),))
                    else:
                        seen[key] = Point(var, scene, ((group, value),), key)
                        order.append(key)
        return [seen[k] for k in order]

    def rows(self, *, only: tuple = (), models: tuple = ("meanfield", "particle")
             ) -> list[RowSpec]:
        """Every row in work order: group by group, the mean-field solves first (cheap),
        then the particle runs seed by seed, so each group's picture fills in evenly."""
        points = self.points()
        out = []
        for group, _, _ in self.groups:
            if only and group not in only:
                continue
            first = [p for p in points if p.groups[0][0] == group]
            if only:   # an explicitly asked group includes its points listed earlier
                first = [p for p in points if any(g == group for g, _ in p.groups)]
            if "meanfield" in models:
                out += [self.meanfield_row(p, c) for p in first for c in self.closures]
            if "particle" in models:
                out += [self.particle_row(p, s) for s in self.seeds for p in first]
        return list({r.key: r for r in out}.values())

    def particle_row(self, p: Point, seed: int) -> RowSpec:
        key = f"particle_{p.key}_seed{seed}"
        return RowSpec(p, "particle", seed, "", p.scene, key,
                       str(Path(self.checkpoints) / self.name / f"{key}.ckpt"))

    def meanfield_row(self, p: Point, closure: str) -> RowSpec:
        scene = p.scene.updated({"meanfield.closure": closure})
        return RowSpec(p, "meanfield", None, closure, scene,
                       f"meanfield_{closure}_{scene.content_hash()}")


def full_study() -> Study:
    """The study of issue 11 at the paper's scale."""
    base = load_scene("paper").updated({
        "aggregates.gamma": 8.0, "particles.N0": 100_000, "aggregates.df": 2.0,
        "run.dt": 0.01, "particles.W1": 0.1, "run.t_end": 500.0, "meanfield.kernel": "ghost"})
    groups = (("base", None, (None,)),
              ("gamma", "aggregates.gamma", (4.0, 6.0, 8.0, 10.0, 12.0)),
              ("df", "aggregates.df", (1.5, 1.7, 1.9, 2.0, 2.1, 2.3)),
              ("N0", "particles.N0", (25_000, 50_000, 100_000, 200_000)),
              ("dt", "run.dt", (0.01, 0.005, 0.0025)),
              ("W1", "particles.W1", (0.1, 0.052)))
    return Study("full", base, groups)


def tiny_study() -> Study:
    """The same study on the `tiny` scale's scenes (compare/sweep.py), for the tests: every
    code path in seconds; its numbers mean nothing."""
    from compare.sweep import get_scale

    # weak aggregates (gamma 1), so that the few tau_f see break-ups
    base = get_scale("tiny").base_scene().updated({"meanfield.kernel": "ghost",
                                                   "aggregates.gamma": 1.0})
    g = base.aggregates.gamma
    groups = (("base", None, (None,)),
              ("gamma", "aggregates.gamma", (g, 1.5 * g)),
              ("df", "aggregates.df", (2.0, 2.2)),
              ("N0", "particles.N0", (200, base.particles.N0)),
              ("dt", "run.dt", (base.run.dt, base.run.dt / 2)),
              ("W1", "particles.W1", (base.particles.W1, 0.052)))
    return Study("tiny", base, groups, seeds=(0, 1), closures=("formation",),
                 folder=Path("reports") / "out" / "study_tiny")


STUDIES = {"full": full_study, "tiny": tiny_study}


def get_study(name: str) -> Study:
    if name not in STUDIES:
        raise ValueError(f"study {name!r} is unknown: must be one of " + ", ".join(STUDIES))
    return STUDIES[name]()


# ------------------------------------------------------------------ computing one row
@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Package version + short git commit of the code that computes a row."""
    from reports._page import git_version
    from smoluchowski_model.solve import version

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


def _particle_row(scene: Scene, seed: int, checkpoint: str | None) -> tuple[dict, dict]:
    import particle_model
    from compare.comparison import particle_steady_counts
    from particle_model.checkpoint import CheckpointError

    ckpt = Path(checkpoint) if checkpoint else None
    resumed = bool(ckpt is not None and ckpt.exists())
    if ckpt is not None:
        ckpt.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        ds = particle_model.run(scene, seed=seed, checkpoint=ckpt)
    except CheckpointError:       # another plan's or format's checkpoint: start afresh
        ckpt.unlink(missing_ok=True)
        resumed = False
        ds = particle_model.run(scene, seed=seed, checkpoint=ckpt)
    wall = time.perf_counter() - start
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
                "note": _warning_note(caught)}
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
    # per pivot (a whole section) on a sectional grid, as compare.comparison does
    _, dist = ob.distribution_by_radius(n_end, scene.particles.r1, scene.aggregates.df,
                                        edges, sizes=ds[names.SIZE].values)
    ts, ys = downsample(ds[names.TIME].values, ds[names.MEAN_SIZE].values)
    summary.update(distribution=dist, time=ts, mean_size=ys)
    return measured, summary


# ---------------------------------------------------------------------- the two files
def _format(name: str, value) -> str:
    if value is None:
        return ""
    if name in _BOOLS:
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return "nan" if math.isnan(value) else repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


def _parse(name: str, text: str):
    if name in _FLOATS:
        return float(text) if text not in ("", "nan") else math.nan
    if name in _INTS:
        return int(text) if text else None
    if name in _BOOLS:
        return text == "true"
    return text


def read_csv(path: Path) -> dict[str, dict]:
    """{key: row} of a points.csv (typed values); empty when there is no file."""
    path = Path(path)
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        return {r["key"]: {c: _parse(c, r.get(c, "")) for c in COLUMNS}
                for r in csv.DictReader(fh)}


def _sort_key(row: dict):
    return (row["model"], row["variant"], row["gamma"], row["N0"], row["df"], row["dt"],
            row["W1"], row["closure"], -1 if row["seed"] is None else row["seed"], row["key"])


def write_csv(rows: dict[str, dict], path: Path) -> Path:
    """Write the rows (sorted, so two machines' files differ only where their rows do)
    through a temporary file and an atomic rename."""
    path = Path(path)
    with atomic_open(path, newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for row in sorted(rows.values(), key=_sort_key):
            w.writerow([_format(c, row.get(c)) for c in COLUMNS])
    return path


def _pad(arrays, fill, dtype=float) -> np.ndarray:
    n = max([0, *(len(a) for a in arrays)])
    out = np.full((len(arrays), max(n, 1)), fill, dtype=dtype)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
    return out


def summaries_dataset(summaries: dict[str, dict]):
    """The per-row summaries as one Dataset (dimension `row`; padding NaN or 0)."""
    import xarray as xr

    keys = sorted(summaries)
    S = [summaries[k] for k in keys]
    F = max([2, *(int(s["fragments"].max()) for s in S if len(s["fragments"]))])
    frag = np.zeros((len(S), F - 1), np.int64)
    for i, s in enumerate(S):
        n = np.asarray(s["fragments"], np.int64)
        ok = n >= 2
        np.add.at(frag[i], n[ok] - 2, np.asarray(s["fragment_events"], np.int64)[ok])
    A = names.attrs
    ds = xr.Dataset(
        {"radius_edge": (("row", "edge"), _pad([s["edges"] for s in S], np.nan),
                         A("l_f", "edges of the shared radius bins (NaN: padding)")),
         "distribution": (("row", "bin"), _pad([s["distribution"] for s in S], np.nan),
                          A("1", "steady aggregates per box in each radius bin")),
         names.FRAGMENTS_PER_EVENT: (("row", names.FRAGMENTS), frag,
                                     A("1", "break-up events with this many fragments")),
         "sample_time": (("row", "sample"), _pad([s["time"] for s in S], np.nan),
                         A("tau_f", "mean time of each block of the <a>(t) samples")),
         names.MEAN_SIZE: (("row", "sample"), _pad([s["mean_size"] for s in S], np.nan),
                           A("primaries", "block mean of <a>(t) (Eq. 23)")),
         "scene_json": (("row",), np.array([s["scene"] for s in S], dtype=object),
                        A("1", "the scene of the row (JSON)"))},
        coords={"row": ("row", np.array(keys, dtype=object), A("1", "row key (points.csv)")),
                names.FRAGMENTS: (names.FRAGMENTS, np.arange(2, F + 1),
                                  A("1", "fragments of one break-up event"))})
    ds.attrs = {"description": "per-row summaries of the paper study (reports/study.py)"}
    for v in ("radius_edge", "distribution", "sample_time", names.MEAN_SIZE,
              names.FRAGMENTS_PER_EVENT):
        ds[v].encoding = {"zlib": True, "complevel": 4}
    return ds


def summaries_from_dataset(ds) -> dict[str, dict]:
    """Inverse of `summaries_dataset` (padding removed)."""
    out = {}
    n = ds[names.FRAGMENTS].values
    for i, key in enumerate(ds["row"].values):
        e = ds["radius_edge"].values[i]
        nb = int(np.isfinite(e).sum())
        t = ds["sample_time"].values[i]
        ok = np.isfinite(t)
        ev = ds[names.FRAGMENTS_PER_EVENT].values[i]
        out[str(key)] = {"edges": e[:nb], "distribution": ds["distribution"].values[i][
                             : max(nb - 1, 0)],
                         "fragments": n[ev > 0], "fragment_events": ev[ev > 0],
                         "time": t[ok], "mean_size": ds[names.MEAN_SIZE].values[i][ok],
                         "scene": str(ds["scene_json"].values[i])}
    return out


class Store:
    """points.csv and summaries.nc in one folder, changed only together and under a lock."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.csv = self.folder / CSV_NAME
        self.nc = self.folder / NC_NAME

    @contextlib.contextmanager
    def locked(self):
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        with open(self.folder / LOCK_NAME, "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def rows(self) -> dict[str, dict]:
        return read_csv(self.csv)

    def summaries(self) -> dict[str, dict]:
        from compare.io import read_dataset

        return summaries_from_dataset(read_dataset(self.nc)) if self.nc.exists() else {}

    def done(self) -> set[str]:
        """Keys of the rows in both files."""
        if not self.nc.exists():
            return set()
        import xarray as xr

        with xr.open_dataset(self.nc, engine="h5netcdf") as ds:
            have = {str(k) for k in ds["row"].values}
        return set(self.rows()) & have

    def add(self, entries: list[tuple[dict, dict]]) -> None:
        """Add (row, summary) pairs by key: the summaries first, then the rows, so a row in
        points.csv always has its summary."""
        def update(rows, sums):
            for row, summary in entries:
                rows[row["key"]], sums[row["key"]] = row, summary
        self._write(update)

    def merge(self, other: Path) -> int:
        """Add the rows of another folder's points.csv + summaries.nc that are not here."""
        theirs = Store(other)
        their_rows, their_sums = theirs.rows(), theirs.summaries()
        added = []

        def update(rows, sums):
            for key in sorted(set(their_rows) & set(their_sums)):
                if key not in rows or key not in sums:
                    rows[key], sums[key] = their_rows[key], their_sums[key]
                    added.append(key)
        self._write(update)
        return len(added)

    def _write(self, update) -> None:
        from compare.io import write_dataset

        with self.locked():
            rows, sums = self.rows(), self.summaries()
            update(rows, sums)
            if sums:
                write_dataset(summaries_dataset(sums), self.nc)
            write_csv(rows, self.csv)


# ------------------------------------------------------------------------------- fill
def fill(study: Study, *, folder: Path | None = None, workers: int | None = None,
         scheduler: str | None = None, limit: int | None = None, only: tuple = (),
         models: tuple = ("meanfield", "particle"), local: bool = False,
         progress: bool = True) -> dict:
    """Compute the study's missing rows (at most `limit`, of the groups `only`) and add
    each to the data as it finishes. Returns {"planned", "present", "computed", "failed"}."""
    from compare.sweep import compute

    store = Store(folder or study.folder)
    bad = sorted(set(only) - set(GROUPS))
    if bad:
        raise ValueError(f"group {bad[0]!r} is unknown: must be one of " + ", ".join(GROUPS))
    planned = study.rows(only=tuple(only), models=tuple(models))
    done = store.done()
    todo = [r for r in planned if r.key not in done]
    if limit is not None:
        todo = todo[: max(0, int(limit))]
    say = print if progress else (lambda *a, **k: None)
    present = sum(r.key in done for r in planned)
    say(f"study {study.name}: {len(planned)} rows planned"
        f"{' in ' + ', '.join(only) if only else ''}, {present} present, computing "
        f"{len(todo)} -> {store.folder}", flush=True)
    calls = [(json.dumps({"model": r.model, "scene": r.scene.to_json(), "seed": r.seed,
                          "checkpoint": r.checkpoint}),) for r in todo]
    start = time.perf_counter()
    computed, failed = 0, []
    for i, result, exc in compute(compute_row, calls, keys=[r.key for r in todo],
                                  scheduler=scheduler, workers=workers, local=local):
        r = todo[i]
        if exc is not None:
            failed.append((r.key, f"{type(exc).__name__}: {exc}"))
            say(f"  FAILED {r.label()} ({r.key}): {type(exc).__name__}: {exc}", flush=True)
            continue
        measured, summary = result
        row = {**r.static(), **measured,
               "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        store.add([(row, summary)])
        if r.checkpoint:
            Path(r.checkpoint).unlink(missing_ok=True)
        computed += 1
        say(f"  [{computed + len(failed)}/{len(todo)}] {r.label()}: alpha_inf "
            f"{row['alpha_inf']:.4g}, tau_inf {row['tau_inf']:.4g}"
            f"{'' if row['steady'] else ' (not steady)'}, {row['wall_s']:.0f} s; "
            f"{time.perf_counter() - start:.0f} s so far", flush=True)
    if failed:
        say(f"study {study.name}: {len(failed)} rows failed (left missing, retried by the "
            f"next fill)", flush=True)
    return {"planned": len(planned), "present": present, "computed": computed,
            "failed": failed}


def status(study: Study, folder: Path | None = None) -> list[str]:
    """Rows present against planned, per group and model."""
    done = Store(folder or study.folder).done()
    lines = []
    for group, _, _ in study.groups:
        for model in ("meanfield", "particle"):
            keys = [r.key for r in study.rows(only=(group,), models=(model,))]
            lines.append(f"{group:<6} {model:<10} {sum(k in done for k in keys):>4} of "
                         f"{len(keys)}")
    everything = [r.key for r in study.rows()]
    lines.append(f"all    rows       {sum(k in done for k in everything):>4} of "
                 f"{len(everything)}")
    return lines


# ----------------------------------------------------------------------------- render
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
        planned = study.rows()
        self.planned = planned
        keys = {r.key for r in planned}
        self.rows = {k: rows[k] for k in keys if k in rows and k in sums}
        self.sums = {k: sums[k] for k in self.rows}
        self.stale = sorted(set(rows) - keys)
        self.missing = [r for r in planned if r.key not in self.rows]

    def point(self, variant: str, **coords) -> Point | None:
        """The point of a variant at the base with `coords` changed (group names)."""
        changes = {self.study.parameter(g): v for g, v in coords.items()}
        scene = self.study.base.updated({
            **changes, "aggregates.rule": _variant(variant).rule,
            "aggregates.zeta_threshold": _variant(variant).zeta_threshold})
        return self.by_key.get(scene.content_hash(without=("meanfield",)))

    def particle_rows(self, p: Point) -> list[tuple[dict, dict]]:
        out = []
        for s in self.study.seeds:
            k = f"particle_{p.key}_seed{s}"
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
        edges = study_edges(p.scene)
        ap = tp = dp = None
        if prs:
            a = np.array([r["alpha_inf"] for r, _ in prs])
            t = np.array([r["tau_inf"] for r, _ in prs])
            steady = all(r["steady"] for r, _ in prs)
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
            am = ob.Estimate(r["alpha_inf"], 0.0, 1, r["steady"])
            tm = ob.Estimate(r["tau_inf"], 0.0, 1, r["steady"])
            dm = s["distribution"] if r["steady"] else None
        return PointView(p.scene, ap, tp, am, tm, edges, dp, dm,
                         [_fragments_dataset(s) for _, s in prs])


def _variant(name: str) -> Variant:
    return next(v for v in VARIANTS if v.name == name)


def _fmt(e: ob.Estimate | None, spec=".4g") -> str:
    if e is None:
        return "-"
    if not math.isfinite(e.value):
        return "no steady state"
    if e.n > 1 or e.stderr > 0:
        return f"{e.value:{spec}} ± {e.stderr:.2g}" + (f" ({e.n})" if e.n > 1 else "")
    return f"{e.value:{spec}}"


def _rel(a: ob.Estimate | None, b: ob.Estimate | None) -> str:
    if a is None or b is None or not (math.isfinite(a.value) and math.isfinite(b.value)):
        return "-"
    return f"{b.value / a.value - 1:+.1%}"


def _primary(study: Study) -> str:
    c = study.base.meanfield.closure
    return c if c in study.closures else study.closures[-1]


MIN_SWEEP_POINTS = 3   # a sweep's finding needs at least this many points of a rule


def _sweep_views(data: Data, variants: dict, group: str, closure: str, model: str) -> dict:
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


def findings_table(data: Data) -> list[str]:
    """The checklist of reports/paper.py at the study's scale: the particles' findings,
    and the mean field's with each closure, under each reading of Eq. 17. Each model's
    findings use the points where that model has data."""
    from reports.paper import findings

    lines = ["| reading | model | finding | numbers | verdict |", "|---|---|---|---|---|"]
    for label, erosion in READINGS.values():
        variants = {"large_scale": "large_scale", "uniform": "uniform", "erosion": erosion}
        runs = [("particle", "particles", data.study.closures[0])]
        runs += [("meanfield", f"mean field, {c}", c) for c in data.study.closures]
        for model, who, closure in runs:
            rules = {r: data.view(data.point(v), closure) for r, v in variants.items()}
            rules = {r: v for r, v in rules.items()
                     if v is not None and getattr(v, f"alpha_{model}") is not None}
            sweeps = {g: _sweep_views(data, variants, g, closure, model)
                      for g in ("gamma", "N0", "df")}
            sweeps = {g: s for g, s in sweeps.items() if s}
            tag = "(particles" if model == "particle" else "(mean field"
            for text, numbers, verdict in findings(rules, sweeps):
                if tag in text or text.endswith(tag.strip("(") + ")"):
                    lines.append(f"| {label} | {who} | {text} | {numbers} | **{verdict}** |")
    if len(lines) == 2:
        lines.append("| - | - | no finding has its points yet | - | - |")
    return lines


def _legend(ax, **kwargs) -> None:
    if ax.get_legend_handles_labels()[0]:   # nothing to label before any row is in
        ax.legend(**kwargs)


def _figures(data: Data, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from reports import plots
    from reports.figures import SWEEP_LABELS, save

    study = data.study
    variants = [v for v in study.variants]
    styles = dict(zip(CLOSURES, (":", "-.", "--")))
    primary = _primary(study)
    paths = []

    # Fig. 2: <a>(t) at the base point
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.6))
    for ax, var in zip(np.atleast_1d(axes), variants):
        p = data.point(var.name)
        for i, (_, s) in enumerate(data.particle_rows(p) if p else []):
            ax.plot(s["time"], s["mean_size"], lw=0.7, alpha=0.6, color="tab:blue",
                    label="particles (each seed)" if i == 0 else None)
        v = data.view(p, primary)
        if v is not None and v.alpha_particle is not None:
            ax.axhline(v.alpha_particle.value, color="tab:blue", lw=1.2,
                       label=r"particles $\alpha_\infty$")
        for c in study.closures:
            m = data.meanfield_row(p, c) if p else None
            if m is not None and len(m[1]["time"]):
                ax.plot(m[1]["time"], m[1]["mean_size"], color="tab:red", ls=styles.get(c, "--"),
                        label=f"mean field, {c}")
        ax.set_title(var.label, fontsize=9)
        ax.set_xlabel(r"$t / \tau_f$")
    np.atleast_1d(axes)[0].set_ylabel(r"$\langle a \rangle$ (block means)")
    _legend(np.atleast_1d(axes)[0], fontsize=7)
    paths.append(save(fig, out / "fig2_mean_size.png"))

    # Fig. 3: fragments per break-up event (particles)
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / len(variants)
    for i, var in enumerate(variants):
        p = data.point(var.name)
        runs = [_fragments_dataset(s) for _, s in (data.particle_rows(p) if p else [])]
        if runs and any(r.sizes[names.FRAGMENTS] for r in runs):
            plots.fragments(ax, runs, label=var.label, offset=(i - 1.5) * width, width=width)
    ax.set_yscale("log")
    ax.set_xlim(1.5, 20.5)
    _legend(ax, fontsize=8)
    ax.set_title("fragments per break-up event, base point (particles)")
    ax.set_xlabel("fragments per break-up event")
    ax.set_ylabel("% of events")
    paths.append(save(fig, out / "fig3_fragments.png"))

    # Figs. 4, 6, 8 (alpha and tau against a parameter) and 5, 7, 9 (distributions)
    for group, num in (("gamma", 4), ("N0", 6), ("df", 8)):
        values = next(v for g, _, v in study.groups if g == group)
        fig, axes = plt.subplots(2, len(variants), figsize=(4.0 * len(variants), 6.4),
                                 sharex=True)
        for j, var in enumerate(variants):
            pts = [(x, data.point(var.name, **{group: x})) for x in values]
            for row, q in enumerate(("alpha", "tau")):
                ax = axes[row, j]
                views = [(x, data.view(p, primary)) for x, p in pts]
                xp = [(x, getattr(v, f"{q}_particle")) for x, v in views
                      if v is not None and getattr(v, f"{q}_particle") is not None]
                if xp:
                    ax.errorbar([x for x, _ in xp], [e.value for _, e in xp],
                                yerr=[e.stderr for _, e in xp], fmt="o-", color="tab:blue",
                                capsize=3, label="particles (mean ± se)")
                for c in study.closures:
                    xm = [(x, data.meanfield_row(p, c)) for x, p in pts if p is not None]
                    xm = [(x, m[0][f"{q}_inf"]) for x, m in xm if m is not None]
                    if xm:
                        ax.plot([x for x, _ in xm], [y for _, y in xm], "s",
                                ls=styles.get(c, "--"), color="tab:red", mfc="none",
                                label=f"mean field, {c}")
                if group == "N0":
                    ax.set_xscale("log")
                if q == "alpha":
                    ax.set_yscale("log")
                    ax.set_title(var.label, fontsize=9)
                else:
                    ax.set_xlabel(SWEEP_LABELS[group])
        axes[0, 0].set_ylabel(r"$\alpha_\infty$ (Eq. 25)")
        axes[1, 0].set_ylabel(r"$\tau_\infty / \tau_f$ (Eq. 24)")
        _legend(axes[0, 0], fontsize=6)
        paths.append(save(fig, out / f"fig{num}_{group}.png"))

        fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.6))
        cmap = plt.get_cmap("viridis")
        for ax, var in zip(np.atleast_1d(axes), variants):
            for k, x in enumerate(values):
                v = data.view(data.point(var.name, **{group: x}), primary)
                if v is None:
                    continue
                colour = cmap(k / max(1, len(values) - 1))
                # dN/d ln r on the drawn bin edges (the bins' widths in ln r differ)
                if v.dist_particle is not None:
                    ax.stairs(plots.per_log_radius(v.dist_particle, v.edges), v.edges,
                              color=colour, label=f"particles, {group} = {x:g}")
                if v.dist_meanfield is not None:
                    ax.stairs(plots.per_log_radius(v.dist_meanfield, v.edges), v.edges,
                              color=colour, ls="--", lw=0.9,
                              label=f"mean field, {group} = {x:g}")
            plots.log_radius_axis(ax)
            ax.set_yscale("log")
            ax.set_ylim(bottom=1e-2)
            ax.set_title(f"{var.label}\n(solid: particles, dashed: mean field {primary})",
                         fontsize=8)
        np.atleast_1d(axes)[0].set_ylabel(plots.DENSITY_LABEL)
        _legend(np.atleast_1d(axes)[0], fontsize=7)
        paths.append(save(fig, out / f"fig{num + 1}_distributions_{group}.png"))
    return paths


def _estimate_rows(data: Data, points: list[tuple[str, Point | None]]) -> list[str]:
    """Table rows: particles and each closure's mean field, with the relative difference."""
    study = data.study
    lines = []
    for label, p in points:
        v = data.view(p, study.closures[0]) if p else None
        cells = [label, _fmt(v.alpha_particle) if v else "-"]
        mfs = [data.view(p, c) if p else None for c in study.closures]
        cells += [f"{_fmt(m.alpha_meanfield)} ({_rel(v.alpha_particle, m.alpha_meanfield)})"
                  if m else "-" for m in mfs]
        cells.append(_fmt(v.tau_particle) if v else "-")
        cells += [f"{_fmt(m.tau_meanfield)} ({_rel(v.tau_particle, m.tau_meanfield)})"
                  if m else "-" for m in mfs]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _estimate_header(study: Study, first: str) -> list[str]:
    cols = [first, "alpha_inf particles"] + [f"alpha_inf {c}" for c in study.closures] + \
        ["tau_inf particles"] + [f"tau_inf {c}" for c in study.closures]
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def _convergence_table(data: Data, group: str) -> list[str]:
    """alpha and tau per variant at each value of the dt or W1 group, with the change
    against the group's first value (the base)."""
    study = data.study
    values = next(v for g, _, v in study.groups if g == group)
    primary = _primary(study)
    lines = [f"| variant | {group} | alpha_inf particles | change | alpha_inf {primary} | "
             f"change | tau_inf particles | change | tau_inf {primary} | change |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for var in study.variants:
        ref = data.view(data.point(var.name, **{group: values[0]}), primary)
        for x in values:
            v = data.view(data.point(var.name, **{group: x}), primary)
            if v is None:
                continue
            cells = [var.label, f"{x:g}"]
            for q in ("alpha", "tau"):
                for m in ("particle", "meanfield"):
                    e = getattr(v, f"{q}_{m}")
                    cells += [_fmt(e), _rel(getattr(ref, f"{q}_{m}") if ref else None, e)
                              if x != values[0] else ""]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def _reading(data: Data) -> list[str]:
    """A short reading of the numbers, each sentence computed from the data."""
    from compare.physics import aggregates as agg_laws

    study = data.study
    base = study.base.aggregates
    primary = _primary(study)
    lines = []
    G = agg_laws.strength_prefactor
    factor = G(base.gamma, base.df, 0.6) / G(base.gamma, base.df, 0.0)
    q = agg_laws.shear_exponent(base.df)
    lines.append(f"- Eq. 17 with erosion's zeta = 0.6 raises the critical shear by "
                 f"{factor:.4g} at df = {base.df:g}, so the largest stable size m*(S) by "
                 f"{factor ** (1 / q):.3g}: this alone separates the two readings.")
    for label, erosion in READINGS.values():
        ls = data.view(data.point("large_scale"), primary)
        un = data.view(data.point("uniform"), primary)
        er = data.view(data.point(erosion), primary)
        for m, who in (("particle", "particles"), ("meanfield", f"mean field ({primary})")):
            es = [getattr(v, f"alpha_{m}") if v else None for v in (ls, un, er)]
            if any(e is None or not math.isfinite(e.value) for e in es):
                continue
            order = sorted(zip(("large-scale", "uniform", "erosion"), es),
                           key=lambda t: -t[1].value)
            lines.append(f"- {label}, {who}: alpha_inf ordered "
                         + " > ".join(f"{n} ({e.value:.4g})" for n, e in order)
                         + f"; erosion / large-scale = {es[2].value / es[0].value:.3g}.")
    for c in study.closures:
        da, dt_ = [], []
        for p in data.points:
            v = data.view(p, c)
            if v.alpha_particle is None or v.alpha_meanfield is None:
                continue
            if math.isfinite(v.alpha_meanfield.value):
                da.append(v.alpha_meanfield.value / v.alpha_particle.value - 1)
                dt_.append(v.tau_meanfield.value / v.tau_particle.value - 1)
        if da:
            lines.append(f"- mean field {c} against the particles over {len(da)} points: "
                         f"alpha_inf {min(da):+.0%} to {max(da):+.0%} (median "
                         f"{np.median(da):+.0%}), tau_inf {min(dt_):+.0%} to {max(dt_):+.0%} "
                         f"(median {np.median(dt_):+.0%}).")
    for group, what in (("dt", "dt"), ("W1", "W1")):
        values = next(v for g, _, v in study.groups if g == group)
        parts = []
        for var in study.variants:
            a = data.view(data.point(var.name, **{group: values[0]}), primary)
            b = data.view(data.point(var.name, **{group: values[-1]}), primary)
            if a and b and a.alpha_particle and b.alpha_particle:
                parts.append(f"{var.label} {_rel(a.alpha_particle, b.alpha_particle)}")
        if parts:
            lines.append(f"- particles' alpha_inf from {what} = {values[0]:g} to "
                         f"{values[-1]:g}: " + ", ".join(parts) + ".")
    if not lines[1:]:
        lines.append("- no point has both models yet: see the missing rows below.")
    return lines


def _missing_table(data: Data) -> list[str]:
    missing = {}
    for r in data.missing:
        e = missing.setdefault(r.point.key, {"point": r.point, "seeds": [], "closures": []})
        (e["seeds"].append(str(r.seed)) if r.model == "particle"
         else e["closures"].append(r.closure))
    if not missing:
        return ["Every planned row is present."]
    lines = [f"{len(data.missing)} of {len(data.planned)} planned rows are not computed yet "
             f"(`python -m reports.study fill` computes them):", "",
             "| groups | variant | gamma | N0 | df | dt | W1 | particle seeds missing | "
             "mean-field closures missing |", "|---|---|---|---|---|---|---|---|---|"]
    for e in missing.values():
        p, s = e["point"], e["point"].scene
        groups = ", ".join(g for g, _ in p.groups)
        lines.append(f"| {groups} | {p.variant.label} | {s.aggregates.gamma:g} | "
                     f"{s.particles.N0} | {s.aggregates.df:g} | {s.run.dt:g} | "
                     f"{s.particles.W1:g} | {', '.join(e['seeds']) or '-'} | "
                     f"{', '.join(e['closures']) or '-'} |")
    return lines


def render(study: Study, folder: Path | None = None) -> Path:
    """report.md and its figures from points.csv and summaries.nc alone."""
    from reports._page import provenance, write_page

    out = Path(folder or study.folder)
    start = time.perf_counter()
    data = Data(study, out)
    figs = _figures(data, out)
    primary = _primary(study)
    n_part = sum(r.model == "particle" for r in data.planned)
    have_part = sum(1 for r in data.planned if r.model == "particle" and r.key in data.rows)
    n_mf = len(data.planned) - n_part
    have_mf = len(data.rows) - have_part
    b = study.base
    body = [
        f"Study `{study.name}`: base scene `{b.name}` (gamma {b.aggregates.gamma:g}, N0 "
        f"{b.particles.N0}, df {b.aggregates.df:g}, dt {b.run.dt:g}, W1 {b.particles.W1:g}, "
        f"t_end {b.run.t_end:g}, kernel `{b.meanfield.kernel}`), seeds "
        f"{', '.join(map(str, study.seeds))} per point, mean field with "
        f"{', '.join(f'`{c}`' for c in study.closures)}. Rows present: {have_part} of "
        f"{n_part} particle realizations, {have_mf} of {n_mf} mean-field solves"
        + (f" ({len(data.stale)} rows in the data belong to no planned point and are "
           f"ignored)" if data.stale else "") + ".",
        "",
        "Variants: " + "; ".join(f"**{v.name}** = {v.label} (rule `{v.rule}`, "
                                 f"aggregates.zeta_threshold = {v.zeta_threshold!r})"
                                 for v in study.variants)
        + ". The reading *zeta in Eq. 17* uses `erosion`, the *zeta-free threshold* "
          "uses `erosion_zeta0`; large-scale and uniform have zeta = 0 and are the same "
          "under both.",
        "", "## Reading", "", *_reading(data),
        "", "## Base point", "", *_estimate_header(study, "variant"),
        *_estimate_rows(data, [(v.label, data.point(v.name)) for v in study.variants]),
        "", "Particles: mean ± standard error over the realizations (their number); "
        "mean field: the relative difference to the particles in brackets.",
        "", "## Findings of the paper at this scale", "",
        "The checklist of `reports/paper.py` on the points computed so far, for each "
        "reading of Eq. 17, the particles and the mean field with each closure. Each "
        "model's findings use the points where it has rows; a sweep's finding needs at "
        f"least {MIN_SWEEP_POINTS} points of a rule, and a finding without its points is "
        "left out (see Missing rows).", "",
        *findings_table(data),
        "", "## dt convergence (base point)", "", *_convergence_table(data, "dt"),
        "", "## Settling velocity W1 (base point)", "",
        "The paper states W1 = 0.1; its Eq. 3 with its parameters gives about 0.052.", "",
        *_convergence_table(data, "W1"),
        "", "## Sweeps", ""]
    for group in ("gamma", "N0", "df"):
        values = next(v for g, _, v in study.groups if g == group)
        body += [f"### {group}", "", *_estimate_header(study, f"variant, {group}")]
        for var in study.variants:
            body += _estimate_rows(data, [(f"{var.label}, {x:g}",
                                           data.point(var.name, **{group: x}))
                                          for x in values])
        body.append("")
    body += ["## Figures", "",
             "Figs. 2-9 of the paper with both models: particles solid or with error bars "
             "(mean ± standard error over the realizations), mean field dashed or dotted "
             f"(distributions: `{primary}`). The mean field has no break-up events to count, "
             "so Fig. 3 is the particles' alone.", ""]
    body += [f"![{p.stem}]({p.name})\n" for p in figs]
    body += ["## Missing rows", "", *_missing_table(data), ""]
    versions = Counter(r["version"] for r in data.rows.values())
    walls = [r["wall_s"] for r in data.rows.values() if r["model"] == "particle"]
    body += ["## Where the numbers come from", "",
             f"- data: `{CSV_NAME}` (one row per particle realization or mean-field solve; "
             f"`point` = the scene hash without [meanfield]) and `{NC_NAME}` (per-row "
             f"summaries), in this folder; this page is rendered from them alone in "
             f"{time.perf_counter() - start:.0f} s",
             "- computed by: " + (", ".join(f"{v} ({n} rows)" for v, n in
                                            sorted(versions.items())) or "nothing yet"),
             "- particle wall time per realization: " + (
                 f"median {np.median(walls):.0f} s, total {sum(walls) / 3600:.1f} h"
                 if walls else "no rows yet"),
             f"- fill the missing rows: `python -m reports.study fill{_study_flag(study)}` "
             f"(`--workers N`, `--scheduler ADDRESS`, `--only GROUP`, `--limit K`), or "
             f"`make report`",
             f"- the definition of the study: `reports/study.py` (`{study.name}_study`)"]
    page = write_page(out / PAGE_NAME, f"The paper's study at scale `{study.name}`: both "
                      "models, both readings of Eq. 17", body,
                      provenance(b, command=f"python -m reports.study render"
                                            f"{_study_flag(study)}", seeds=study.seeds),
                      scene=b)
    return page


def _study_flag(study: Study) -> str:
    return "" if study.name == "full" else f" --study {study.name}"


# ------------------------------------------------------------------ command line
def main(out_dir: str | Path | None = None, *, study: str = "full", fill_first: bool = True,
         scheduler: str | None = None, workers: int | None = None, local: bool = False,
         progress: bool = True) -> Path:
    """Fill the missing rows (unless fill_first is false), then render the page."""
    s = get_study(study)
    folder = Path(out_dir) if out_dir else s.folder
    if fill_first:
        fill(s, folder=folder, scheduler=scheduler, workers=workers, local=local,
             progress=progress)
    return render(s, folder)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m reports.study",
                                description="the paper's study at full scale, as data")
    sub = p.add_subparsers(dest="command", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--study", default="full", help="full or tiny")
    common.add_argument("--out", help="data folder (default reports/paper)")
    f = sub.add_parser("fill", parents=[common], help="compute the missing rows")
    f.add_argument("--workers", type=int, help="local dask workers (default: cores)")
    f.add_argument("--scheduler", help="address of an existing dask scheduler")
    f.add_argument("--limit", type=int, help="compute at most this many rows")
    f.add_argument("--only", action="append", default=[], metavar="GROUP",
                   help="only this group's rows: " + ", ".join(GROUPS) + " (repeatable)")
    f.add_argument("--model", choices=["particle", "meanfield", "both"], default="both")
    f.add_argument("--local", action="store_true", help="in this process, no dask")
    f.add_argument("--quiet", action="store_true")
    sub.add_parser("render", parents=[common], help="write report.md and the figures")
    sub.add_parser("status", parents=[common], help="rows present, per group")
    m = sub.add_parser("merge", parents=[common], help="add another folder's rows")
    m.add_argument("other", help="folder with the other points.csv and summaries.nc")
    return p


def cli(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        study = get_study(args.study)
        folder = Path(args.out) if args.out else study.folder
        if args.command == "fill":
            models = ("meanfield", "particle") if args.model == "both" else (args.model,)
            only = tuple(g for text in args.only for g in text.split(",") if g)
            res = fill(study, folder=folder, workers=args.workers, scheduler=args.scheduler,
                       limit=args.limit, only=only, models=models, local=args.local,
                       progress=not args.quiet)
            return 1 if res["failed"] else 0
        if args.command == "render":
            print(f"wrote {render(study, folder)}")
        elif args.command == "status":
            print("\n".join(status(study, folder)))
        else:
            print(f"added {Store(folder).merge(Path(args.other))} rows from {args.other}")
        return 0
    except ValueError as exc:
        print(f"reports.study: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("reports.study: interrupted (the rows finished so far are kept)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(cli())
