"""The particle engine's draws from the fragment law of one break-up (Eq. 19 and the uniform
rule; the exact laws are `compare.physics.fragments`, which the mean field uses).

`sample_first_fragment` draws a1 for an aggregate of size a from the law (code, c, sigma) of
`compare.physics.fragments.law_parameters`; `sample_cascade` breaks an aggregate at a
threshold m until every piece is <= m (`fragment` places the pieces). `draw_first_fragments`
and `draw_cascades` draw many at once, for checks against the exact laws.

Numba keeps its own random state, apart from NumPy's: seed it from compiled code, for example
with `seed_numba(seed)`, before calling the samplers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from compare.base.jit import jit
from compare.physics.fragments import MIN_ACCEPTANCE, UNIFORM, check_size, law_parameters

__all__ = ["seed_numba", "truncated_normal", "sample_first_fragment", "sample_cascade",
           "draw_first_fragments", "draw_cascades", "CascadeDraws"]

_SQRT2 = math.sqrt(2.0)


@jit
def seed_numba(seed):
    """Seed Numba's random state (separate from NumPy's) for all compiled samplers."""
    np.random.seed(seed)


@jit
def _normal_cdf(x):
    return 0.5 * math.erfc(-x / _SQRT2)


@jit
def _truncated_normal_right(lo, hi):
    """Exact draw of Z ~ N(0, 1) given lo <= Z < hi, for 0 <= lo < hi (hi may be inf).

    Robert (1995): where the density varies by less than e across the interval, a uniform
    proposal; otherwise an exponential proposal of rate (lo + sqrt(lo^2 + 4))/2 shifted to lo,
    rejecting z >= hi. Both accept with probability above ~0.3 everywhere.
    """
    if (hi - lo) * (hi + lo) <= 2.0:
        while True:
            z = lo + (hi - lo) * np.random.random()
            if np.random.random() < math.exp(0.5 * (lo - z) * (lo + z)):
                return z
    alpha = 0.5 * (lo + math.sqrt(lo * lo + 4.0))
    while True:
        z = lo + np.random.exponential() / alpha
        if z < hi and np.random.random() < math.exp(-0.5 * (z - alpha) * (z - alpha)):
            return z


@jit
def truncated_normal(lo, hi):
    """Exact draw of Z ~ N(0, 1) given lo <= Z < hi (lo < hi)."""
    if hi <= 0.0:
        return -_truncated_normal_right(-hi, -lo)
    if lo >= 0.0:
        return _truncated_normal_right(lo, hi)
    if hi - lo >= 2.0:  # straddles 0 and holds mass >= 0.47: plain rejection
        while True:
            z = np.random.standard_normal()
            if lo <= z < hi:
                return z
    while True:  # straddles 0, narrow: uniform proposal, density ratio >= e^-2
        z = lo + (hi - lo) * np.random.random()
        if np.random.random() < math.exp(-0.5 * z * z):
            return z


@jit
def sample_first_fragment(a, code, c, sigma):
    """Draw a1 for an aggregate of size a >= 2 from the law (code, c, sigma) of `law_parameters`.

    UNIFORM: a1 uniform on 1..a-1. GAUSSIAN: Eq. 19 literally: draw xi ~ N(0, sigma^2), take
    a1 = floor((c + xi) a + 1/2), accept if 1 <= a1 <= a - 1, else redraw. The loop accepts
    with probability Z (the accepted normal mass); where Z < MIN_ACCEPTANCE (small sigma
    with c near an end, e.g. a = 3 with c = 0.104 and sigma = 0.05, or very large sigma) the
    accepted xi is drawn directly from the normal law truncated to the accepted interval and
    rounded the same way: the same law at bounded cost. For a = 2 the answer is 1.
    """
    if a < 2:
        raise ValueError("sample_first_fragment needs a >= 2")
    if code == UNIFORM:
        return np.random.randint(1, a)
    if a == 2:
        return 1
    lo = (0.5 / a - c) / sigma
    hi = ((a - 0.5) / a - c) / sigma
    if _normal_cdf(hi) - _normal_cdf(lo) >= MIN_ACCEPTANCE:
        while True:
            x = (c + sigma * np.random.standard_normal()) * a + 0.5
            if 1.0 <= x < a:
                return np.int64(math.floor(x))
    x = (c + sigma * truncated_normal(lo, hi)) * a + 0.5
    return min(max(np.int64(math.floor(x)), 1), a - 1)


@jit
def sample_cascade(a, m, code, c, sigma, sizes, parent, split_a1, split_a2):
    """Break an aggregate of size a at threshold m until every piece is <= m; returns n.

    Fills int64 buffers of length >= a: sizes[i] the final fragment sizes (i < n); for i >= 1,
    parent[i] the fragment that i was split from and split_a1[i], split_a2[i] the two piece
    sizes at that split (the first piece keeps index parent[i] and its position; piece i is
    placed at distance r(split_a1[i]) + r(split_a2[i]) from it). parent[i] < i, so placing
    fragments in index order works. Index 0 has parent -1 and zero split sizes. a <= m (or
    a = 1) gives n = 1; size 1 never breaks.
    """
    if sizes.shape[0] < a or parent.shape[0] < a or split_a1.shape[0] < a \
            or split_a2.shape[0] < a:
        raise ValueError("sample_cascade needs buffers of length >= a")
    sizes[0] = a
    parent[0] = -1
    split_a1[0] = 0
    split_a2[0] = 0
    n = 1
    i = 0
    while i < n:
        s = sizes[i]
        while s > m and s >= 2:
            a1 = sample_first_fragment(s, code, c, sigma)
            sizes[i] = a1
            sizes[n] = s - a1
            parent[n] = i
            split_a1[n] = a1
            split_a2[n] = s - a1
            n += 1
            s = a1
        i += 1
    return n


@jit
def _draw_first_fragments(a, code, c, sigma, size, seed):
    np.random.seed(seed)
    out = np.empty(size, dtype=np.int64)
    for i in range(size):
        out[i] = sample_first_fragment(a, code, c, sigma)
    return out


@jit
def _draw_cascades(a, m, code, c, sigma, size, seed):
    np.random.seed(seed)
    sizes = np.empty(a, dtype=np.int64)
    parent = np.empty(a, dtype=np.int64)
    s1 = np.empty(a, dtype=np.int64)
    s2 = np.empty(a, dtype=np.int64)
    counts = np.empty(size, dtype=np.int64)
    flat = np.empty(max(16, 4 * size), dtype=np.int64)
    used = 0
    for d in range(size):
        n = sample_cascade(a, m, code, c, sigma, sizes, parent, s1, s2)
        if used + n > flat.shape[0]:
            grown = np.empty(2 * flat.shape[0] + n, dtype=np.int64)
            grown[:used] = flat[:used]
            flat = grown
        flat[used : used + n] = sizes[:n]
        used += n
        counts[d] = n
    return counts, flat[:used].copy()


class CascadeDraws(NamedTuple):
    """Independent cascades of one size a: n_fragments[d] of draw d, its sizes concatenated."""

    a: int
    n_fragments: np.ndarray
    sizes: np.ndarray

    def size_counts(self) -> np.ndarray:
        """(draws, a) array: number of fragments of size k (column k - 1) in each draw."""
        draws = self.n_fragments.shape[0]
        which = np.repeat(np.arange(draws), self.n_fragments)
        return np.bincount(which * self.a + self.sizes - 1,
                           minlength=draws * self.a).reshape(draws, self.a)


def draw_first_fragments(a, rule, *, size, seed, zeta=None, sigma=0.2, prefactor="volume"):
    """`size` draws of a1 from `sample_first_fragment`, Numba's state seeded with `seed`."""
    a = check_size(a, lo=2)
    code, c, sigma = law_parameters(rule, zeta=zeta, sigma=sigma, prefactor=prefactor)
    return _draw_first_fragments(a, code, c, sigma, check_size(size, "size"), seed)


def draw_cascades(a, m, rule, *, size, seed, zeta=None, sigma=0.2, prefactor="volume"):
    """`size` cascades from `sample_cascade`, Numba's state seeded with `seed`."""
    a, m = check_size(a), check_size(m, "m")
    code, c, sigma = law_parameters(rule, zeta=zeta, sigma=sigma, prefactor=prefactor)
    counts, flat = _draw_cascades(a, m, code, c, sigma, check_size(size, "size"), seed)
    return CascadeDraws(a, counts, flat)
