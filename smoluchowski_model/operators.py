"""The right-hand side of the population balance and its analytic Jacobian (JAX).

State y = [n_1 .. n_K, m_lost(, q)]: number concentrations on the pivots, the mass that has
left the grid, and optionally q = int_0^t <a> dt (for tau_inf, Eq. 24). With
g^c(n) the formation rate of part c of the kernel (see `kernels.KernelParts`),

    dn/dt = sum_c Phi_c g^c(n) - n * (K n) + F n,
    dm_lost/dt = sum_i x_i n_i (K_out n)_i,

where Phi_c maps a newly formed aggregate to what is left of it after break-up at
formation (closure F1; the identity otherwise), F = B diag(rate) - diag(rate) is the
constant fragmentation operator, and K_out is the kernel restricted to pairs whose merger
is larger than the last pivot (those aggregates leave the grid, and their mass is counted,
not dropped). sum_k x_k dn_k/dt + dm_lost/dt = 0 holds to round-off for any kernel.

Formation rates:
- discrete grid: g_k = 1/2 sum_{i+j=k} K_ij n_i n_j, as anti-diagonal sums of K * n n^T
  (O(K^2)), or, for separable parts K_ij = sum_r a_r(i) b_r(j), as 1/2 sum_r
  conv(a_r n, b_r n): a direct convolution below 192 sizes (O(R K^2), exact to round-off
  in every entry, ten times faster than the anti-diagonal sums at K = 160), by FFT from
  there (O(R K log K));
- sectional grid: each pair i <= j forms x_i + x_j, carried by the two neighbouring pivots
  with the fixed-pivot weights of `grid.Grid.locate`.

Jacobian (O(K^2) to form; the fragmentation part is the constant F):
  d(gain_k)/dn_l = K_{k-l,l} n_{k-l} (discrete), the loss n_k (K n)_k gives
  delta_kl (K n)_k + n_k K_kl.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .grid import Grid

__all__ = ["Aggregation", "RowBlocks", "System", "build_aggregation", "build_system",
           "row_blocks"]

FFT_MIN_K = 192  # below this the separable gain is a direct convolution: as fast, exact
_ROW_BLOCKS_MIN_K = 256  # from here F's products by row blocks (half the matrix read)
_PAIR_BUCKET = 512  # sectional pair lists are padded (weight 0) to a multiple of this


def _antidiagonal_sums(M):
    """s[m] = sum_{i+j=m} M[i, j] for m = 0..2K-2, by the skew reshape (no gather)."""
    K = M.shape[0]
    B = jnp.concatenate([M, jnp.zeros_like(M)], axis=1).reshape(-1)[: K * (2 * K - 1)]
    return B.reshape(K, 2 * K - 1).sum(0)


def _fft_size(n):
    """The least 2^a 3^b 5^c >= n: the FFT is as fast per point at these lengths as at
    powers of 2, and a power of 2 can be 1.6x longer (measured: K = 10^4, 20 000 points
    against 32 768, 2x faster; reports/benchmarks/README.md#array-kernels-on-the-fast-path)."""
    n = int(n)
    best = 1 << (n - 1).bit_length()
    p2 = 1
    while p2 < best:
        p3 = p2
        while p3 < best:
            p5 = p3
            while p5 < n:
                p5 *= 5
            best = min(best, p5)
            p3 *= 3
        p2 *= 2
    return best


class Aggregation(eqx.Module):
    """Aggregation operator on one grid (arrays as built by `build_aggregation`)."""

    x: jax.Array                 # [K] pivots
    kmat: jax.Array | None       # [K, K] total kernel (loss); None: from the factors
    kout: jax.Array | None       # [K, K] kernel of pairs leaving the grid; None: likewise
    parts: tuple                 # [K, K] kernel of each part (gain), or None (factors)
    maps: tuple                  # [K, K] formation map of each part, or None
    fft: tuple                   # per part: (a [R, K], b [R, K]) factors or None
    pairs: tuple | None          # sectional: (i, j, t, w_lo, w_hi, half) [P]
    part_pairs: tuple | None     # sectional: kernel values of each part on the pairs [P]
    sectional: bool = eqx.field(static=True)
    use_fft: bool = eqx.field(static=True, default=True)   # separable gain by FFT

    @property
    def K(self):
        return self.x.shape[0]

    # -- formation rates ---------------------------------------------------------------
    def _gain_part(self, c, n):
        K = n.shape[0]
        if self.sectional:
            i, j, t, w_lo, w_hi, half = self.pairs
            rate = half * self.part_pairs[c] * n[i] * n[j]
            g = jnp.zeros(K).at[t].add(w_lo * rate)
            return g.at[jnp.minimum(t + 1, K - 1)].add(w_hi * rate)
        if self.fft[c] is not None and self.use_fft:
            a, b = self.fft[c]
            nfft = _fft_size(2 * K - 1)     # the linear convolution, no wrap-around
            fa = jnp.fft.rfft(a * n[None, :], nfft)
            fb = jnp.fft.rfft(b * n[None, :], nfft)
            conv = jnp.fft.irfft((fa * fb).sum(0), nfft)[: K - 1]
        elif self.fft[c] is not None:
            a, b = self.fft[c]
            conv = sum(jnp.convolve(a[r] * n, b[r] * n)[: K - 1] for r in range(a.shape[0]))
        else:
            conv = _antidiagonal_sums(self.parts[c] * jnp.outer(n, n))[: K - 1]
        # conv[m] collects i + j = m (0-based), i.e. size m + 2
        return jnp.concatenate([jnp.zeros(1), 0.5 * conv])

    def _dense(self):
        """(kmat, kout, parts) as matrices: kept, or formed from the separable factors
        (a factored kernel keeps only them; the Jacobian, formed rarely, needs the matrix)."""
        if self.kmat is not None:
            return self.kmat, self.kout, self.parts
        a, b = self.fft[0]
        kmat = jnp.einsum("rk,rl->kl", a, b)
        kout = jnp.where(self.x[:, None] + self.x[None, :] > self.x[-1], kmat, 0.0)
        return kmat, kout, (kmat,)

    def _gain_part_jac(self, c, n, part):
        K = n.shape[0]
        if self.sectional:
            i, j, t, w_lo, w_hi, half = self.pairs
            kc = half * self.part_pairs[c]
            di = kc * n[j]                      # d rate / d n_i
            dj = kc * n[i]
            t1 = jnp.minimum(t + 1, K - 1)
            G = jnp.zeros((K, K))
            G = G.at[t, i].add(w_lo * di).at[t1, i].add(w_hi * di)
            return G.at[t, j].add(w_lo * dj).at[t1, j].add(w_hi * dj)
        # G[a, b] = K[b, a-b-1] n[a-b-1] for a > b: rows of P = K * n (column-scaled)
        P = part * n[None, :]
        a = jnp.arange(K)[:, None]
        b = jnp.arange(K)[None, :]
        idx = a - b - 1
        vals = P[b, jnp.clip(idx, 0, K - 1)]
        return jnp.where(idx >= 0, vals, 0.0)

    def rates(self, n):
        """(dn/dt from aggregation [K], rate of mass leaving the grid)."""
        if not self.sectional and len(self.parts) == 1 and self.fft[0] is not None:
            # separable kernel: K n and the outflow in O(R K)
            a, b = self.fft[0]
            bn = b * n[None, :]
            kn = (a * bn.sum(1)[:, None]).sum(0)
            # pairs (i, j) (0-based) leave when j >= K - 1 - i: suffix sums of b n
            suffix = jnp.cumsum(bn[:, ::-1], axis=1)[:, ::-1]      # suffix[:, m] = sum_{j>=m}
            tail = suffix[:, ::-1]                                 # tail[:, i] = suffix[K-1-i]
            lost = jnp.sum(self.x * n * (a * tail).sum(0))
        else:
            kn = self.kmat @ n
            lost = jnp.dot(self.x * n, self.kout @ n)
        out = -n * kn
        for c in range(len(self.parts)):
            g = self._gain_part(c, n)
            out = out + (g if self.maps[c] is None else self.maps[c] @ g)
        return out, lost

    def jacobians(self, n):
        """(d(dn/dt)/dn [K, K], d(lost rate)/dn [K])."""
        kmat, kout, parts = self._dense()
        kn = kmat @ n
        J = -jnp.diag(kn) - n[:, None] * kmat
        for c in range(len(parts)):
            G = self._gain_part_jac(c, n, parts[c])
            J = J + (G if self.maps[c] is None else self.maps[c] @ G)
        dlost = self.x * (kout @ n) + (self.x * n) @ kout
        return J, dlost


def build_aggregation(grid: Grid, kernel, maps=None, *, fft=None) -> Aggregation:
    """Aggregation operator for `kernel` (a `kernels.KernelParts`) on `grid`.

    maps: per kernel part, a formation map [K, K] (column n: what a newly formed
    aggregate at pivot n becomes) or None. fft: for separable parts on the discrete grid,
    True: FFT convolutions; False: anti-diagonal sums of the kernel matrix; None (default):
    convolutions, by FFT from K = 192, direct below.
    """
    x = grid.x
    K = grid.K
    sectional = not grid.is_discrete
    use_fft = (K >= FFT_MIN_K) if fft is None else bool(fft)
    n_parts = len(kernel.parts)
    if maps is None:
        maps = [None] * n_parts
    if len(maps) != n_parts:
        raise ValueError("one formation map (or None) is needed per kernel part")
    fft_parts = [None] * n_parts
    if not sectional and fft is not False and kernel.factors is not None and n_parts == 1:
        # separable: the operator keeps the factors only (O(r K) memory; the Jacobian
        # forms the matrix from them)
        a = np.stack([f[0] for f in kernel.factors])
        b = np.stack([f[1] for f in kernel.factors])
        fft_parts[0] = (jnp.asarray(a), jnp.asarray(b))
        return Aggregation(
            x=jnp.asarray(x), kmat=None, kout=None, parts=(None,),
            maps=tuple(None if m is None else jnp.asarray(m) for m in maps),
            fft=tuple(fft_parts), pairs=None, part_pairs=None, sectional=False,
            use_fft=use_fft)
    kmat = np.asarray(kernel.dense(), dtype=float)
    parts = [kmat if m is None else np.asarray(m, dtype=float) for _, m in kernel.parts]
    merged = x[:, None] + x[None, :]
    out_mask = merged > x[-1]
    kout = np.where(out_mask, kmat, 0.0)
    pairs = part_pairs = None
    if sectional:
        ii, jj = np.triu_indices(K)
        keep = ~out_mask[ii, jj]
        ii, jj = ii[keep], jj[keep]
        t, w_lo, w_hi, _ = grid.locate(x[ii] + x[jj])
        half = np.where(ii == jj, 0.5, 1.0)
        vals = [m[ii, jj] for m in parts]
        # padded with pairs of weight 0 to a multiple of _PAIR_BUCKET: grids with as many
        # pivots (nearby scenes of a sweep) then share array shapes and compiled code
        pad = -ii.size % _PAIR_BUCKET
        ii, jj, t = (np.concatenate([v, np.zeros(pad, dtype=v.dtype)]) for v in (ii, jj, t))
        w_lo, w_hi, half, *vals = (np.concatenate([v, np.zeros(pad)])
                                   for v in (w_lo, w_hi, half, *vals))
        pairs = tuple(jnp.asarray(v) for v in (ii, jj, t, w_lo, w_hi, half))
        part_pairs = tuple(jnp.asarray(v) for v in vals)
    return Aggregation(
        x=jnp.asarray(x), kmat=jnp.asarray(kmat), kout=jnp.asarray(kout),
        parts=tuple(jnp.asarray(m) for m in parts),
        maps=tuple(None if m is None else jnp.asarray(m) for m in maps),
        fft=tuple(fft_parts), pairs=pairs, part_pairs=part_pairs, sectional=sectional,
        use_fft=use_fft)


class RowBlocks(eqx.Module):
    """A constant matrix by blocks of rows, each kept only over the columns where it has
    nonzeros: M v is then one product per block over those columns. The fragmentation
    operator is upper triangular (fragments are smaller than their parent), so its product
    reads half the matrix."""

    blocks: tuple                                  # [rows, columns] of each block
    spans: tuple = eqx.field(static=True)          # (col_lo, col_hi) of each block

    def __matmul__(self, v):
        return jnp.concatenate([b @ v[lo:hi] for b, (lo, hi) in zip(self.blocks, self.spans)])


def row_blocks(M, block: int = 128) -> RowBlocks:
    """`RowBlocks` of the dense square matrix M (numpy), in blocks of `block` rows: a block
    starts at its diagonal where nothing lies to the left of it (the spans depend on that
    pattern only, so operators of one shape share compiled code)."""
    M = np.asarray(M, dtype=float)
    blocks, spans = [], []
    for r0 in range(0, M.shape[0], block):
        rows = M[r0 : r0 + block]
        lo = r0 if not np.any(rows[:, :r0]) else 0
        blocks.append(jnp.asarray(rows[:, lo:]))
        spans.append((lo, M.shape[1]))
    return RowBlocks(blocks=tuple(blocks), spans=tuple(spans))


class System(eqx.Module):
    """dy/dt = rhs(y) for y = [n (K), m_lost(, q)], with its Jacobian `jac(y)`."""

    x: jax.Array
    agg: Aggregation | None
    frag: jax.Array | None       # [K, K] constant fragmentation operator F
    frag_rows: RowBlocks | None  # F by blocks of rows, for the products in rhs
    track_mean: bool = eqx.field(static=True)

    @property
    def K(self) -> int:
        return self.x.shape[0]

    @property
    def size(self) -> int:
        return self.K + 1 + int(self.track_mean)

    def conserved(self):
        """Weights c with c . rhs(y) = 0: mass on the grid plus mass lost."""
        c = jnp.concatenate([self.x, jnp.ones(1)])
        if self.track_mean:
            c = jnp.concatenate([c, jnp.zeros(1)])
        return c

    def rhs(self, y):
        K = self.K
        n = y[:K]
        dn = jnp.zeros(K)
        lost = jnp.zeros(())
        if self.agg is not None:
            dn, lost = self.agg.rates(n)
        if self.frag is not None:
            dn = dn + (self.frag @ n if self.frag_rows is None else self.frag_rows @ n)
        extra = [lost[None]]
        if self.track_mean:
            extra.append(_mean_size(self.x, n)[None])
        return jnp.concatenate([dn] + extra)

    def jac(self, y):
        K = self.K
        n = y[:K]
        N = self.size
        J = jnp.zeros((N, N))
        if self.agg is not None:
            Jn, dlost = self.agg.jacobians(n)
            J = J.at[:K, :K].set(Jn).at[K, :K].set(dlost)
        if self.frag is not None:
            J = J.at[:K, :K].add(self.frag)
        if self.track_mean:
            J = J.at[K + 1, :K].set(_mean_size_grad(self.x, n))
        return J


def _mean_size(x, n):
    N = n.sum()
    return jnp.where(N > 0, jnp.dot(x, n) / jnp.where(N > 0, N, 1.0), 0.0)


def _mean_size_grad(x, n):
    N = n.sum()
    Ns = jnp.where(N > 0, N, 1.0)
    return jnp.where(N > 0, (x * N - jnp.dot(x, n)) / (Ns * Ns), 0.0)


def build_system(grid: Grid, kernel=None, *, maps=None, fragmentation=None,
                 track_mean=False, fft=None) -> System:
    """A `System` on `grid`: kernel a `KernelParts` (or None: no aggregation), maps the
    formation maps per kernel part, fragmentation the [K, K] operator F (or None)."""
    agg = None if kernel is None else build_aggregation(grid, kernel, maps, fft=fft)
    frag = frag_rows = None
    if fragmentation is not None:
        F = np.asarray(fragmentation, dtype=float)
        if F.shape != (grid.K, grid.K):
            raise ValueError(f"fragmentation operator has shape {F.shape}: must be "
                             f"({grid.K}, {grid.K})")
        frag = jnp.asarray(F)
        if grid.K >= _ROW_BLOCKS_MIN_K:
            frag_rows = row_blocks(F)
    return System(x=jnp.asarray(grid.x), agg=agg, frag=frag, frag_rows=frag_rows,
                  track_mean=bool(track_mean))
