"""The decisive test of the closure: the mean field fed the kernel and the break-up measured
from particle runs (`compare.analysis.measure`), beside the theoretical kernels and closures, each
solve compared with the particles' steady distribution, alpha_inf and tau_inf.

Each solve runs in its own process with a time limit (`solve_with_timeout`), so one stiff
case cannot hold up the table; a case over its limit, or one the solver gives up on
(`SolverError`, `GridOverflowError`), is a row with its note; any other failure is a fault
of the code and is raised (`SolveFault`, with the child's traceback).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from compare.analysis.measure import (
    kernel_on_grid,
    measured_breakup,
    measured_kernel,
    tallies_used,
)
from compare.analysis.measured_closure import formations, measured_closure_on_grid, theory_breakup
from compare.base import names
from compare.base.scene import THEORETICAL_CLOSURES, Scene

# the longest discrete grid solved: the implicit solver factors a dense K x K Jacobian
# (K = 4096: 134 MB, ~2e10 flops a factorization); mass past it is booked and noted
MAX_DISCRETE = 4096

__all__ = ["MAX_DISCRETE", "MeanFieldRow", "MeanFieldTable", "measured_meanfield", "SolveFault",
           "solve_with_timeout", "THEORETICAL_CLOSURES"]



# ------------------------------------------------------------------------ the decisive test
@dataclass(frozen=True)
class MeanFieldRow:
    kernel: str
    closure: str
    alpha: float
    tau: float
    mean_size_end: float        # <a> at run.t_end (defined when no steady state is reached)
    tv: float                   # total-variation distance to the particle distribution
    tv_ci: tuple
    p_value: float
    z_alpha: float
    steady: bool
    note: str = ""


@dataclass
class MeanFieldTable:
    scene: Scene
    alpha_particle: object      # observables.Estimate
    tau_particle: object
    rows: list
    kernel_info: dict
    breakup_info: dict
    mean_size_end: float = float("nan")      # particles' <a> at t_end, realization mean
    # what the rows were computed from: the measured kernel K [S, S], break-up rate [S]
    # and daughters [S, S] fed to the solver, the particles' steady distribution on the
    # radius bins `edges` with its effective number of independent aggregates, and the
    # time the solves ran to at most
    measured: dict = field(default_factory=dict)
    dist_particle: np.ndarray | None = None
    edges: np.ndarray | None = None
    n_effective: float = float("nan")
    steady_limit: float = float("nan")

    def table(self) -> str:
        a, t = self.alpha_particle, self.tau_particle
        lines = ["| kernel | closure | alpha_inf | alpha / particles | z (alpha) | tau_inf | "
                 "<a>(t_end) | TV distance [95 % CI] | p | note |",
                 "|---|---|---|---|---|---|---|---|---|---|",
                 f"| particles | | {a.value:.3f} ± {a.stderr:.3f} | 1 | | "
                 f"{t.value:.2f} ± {t.stderr:.2f} | {self.mean_size_end:.3f} | | | "
                 f"{a.n} realizations |"]
        for r in self.rows:
            rel = r.alpha / a.value if math.isfinite(r.alpha) else float("nan")
            lines.append(f"| {r.kernel} | {r.closure} | {r.alpha:.3f} | {rel:.3f} | "
                         f"{r.z_alpha:+.1f} | {r.tau:.2f} | {r.mean_size_end:.3f} | "
                         f"{r.tv:.3f} [{r.tv_ci[0]:.3f}, "
                         f"{r.tv_ci[1]:.3f}] | {r.p_value:.3g} | {r.note} |")
        return "\n".join(lines)

    def row(self, kernel: str, closure: str) -> MeanFieldRow:
        for r in self.rows:
            if r.kernel == kernel and r.closure == closure:
                return r
        raise KeyError((kernel, closure))


def _largest_seen(run: xr.Dataset) -> int:
    """The largest aggregate size in a run's size snapshots."""
    snaps = run[names.SIZE_SNAPSHOTS].values
    seen = np.flatnonzero(snaps.sum(axis=0))
    return int(seen[-1]) + 1 if seen.size else 1


def _note(message: str) -> str:
    """A solver warning shortened for a table cell."""
    if message.startswith("scene ") and ": " in message:
        message = message.split(": ", 1)[1]
    return message.split(" (alpha_inf")[0].split(": the grid")[0]


def _solve_one(scene_json, kernel, closure, limit) -> dict:
    """One mean-field solve: its attrs, steady counts, <a>(t_end) and the RuntimeWarnings,
    or the solver's own failure (`SolverError`, `GridOverflowError`: reported as the row's
    note). Any other exception is a fault of the code and propagates."""
    import smoluchowski_model as sm

    scene = Scene.from_json(scene_json)
    if isinstance(closure, tuple):
        closure = sm.MeasuredClosure(*closure)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ds = sm.solve(scene, kernel=kernel, closure=closure, steady_limit=limit)
    except (sm.SolverError, sm.GridOverflowError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"[:120]}
    notes = sorted({_note(str(w.message)) for w in caught
                    if issubclass(w.category, RuntimeWarning)})
    keep = ("alpha_inf", "tau_inf", "steady", "mass_left_grid")
    return {"attrs": {k: float(ds.attrs.get(k, 0)) for k in keep},
            "steady_counts": ds[names.STEADY_DISTRIBUTION].values,
            "mean_size_end": float(ds[names.MEAN_SIZE].values[-1]), "notes": notes}


def _die_with_parent() -> None:
    """On Linux, have this process stopped when its parent dies (a table killed midway
    leaves no solve running); elsewhere nothing."""
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _solve_case(scene_json, kernel, closure, limit, queue):
    """`_solve_one` in a child process, its result put on `queue`; a fault of the code is
    put there as its traceback ("fault"), for the parent to raise."""
    import traceback

    _die_with_parent()
    try:
        out = _solve_one(scene_json, kernel, closure, limit)
    except BaseException:
        out = {"fault": traceback.format_exc()}
    queue.put(out)


class SolveFault(RuntimeError):
    """A mean-field solve in its own process failed by a fault of the code (not the
    solver's own failure, which is a row's note); the message holds the child's
    traceback."""


def solve_with_timeout(scene, kernel, closure, limit, timeout):
    """`_solve_case` in a spawned process (JAX does not survive a fork), stopped after
    `timeout` seconds of wall time: some stiff cases take the implicit solver ever smaller
    steps, and the table should still come back. timeout None: in this process, no
    limit."""
    import multiprocessing as mp
    import queue as queue_mod

    if timeout is None:
        return _solve_one(scene.to_json(), kernel, closure, limit)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_solve_case, args=(scene.to_json(), kernel, closure, limit, q),
                       daemon=True)
    proc.start()
    try:
        out = q.get(timeout=timeout)
    except queue_mod.Empty:
        out = {"error": f"no result in {timeout:g} s of wall time"}
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join()
    if "fault" in out:
        raise SolveFault(f"the mean-field solve of scene {scene.name!r} in its own process "
                         f"failed:\n{out['fault']}")
    return out


def _past_the_discrete_grid(scene: Scene, K_meas, kinfo, closure, binfo, *, shape: str):
    """(scene, K, closure) on the scene's sectional grid, to the automatic grid's first end,
    for runs whose aggregates outgrow MAX_DISCRETE: the measured kernel at the pivots within
    the tallies' grid and the theory's at the measured level beyond; the measured closure
    with its fragments spread on the pivots by the fixed-pivot weights, and the theory's at
    its ratio past its last size (`compare.analysis.measured_closure.on_sectional_grid`)."""
    from compare.analysis.measured_closure import on_sectional_grid
    from smoluchowski_model.grid import auto_max_size, grid_from_scene
    from smoluchowski_model.kernels import scene_kernel

    S = int(scene.meanfield.max_size)
    scene = scene.updated({"meanfield.grid": "sectional"})
    end = max(int(auto_max_size(scene)), S)
    scene = scene.updated({"meanfield.max_size": end})
    grid = grid_from_scene(scene)
    K = scene_kernel(shape, scene, grid.x).matrix * kinfo["overall_ratio"]
    on = np.flatnonzero(grid.x <= S)
    sizes = grid.x[on].astype(np.int64) - 1
    K[np.ix_(on, on)] = np.asarray(K_meas)[np.ix_(sizes, sizes)]
    closure = on_sectional_grid(*closure, binfo, theory_breakup(scene, grid), grid)
    binfo["tallies_grid"], binfo["grid_pivots"] = S, int(grid.K)
    return scene, K, closure


def measured_meanfield(scene: Scene, runs: list[xr.Dataset], *,
                       kernels=("shear", "ghost"), closures=THEORETICAL_CLOSURES,
                       hybrids=("formation_crossing",), measured_closure_with=("ghost",),
                       shape: str = "ghost",
                       steady_limit: float | None = None,
                       case_timeout: float | None = 300.0,
                       n_boot: int = 1000, progress=None,
                       tallies: str = "net") -> MeanFieldTable:
    """The mean field with the kernel and break-up closure measured in `runs`, against the
    same with each theoretical kernel x closure, all against the particles' steady state.

    The measured kernel and closure (`kernel_on_grid` with the `shape` kernel inside each
    class; `breakup_on_grid` continued past the tallies by the theory closure,
    `compare.analysis.measured_closure`) go to `smoluchowski_model.solve` on the discrete grid.
    The measured kernel is also paired with each closure in `hybrids`, and the measured
    closure with each kernel in `measured_closure_with`, which says which half fails. Each solve
    runs to its steady state or to `steady_limit` (default 10 run.t_end: a case that runs
    away gives alpha_inf = nan, noted in its row, and <a>(t_end) still compares), each in
    its own process stopped after `case_timeout` seconds (None: all in this process, no
    limit).
    Every row: alpha_inf, tau_inf, the z-score of alpha_inf against the particles' (their
    realization spread), and the total-variation distance of the steady distributions on
    shared radius bins with its bootstrap CI and p-value (`compare.analysis.comparison`).
    progress: called as progress(kernel, closure, previous row) before each solve, and
    with (None, None, last row) at the end. tallies: which tallies are measured (module
    docstring).
    """
    from compare.analysis import observables as ob
    from compare.analysis.agreement import compare_distributions
    from compare.analysis.comparison import compare_scene, particle_steady_counts
    from smoluchowski_model.kernels import scene_kernel

    if scene.meanfield.grid != "discrete":
        scene = scene.updated({"meanfield.grid": "discrete"})
    wanted = None
    if scene.meanfield.max_size == "auto":
        # the tallies are per size: every case runs on the automatic grid's first end, or at
        # twice the largest aggregate the runs saw if that is less (the measured kernel is 0
        # beyond the pairs they saw; a theoretical case that passes it says so in its note),
        # on the discrete grid up to MAX_DISCRETE; past that, on the sectional grid of
        # `_past_the_discrete_grid`
        from smoluchowski_model.grid import auto_max_size

        seen = max(_largest_seen(r) for r in runs)
        # (the automatic end of the sectional grid: the discrete one's stops at 4096)
        auto_end = auto_max_size(scene.updated({"meanfield.grid": "sectional"}))
        wanted = int(min(auto_end, max(2 * seen, 64)))
        scene = scene.updated({"meanfield.max_size": min(wanted, MAX_DISCRETE)})
    S = scene.meanfield.max_size
    x = np.arange(1, S + 1, dtype=float)
    theory = {k: scene_kernel(k, scene, x).matrix for k in set(kernels) | {shape}}
    mk = measured_kernel(runs, scene, max_size=S, tallies=tallies)
    mb = measured_breakup(runs, max_size=S, tallies=tallies)
    # pairs beyond the runs' pair size cap have exposure but no tallies: they take the
    # theory's kernel at the measured overall level (and the closure the theory's, past it)
    cap = min(int(r.attrs.get("pair_size_cap", S)) for r in runs)
    if cap < S:
        out = np.zeros((S, S), bool)
        out[cap:, :] = out[:, cap:] = True
        mk = dataclasses.replace(mk, exposure=np.where(out, 0.0, mk.exposure))
    K_meas, kinfo = kernel_on_grid(mk, theory[shape])
    if cap < S:
        K_meas = np.where(out, theory[shape] * kinfo["overall_ratio"], K_meas)
        kinfo["pair_size_cap"] = cap
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)    # warned once when measured
        used = [tallies_used(r, tallies) for r in runs]
    kinfo["tallies"] = ", ".join(sorted(set(used)))
    kinfo["sibling_merges_removed"] = int(sum(
        r[names.SIBLING_MERGES if u == "net" else names.STEADY_SIBLING_MERGES].values.sum()
        for r, u in zip(runs, used) if u != "all"))
    # the tallies' closure, continued past its last dense size class by the theory's
    # (`compare.analysis.measured_closure`): a kernel that grows aggregates the runs never had
    # finds them breaking as the theory says, not at the last class's rate
    rate, D, Phi, binfo = measured_closure_on_grid(mb, theory_breakup(scene, S),
                                                   formations(mk), tallied_upto=cap + 1)
    if wanted is not None and wanted > MAX_DISCRETE:
        scene, K_meas, (rate, D, Phi) = _past_the_discrete_grid(
            scene, K_meas, kinfo, (rate, D, Phi), binfo, shape=shape)
    measured_closure = (rate, D, Phi)  # a MeasuredClosure in the solving process

    cases = [("measured", "measured", K_meas, measured_closure)]
    cases += [("measured", c, K_meas, c) for c in hybrids]
    cases += [(k, "measured", k, measured_closure) for k in measured_closure_with]
    cases += [(k, c, k, c) for k in kernels for c in closures]

    comp = compare_scene(scene, runs, None)
    alpha_p, tau_p = comp.alpha_particle, comp.tau_particle
    counts = [particle_steady_counts(r, w)[0] for r, w in zip(runs, comp.windows)]
    from smoluchowski_model.grid import grid_from_scene

    pivots = grid_from_scene(scene).x.astype(int) - 1
    size_max = max(int(scene.meanfield.max_size), *(c.size for c in counts))
    r1, df = scene.particles.r1, scene.aggregates.df
    edges = ob.radius_bins(r1, df, size_max)
    mean_counts = np.zeros(size_max)
    for c in counts:
        mean_counts[: c.size] += c / len(counts)
    _, dist_p = ob.distribution_by_radius(mean_counts, r1, df, edges)
    limit = 10.0 * scene.run.t_end if steady_limit is None else float(steady_limit)
    rows = []
    nan2 = (float("nan"), float("nan"))
    for kname, cname, kernel, closure in cases:
        if progress is not None:
            progress(kname, cname, rows[-1] if rows else None)
        out = solve_with_timeout(scene, kernel, closure, limit, case_timeout)
        if "error" in out:
            rows.append(MeanFieldRow(kname, cname, float("nan"), float("nan"),
                                     float("nan"), float("nan"), nan2, float("nan"),
                                     float("nan"), False, out["error"]))
            continue
        notes = out["notes"]
        steady = bool(out["attrs"]["steady"])
        alpha = out["attrs"]["alpha_inf"]
        tau = out["attrs"]["tau_inf"]
        z = (alpha_p.value - alpha) / alpha_p.stderr if alpha_p.stderr > 0 else float("nan")
        mf = np.zeros(size_max)
        # each pivot's count at its size (every size on the discrete grid); round-off
        # negatives dropped
        mf[pivots] = np.maximum(out["steady_counts"], 0.0)
        _, dist_m = ob.distribution_by_radius(mf, r1, df, edges)
        if steady and dist_m.sum() > 0 and dist_p.sum() > 0:
            test = compare_distributions(dist_p, dist_m, n_effective=comp.n_effective,
                                         n_boot=n_boot, seed=scene.run.seed)
            tv, ci, p = test.distance, test.ci, test.p_value
        else:
            tv, ci, p = float("nan"), nan2, float("nan")
        a_end = out["mean_size_end"]
        rows.append(MeanFieldRow(kname, cname, alpha, tau, a_end, tv, tuple(ci), p, z,
                                 steady, "; ".join(notes)))
    a_end_p = float(np.mean([r[names.MEAN_SIZE].values[-1] for r in runs]))
    if progress is not None:
        progress(None, None, rows[-1] if rows else None)
    return MeanFieldTable(scene, alpha_p, tau_p, rows, kinfo, binfo, a_end_p,
                          measured={"kernel": K_meas, "rate": rate, "daughters": D,
                                    "formation": Phi},
                          dist_particle=dist_p, edges=edges,
                          n_effective=float(comp.n_effective), steady_limit=limit)
