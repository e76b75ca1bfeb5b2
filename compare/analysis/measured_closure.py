"""The measured break-up closure on the mean-field grid, continued by the theory's closure
where the particle tallies end.

`compare.analysis.measure.breakup_on_grid` gives every size the rate and fragments the particle runs
tallied, pooled on logarithmic size classes. Past the largest class with dense tallies the
runs say nothing, and a closure held there at its last measured level lets a mean field
whose kernel grows bigger aggregates than the particles have (the theory kernel with the
measured closure) carry mass into sizes that break too slowly: it never reaches a steady
state (docs/meanfield.md, "The measured closure past the tallies"). Here the sizes past the
last dense class take the theory's closure (`formation_crossing`: F1's formation map for
every aggregate formed there, F3's crossing rate with one binary split), its rate scaled by
the ratio of the events the runs tallied to those the theory predicts for the same runs in
the last dense classes:

    T_k = r3_k E_k + p1_k F_k,    ratio = sum B_k / sum T_k   (k in the last dense classes)

with E_k the exposure, F_k the aggregates of size k formed by collisions (the net collision
tallies), r3_k F3's rate and p1_k the theory's probability that an aggregate formed at size
k breaks at once (1 - Phi_kk). F3's rate is scaled by the ratio, F1 in its integrated
hazard, -ln(1 - p1) -> ratio x -ln(1 - p1): a size formed where the theory breaks it
surely (p1 -> 1, the largest sizes) still breaks surely, and where p1 is small its
probability is scaled as F3's rate. The column of a size formed there is
(1 - w) e_n + w Phi[:, n], w = (1 - (1 - p1)^ratio) / p1: its diagonal (1 - p1)^ratio,
its pieces F1's cascade times w, so it still carries its parent's mass.

Below the last dense class the closure is `breakup_on_grid`'s, unchanged, but for parents
whose fragments the runs did not tally in full (beyond their pair size cap), which split
as the theory's binary law.

Past the largest size whose fragments the runs tallied, then, nothing of the closure is
per size: it is the theory's at one level. `on_sectional_grid` carries the whole closure onto
a sectional grid: each pivot up to there takes its size's rate, its fragments spread on the
pivots by the fixed-pivot weights (number and mass kept), and the pivots past it the
theory's closure at the same level. A mean field whose aggregates outgrow any dense discrete
grid (erosion with zeta in Eq. 17) is then solved on the same closure without the grid's
end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compare.analysis.measure import (
    MeasuredBreakup,
    MeasuredKernel,
    breakup_on_grid,
    class_of,
    size_classes,
)
from compare.base.scene import Scene

__all__ = ["TheoryBreakup", "theory_breakup", "formations", "measured_closure_on_grid",
           "on_sectional_grid", "spread_matrix"]

MIN_CLASS_EVENTS = 20     # break-up events that make a size class dense
TAIL_CLASSES = 2          # dense classes whose events set the ratio to the theory


@dataclass(frozen=True)
class TheoryBreakup:
    """The theory's closure on a grid of K pivots (the discrete grid 1..S, or a sectional
    one): F3's rate [K], F1's formation map Phi [K, K] (what an aggregate formed at pivot n
    turns into) and the binary split [K, K] of a crossing."""

    rate: np.ndarray
    formation: np.ndarray
    binary: np.ndarray

    @property
    def formation_break(self) -> np.ndarray:
        """p1 [S]: the probability that an aggregate formed at size k breaks at once."""
        return np.clip(1.0 - np.diag(self.formation), 0.0, 1.0)


def theory_breakup(scene: Scene, max_size) -> TheoryBreakup:
    """`formation_crossing` of `scene` on the discrete grid 1..max_size, or on the
    `smoluchowski_model.grid.Grid` given (`smoluchowski_model.closures.build_closure`; F1
    with the collision-weighted law of S, as for shear-driven collisions)."""
    from compare.physics import fragments as frag_laws
    from smoluchowski_model.closures import build_closure, daughters_on_grid
    from smoluchowski_model.grid import Grid, discrete_grid
    from smoluchowski_model.kernels import SHEAR

    grid = max_size if isinstance(max_size, Grid) else discrete_grid(int(max_size))
    scene = scene.updated({"run.fragmentation": True})
    c = build_closure(scene, grid, (SHEAR,), "formation_crossing")
    binary = daughters_on_grid(grid, frag_laws.law_kwargs_from_scene(scene))
    return TheoryBreakup(np.asarray(c.rate, float), np.asarray(c.maps[SHEAR], float), binary)


def formations(mk: MeasuredKernel) -> np.ndarray:
    """F [S]: aggregates of size k = i + j <= S formed by the tallied collisions C_ij."""
    C = np.asarray(mk.collisions, float)
    S = C.shape[0]
    i, j = np.triu_indices(S)                   # each unordered pair once
    k = i + j + 2                               # sizes i + 1 and j + 1
    keep = k <= S
    return np.bincount(k[keep] - 1, C[i[keep], j[keep]], S)


def measured_closure_on_grid(mb: MeasuredBreakup, theory: TheoryBreakup,
                             formed: np.ndarray, *, edges=None, min_events: int = 5,
                             min_class_events: int = MIN_CLASS_EVENTS,
                             tail_classes: int = TAIL_CLASSES, tallied_upto: int | None = None):
    """(rate [S], daughters [S, S], formation map [S, S], info): the measured closure on
    the grid of `theory` (S at least the tallies' size), continued past the last dense
    class by the theory's, scaled (module docstring). tallied_upto: the largest size whose
    formations and fragments the runs tallied in full (a run's pair size cap + 1); the
    theory's closure takes over past it too."""
    S = theory.rate.size
    m = mb.rate.size
    if m > S:
        raise ValueError(f"the theory's grid ({S}) is shorter than the tallies ({m})")
    pad = S - m

    def grow(v):
        return np.pad(np.asarray(v, float), (0, pad))

    full = MeasuredBreakup(grow(mb.rate), grow(mb.rate_stderr),
                           np.pad(np.asarray(mb.daughters, float), ((0, pad), (0, pad))),
                           grow(mb.events), grow(mb.exposure))
    edges = size_classes(S) if edges is None else edges
    rate, D, info = breakup_on_grid(full, theory.binary, edges=edges, min_events=min_events)
    cls = class_of(S, edges)
    n = edges.size - 1
    sB = np.bincount(cls, full.events, n)
    dense = np.flatnonzero(sB >= min_class_events)
    Phi = np.eye(S)
    if dense.size == 0:               # nothing measured well: the theory's closure whole
        ratio, top = 1.0, 0
    else:
        last = dense[-1]
        # the largest size of the last dense class, or the largest the runs saw if less
        top = int(min(edges[last + 1] - 1, np.flatnonzero(full.exposure > 0)[-1] + 1,
                      S if tallied_upto is None else tallied_upto))
        tail = np.isin(cls, dense[-tail_classes:])
        F = np.zeros(S)
        F[: min(S, np.size(formed))] = np.asarray(formed, float)[:S]
        T = theory.rate * full.exposure + theory.formation_break * F
        expected = T[tail].sum()
        ratio = float(full.events[tail].sum() / expected) if expected > 0 else 1.0
    beyond = np.arange(S) >= top
    rate = np.where(beyond, ratio * theory.rate, rate)
    rate[0] = 0.0
    # the theory's fragments past the tallies, and where a parent's fragments were not
    # tallied in full (parents beyond the runs' pair size cap)
    x = np.arange(1, S + 1.0)
    short = (rate > 0) & ~np.isclose(x @ D, x, rtol=1e-9, atol=0.0)
    D[:, beyond | short] = theory.binary[:, beyond | short]
    Phi = _scaled_formation(Phi, theory, ratio, beyond)
    info = dict(info, theory_beyond_size=int(top), ratio_to_theory=float(ratio),
                dense_classes=int(dense.size),
                sizes_with_untallied_fragments=int((short & ~beyond).sum()))
    return rate, D, Phi, info


def _scaled_formation(Phi, theory: TheoryBreakup, ratio: float, beyond) -> np.ndarray:
    """Phi with the columns `beyond` F1's at `ratio` times the theory's level: its
    integrated hazard -ln(1 - p1) times the ratio, so that a size formed where the theory
    breaks it surely (p1 -> 1) still breaks surely (module docstring)."""
    p1 = theory.formation_break
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(p1 > 0, -np.expm1(ratio * np.log1p(-np.minimum(p1, 1.0))) / p1, ratio)
    w = np.where(beyond, w, 0.0)
    return (1.0 - w)[None, :] * Phi + w[None, :] * theory.formation


def on_sectional_grid(rate, D, Phi, info: dict, theory: TheoryBreakup, grid):
    """(rate [K], daughters [K, K], formation map [K, K]): the closure of
    `measured_closure_on_grid` (per size 1..S, `info` its info) on the sectional `grid` of
    `theory` (K pivots). A pivot at or below the measured closure's last size (its
    `theory_beyond_size`) takes its size's measured rate, and its fragments and formation
    map spread on the pivots by the fixed-pivot weights, which keep number and mass; a
    pivot past it takes the theory's closure at the measured ratio, which is what the
    per-size closure is there."""
    top = int(info["theory_beyond_size"])
    ratio = float(info["ratio_to_theory"])
    rate = np.asarray(rate, float)
    x = np.asarray(grid.x, float)
    if not 1 <= top <= min(rate.size, grid.max_size):
        raise ValueError(f"the measured closure's last size {top} must lie on the per-size "
                         f"closure (1..{rate.size}) and the grid (1..{grid.max_size})")
    K = x.size
    W = spread_matrix(grid, top)
    measured = x <= top
    sizes = x[measured].astype(np.int64) - 1
    rate_k = ratio * theory.rate
    rate_k[measured] = rate[sizes]
    D_k = np.array(theory.binary, float)
    D_k[:, measured] = W @ np.asarray(D, float)[:top, sizes]
    Phi_k = np.eye(K)
    Phi_k[:, measured] = W @ np.asarray(Phi, float)[:top, sizes]
    return rate_k, D_k, _scaled_formation(Phi_k, theory, ratio, ~measured)


def spread_matrix(grid, max_size: int) -> np.ndarray:
    """W [K, max_size]: size s (column s - 1) on the pivots of `grid` by the fixed-pivot
    weights (`smoluchowski_model.grid.Grid.locate`): every column holds number 1 and mass s."""
    s = np.arange(1, int(max_size) + 1, dtype=float)
    t, w_lo, w_hi, inside = grid.locate(s)
    if not inside.all():
        raise ValueError(f"sizes up to {max_size} do not all lie on the grid (1..{grid.max_size})")
    W = np.zeros((grid.K, s.size))
    cols = np.arange(s.size)
    np.add.at(W, (t, cols), w_lo)
    np.add.at(W, (np.minimum(t + 1, grid.K - 1), cols), w_hi)
    return W
