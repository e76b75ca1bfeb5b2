"""The population balance in size x shear: break-up at first passage (closure F4,
docs/meanfield.md#f4-first-passage).

Every aggregate carries the shear rate S at its place. N[i, a] is the concentration (per
l_f^3) of aggregates of pivot size a whose S lies in shear cell i; the cells of
`ShearCells` partition [0, s_top], P_i their stationary probability. Three processes
change N:

- S moves (`transport`): for every size, the Markov projection of S
  (`compare.physics.passage`, diffusivity D(s), stationary law p) discretised as a chain
  between neighbouring cells that satisfies detailed balance with the cell probabilities
  (rate G / P_i from i to i + 1 and G / P_{i+1} back, G = D p / distance at the shared
  edge), so that S keeps its law exactly wherever nothing breaks or merges.
- First passage (`transport`, `fragment injection`): size a lives below its barrier b_a,
  the break-up threshold S_crit(a) of Eq. 17 raised for checks every run.dt
  (`passage.checked_level`); at b_a it is absorbed (u = N / P vanishes there), at the
  rate D p / (distance to b_a) out of its last cell, and its two fragments (the split
  matrix B of Eq. 19) appear in the same cell: fragments start at the shear that broke
  their parent, just below their own, higher, barrier.
- Collisions happen between aggregates at the same place, so at the same S: in cell i,
  pairs (k, l) merge at the rate K_kl(s) N_ik N_il / P_i (the local concentrations are
  N / P_i over a share P_i of the volume), with the shear part of the kernel scaled by
  E[S | cell] / <S> and the settling part unchanged (so that its mean over S is the
  scene's kernel). The new aggregate sits at the same S; where S exceeds its own threshold
  it breaks at once and cascades at that S (closure F1, with the law of S restricted to
  the cell, collision-weighted for the shear part).

The linear part (S transport, absorption, fragments) is a constant sparse matrix A; the
collisions a quadratic G(N). `solve_resolved` integrates dN/dt = A N + G(N) by the
second-order implicit-explicit BDF (A implicit, G explicit), whose fixed points are exactly
the steady states A N + G(N) = 0, and finishes the steady state by Newton's method.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from compare.base.errors import UsageError
from compare.base.jit import jit
from compare.physics import aggregates as agg_laws
from compare.physics import fragments as frag_laws
from compare.physics import passage
from compare.physics import shear as shear_laws

from .closures import daughters_on_grid
from .grid import Grid
from .kernels import SHEAR, KernelParts, scene_kernel

__all__ = ["ShearCells", "shear_cells", "ResolvedModel", "build_resolved", "cell_formation_maps",
           "collisions", "collision_jacobian", "initial_cells", "TOP_TAIL", "SHEAR"]

TOP_TAIL = 1e-13      # the cells reach the shear exceeded with this probability
MAX_CHECK_INTERVAL = 0.1   # run.dt / tau_f up to which checks every dt are a shifted barrier
_MIN_CUT = 0.1        # a cut cell narrower than this share of its cell joins its neighbour


@dataclass(frozen=True, eq=False)
class ShearCells:
    """Cells of S: edges [M + 1] from 0 to s_top; P [M] stationary probabilities;
    s_mean [M] E[S | cell]."""

    edges: np.ndarray
    P: np.ndarray
    s_mean: np.ndarray

    @property
    def M(self) -> int:
        return int(self.P.size)


def _between(law, lo, hi):
    """P(lo < S <= hi) with the tails' relative precision."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    by_cdf = law.cdf(hi) - law.cdf(lo)
    by_sf = law.sf(lo) - law.sf(hi)
    return np.where(law.sf(lo) < 0.5, by_sf, by_cdf)


def shear_cells(law, n_cells: int) -> ShearCells:
    """`n_cells` equal cells of S on [0, s_top], s_top exceeded with probability TOP_TAIL."""
    s_top = float(law.isf(TOP_TAIL))
    edges = np.linspace(0.0, s_top, int(n_cells) + 1)
    P = _between(law, edges[:-1], edges[1:])
    cw = law.collision_weighted
    Pw = _between(cw, edges[:-1], edges[1:])
    s_mean = law.mean * Pw / P
    return ShearCells(edges, P, s_mean)


def cell_formation_maps(B, law, edges, s_crit) -> np.ndarray:
    """[M, K, K]: F1's formation map (`closures.formation_map`) in every cell of S, with the
    law of S restricted to the cell [edges[i], edges[i + 1]]."""
    from .closures import cascade_at_shear

    s = np.asarray(s_crit, dtype=float)
    finite = np.isfinite(s)
    pts = np.concatenate([edges, s[finite]])
    order = np.unique(pts)
    cdf = law.cdf(order)
    sf = law.sf(order)

    def between(lo, hi):          # P(lo < S <= hi), lo <= hi, both in `order`
        il, ih = np.searchsorted(order, lo), np.searchsorted(order, hi)
        return np.where(sf[il] < 0.5, sf[il] - sf[ih], cdf[ih] - cdf[il])

    K = s.size
    M = edges.size - 1
    out = np.empty((M, K, K))
    for i in range(M):
        lo, hi = edges[i], edges[i + 1]
        mass = between(lo, hi)
        c = np.where(finite, np.clip(s, lo, hi), hi)       # thresholds inside the cell
        stable = between(np.full(K, lo), c) / mass
        # P(s_n < S <= s_k | cell) for s_k >= s_n
        lo_n = np.broadcast_to(c[None, :], (K, K))
        hi_k = np.broadcast_to(c[:, None], (K, K))
        btw = np.where(hi_k >= lo_n, between(np.minimum(lo_n, hi_k), hi_k), 0.0) / mass
        btw = np.where(s[:, None] >= s[None, :], np.maximum(btw, 0.0), 0.0)
        out[i] = np.diag(stable) + cascade_at_shear(B, btw)
    return out


@dataclass(frozen=True, eq=False)
class ResolvedModel:
    """Arrays of the size x shear balance on one size grid.

    cells: the shear cells; barrier [K]: b_a (inf: never breaks within the cells);
    last [K]: index of the last cell of each size; Pa [M, K]: each size's probability
    of each cell (cut at its barrier; 0 beyond); A: the linear operator (sparse, on the
    state flattened cell-major, index i K + a); absorb [K, 2, 2]: per size the two
    (cell, coefficient) terms of its first-passage flux; pairs: (ip, jp, t, w_lo, w_hi,
    inside) of the pairs ip <= jp (weights 0 off the grid);
    pair_rate [parts, M, P]: per kernel part the rate coefficients (half on the diagonal, over
    the larger of the two sizes' cell probabilities); maps: per kernel part [M, K, K]
    formation maps; out_mass [P]: the mass of a pair whose product leaves the grid (0 on
    it); pair_base [parts, P] and cell_factor [parts, M]: pair_rate's factors that do not
    depend on the cell and on the pair (pair_rate = cell_factor pair_base / max Pa); x [K]
    pivots.
    """

    grid: Grid
    cells: ShearCells
    barrier: np.ndarray
    last: np.ndarray
    Pa: np.ndarray
    A: sp.csr_matrix
    absorb: np.ndarray
    pairs: tuple
    pair_rate: np.ndarray
    maps: tuple
    out_mass: np.ndarray
    pair_base: np.ndarray
    cell_factor: np.ndarray

    @functools.cached_property
    def packed_pairs(self):
        """The pairs in the order `_pair_rates` walks them: (ends [M], i, j, t, w_lo, w_hi,
        out_mass [Q], base [Q, D], factor [M, D], 1 / Pa [M, K]). The Q pairs of a non-zero rate
        run by the last cell both sizes reach, from the highest down, so that the pairs live
        in cell m (both sizes below their barriers there) are the first ends[m]: every cell
        walks one short list, which stays in the cache, and builds its rates from it."""
        ip, jp, t, w_lo, w_hi, _ = self.pairs
        reach = np.minimum(self.last[ip], self.last[jp])
        p = np.flatnonzero(np.any(self.pair_base > 0, axis=0))
        p = p[np.argsort(-reach[p], kind="stable")]
        ends = np.searchsorted(-reach[p], -np.arange(self.M), side="right").astype(np.int64)
        return (ends, ip[p].copy(), jp[p].copy(), t[p].copy(), w_lo[p].copy(),
                w_hi[p].copy(), self.out_mass[p].copy(),
                np.ascontiguousarray(self.pair_base[:, p].T),
                np.ascontiguousarray(self.cell_factor.T),
                1.0 / np.where(self.Pa > 0, self.Pa, np.inf))

    @property
    def K(self) -> int:
        return self.grid.K

    @property
    def M(self) -> int:
        return self.cells.M

    @property
    def x(self) -> np.ndarray:
        return self.grid.x


def cell_domains(cells: ShearCells, law, barrier):
    """(last [K], Pa [M, K], centre [M, K]): each size's cells below its barrier."""
    e = cells.edges
    M = cells.M
    K = barrier.size
    width = e[1] - e[0]
    last = np.full(K, M - 1)
    Pa = np.repeat(cells.P[:, None], K, 1)
    top = np.repeat(e[1:, None], K, 1)
    for a in range(K):
        b = barrier[a]
        if not b < e[-1]:
            continue
        J = int(np.searchsorted(e, b, side="right") - 1)
        if b - e[J] < _MIN_CUT * width and J > 0:
            J -= 1
        last[a] = J
        Pa[J, a] = float(_between(law, e[J], b))
        Pa[J + 1:, a] = 0.0
        top[J, a] = b
        top[J + 1:, a] = np.nan
    centre = 0.5 * (e[:-1, None] + top)
    return last, Pa, centre


def _transport(cells, law, D_edge, barrier, last, Pa, centre, tau_scale):
    """The S chain and the barriers: (rows, cols, vals, absorb [K, 2, 2]).

    absorb[a] = ((cell, coefficient), (cell, coefficient)): the first-passage flux of size a
    is sum coefficient N[cell, a]. With u = N / P vanishing at the barrier b, the flux
    D p du/ds at b is taken from the quadratic through (b, 0) and the last two cell centres
    (second order in the cell width; the last centre alone where a size has one cell)."""
    e = cells.edges
    K = barrier.size
    p_edge = law.pdf(e)
    rows, cols, vals = [], [], []
    absorb = np.zeros((K, 2, 2))
    for a in range(K):
        J = last[a]
        i = np.arange(J)
        G = tau_scale[a] * D_edge[1:J + 1] * p_edge[1:J + 1] / (centre[i + 1, a] - centre[i, a])
        up = G / Pa[i, a]
        down = G / Pa[i + 1, a]
        ia = i * K + a
        ib = (i + 1) * K + a
        rows += [ib, ia, ia, ib]
        cols += [ia, ib, ia, ib]
        vals += [up, down, -up, -down]
        b = barrier[a]
        if not b < e[-1]:
            continue
        Dp = float(passage.shear_diffusivity(law, b)) * tau_scale[a] * float(law.pdf(b))
        d1 = b - centre[J, a]
        if J == 0:
            absorb[a] = ((J, Dp / (d1 * Pa[J, a])), (J, 0.0))
            continue
        d2 = b - centre[J - 1, a]
        absorb[a] = ((J, Dp * d2 / (d1 * (d2 - d1) * Pa[J, a])),
                     (J - 1, -Dp * d1 / (d2 * (d2 - d1) * Pa[J - 1, a])))
    return (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), absorb)


def fragment_entries(B, absorb, barrier, last, centre):
    """(rows, cols, values) of the first passages into the transport matrix: each parent a's
    absorbing flux (its entries of `absorb`, cell and coefficient) leaves its barrier's cell
    and puts B[k, a] fragments of each size k in the two cells of k whose centres bracket
    the barrier (linear weights), all parents and fragments at once."""
    K = B.shape[0]
    parents = np.flatnonzero(np.any(absorb[:, :, 1] != 0, axis=1))
    k, a = np.nonzero(B[:, parents])
    a = parents[a]
    # the bracketing cells of k around barrier[a] and their weights (one cell, weight 1,
    # beyond the first or last centre of k), searched once per fragment size
    lo = np.zeros(k.size, np.int64)
    w_hi = np.zeros(k.size)
    for kk in np.unique(k):
        sel = np.flatnonzero(k == kk)
        cen = centre[: last[kk] + 1, kk]
        j = np.searchsorted(cen, barrier[a[sel]])
        inner = (j > 0) & (j < cen.size)
        jj = np.clip(j, 1, max(cen.size - 1, 1))
        lo[sel] = np.where(j >= cen.size, cen.size - 1, np.where(inner, j - 1, 0))
        if cen.size > 1:
            w_hi[sel] = np.where(inner, (barrier[a[sel]] - cen[jj - 1])
                                 / (cen[jj] - cen[jj - 1]), 0.0)
    rows, cols, vals = [], [], []
    for e in range(absorb.shape[1]):
        cell = absorb[a, e, 0].astype(np.int64)
        coef = absorb[a, e, 1] * B[k, a]
        two = w_hi > 0
        rows += [lo * K + k, (lo[two] + 1) * K + k[two]]
        cols += [cell * K + a, cell[two] * K + a[two]]
        vals += [(1.0 - w_hi) * coef, w_hi[two] * coef[two]]
        # and the flux leaves the parent's last cell
        rows.append(last[parents] * K + parents)
        cols.append(absorb[parents, e, 0].astype(np.int64) * K + parents)
        vals.append(-absorb[parents, e, 1])
    return (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))


def sweeping_mode(scene, sweeping=None) -> str:
    """The sweeping a model of `scene` uses: `sweeping` ("passage", "integral", "off"; True
    and False for the last two), or meanfield.sweeping when None."""
    if sweeping is None:
        return str(scene.meanfield.sweeping)
    return {True: "integral", False: "off"}.get(sweeping, sweeping)


def build_resolved(scene, grid: Grid, *, law=None, kernel: str | KernelParts = "ghost",
                   n_cells: int = 48, dt: float | None = None,
                   sweeping: str | bool | None = None) -> ResolvedModel:
    """The size x shear model of `scene` on `grid`.

    dt: the break-up check interval (default run.dt; 0 for the continuous limit).
    n_cells: shear cells on [0, s_top]. sweeping (default meanfield.sweeping): speed up
    each size's S process by the first-passage speed-up of its settling velocity
    (`speedup.speedup_for`, "passage"), by the strain's integral time along its path
    (`passage.sweeping_time_factor`, "integral"; also True), or not ("off"; also False).
    kernel: a scene kernel name, or `KernelParts` on the grid's pivots (a SHEAR part scales
    with the cell's S, a SETTLING part does not).
    """
    if law is None:
        law = shear_laws.shear_law(scene)
    tau_f = float(scene.flow.tau_f)
    dt = float(scene.run.dt if dt is None else dt)
    if not 0.0 <= dt <= MAX_CHECK_INTERVAL * tau_f:
        raise UsageError(f"run.dt = {dt!r} is out of range for meanfield.closure = "
                         f"'first_passage': the shift of a barrier checked every dt "
                         f"(compare.physics.passage.checked_level) holds for 0 <= dt <= "
                         f"{MAX_CHECK_INTERVAL:g} flow.tau_f = {MAX_CHECK_INTERVAL * tau_f:g}")
    laws = agg_laws.AggregateLaws.from_scene(scene)
    x = grid.x
    K = grid.K
    s_crit = laws.critical_shear_on(x)
    barrier = np.where(np.isfinite(s_crit), passage.checked_level(law, s_crit, dt, tau_f),
                       np.inf)
    cells = shear_cells(law, n_cells)
    last, Pa, centre = cell_domains(cells, law, barrier)
    D_edge = passage.shear_diffusivity(law, cells.edges, tau_f)
    tau_scale = np.ones(K)
    sweeping = sweeping_mode(scene, sweeping)
    if sweeping == "integral":    # S seen along each size's path decorrelates faster
        tau_scale = passage.sweeping_time_factor(shear_laws.flow_modes(scene),
                                                 laws.settling_velocity(x), tau_f)
    elif sweeping == "passage":
        from .speedup import speedup_for

        tau_scale = speedup_for(scene, laws.settling_velocity(x), dt)
    elif sweeping != "off":
        raise ValueError(f"sweeping = {sweeping!r}: must be 'passage', 'integral' or 'off'")
    r, c, v, absorb = _transport(cells, law, D_edge, barrier, last, Pa, centre, tau_scale)
    # fragments of a first passage: one binary split at the parent's barrier, each fragment
    # shared between its two cells whose centres bracket that shear (linear weights, so
    # that the fragments start at the barrier on average, not at a cell's centre)
    B = daughters_on_grid(grid, frag_laws.law_kwargs_from_scene(scene))
    fr, fc, fv = fragment_entries(B, absorb, barrier, last, centre)
    rows = np.concatenate([r, fr])
    cols = np.concatenate([c, fc])
    vals = np.concatenate([v, fv])
    n = cells.M * K
    A = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    # collisions: pairs ip <= jp, their product on the grid (fixed-pivot weights) or off it
    parts = scene_kernel(kernel, scene, x, law=law) if isinstance(kernel, str) else kernel
    ip, jp = np.triu_indices(K)
    t, w_lo, w_hi, inside = grid.locate(x[ip] + x[jp])
    w_lo, w_hi = np.where(inside, w_lo, 0.0), np.where(inside, w_hi, 0.0)   # off the grid
    half = np.where(ip == jp, 0.5, 1.0)
    Pmax = np.maximum(Pa[:, ip], Pa[:, jp])
    live = (Pa[:, ip] > 0) & (Pa[:, jp] > 0)
    inv = np.where(live, 1.0 / np.where(live, Pmax, 1.0), 0.0)
    pair_rate, maps, pair_base, cell_factor = [], [], [], []
    for driver, m in parts.parts:
        fac = cells.s_mean / law.mean if driver == SHEAR else np.ones(cells.M)
        pair_base.append(half * m[ip, jp])
        cell_factor.append(fac)
        pair_rate.append(fac[:, None] * pair_base[-1][None, :] * inv)
        base = law.collision_weighted if driver == SHEAR else law
        maps.append(cell_formation_maps(B, base, cells.edges, s_crit))
    out_mass = np.where(inside, 0.0, x[ip] + x[jp])
    pairs = (ip.astype(np.int64), jp.astype(np.int64), t.astype(np.int64), w_lo, w_hi,
             inside)
    return ResolvedModel(grid=grid, cells=cells, barrier=barrier, last=last, Pa=Pa, A=A,
                         absorb=absorb, pairs=pairs,
                         pair_rate=np.ascontiguousarray(np.stack(pair_rate)),
                         maps=tuple(maps), out_mass=out_mass, pair_base=np.stack(pair_base),
                         cell_factor=np.stack(cell_factor))


@jit
def _pair_rates(N, ends, ip, jp, t, w_lo, w_hi, out_mass, base, factor, inv_pa, gain, loss):
    """One pass over cells and their live pairs (both sizes below their barriers there,
    the first ends[m] of `ResolvedModel.packed_pairs`), each pair's rate per kernel part
    factor[m, d] base[q, d] min(inv_pa[m, i], inv_pa[m, j]) (over the larger of the two
    sizes' cell probabilities): gain before formation break-up per
    kernel part [D, M, K], loss rate per aggregate [M, K]; returns the mass leaving the
    grid per time."""
    Q, D = base.shape
    M, K = N.shape
    lost = 0.0
    for m in range(M):
        n = N[m]
        ia = inv_pa[m]
        lo = loss[m]
        fm = factor[m]
        for q in range(ends[m]):
            i = ip[q]
            j = jp[q]
            a = n[i]
            b = n[j]
            ab = a * b
            inv = min(ia[i], ia[j])
            ctot = 0.0
            k = t[q]
            hi = min(k + 1, K - 1)
            for d in range(D):
                c = fm[d] * base[q, d] * inv
                ctot += c
                R = c * ab
                gain[d, m, k] += R * w_lo[q]
                gain[d, m, hi] += R * w_hi[q]
                lost += R * out_mass[q]
            lo[i] += ctot * b
            lo[j] += ctot * a
    return lost


def collisions(model: ResolvedModel, N: np.ndarray):
    """(gain [M, K], loss rate per aggregate [M, K], mass lost per time) of the collisions:
    dN/dt = gain - loss * N, the gain after break-up at formation. (The loss rate of size
    ip counts its pairs with jp and vice versa; a pair ip = jp twice, its coefficient
    carries the 1/2.)"""
    M, K = N.shape
    g = np.zeros((model.pair_rate.shape[0], M, K))
    loss = np.zeros((M, K))
    lost = _pair_rates(np.ascontiguousarray(N), *model.packed_pairs, g, loss)
    gain = np.zeros((M, K))
    for d, Phi in enumerate(model.maps):
        gain += (Phi @ g[d][:, :, None])[:, :, 0]       # per cell Phi g (matmul: 2x einsum)
    return gain, loss, lost


def collision_jacobian(model: ResolvedModel, N: np.ndarray) -> np.ndarray:
    """d(gain - loss N)/dN per cell: [M, K, K] (cells do not exchange by collisions).

    With R_p = c_p N_ip N_jp, dR_p/dN_ip = c_p N_jp and dR_p/dN_jp = c_p N_ip. The gain
    before break-up at formation, S^T dR/dN, has the entries (t_p, ip) and (t_p + 1, ip)
    with weights w_lo, w_hi times c_p N_jp, and the same at column jp times c_p N_ip;
    the formation maps multiply it (one K x K product per cell); the loss (E_i + E_j)^T
    dR/dN has the entries (ip | jp, ip) times c N_jp and (ip | jp, jp) times c N_ip. All
    are summed by one bincount over the cells."""
    ip, jp, t, w_lo, w_hi, inside = model.pairs
    M, K = N.shape
    KK = K * K
    t_hi = np.minimum(t + 1, K - 1)
    base = (np.arange(M) * KK)[:, None]
    nj, ni = N[:, jp], N[:, ip]

    def summed(flat_idx, values):
        idx = (base + flat_idx[None, :]).reshape(-1)
        return np.bincount(idx, weights=values.reshape(-1), minlength=M * KK).reshape(M, K, K)

    w_in = np.where(inside, 1.0, 0.0)
    g_idx = np.concatenate([t * K + ip, t_hi * K + ip, t * K + jp, t_hi * K + jp])
    J = np.zeros((M, K, K))
    for rate, Phi in zip(model.pair_rate, model.maps):
        a, b = rate * nj, rate * ni
        vals = np.concatenate([a * (w_lo * w_in), a * (w_hi * w_in), b * (w_lo * w_in),
                               b * (w_hi * w_in)], axis=1)
        J += Phi @ summed(g_idx, vals)
    c = sum(model.pair_rate)
    a, b = c * nj, c * ni
    l_idx = np.concatenate([ip * K + ip, jp * K + ip, ip * K + jp, jp * K + jp])
    J -= summed(l_idx, np.concatenate([a, a, b, b], axis=1))
    return J


def initial_cells(model: ResolvedModel, n0: np.ndarray) -> np.ndarray:
    """N [M, K] for pivot concentrations n0 spread over the cells by the law of S (each
    size below its barrier, renormalised)."""
    w = model.Pa / np.maximum(model.Pa.sum(0, keepdims=True), 1e-300)
    return w * np.asarray(n0)[None, :]
