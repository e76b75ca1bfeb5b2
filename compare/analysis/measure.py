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
fed to the mean-field solver (`compare.analysis.measured_meanfield`), the decisive test of the
closure.

`separated_start_run` starts a pure-aggregation run from non-overlapping positions: from a
uniform start, the pairs that overlap at t = 0 (about 4 pi R^3 / 3 per pair, the collisions
of ~3 tau_f at the shear kernel's rate, half of them approaching) all merge in the first
step, an excess the mean field does not have.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from compare.base import names
from compare.base.scene import Scene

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
    "tallies_used",
]

MIN_SNAPSHOTS = 20
TALLIES = ("net", "steady", "all")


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


def tallies_used(run: xr.Dataset, tallies: str) -> str:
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
    if tallies_used(run, tallies) == "steady":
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
    steady = tallies_used(run, tallies) == "steady"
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
        use = tallies_used(run, tallies)        # resolved once: a fallback warns once per run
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
        use = tallies_used(run, tallies)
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


def class_of(S: int, edges: np.ndarray) -> np.ndarray:
    """The class of each size 1..S in the classes that start at `edges` (0-based)."""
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
    cls = class_of(S, edges)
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
    cls = class_of(S, edges)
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
    cls = class_of(S, edges)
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
