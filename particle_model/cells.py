"""Column cells for contact search (paper Sec. 2.6, link cells; MODEL.md section 5).

The box is cut into nc x nc columns along x3 (side L / nc in x1, x2). Aggregates are sorted
by column (stable counting sort) and, within a column, by x3 (insertion sort, nearly linear
because the state stays in this order from step to step), and the state arrays are permuted
into that order. A pair can then be found by a merge-like sweep of two sorted columns.

Search distance. A pair touches during the step only if its start separation d0 satisfies
|d0| <= R + |w|, w = dx_j - dx_i its relative displacement. With dx = u(x) h + eps (eps the
settling relative to a primary's and the inertial lag), and u Lipschitz with constant G over
the box (G = sum_k 2 |kappa_k| |u_k|, `flow.shear_bound`), |w| <= G h |d0| + |eps_i| +
|eps_j|, so contact needs |d0| <= (e_i + e_j) / (1 - G h) with the extent e = r + |eps|. For
inertialess primaries e = r1: the search distance is set by the aggregates' size, not by how
far the flow carries them in a step. Aggregates of extent above e_cut (at most about sqrt(n)
of them: the largest, fastest or most inertial) are "big" and handled apart, so one large
aggregate does not make everybody's columns huge; their searches use the plain bound
|d0| <= r_q + r_k + |dx_q| + |dx_k|. With fewer than 3 columns per side, everybody is big.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import jit, pjit, prange

__all__ = ["ColumnGrid", "plan_grid", "sort_by_column", "COLUMN_OCCUPANCY"]

# aggregates per column when the search distance does not force wider columns
COLUMN_OCCUPANCY = 8.0
# histogram bins used to pick e_cut
_BINS = 512


@dataclass(frozen=True)
class ColumnGrid:
    """nc columns per side. Small aggregates have extent e <= e_cut (their radius too);
    small pairs are searched within rho = 2 e_cut lip, lip = 1 / (1 - G h), and per pair
    within (e_i + e_j) lip. dx_max is the largest |dx| (plain bound for the big ones)."""

    nc: int
    e_cut: float
    lip: float
    dx_max: float
    L: float

    @property
    def rho(self) -> float:
        return 2.0 * self.e_cut * self.lip

    @property
    def all_pairs(self) -> bool:
        return self.nc < 3


@jit
def _extent_cut(e, n, limit):
    """A value e_cut with at most `limit` of e[0..n-1] above it (histogram of 512 bins)."""
    emax = 0.0
    for i in range(n):
        emax = max(emax, e[i])
    if n <= limit or emax == 0.0:
        return emax
    hist = np.zeros(_BINS + 1, dtype=np.int64)
    scale = _BINS / emax
    for i in range(n):
        hist[min(int(e[i] * scale), _BINS)] += 1
    above = 0
    for b in range(_BINS, -1, -1):
        if above + hist[b] > limit:
            return min(emax, (b + 1) / scale)
        above += hist[b]
    return emax


def plan_grid(L: float, n: int, e: np.ndarray, lip: float, dx_max: float,
              occupancy: float = COLUMN_OCCUPANCY) -> ColumnGrid:
    """Columns for the n aggregates of extents e[:n] (see module docstring)."""
    n_big_max = max(16, int(math.sqrt(n)))
    e_cut = float(_extent_cut(e, n, n_big_max))
    rho = 2.0 * e_cut * lip
    width = max(rho, L / math.sqrt(max(n / occupancy, 1.0)))
    nc = int(math.floor(L / width * (1.0 - 1e-12)))
    if nc < 3 or not rho < L / 3.0:
        return ColumnGrid(nc=1, e_cut=-1.0, lip=lip, dx_max=dx_max, L=L)
    return ColumnGrid(nc=nc, e_cut=e_cut, lip=lip, dx_max=dx_max, L=L)


@jit
def _column_sort(x, e, n, nc, L, e_cut, start, order):
    """Stable sort by column, then by x3 within each column (insertion sort). start[c] ..
    start[c+1]-1 are column c's rows; the big ones (e > e_cut) fill the bucket nc^2 last."""
    scale = nc / L
    ncol = nc * nc
    col = np.empty(n, dtype=np.int64)
    start[:] = 0
    for i in range(n):
        if e[i] > e_cut:
            c = ncol
        else:
            c = min(int(x[i, 0] * scale), nc - 1) * nc + min(int(x[i, 1] * scale), nc - 1)
        col[i] = c
        start[c + 1] += 1
    for c in range(ncol + 1):
        start[c + 1] += start[c]
    fill = start[:ncol + 1].copy()
    for i in range(n):
        c = col[i]
        order[fill[c]] = i
        fill[c] += 1
    for c in range(ncol):
        for k in range(start[c] + 1, start[c + 1]):
            item = order[k]
            z = x[item, 2]
            m = k - 1
            while m >= start[c] and x[order[m], 2] > z:
                order[m + 1] = order[m]
                m -= 1
            order[m + 1] = item


@pjit
def _gather_state(order, n, x, dx, v, a, e, x2, dx2, v2, a2, e2):
    for i in prange(n):
        k = order[i]
        for d in range(3):
            x2[i, d] = x[k, d]
            dx2[i, d] = dx[k, d]
            v2[i, d] = v[k, d]
        a2[i] = a[k]
        e2[i] = e[k]


def sort_by_column(grid: ColumnGrid, n: int, state: tuple, spare: tuple):
    """Permute the first n rows of state = (x, dx, v, a, e) into column order (big ones
    last) into the same-shaped spare arrays. Returns (start, sorted state): column c holds
    rows start[c]..start[c+1]-1, the big ones rows start[nc^2]..n-1."""
    nc = grid.nc
    x, dx, v, a, e = state
    start = np.zeros(nc * nc + 2, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    _column_sort(x, e, n, nc, grid.L, grid.e_cut, start, order)
    _gather_state(order, n, x, dx, v, a, e, *spare)
    return start, spare
