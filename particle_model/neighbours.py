"""The candidate list of the contact search and when to rebuild it (`cells` explains why a
list stays valid between builds).

Dynamic slots: 1 for a big aggregate unchanged since the build (searched around its build
position with the drift bound), 2 for one merged, broken or created since (searched around
its position now with the plain bound); 0 for listed ones.

Between builds the engine keeps, per slot, A (accumulated |eps|) and B (accumulated |dx|)
since the build and a flag for dynamic slots, and globally P = prod (1 - G h). A step may use
the list if P lam > 2 max over listed slots of (A + e lip), lip = 1 / (1 - G h) of the step;
dynamic slots are searched with reach B_max = max over listed slots of (B + |dx|).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import cells
from ._jit import pjit, prange

__all__ = ["NeighbourList", "build", "drift_bounds", "accumulate"]


@dataclass
class NeighbourList:
    """The columns and listed pairs of one build. Rows 0..n_build-1 were the live slots in
    column order at the build (big ones from first_big); later slots are dynamic."""

    grid: cells.ColumnGrid
    start: np.ndarray
    zkey: np.ndarray
    n_build: int
    first_big: int
    pairs_i: np.ndarray
    pairs_j: np.ndarray
    xbig: np.ndarray
    P: float = 1.0
    steps: int = 0

    @classmethod
    def empty(cls, L: float) -> "NeighbourList":
        z = np.zeros(0, np.int64)
        return cls(grid=cells.ColumnGrid(nc=1, e_cut=-1.0, lam=0.0, L=L),
                   start=np.zeros(3, np.int64), zkey=np.zeros(0), n_build=0, first_big=0,
                   pairs_i=z, pairs_j=z, xbig=np.zeros((0, 3)), P=0.0)

    def valid(self, M: float) -> bool:
        """Whether the list holds every pair that can touch in this step (M = max over
        listed slots of A + e lip)."""
        return self.grid.nc >= 3 and self.P * self.grid.lam > 2.0 * M


def build(L: float, n: int, n_live: int, state: tuple, spare: tuple, lip: float, grid=None):
    """Sort the live slots of state = (x, dx, v, a, e) into column order (into spare) and list
    their close pairs (columns from `cells.plan_grid` unless `grid` is given). Returns
    (NeighbourList, sorted state, n_live)."""
    x, dx, v, a, e = state
    if grid is None:
        grid = cells.plan_grid(L, n, n_live, e, a, lip)
    start, n_sorted, srt = cells.sort_by_column(grid, n, state, spare)
    first_big = int(start[grid.nc ** 2])
    pi, pj = cells.list_pairs(grid, start, srt[0])
    nb = NeighbourList(grid=grid, start=start, zkey=np.ascontiguousarray(srt[0][:first_big, 2]),
                       n_build=n_sorted, first_big=first_big, pairs_i=pi, pairs_j=pj,
                       xbig=srt[0][first_big:n_sorted].copy())
    return nb, srt, n_sorted


@pjit
def _drift_kernel(n, n_build, a, dyn, e, dx, acc_e, acc_dx, lip):
    M = 0.0
    B = 0.0
    for i in prange(n):
        if i < n_build and a[i] > 0 and not dyn[i]:
            step = math.sqrt(dx[i, 0] ** 2 + dx[i, 1] ** 2 + dx[i, 2] ** 2)
            M = max(M, acc_e[i] + e[i] * lip)
            B = max(B, acc_dx[i] + step)
    return M, B


def drift_bounds(nb: NeighbourList, n, a, dyn, e, dx, acc_e, acc_dx, lip):
    """(M, B_max) of this step over the listed slots (see the module docstring)."""
    if nb.n_build == 0:
        return math.inf, math.inf
    return _drift_kernel(min(n, nb.n_build), nb.n_build, a, dyn, e, dx, acc_e, acc_dx, lip)


@pjit
def _accumulate_kernel(n, a, e, r, dx, acc_e, acc_dx):
    for i in prange(n):
        s = a[i]
        if s > 0:
            acc_e[i] += e[i] - r[s]
            acc_dx[i] += math.sqrt(dx[i, 0] ** 2 + dx[i, 1] ** 2 + dx[i, 2] ** 2)


def accumulate(nb: NeighbourList, n, a, e, r, dx, acc_e, acc_dx, shrink):
    """Add this step's |eps| and |dx| to the slots' drifts and its factor to P."""
    _accumulate_kernel(n, a, e, r, dx, acc_e, acc_dx)
    nb.P *= shrink
    nb.steps += 1
