"""Column cells and the candidate-pair list for contact search (paper Sec. 2.6, link cells;
docs/numerics.md#contact-detection).

Columns. The box is cut into nc x nc columns along x3 (side L / nc in x1, x2). At a build,
the live aggregates are sorted by column (stable counting sort) and, within a column, by x3
(insertion sort, nearly linear since the state keeps this order between builds), and the
state arrays are permuted into that order (dead slots drop out). Each slot gets its own list
radius R_i, and the pairs with |d| <= R_i + R_j are found by merge sweeps of neighbouring
sorted columns (column side >= the largest pair radius) and kept as a candidate list, valid
for many steps.

Why a list stays valid. A pair at start separation d_m in step m moves apart by at most
|w_m| <= G_m h |d_m| + |eps_i| + |eps_j|: dx = u(x) h + eps, u Lipschitz with constant G_m
over the box (G = sum_k 2 |kappa_k| |u_k|, `flow.shear_bound`), eps the motion apart from the
flow and a primary's settling (zero for inertialess primaries). Hence
|d_k| >= P_k |d_0| - A_i - A_j with P_k = prod_{m<k} (1 - G_m h) and A the accumulated |eps|
since the build, while contact in step k needs |d_k| <= (e_i + e_j) / (1 - G_k h), e = r + |eps|
the extent. A pair left off the list has |d_0| > R_i + R_j, so it cannot touch in step k while
both slots keep P_k R > A + e / (1 - G_k h): each slot is checked on its own every step
(`neighbours.drift_bounds`), and one that fails becomes dynamic, not the whole list (with
G h >= 1/2 the engine uses the plain bound eps = dx, G = 0 instead). The search distance is
thus set by each aggregate's own size and drift, not by the largest aggregates nor by how far
the flow carries them.

The list radius. With a skin s, the list is meant to last T = ln(1 + s) / -ln(1 - G h) steps
(P_T = 1 / (1 + s)); a slot drifting eps per step then needs R = (1 + s) lip (r + (T + 1)
|eps|), lip = 1 / (1 - G h) of the build step: R grows with the slot's own drift, so a primary
in the paper's box lists a few hundredths of a pair and fast-settling ones list more.

Big and dynamic aggregates. Slots whose list radius exceeds R_cut at the build (at most about
sqrt(n): the largest, fastest or most inertial) are not listed. They, and every slot that
fails its check, merges or is created between builds, are "dynamic": each keeps a reference
position (its position at the build; a fragment takes its parent's) and its accumulated drift
A from it (position jumps at merges and fragment offsets included), and is searched each step
through the columns around that reference within (e lip + A + M) / P, M the largest A + e lip
over the listed slots: the same bound, so no contact is missed and the search does not widen
with the distance the flow carried anybody. With fewer than 3 columns per side, everybody is
dynamic (all pairs, plain bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from compare.base.jit import jit, pjit, prange

__all__ = ["ColumnGrid", "plan_grid", "list_radii", "list_life", "list_skin", "cap_radii",
           "sort_by_column", "list_pairs"]

# aggregates per column when the pair radii do not force wider columns
COLUMN_OCCUPANCY = 8.0
# list radius R = (1 + skin) lip (r + (T + 1) |eps|): the skin sets the list's intended life
# T in steps (P_T = 1 / (1 + skin)), chosen in [SKIN_MIN, SKIN_MAX] so that a typical slot
# lists about LIST_PAIRS pairs; at most MAX_LIFE steps where the flow's bound gives more. A
# slot's drift allowance (T + 1) |eps| is capped at DRIFT_ALLOWANCE r: one that drifts faster
# fails its check sooner and is searched as a dynamic one instead of listing many pairs
SKIN_MIN, SKIN_MAX = 0.3, 4.0
LIST_PAIRS = 0.4
MAX_LIFE = 64
DRIFT_ALLOWANCE = 1.0
# the largest list radius, as a fraction of the radius holding LIST_PAIRS pairs per aggregate
CUT_PAIRS = 1.0
# histogram bins used to pick R_cut
_BINS = 512

# neighbour columns of the half stencil in (x1, x2); each column is swept with itself too
_HALF = np.array([(0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64)


@dataclass(frozen=True)
class ColumnGrid:
    """nc columns per side; listed (small) slots have list radius <= R_cut; pairs of listed
    slots with |d| <= R_i + R_j are listed. life: the steps the skin was sized for."""

    nc: int
    R_cut: float
    L: float
    life: int = 0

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


def list_life(lip: float, skin: float) -> int:
    """Steps T until P = (1 - G h)^T falls to 1 / (1 + skin), G h = 1 - 1 / lip."""
    gh = 1.0 - 1.0 / lip
    if gh <= 0.0:
        return MAX_LIFE
    return int(min(MAX_LIFE, math.floor(math.log1p(skin) / -math.log1p(-gh))))


def list_skin(L: float, n_live: int, e_typical: float, lip: float) -> float:
    """Skin at which a slot of extent e_typical lists about LIST_PAIRS pairs at uniform
    density."""
    lam_pairs = (LIST_PAIRS * 6.0 * L ** 3 / (4.0 * math.pi * max(n_live, 1))) ** (1 / 3)
    rho = 2.0 * e_typical * lip
    if not rho > 0.0:
        return SKIN_MAX
    return min(max(lam_pairs / rho - 1.0, SKIN_MIN), SKIN_MAX)


@pjit
def _radii_kernel(n, a, e, r, scale, life, allowance, out):
    for i in prange(n):
        s = a[i]
        if s == 0:
            out[i] = 0.0
            continue
        eps = e[i] - r[s]
        drift = (life + 1) * eps
        if drift > allowance * r[s]:
            drift = (math.floor(allowance * r[s] / eps) + 1.0) * eps
        out[i] = scale * (r[s] + drift)


def list_radii(L: float, n: int, n_live: int, a: np.ndarray, e: np.ndarray, r: np.ndarray,
               lip: float, out: np.ndarray) -> tuple[int, float]:
    """Each slot's list radius (see the module docstring) into out[:n] (0 for dead slots);
    returns (life T, skin)."""
    live = e[:n][a[:n] > 0]
    skin = list_skin(L, n_live, float(np.median(live)) if live.size else 0.0, lip)
    life = list_life(lip, skin)
    _radii_kernel(n, a, e, r, (1.0 + skin) * lip, float(life), DRIFT_ALLOWANCE, out)
    return life, skin


def plan_grid(L: float, n: int, n_live: int, R: np.ndarray, a: np.ndarray, life: int = 0,
              occupancy: float = COLUMN_OCCUPANCY) -> ColumnGrid:
    """Columns for the slots 0..n-1 (a = 0: dead) of list radii R.

    R_cut, the largest list radius kept, is at most CUT_PAIRS x the radius that would hold
    LIST_PAIRS pairs per aggregate at uniform density (the column sweep's cost grows with
    R_cut^3), and low enough that at most about sqrt(n) slots lie above it."""
    n_big_max = max(16, int(math.sqrt(n_live)))
    lam_pairs = (LIST_PAIRS * 6.0 * L ** 3 / (4.0 * math.pi * max(n_live, 1))) ** (1 / 3)
    R_cut = min(float(_extent_cut(R, a, n, n_big_max)), CUT_PAIRS * lam_pairs)
    width = max(2.0 * R_cut, L / math.sqrt(max(n_live / occupancy, 1.0)))
    nc = int(math.floor(L / width * (1.0 - 1e-12)))
    if nc < 3 or not 2.0 * R_cut < L / 3.0:
        return ColumnGrid(nc=1, R_cut=-1.0, L=L, life=life)
    return ColumnGrid(nc=nc, R_cut=R_cut, L=L, life=life)


@pjit
def cap_radii(n, a, e, lip, R_cut, R):
    """R <- min(R, R_cut) for the slots worth listing; +inf (big: searched as dynamic ones)
    for those whose extent would leave less than the smallest skin under R_cut."""
    for i in prange(n):
        if a[i] == 0:
            continue
        if (1.0 + SKIN_MIN) * lip * e[i] > R_cut:
            R[i] = np.inf
        elif R[i] > R_cut:
            R[i] = R_cut


@jit
def _column_sort(x, R, a, n, nc, L, R_cut, start, order):
    """Stable sort of the live slots by column, then by x3 within each column (insertion
    sort). start[c]..start[c+1]-1 are column c's rows; the big ones (R > R_cut) fill the
    bucket nc^2 last. Returns the number of live slots."""
    scale = nc / L
    ncol = nc * nc
    col = np.empty(n, dtype=np.int64)
    start[:] = 0
    for i in range(n):
        if a[i] == 0:
            c = -1
        elif R[i] > R_cut:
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
def _gather_state(order, n, x, dx, v, a, e, R, x2, dx2, v2, a2, e2, R2):
    for i in prange(n):
        k = order[i]
        for d in range(3):
            x2[i, d] = x[k, d]
            dx2[i, d] = dx[k, d]
            v2[i, d] = v[k, d]
        a2[i] = a[k]
        e2[i] = e[k]
        R2[i] = R[k]


def sort_by_column(grid: ColumnGrid, n: int, state: tuple, spare: tuple, R: np.ndarray,
                   order=None):
    """Permute the live slots among the first n of state = (x, dx, v, a, e) into column order
    (big ones last), into the same-shaped spare arrays; R, the list radii, likewise. Returns
    (start, n_live, sorted state, sorted R): column c holds rows start[c]..start[c+1]-1, the
    big ones rows start[nc^2]..n_live-1. order [>= n] int64, when given, receives the old
    slot of each new row."""
    nc = grid.nc
    x, dx, v, a, e = state
    start = np.zeros(nc * nc + 2, dtype=np.int64)
    order = np.empty(n, dtype=np.int64) if order is None else order[:n]
    n_live = int(_column_sort(x, R, a, n, nc, grid.L, grid.R_cut, start, order))
    R_sorted = np.empty(n_live)
    _gather_state(order, n_live, x, dx, v, a, e, R, *spare, R_sorted)
    return start, n_live, spare, R_sorted


@jit(inline="always")
def _wrap_index(c, nc, L):
    """Column index folded into 0..nc-1 and the shift to add to its members' positions."""
    if c < 0:
        return c + nc, -L
    if c >= nc:
        return c - nc, L
    return c, 0.0


@jit(inline="always")
def _close(x, R, i, j, s0, s1, s2):
    """|d|^2 of the pair (i, j) when |d| <= R_i + R_j, else -1."""
    d0 = x[j, 0] + s0 - x[i, 0]
    d1 = x[j, 1] + s1 - x[i, 1]
    d2 = x[j, 2] + s2 - x[i, 2]
    lim = R[i] + R[j]
    dd = d0 * d0 + d1 * d1 + d2 * d2
    return dd if dd <= lim * lim else -1.0


@jit(inline="always")
def _keep(i, j, dd, cnt, cap, base, out_i, out_j, out_d):
    """Keep the pair (i, j) at squared distance dd (none when dd < 0)."""
    if dd < 0.0:
        return cnt
    if cnt < cap:
        out_i[base + cnt] = min(i, j)
        out_j[base + cnt] = max(i, j)
        out_d[base + cnt] = math.sqrt(dd)
    return cnt + 1


@pjit
def _sweep_pairs(nc, start, x, R, R_cut, L, half, cap, out_i, out_j, out_d, out_n):
    """Pairs of listed slots with |d| <= R_i + R_j: each column swept against itself and its
    half-stencil neighbours in x3 (periodic), within R_i + R_cut of slot i, with their
    distance |d| (out_d). One buffer of `cap` pairs per chunk of columns; out_n[chunk] > cap
    means the caller must retry with more room."""
    ncol = nc * nc
    nch = out_n.shape[0]
    per = (ncol + nch - 1) // nch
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
                win = R[i] + R_cut
                j = i + 1
                while j < i1 and x[j, 2] - zi <= win:
                    cnt = _keep(i, j, _close(x, R, i, j, 0.0, 0.0, 0.0), cnt, cap, base,
                                out_i, out_j, out_d)
                    j += 1
                if zi < win:
                    j = i1 - 1
                    while j > i and x[j, 2] - L >= zi - win:
                        cnt = _keep(i, j, _close(x, R, i, j, 0.0, 0.0, -L), cnt, cap, base,
                                    out_i, out_j, out_d)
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
                    win = R[i] + R_cut
                    while lo < j1 and x[lo, 2] < zi - 2.0 * R_cut:
                        lo += 1
                    j = lo
                    while j < j1 and x[j, 2] <= zi + win:
                        cnt = _keep(i, j, _close(x, R, i, j, sx, sy, 0.0), cnt, cap, base,
                                    out_i, out_j, out_d)
                        j += 1
                    if zi < win:
                        j = j1 - 1
                        while j >= j0 and x[j, 2] - L >= zi - win:
                            cnt = _keep(i, j, _close(x, R, i, j, sx, sy, -L), cnt, cap, base,
                                        out_i, out_j, out_d)
                            j -= 1
                    if zi > L - win:
                        j = j0
                        while j < j1 and x[j, 2] + L <= zi + win:
                            cnt = _keep(i, j, _close(x, R, i, j, sx, sy, L), cnt, cap, base,
                                        out_i, out_j, out_d)
                            j += 1
        out_n[ch] = cnt


def list_pairs(grid: ColumnGrid, start: np.ndarray, x: np.ndarray, R: np.ndarray,
               cap: int = 256):
    """(i, j), i < j, of every pair of listed slots with |d| <= R_i + R_j (min image), their
    distances |d|, and the per-chunk buffer size that held them (a hint for the next
    build)."""
    if grid.all_pairs:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0), cap
    ncol = grid.nc ** 2
    nch = int(min(256, ncol))
    while True:
        out_i = np.empty(nch * cap, dtype=np.int64)
        out_j = np.empty(nch * cap, dtype=np.int64)
        out_d = np.empty(nch * cap)
        out_n = np.zeros(nch, dtype=np.int64)
        _sweep_pairs(grid.nc, start, x, R, grid.R_cut, grid.L, _HALF, cap, out_i, out_j,
                     out_d, out_n)
        if out_n.max(initial=0) <= cap:
            break
        cap = int(1.25 * out_n.max()) + 16
    keep = (np.arange(cap)[None, :] < out_n[:, None]).ravel()
    return out_i[keep], out_j[keep], out_d[keep], cap
