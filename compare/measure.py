"""Mean-field kernels measured from particle-run tallies, with Poisson uncertainties.

Collision kernel: a pair of sizes (i, j) collides at the rate K_ij n_i n_j per unit volume,
so over a run K_ij = C_ij V / X_ij, with C_ij the tallied collisions, V = L^3 and the pair
exposure X_ij = int N_i N_j dt (i != j) or int N_i (N_i - 1)/2 dt (i = j). X_ij is the
trapezoid rule over the run's size snapshots when there are at least 20; otherwise it is
approximated by E_i E_j / T from the per-size exposures E_i = int N_i dt (exact only if N_i
and N_j do not co-vary in time), and `exposure_method` says which was used.

Break-up: rate_k = B_k / E_k (events per aggregate per tau_f), and the fragment matrix
D[k, n] = expected number of fragments of size k per break-up event of size n (the whole
cascade), the same layout as the mean-field solver's `daughters`.

Which tallies (`tallies`): "net" (the default) takes the whole run's tallies net of sibling
re-merges: a contact between two fragments of one break-up event within a few steps of it
(half of the binary break-ups: the fragments are placed touching and the flow's symmetry
brings them back) is read as no break-up, and that contact leaves the collision tally. Both
fluxes are removed together, so the size balance of the tallies is unchanged, but the mean
field no longer sees a pair correlation as K_ij n_i n_j (a rate proportional to n_i n_j that
is really proportional to the parents' break-up rate). "steady" takes the same from the
averaging window only: there the particles' time-averaged distribution is, up to sampling,
a fixed point of the measured mean field (the measured rates at that distribution reproduce
the tallied fluxes, which balance), but the transient's rates are missing, and with them
tau_inf. "all" takes every contact and break-up of the whole run.

Single sizes are too rare for a per-pair estimate beyond the smallest sizes, so
`kernel_on_grid` and `breakup_on_grid` pool the tallies on logarithmic size classes and
carry the measured/theoretical ratio of each class onto every size in it; that is what is
fed to the mean-field solver (`measured_meanfield`), the decisive test of the closure.

`separated_start_run` starts a pure-aggregation run from non-overlapping positions: from a
uniform start, the pairs that overlap at t = 0 (about 4 pi R^3 / 3 per pair, the collisions
of ~3 tau_f at the shear kernel's rate, half of them approaching) all merge in the first
step, an excess the mean field does not have.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from compare.physics import names
from compare.scene import Scene

__all__ = [
    "MeasuredKernel",
    "MeasuredBreakup",
    "Pooled",
    "pair_exposure",
    "measured_kernel",
    "measured_breakup",
    "size_classes",
    "pooled_kernel",
    "kernel_on_grid",
    "breakup_on_grid",
    "separated_start_run",
    "MeanFieldRow",
    "MeanFieldTable",
    "measured_meanfield",
    "THEORETICAL_CLOSURES",
]

MIN_SNAPSHOTS = 20
TALLIES = ("net", "steady", "all")
THEORETICAL_CLOSURES = ("formation", "renewal", "crossing", "formation_renewal",
                        "formation_crossing")


@dataclass(frozen=True)
class MeasuredKernel:
    K: np.ndarray              # (S, S) kernel, NaN where the pair was never exposed
    stderr: np.ndarray         # Poisson error, K / sqrt(C)
    collisions: np.ndarray     # (S, S) symmetric counts
    exposure: np.ndarray       # (S, S) pair exposure, box^2 tau_f
    exposure_method: str
    volume: float              # box volume L^3

    def expected(self, theory: np.ndarray) -> np.ndarray:
        """Collisions a kernel matrix `theory` (S, S) predicts for these exposures."""
        return np.asarray(theory, float) * self.exposure / self.volume


@dataclass(frozen=True)
class MeasuredBreakup:
    rate: np.ndarray           # (S,) events per aggregate per tau_f
    rate_stderr: np.ndarray
    daughters: np.ndarray      # (S, S) D[k-1, n-1]
    events: np.ndarray         # (S,) break-up events per parent size
    exposure: np.ndarray       # (S,) aggregates x tau_f


def _trapezoid_weights(t: np.ndarray) -> np.ndarray:
    w = np.zeros(t.size)
    d = np.diff(t)
    w[:-1] += d / 2
    w[1:] += d / 2
    return w


def _uses(run: xr.Dataset, tallies: str) -> str:
    """The tallies a run gives for `tallies`: "net", "steady" or "all" (a run written before
    the engine tallied sibling re-merges has only "all", with a warning)."""
    if tallies not in TALLIES:
        raise ValueError(f"tallies = {tallies!r} is unknown: must be one of "
                         f"{', '.join(map(repr, TALLIES))}")
    need = {"net": names.NET_COLLISIONS, "steady": names.STEADY_COLLISIONS}.get(tallies)
    if need is not None and need not in run:
        warnings.warn(f"a particle run has no {need} (written before sibling re-merges were "
                      f"tallied): its tallies are taken whole, every contact", RuntimeWarning,
                      stacklevel=4)
        return "all"
    return tallies


_VARIABLES = {
    "all": (names.COLLISIONS, names.BREAKUPS, names.BREAKUP_FRAGMENTS),
    "net": (names.NET_COLLISIONS, names.NET_BREAKUPS, names.NET_BREAKUP_FRAGMENTS),
    "steady": (names.STEADY_COLLISIONS, names.STEADY_BREAKUPS, names.STEADY_BREAKUP_FRAGMENTS),
}


def _window_span(run: xr.Dataset) -> tuple[float, float]:
    attrs = run[names.STEADY_COLLISIONS].attrs
    return float(attrs["t_from"]), float(attrs["t_to"])


def _exposure(run: xr.Dataset, S: int, tallies: str) -> np.ndarray:
    """Per-size exposure E_i (aggregates x tau_f) of the run or of its averaging window."""
    E = np.zeros(S)
    if _uses(run, tallies) == "steady":
        t0, t1 = _window_span(run)
        e = np.nan_to_num(run[names.STEADY_DISTRIBUTION].values[:S]) * (t1 - t0)
    else:
        e = run[names.EXPOSURE].values[:S]
    E[: e.size] = e
    return E


def pair_exposure(run: xr.Dataset, S: int, tallies: str = "all") -> tuple[np.ndarray, str]:
    """X[i-1, j-1] of one run (or of its averaging window, tallies="steady") for sizes <= S,
    and the method used (module docstring)."""
    t = run[names.TIME].values
    steady = _uses(run, tallies) == "steady"
    span = _window_span(run) if steady else (-np.inf, np.inf)
    if names.SIZE_SNAPSHOTS in run:
        snaps = run[names.SIZE_SNAPSHOTS]
        ts = snaps[names.SNAPSHOT_TIME].values
        inside = (ts >= span[0] - 1e-9) & (ts <= span[1] + 1e-9)
        if inside.sum() >= MIN_SNAPSHOTS:
            ts = ts[inside]
            N = np.zeros((ts.size, S))
            vals = snaps.values[inside, :S]
            N[:, : vals.shape[1]] = vals
            w = _trapezoid_weights(ts)
            X = (N * w[:, None]).T @ N
            X[np.diag_indices(S)] = ((N * (N - 1) / 2) * w[:, None]).sum(axis=0)
            return X, "snapshots"
    if np.isfinite(span[0]):
        T = span[1] - span[0]
    else:
        T = float(t[-1] - t[0]) if t.size > 1 else float(t[-1])
    E = _exposure(run, S, "steady" if steady else "all")
    X = np.outer(E, E) / T
    X[np.diag_indices(S)] = np.maximum(E * E / T - E, 0.0) / 2   # N (N - 1) / 2 at constant N
    return X, "product of exposures"


def _dense_pairs(run: xr.Dataset, var: str, S: int) -> np.ndarray:
    c = run[var].values
    out = np.zeros((S, S))
    n = min(S, c.shape[0])
    out[:n, :n] = c[:n, :n]
    return out


def _check_cap(runs, S: int, what: str) -> None:
    for run in runs:
        cap = int(run.attrs.get("pair_size_cap", run.sizes.get(names.SIZE_I, S)))
        left = int(run[what].attrs.get("not_listed", 0))
        if cap < S and left:
            warnings.warn(f"{what}: {left} tallies of sizes beyond the run's pair size cap "
                          f"{cap} are not in the Dataset (max_size = {S})", RuntimeWarning,
                          stacklevel=3)


def measured_kernel(runs: list[xr.Dataset], scene: Scene, *, max_size: int,
                    tallies: str = "net") -> MeasuredKernel:
    """K_ij for i, j <= max_size from one or more particle runs of the same scene, from the
    `tallies` named (module docstring)."""
    S = int(max_size)
    V = scene.flow.L ** 3
    C = np.zeros((S, S))
    X = np.zeros((S, S))
    methods = set()
    _check_cap(runs, S, names.COLLISIONS)
    for run in runs:
        use = _uses(run, tallies)        # resolved once: a fallback warns once per run
        c = _dense_pairs(run, _VARIABLES[use][0], S)
        C += np.triu(c) + np.triu(c, 1).T   # tallies hold i <= j
        x, method = pair_exposure(run, S, use)
        X += x
        methods.add(method)
    with np.errstate(divide="ignore", invalid="ignore"):
        K = np.where(X > 0, C * V / X, np.nan)
        se = np.where(C > 0, K / np.sqrt(np.maximum(C, 1)), np.nan)
    return MeasuredKernel(K, se, C, X, ", ".join(sorted(methods)), float(V))


def measured_breakup(runs: list[xr.Dataset], *, max_size: int,
                     tallies: str = "net") -> MeasuredBreakup:
    """Break-up rate and fragment matrix per parent size from particle runs, from the
    `tallies` named (module docstring)."""
    S = int(max_size)
    B = np.zeros(S)
    E = np.zeros(S)
    F = np.zeros((S, S))       # F[parent-1, fragment-1]
    _check_cap(runs, S, names.BREAKUP_FRAGMENTS)
    for run in runs:
        use = _uses(run, tallies)
        _, bvar, fvar = _VARIABLES[use]
        b = run[bvar].values[:S]
        B[: b.size] += b
        E += _exposure(run, S, use)
        F += _dense_pairs(run, fvar, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(E > 0, B / E, 0.0)
        rate_se = np.where(E > 0, np.sqrt(B) / E, np.nan)
        D = np.where(B[:, None] > 0, F / np.maximum(B[:, None], 1), 0.0).T
    return MeasuredBreakup(rate, rate_se, D, B, E)


# ------------------------------------------------------------------------ pooled on classes
def size_classes(max_size: int, *, per_octave: int = 2, exact_below: int = 4) -> np.ndarray:
    """Class edges e_0 = 1 < e_1 < ... (class c holds sizes e_c .. e_{c+1} - 1): every size
    below `exact_below` alone, then `per_octave` geometric classes per doubling."""
    S = int(max_size)
    edges = list(range(1, min(exact_below, S + 1) + 1))
    x = float(edges[-1])
    while edges[-1] <= S:
        x *= 2.0 ** (1.0 / per_octave)
        e = int(round(x))
        if e > edges[-1]:
            edges.append(min(e, S + 1))
    return np.asarray(edges, dtype=int)


def _class_of(S: int, edges: np.ndarray) -> np.ndarray:
    return np.searchsorted(edges, np.arange(1, S + 1), side="right") - 1


@dataclass(frozen=True)
class Pooled:
    """Tallies pooled over groups of pairs: measured K = V sum C / sum X with its Poisson
    error, the exposure-weighted theoretical kernels, and the groups' mean sizes."""

    size: np.ndarray           # exposure-weighted mean of the varying size in each group
    K: np.ndarray
    stderr: np.ndarray
    collisions: np.ndarray
    theory: dict = field(default_factory=dict)   # name -> exposure-weighted theory


def pooled_kernel(mk: MeasuredKernel, theory: dict, *, row: int | None = None,
                  edges: np.ndarray | None = None) -> Pooled:
    """K_{row, j} (or, with row=None, K_jj) pooled over the size classes of j.

    theory: {name: (S, S) kernel matrix}, averaged over each class with the pair exposure
    as weight, so that theory and measurement refer to the same pairs."""
    S = mk.K.shape[0]
    edges = size_classes(S) if edges is None else edges
    j = np.arange(S)
    if row is None:
        C, X = mk.collisions[j, j], mk.exposure[j, j]
        T = {k: np.asarray(v, float)[j, j] for k, v in theory.items()}
    else:
        C, X = mk.collisions[row - 1], mk.exposure[row - 1]
        T = {k: np.asarray(v, float)[row - 1] for k, v in theory.items()}
    cls = _class_of(S, edges)
    n = edges.size - 1
    sC = np.bincount(cls, C, n)
    sX = np.bincount(cls, X, n)
    sJ = np.bincount(cls, X * (j + 1), n)
    with np.errstate(divide="ignore", invalid="ignore"):
        K = np.where(sX > 0, sC * mk.volume / sX, np.nan)
        se = np.where(sC > 0, K / np.sqrt(np.maximum(sC, 1)), np.nan)
        size = np.where(sX > 0, sJ / sX, np.nan)
        th = {k: np.where(sX > 0, np.bincount(cls, v * X, n) / sX, np.nan)
              for k, v in T.items()}
    return Pooled(size, K, se, sC, th)


def kernel_on_grid(mk: MeasuredKernel, theory: np.ndarray, *, edges=None,
                   min_collisions: int = 10) -> tuple[np.ndarray, dict]:
    """The measured kernel on every pair of sizes <= S, for the mean-field solver.

    On each pair of size classes with at least `min_collisions` collisions the kernel is
    theory_ij x (sum C / sum E), E the collisions `theory` predicts for the exposures
    (`MeasuredKernel.expected`); the class pairs with fewer are pooled together into one
    ratio. So the measurement sets the level of every class pair, and `theory` only its
    shape within a class. Only pairs with exposure count, and the kernel of a pair never
    exposed is 0: such contacts are those of aggregates that lived between two snapshots
    only (one formed in a merge and touching a third in the same step, before it breaks),
    a rate the pair's numbers do not set; spread over never-seen pairs with the theory's
    shape, it would give the mean field the growth of big aggregates that the particles never
    have (`info` counts those contacts). Returns (K [S, S], info).
    """
    theory = np.asarray(theory, float)
    S = theory.shape[0]
    edges = size_classes(S) if edges is None else edges
    cls = _class_of(S, edges)
    n = edges.size - 1
    exposed = mk.exposure > 0
    E = mk.expected(theory) * exposed
    C = mk.collisions * exposed
    flat = (cls[:, None] * n + cls[None, :]).ravel()
    sC = np.bincount(flat, C.ravel(), n * n)
    sE = np.bincount(flat, E.ravel(), n * n)
    rich = sC >= min_collisions
    rest_C, rest_E = sC[~rich].sum(), sE[~rich].sum()
    rest = rest_C / rest_E if rest_E > 0 else 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(rich, sC / np.where(sE > 0, sE, 1.0), rest)
    K = theory * ratio[flat].reshape(S, S) * exposed
    K = 0.5 * (K + K.T)
    total = C.sum() / max(E.sum(), 1e-300)
    info = {"class_pairs_measured": int(rich.sum()), "class_pairs": int(n * n),
            "collisions_of_unexposed_pairs": float(mk.collisions.sum() - C.sum()) / 2,
            "collisions_in_measured_classes": float(sC[rich].sum()),
            "pooled_ratio_of_sparse_classes": float(rest),
            "overall_ratio": float(total)}
    return K, info


def breakup_on_grid(mb: MeasuredBreakup, binary: np.ndarray, *, edges=None,
                    min_events: int = 5) -> tuple[np.ndarray, np.ndarray, dict]:
    """Measured break-up rate [S] and daughters [S, S] on every size, for the solver.

    Sizes with at least `min_events` events keep their own rate B_k / E_k; the others get
    the rate pooled over their size class (sum B / sum E), and sizes beyond the largest
    class with events the rate of that class. A size that breaks but was never seen
    breaking takes the binary split law `binary` [S, S] (`fragments.daughter_matrix`) as its
    fragments; the others their tallied cascade. Returns (rate, daughters, info).
    """
    S = mb.rate.size
    edges = size_classes(S) if edges is None else edges
    cls = _class_of(S, edges)
    n = edges.size - 1
    sB = np.bincount(cls, mb.events, n)
    sE = np.bincount(cls, mb.exposure, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        class_rate = np.where(sE > 0, sB / sE, np.nan)
    seen = np.flatnonzero(sB > 0)
    if seen.size:
        last = seen[-1]
        class_rate[last + 1:] = class_rate[last]
        class_rate = np.where(np.isnan(class_rate), 0.0, class_rate)
    else:
        class_rate = np.zeros(n)
    rate = np.where(mb.events >= min_events, mb.rate, class_rate[cls])
    rate[0] = 0.0
    D = mb.daughters.copy()
    fill = (mb.events == 0) & (rate > 0)
    D[:, fill] = np.asarray(binary, float)[:, fill]
    info = {"sizes_with_own_rate": int((mb.events >= min_events).sum()),
            "sizes_with_binary_fragments": int(fill.sum()),
            "events": float(mb.events.sum())}
    return rate, D, info


# ------------------------------------------------------------------------ particle runs
def separated_start_run(scene: Scene, *, seed: int, t_end: float | None = None,
                        snapshot_interval: float | None = None,
                        average_from: float | None = None) -> xr.Dataset:
    """A particle run whose initial aggregates do not overlap (uniform positions redrawn
    until no two collision spheres intersect); otherwise `particle_model.run`."""
    import particle_model

    if snapshot_interval is None:
        snapshot_interval = scene.run.dt
    return particle_model.run(scene, seed=seed, t_end=t_end, initial="separated",
                              snapshot_interval=snapshot_interval, average_from=average_from)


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
    or the error (reported as the row's note)."""
    try:
        import smoluchowski_model as sm

        scene = Scene.from_json(scene_json)
        if isinstance(closure, tuple):
            closure = sm.MeasuredClosure(*closure)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ds = sm.solve(scene, kernel=kernel, closure=closure, steady_limit=limit)
        notes = sorted({_note(str(w.message)) for w in caught
                        if issubclass(w.category, RuntimeWarning)})
        keep = ("alpha_inf", "tau_inf", "steady", "mass_left_grid")
        return {"attrs": {k: float(ds.attrs.get(k, 0)) for k in keep},
                "steady_counts": ds[names.STEADY_DISTRIBUTION].values,
                "mean_size_end": float(ds[names.MEAN_SIZE].values[-1]), "notes": notes}
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}"[:120]}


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
    """`_solve_one` in a child process, its result put on `queue`."""
    _die_with_parent()
    queue.put(_solve_one(scene_json, kernel, closure, limit))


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
    return out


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
    class, `breakup_on_grid`) go to `smoluchowski_model.solve` on the scene's discrete grid.
    The measured kernel is also paired with each closure in `hybrids`, and the measured
    closure with each kernel in `measured_closure_with`, which says which half fails. Each solve
    runs to its steady state or to `steady_limit` (default 10 run.t_end: a case that runs
    away gives alpha_inf = nan, noted in its row, and <a>(t_end) still compares), each in
    its own process stopped after `case_timeout` seconds (None: all in this process, no
    limit).
    Every row: alpha_inf, tau_inf, the z-score of alpha_inf against the particles' (their
    realization spread), and the total-variation distance of the steady distributions on
    shared radius bins with its bootstrap CI and p-value (`compare.comparison`).
    progress: called as progress(kernel, closure, previous row) before each solve, and
    with (None, None, last row) at the end. tallies: which tallies are measured (module
    docstring).
    """
    from compare import observables as ob
    from compare.agreement import compare_distributions
    from compare.comparison import compare_scene, particle_steady_counts
    from compare.physics import fragments as frag_laws
    from smoluchowski_model.kernels import scene_kernel

    if scene.meanfield.grid != "discrete":
        scene = scene.updated({"meanfield.grid": "discrete"})
    if scene.meanfield.max_size == "auto":
        # the tallies are per size: every case runs on the automatic grid's first end, or at
        # twice the largest aggregate the runs saw if that is less (the measured kernel is 0
        # beyond the pairs they saw; a theoretical case that passes it says so in its note)
        from smoluchowski_model.grid import auto_max_size

        seen = max(_largest_seen(r) for r in runs)
        scene = scene.updated({"meanfield.max_size": int(min(auto_max_size(scene),
                                                             max(2 * seen, 64)))})
    S = scene.meanfield.max_size
    x = np.arange(1, S + 1, dtype=float)
    theory = {k: scene_kernel(k, scene, x).matrix for k in set(kernels) | {shape}}
    mk = measured_kernel(runs, scene, max_size=S, tallies=tallies)
    mb = measured_breakup(runs, max_size=S, tallies=tallies)
    K_meas, kinfo = kernel_on_grid(mk, theory[shape])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)    # warned once when measured
        used = [_uses(r, tallies) for r in runs]
    kinfo["tallies"] = ", ".join(sorted(set(used)))
    kinfo["sibling_merges_removed"] = int(sum(
        r[names.SIBLING_MERGES if u == "net" else names.STEADY_SIBLING_MERGES].values.sum()
        for r, u in zip(runs, used) if u != "all"))
    binary = frag_laws.daughter_matrix(S, **frag_laws.law_kwargs_from_scene(scene))
    rate, D, binfo = breakup_on_grid(mb, binary)
    measured_closure = (rate, D)       # a MeasuredClosure in the solving process

    cases = [("measured", "measured", K_meas, measured_closure)]
    cases += [("measured", c, K_meas, c) for c in hybrids]
    cases += [(k, "measured", k, measured_closure) for k in measured_closure_with]
    cases += [(k, c, k, c) for k in kernels for c in closures]

    comp = compare_scene(scene, runs, None)
    alpha_p, tau_p = comp.alpha_particle, comp.tau_particle
    counts = [particle_steady_counts(r, w)[0] for r, w in zip(runs, comp.windows)]
    size_max = max(S, *(c.size for c in counts))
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
        steady_counts = out["steady_counts"]
        mf[: steady_counts.size] = np.maximum(steady_counts, 0.0)   # round-off negatives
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
                          measured={"kernel": K_meas, "rate": rate, "daughters": D},
                          dist_particle=dist_p, edges=edges,
                          n_effective=float(comp.n_effective), steady_limit=limit)
