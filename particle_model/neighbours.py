"""The candidate list of the contact search, each slot's check of it, and when to rebuild
(`cells` explains why a list stays valid between builds).

Each slot's state, `dyn`: LISTED (its pairs are in the list), SEARCHED (dynamic: searched
around its reference position with the drift bound; big at the build, failed its check,
merged, or created since: `xref`, `acc_e`), ALL_PAIRS (dynamic, searched around its position
now with the plain bound; all-pairs grids only), FAILING (failed its check this step, made
SEARCHED before the contact search). Any state but LISTED is dynamic.

Between builds the engine keeps, per slot, A (accumulated |eps|, `acc_e`) since the build and
the reference position, and globally P = prod (1 - G h). A listed slot stays listed while
P R > A + e lip, lip = 1 / (1 - G h) of the step; one that fails is made dynamic on the spot.

The same bound skips most listed pairs in a step: a pair at distance |d_0| at the build is
at least P |d_0| - A_i - A_j apart now, and touches in the step only if that is at most
(e_i + e_j) lip. So a pair with P |d_0| > need_i + need_j, need = A + e lip (each listed
slot's, written by `drift_bounds` for the step), cannot touch and is not tested; early in a
list's life, when P is near 1 and the slots' drifts small, that is most of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from compare.base.jit import jit, pjit, prange

from . import cells

__all__ = ["NeighbourList", "build", "drift_bounds", "LISTED", "SEARCHED", "ALL_PAIRS",
           "FAILING"]

LISTED, SEARCHED, ALL_PAIRS, FAILING = 0, 1, 2, 3


@dataclass
class NeighbourList:
    """The columns and listed pairs of one build. Rows 0..n_build-1 were the live slots in
    column order at the build (big ones from first_big), with list radii R; later slots are
    dynamic. gap: each listed pair's distance |d_0| at the build; need: each row's A + e lip
    of the step `need_step` (`drift_bounds`; pairs are skipped by it only in that step);
    tested: the listed pairs tested in the last contact search. cache, pool: each dynamic
    slot's candidates among the listed slots (`columns.cover`), for slots below capacity.
    pair_cap: the per-chunk pair buffer that held the sweep (the next build's first try)."""

    grid: cells.ColumnGrid
    start: np.ndarray
    zkey: np.ndarray
    n_build: int
    first_big: int
    pairs_i: np.ndarray
    pairs_j: np.ndarray
    R: np.ndarray
    gap: np.ndarray | None = None
    P: float = 1.0
    steps: int = 0
    pair_cap: int = 256
    adj_start: np.ndarray | None = None
    adj: np.ndarray | None = None
    need: np.ndarray | None = None
    need_step: int = -1
    tested: int = 0
    capacity: int = 0
    cache: tuple | None = None
    pool: tuple | None = None
    event_room: int = 0     # the contact search's event buffers that held the last step

    def __post_init__(self):
        if self.gap is None:  # unknown distances (a version 4 checkpoint): skip no pair
            self.gap = np.zeros(self.pairs_i.shape[0])
        if self.need is None:
            self.need = np.zeros(self.n_build)
        if self.cache is None:  # (first, length, distance covered) per slot, the first two
            # read only where the third is > 0; (slots, distances, used) of the pool
            cap = max(self.capacity, self.n_build)
            self.cache = (np.empty(cap, np.int64), np.empty(cap, np.int64), np.zeros(cap))
            size = max(1024, cap // 8)
            self.pool = (np.empty(size, np.int64), np.empty(size), np.zeros(1, np.int64))
        # each listed slot's partners (both ways), for re-testing a merged slot that stays
        # listed: rows adj_start[i]..adj_start[i+1]-1 of adj
        if self.adj is None:
            self.adj_start, self.adj = _adjacency(self.n_build, self.pairs_i, self.pairs_j)

    @property
    def n_big(self) -> int:
        """Slots dynamic from the build on (not listed)."""
        return self.n_build - self.first_big

    @classmethod
    def empty(cls, L: float, pair_cap: int = 256) -> "NeighbourList":
        z = np.zeros(0, np.int64)
        return cls(grid=cells.ColumnGrid(nc=1, R_cut=-1.0, L=L), start=np.zeros(3, np.int64),
                   zkey=np.zeros(0), n_build=0, first_big=0, pairs_i=z, pairs_j=z,
                   R=np.zeros(0), P=0.0, pair_cap=pair_cap)

    def advance(self, shrink: float) -> None:
        """One more step on this list: P <- P (1 - G h). (Each slot's A is advanced with its
        position, `engine`.)"""
        self.P *= shrink
        self.steps += 1

    def usable(self) -> bool:
        """Whether a list was built over columns (otherwise the step rebuilds)."""
        return self.n_build > 0 and not self.grid.all_pairs


def build(L: float, n: int, n_live: int, state: tuple, spare: tuple, r: np.ndarray,
          lip: float, grid=None, pair_cap: int = 256, order=None):
    """Sort the live slots of state = (x, dx, v, a, e) into column order (into spare) and list
    their close pairs (columns from `cells.plan_grid` unless `grid` is given; r: radius by
    size). Returns (NeighbourList, sorted state, n_live); order, when given, receives the old
    slot of each new row (`cells.sort_by_column`)."""
    x, dx, v, a, e = state
    R = np.empty(n)
    life, _ = cells.list_radii(L, n, n_live, a, e, r, lip, R)
    if grid is None:
        grid = cells.plan_grid(L, n, n_live, R, a, life)
    cells.cap_radii(n, a, e, lip, grid.R_cut, R)
    start, n_sorted, srt, R_sorted = cells.sort_by_column(grid, n, state, spare, R,
                                                              order)
    first_big = int(start[grid.nc ** 2])
    pi, pj, gap, cap = cells.list_pairs(grid, start, srt[0], R_sorted, pair_cap)
    nb = NeighbourList(grid=grid, start=start, zkey=np.ascontiguousarray(srt[0][:first_big, 2]),
                       n_build=n_sorted, first_big=first_big,
                       pairs_i=pi, pairs_j=pj, R=R_sorted, gap=gap, pair_cap=cap,
                       capacity=x.shape[0])
    return nb, srt, n_sorted


@jit
def _adjacency(n, pi, pj):
    start = np.zeros(n + 1, dtype=np.int64)
    for p in range(pi.shape[0]):
        start[pi[p] + 1] += 1
        start[pj[p] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:n].copy()
    adj = np.empty(2 * pi.shape[0], dtype=np.int64)
    for p in range(pi.shape[0]):
        adj[fill[pi[p]]] = pj[p]
        fill[pi[p]] += 1
        adj[fill[pj[p]]] = pi[p]
        fill[pj[p]] += 1
    return start, adj


@pjit
def _drift_kernel(n, R, P, a, dyn, e, acc_e, lip, needs):
    """M over the listed slots that pass their check, and each one's A + e lip in needs
    (0 for the others); those that fail become FAILING (to be made dynamic). Returns (M,
    number failed)."""
    M = 0.0
    failed = 0
    for i in prange(n):
        needs[i] = 0.0
        if a[i] > 0 and dyn[i] == LISTED:
            need = acc_e[i] + e[i] * lip
            if need < P * R[i]:
                M = max(M, need)
                needs[i] = need
            else:
                dyn[i] = FAILING
                failed += 1
    return M, failed


@jit
def _demote(n, dyn, dyn_list, n_dyn):
    for i in range(n):
        if dyn[i] == FAILING:
            dyn[i] = SEARCHED
            dyn_list[n_dyn] = i
            n_dyn += 1
    return n_dyn


def drift_bounds(nb: NeighbourList, n, a, dyn, e, acc_e, dyn_list, n_dyn, lip):
    """Check every listed slot for this step (see the module docstring): those that fail are
    made dynamic (appended to dyn_list in slot order), and each listed one's A + e lip is kept
    in nb.need for this step's pair skip. Returns (M, new n_dyn, number made dynamic), M the
    largest A + e lip over the slots still listed."""
    if nb.n_build == 0:
        return math.inf, n_dyn, 0
    m = min(n, nb.n_build)
    M, failed = _drift_kernel(m, nb.R, nb.P, a, dyn, e, acc_e, lip, nb.need)
    nb.need_step = nb.steps
    if failed:
        n_dyn = _demote(m, dyn, dyn_list, n_dyn)
    return M, n_dyn, int(failed)
