"""Column cells and the candidate-pair list for contact search (paper Sec. 2.6, link cells;
MODEL.md section 5).

Columns. The box is cut into nc x nc columns along x3 (side L / nc in x1, x2). At a build,
the live aggregates are sorted by column (stable counting sort) and, within a column, by x3
(insertion sort, nearly linear since the state keeps this order between builds), and the
state arrays are permuted into that order (dead slots drop out). Pairs closer than a list
radius lam are then found by merge sweeps of neighbouring sorted columns (column side >= lam)
and kept as a candidate list, valid for several steps.

Why a list stays valid. A pair at start separation d_m in step m moves apart by at most
|w_m| <= G_m h |d_m| + |eps_i| + |eps_j|: dx = u(x) h + eps, u Lipschitz with constant G_m
over the box (G = sum_k 2 |kappa_k| |u_k|, `flow.shear_bound`), eps the motion apart from the
flow and a primary's settling (zero for inertialess primaries). Hence
|d_k| >= P_k |d_0| - A_i - A_j with P_k = prod_{m<k} (1 - G_m h) and A the accumulated |eps|
since the build, while contact in step k needs |d_k| <= (e_i + e_j) / (1 - G_k h), e = r + |eps|
the extent. So the list of pairs with |d_0| <= lam holds every pair that can touch in step k as
long as P_k lam > 2 max_i (A_i + e_i / (1 - G_k h)); the engine rebuilds when that fails (with
G h >= 1/2 it uses the plain bound eps = dx, G = 0 instead). The search distance is thus set
by the aggregates' size, not by how far the flow carries them.

Big and dynamic aggregates. Aggregates of extent above e_cut at the build (at most about
sqrt(n): the largest, fastest or most inertial) are not listed; they, and every slot that
merges, breaks or is created between builds, are "dynamic" and searched each step around
their position with the plain bound, through the columns (whose positions are those of the
build, so the search widens by B, the largest distance a listed aggregate moved since).
With fewer than 3 columns per side, everybody is dynamic (all pairs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import jit, pjit, prange

__all__ = ["ColumnGrid", "plan_grid", "sort_by_column", "list_pairs", "COLUMN_OCCUPANCY",
           "SKIN_MIN", "SKIN_MAX", "LIST_PAIRS"]

# aggregates per column when the list radius does not force wider columns
COLUMN_OCCUPANCY = 8.0
# list radius = (1 + skin) x the search distance of the build step, with the skin in
# [SKIN_MIN, SKIN_MAX] chosen so that about LIST_PAIRS pairs per aggregate are listed: a wide
# skin lasts more steps between builds, a narrow one lists fewer pairs to test each step
SKIN_MIN, SKIN_MAX = 0.3, 2.0
LIST_PAIRS = 0.4
# histogram bins used to pick e_cut
_BINS = 512

# neighbour columns of the half stencil in (x1, x2); each column is swept with itself too
_HALF = np.array([(0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64)


@dataclass(frozen=True)
class ColumnGrid:
    """nc columns per side; small aggregates have extent <= e_cut (radius too); pairs of
    small ones closer than lam are listed."""

    nc: int
    e_cut: float
    lam: float
    L: float

    @property
    def all_pairs(self) -> bool:
        return self.nc < 3


@jit
def _extent_cut(e, a, n, limit):
    """A value e_cut with at most `limit` live extents above it (histogram of 512 bins)."""
    emax = 0.0
    live = 0
    for i in range(n):
        if a[i] > 0:
            emax = max(emax, e[i])
            live += 1
    if live <= limit or emax == 0.0:
        return emax
    hist = np.zeros(_BINS + 1, dtype=np.int64)
    scale = _BINS / emax
    for i in range(n):
        if a[i] > 0:
            hist[min(int(e[i] * scale), _BINS)] += 1
    above = 0
    for b in range(_BINS, -1, -1):
        if above + hist[b] > limit:
            return min(emax, (b + 1) / scale)
        above += hist[b]
    return emax


def plan_grid(L: float, n: int, n_live: int, e: np.ndarray, a: np.ndarray, lip: float,
              occupancy: float = COLUMN_OCCUPANCY) -> ColumnGrid:
    """Columns for the slots 0..n-1 (a = 0: dead) of extents e, at the step's factor lip."""
    n_big_max = max(16, int(math.sqrt(n_live)))
    e_cut = float(_extent_cut(e, a, n, n_big_max))
    rho = 2.0 * e_cut * lip
    # radius holding LIST_PAIRS pairs per aggregate at uniform density
    lam_pairs = (LIST_PAIRS * 2.0 * 3.0 * L ** 3 / (4.0 * math.pi * max(n_live, 1))) ** (1 / 3)
    skin = min(max(lam_pairs / rho - 1.0, SKIN_MIN), SKIN_MAX) if rho > 0 else SKIN_MAX
    lam = (1.0 + skin) * rho
    width = max(lam, L / math.sqrt(max(n_live / occupancy, 1.0)))
    nc = int(math.floor(L / width * (1.0 - 1e-12)))
    if nc < 3 or not lam < L / 3.0:
        return ColumnGrid(nc=1, e_cut=-1.0, lam=0.0, L=L)
    return ColumnGrid(nc=nc, e_cut=e_cut, lam=lam, L=L)


@jit
def _column_sort(x, e, a, n, nc, L, e_cut, start, order):
    """Stable sort of the live slots by column, then by x3 within each column (insertion
    sort). start[c]..start[c+1]-1 are column c's rows; the big ones (e > e_cut) fill the
    bucket nc^2 last. Returns the number of live slots."""
    scale = nc / L
    ncol = nc * nc
    col = np.empty(n, dtype=np.int64)
    start[:] = 0
    for i in range(n):
        if a[i] == 0:
            c = -1
        elif e[i] > e_cut:
            c = ncol
        else:
            c = min(int(x[i, 0] * scale), nc - 1) * nc + min(int(x[i, 1] * scale), nc - 1)
        col[i] = c
        if c >= 0:
            start[c + 1] += 1
    for c in range(ncol + 1):
        start[c + 1] += start[c]
    fill = start[:ncol + 1].copy()
    for i in range(n):
        c = col[i]
        if c >= 0:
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
    return start[ncol + 1]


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
    """Permute the live slots among the first n of state = (x, dx, v, a, e) into column order
    (big ones last), into the same-shaped spare arrays. Returns (start, n_live, sorted state):
    column c holds rows start[c]..start[c+1]-1, the big ones rows start[nc^2]..n_live-1."""
    nc = grid.nc
    x, dx, v, a, e = state
    start = np.zeros(nc * nc + 2, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    n_live = int(_column_sort(x, e, a, n, nc, grid.L, grid.e_cut, start, order))
    _gather_state(order, n_live, x, dx, v, a, e, *spare)
    return start, n_live, spare


@jit(inline="always")
def _wrap_index(c, nc, L):
    """Column index folded into 0..nc-1 and the shift to add to its members' positions."""
    if c < 0:
        return c + nc, -L
    if c >= nc:
        return c - nc, L
    return c, 0.0


@jit(inline="always")
def _close(x, i, j, s0, s1, s2, lam2):
    d0 = x[j, 0] + s0 - x[i, 0]
    d1 = x[j, 1] + s1 - x[i, 1]
    d2 = x[j, 2] + s2 - x[i, 2]
    return d0 * d0 + d1 * d1 + d2 * d2 <= lam2


@jit(inline="always")
def _keep(i, j, cnt, cap, base, out_i, out_j):
    if cnt < cap:
        out_i[base + cnt] = min(i, j)
        out_j[base + cnt] = max(i, j)
    return cnt + 1


@pjit
def _sweep_pairs(nc, start, x, L, lam, half, cap, out_i, out_j, out_n):
    """Pairs of small aggregates closer than lam: each column swept against itself and its
    half-stencil neighbours in x3 (periodic). One buffer of `cap` pairs per chunk of columns;
    out_n[chunk] > cap means the caller must retry with more room."""
    ncol = nc * nc
    nch = out_n.shape[0]
    per = (ncol + nch - 1) // nch
    lam2 = lam * lam
    for ch in prange(nch):
        cnt = 0
        base = ch * cap
        for col in range(ch * per, min(ncol, (ch + 1) * per)):
            i0 = start[col]
            i1 = start[col + 1]
            if i0 == i1:
                continue
            cx = col // nc
            cy = col % nc
            for i in range(i0, i1):
                zi = x[i, 2]
                j = i + 1
                while j < i1 and x[j, 2] - zi <= lam:
                    if _close(x, i, j, 0.0, 0.0, 0.0, lam2):
                        cnt = _keep(i, j, cnt, cap, base, out_i, out_j)
                    j += 1
                if zi < lam:
                    j = i1 - 1
                    while j > i and x[j, 2] - L >= zi - lam:
                        if _close(x, i, j, 0.0, 0.0, -L, lam2):
                            cnt = _keep(i, j, cnt, cap, base, out_i, out_j)
                        j -= 1
            for o in range(half.shape[0]):
                nx, sx = _wrap_index(cx + half[o, 0], nc, L)
                ny, sy = _wrap_index(cy + half[o, 1], nc, L)
                col2 = nx * nc + ny
                j0 = start[col2]
                j1 = start[col2 + 1]
                if j0 == j1:
                    continue
                lo = j0
                for i in range(i0, i1):
                    zi = x[i, 2]
                    while lo < j1 and x[lo, 2] < zi - lam:
                        lo += 1
                    j = lo
                    while j < j1 and x[j, 2] <= zi + lam:
                        if _close(x, i, j, sx, sy, 0.0, lam2):
                            cnt = _keep(i, j, cnt, cap, base, out_i, out_j)
                        j += 1
                    if zi < lam:
                        j = j1 - 1
                        while j >= j0 and x[j, 2] - L >= zi - lam:
                            if _close(x, i, j, sx, sy, -L, lam2):
                                cnt = _keep(i, j, cnt, cap, base, out_i, out_j)
                            j -= 1
                    if zi > L - lam:
                        j = j0
                        while j < j1 and x[j, 2] + L <= zi + lam:
                            if _close(x, i, j, sx, sy, L, lam2):
                                cnt = _keep(i, j, cnt, cap, base, out_i, out_j)
                            j += 1
        out_n[ch] = cnt


def list_pairs(grid: ColumnGrid, start: np.ndarray, x: np.ndarray):
    """(i, j), i < j, of every pair of small aggregates closer than grid.lam (min image)."""
    if grid.all_pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ncol = grid.nc ** 2
    nch = int(min(256, ncol))
    cap = 256
    while True:
        out_i = np.empty(nch * cap, dtype=np.int64)
        out_j = np.empty(nch * cap, dtype=np.int64)
        out_n = np.zeros(nch, dtype=np.int64)
        _sweep_pairs(grid.nc, start, x, grid.L, grid.lam, _HALF, cap, out_i, out_j, out_n)
        if out_n.max(initial=0) <= cap:
            break
        cap = int(2 * out_n.max())
    keep = (np.arange(cap)[None, :] < out_n[:, None]).ravel()
    return out_i[keep], out_j[keep]
