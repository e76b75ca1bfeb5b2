"""Fragment laws of one break-up (Eq. 19 and the uniform rule), shared by both models.

docs/physics.md#fragment-sizes. A break-up of an aggregate of `a` primaries gives a first
fragment `a1` and a second `a2 = a - a1`:

- Gaussian rule (large-scale splitting, zeta = 0, and erosion, zeta = 0.6): Eq. 19 with the
  volume prefactor 3/4, `a1 = round((c + xi) a)`, `xi ~ N(0, sigma^2)`, redrawn until
  `1 <= a1 <= a - 1`. Its exact law is a normal law truncated to the accepted interval and
  integrated over the rounding intervals,
  `P(j | a) = [Phi(((j+1/2)/a - c)/sigma) - Phi(((j-1/2)/a - c)/sigma)] / Z`.
- Uniform rule: `a1` uniform on 1..a-1.

The Smoluchowski solver uses the exact laws (`fragment_pmf`, `fragment_cdf`,
`daughter_matrix`, `cascade_table`, `fragments_per_event_pmf`); the particle engine draws
from the same law with its samplers (`particle_model.sampling`), which take the same
`(code, c, sigma)` triple returned by `law_parameters`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import special

from compare.base.scene import DEFAULT_ZETA, PREFACTORS, RULES

__all__ = [
    "GAUSSIAN",
    "UNIFORM",
    "RULES",
    "PREFACTORS",
    "MIN_ACCEPTANCE",
    "cap_fraction",
    "law_parameters",
    "law_parameters_from_scene",
    "law_kwargs_from_scene",
    "fragment_pmf",
    "fragment_cdf",
    "fragment_interval",
    "daughter_kernel",
    "daughter_matrix",
    "cascade_counts",
    "cascade_table",
    "mean_fragments_per_event",
    "fragments_per_event_pmf",
    "fragments_per_event_table",
    "fragments_per_event_mixture",
    "check_size",
]

GAUSSIAN = 0  # Eq. 19: rounded normal fraction with redraw (large_scale, erosion)
UNIFORM = 1   # a1 uniform on 1..a-1

_RULE_CODE = {"large_scale": GAUSSIAN, "erosion": GAUSSIAN, "uniform": UNIFORM}

# Below this acceptance probability of the Eq. 19 redraw loop, the sampler draws the truncated
# normal directly (same law, bounded cost); see `particle_model.sampling`.
MIN_ACCEPTANCE = 0.1

_SQRT2 = math.sqrt(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X, _GL_W = _GL_X[4:], 2.0 * _GL_W[4:]  # the symmetric pairs, summed as cosh


# ---------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------
def cap_fraction(zeta, prefactor="volume"):
    """Fraction c of the volume cut off at zeta r_a (Eq. 19, docs/physics.md#eq-19-misprint).

    volume (correct): c = (3/4)(2/3 - zeta + zeta^3/3) = (1 - zeta)^2 (2 + zeta) / 4, which is
    1/2 at zeta = 0 and 0.104 at zeta = 0.6; printed: the misprinted prefactor 4/3, i.e.
    (16/9) times the volume value (8/9 at zeta = 0).
    """
    if prefactor not in PREFACTORS:
        raise ValueError(f"prefactor = {prefactor!r} is unknown: must be one of "
                         + ", ".join(repr(p) for p in PREFACTORS))
    zeta = np.asarray(zeta, dtype=float) if np.ndim(zeta) else float(zeta)
    volume = (1.0 - zeta) ** 2 * (2.0 + zeta) / 4.0
    return volume if prefactor == "volume" else volume * (16.0 / 9.0)


def law_parameters(rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """(code, c, sigma) of a fragmentation rule, as the samplers and exact laws take them.

    code is GAUSSIAN for large_scale (zeta default 0) and erosion (zeta default 0.6), UNIFORM
    for uniform; c is the cap fraction of Eq. 19 (for the uniform rule it is unused and
    returned as 1/2, its mean fraction).
    """
    if rule not in _RULE_CODE:
        raise ValueError(f"rule = {rule!r} is unknown: must be one of "
                         + ", ".join(repr(r) for r in RULES))
    if zeta is None:
        zeta = DEFAULT_ZETA[rule]
    zeta = float(zeta)
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f"zeta = {zeta!r} is out of range: must be in [0, 1)")
    sigma = float(sigma)
    if not (sigma > 0.0 and math.isfinite(sigma)):
        raise ValueError(f"sigma = {sigma!r} is out of range: must be a finite number > 0")
    c = cap_fraction(zeta, prefactor)
    code = _RULE_CODE[rule]
    return (code, 0.5 if code == UNIFORM else float(c), sigma)


def law_kwargs_from_scene(scene) -> dict:
    """The rule and keyword options of the scene's fragment law, for `fn(a, **kwargs)`."""
    agg = scene.aggregates
    return dict(rule=agg.rule, zeta=agg.zeta_value, sigma=agg.sigma_F,
                prefactor=agg.eq19_prefactor)


def law_parameters_from_scene(scene):
    """(code, c, sigma) of the scene's fragment law (aggregates.rule, zeta, sigma_F, ...)."""
    kw = law_kwargs_from_scene(scene)
    return law_parameters(kw.pop("rule"), **kw)


def check_size(a, name="a", lo=1):
    """a as an int, or ValueError naming it unless it is an integer >= lo."""
    if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)) or a < lo:
        raise ValueError(f"{name} = {a!r} is not allowed: must be an integer >= {lo}")
    return int(a)


def _check_sizes(a, name="a", lo=2):
    arr = np.asarray(a)
    if arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr)) or np.any(arr != np.floor(arr)) \
            or np.any(arr < lo):
        raise ValueError(f"{name} = {a!r} is not allowed: must be integers >= {lo}")
    return arr.astype(float)


# ---------------------------------------------------------------------------------------
# exact laws
# ---------------------------------------------------------------------------------------
def _log1mexp(d):
    """log(1 - e^d) for d < 0, accurate at both ends."""
    return np.where(d > -math.log(2.0), np.log(-np.expm1(d)), np.log1p(-np.exp(d)))


def _log_normal_mass(mid, h):
    """log of the standard normal mass on [mid - h, mid + h] (h > 0), to full relative precision.

    The interval is reflected to the left of 0. Narrow intervals (h (1 + |mid|) <= 1/2) use
    8-point Gauss-Legendre quadrature of the density about mid, whose relative error there is
    below 1e-16; wide ones in the far tail use the scaled complementary error function, so
    log Phi(lo) - log Phi(hi) is formed without cancellation; the rest take Phi differences,
    which lose at most a small factor there.
    """
    mid, h = np.broadcast_arrays(np.asarray(mid, dtype=float), np.asarray(h, dtype=float))
    m = -np.abs(mid)
    out = np.empty(m.shape)
    narrow = h * (1.0 - m) <= 0.5
    tail = ~narrow & (m + h <= -1.0)
    bulk = ~(narrow | tail)
    if narrow.any():
        mn, hn = m[narrow], h[narrow]
        t = hn[:, None] * _GL_X
        s = (np.cosh(mn[:, None] * t) * np.exp(-0.5 * t * t)) @ _GL_W
        out[narrow] = -0.5 * mn * mn - _LOG_SQRT_2PI + np.log(hn * s)
    if tail.any():
        mt, ht = m[tail], h[tail]
        lo, hi = mt - ht, mt + ht
        ex_hi = special.erfcx(-hi / _SQRT2)
        # log Phi(lo) - log Phi(hi); hi^2 - lo^2 = 4 h mid
        d = np.log(special.erfcx(-lo / _SQRT2) / ex_hi) + 2.0 * ht * mt
        out[tail] = np.log(0.5 * ex_hi) - 0.5 * hi * hi + _log1mexp(d)
    if bulk.any():
        mb, hb = m[bulk], h[bulk]
        out[bulk] = np.log(special.ndtr(mb + hb) - special.ndtr(mb - hb))
    return out


def _gaussian_log_z(a, c, sigma):
    """log Z of Eq. 19: the accepted set j = 1..a-1 is c + xi in [1/(2a), 1 - 1/(2a))."""
    return _log_normal_mass((0.5 - c) / sigma, (a - 1.0) / (2.0 * a * sigma))


def _gaussian_log_prob(a, j1, j2, c, sigma, log_z=None):
    """log P(j1 <= a1 <= j2 | a) of Eq. 19, integers 1 <= j1 <= j2 <= a - 1 (float arrays).

    a1 takes values j1..j2 when c + xi lies in [(j1 - 1/2)/a, (j2 + 1/2)/a).
    """
    num = _log_normal_mass(((j1 + j2) / (2.0 * a) - c) / sigma, (j2 - j1 + 1.0) / (2.0 * a * sigma))
    return num - (_gaussian_log_z(a, c, sigma) if log_z is None else log_z)


def _pmf_values(a, j, code, c, sigma):
    """P(a1 = j | a) elementwise for broadcast arrays a, j; 0 outside 1 <= j <= a - 1."""
    a0 = np.asarray(a, dtype=float)
    a, j = np.broadcast_arrays(a0, np.asarray(j, dtype=float))
    out = np.zeros(a.shape)
    ok = (j >= 1.0) & (j <= a - 1.0)
    if code == UNIFORM:
        out[ok] = 1.0 / (a[ok] - 1.0)
    elif ok.any():
        log_z = np.broadcast_to(_gaussian_log_z(np.maximum(a0, 2.0), c, sigma), a.shape)[ok]
        jj = j[ok]
        out[ok] = np.exp(_gaussian_log_prob(a[ok], jj, jj, c, sigma, log_z))
    return out


def _law(rule, zeta, sigma, prefactor):
    return law_parameters(rule, zeta=zeta, sigma=sigma, prefactor=prefactor)


def fragment_pmf(a, rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """Exact law of the first fragment, P(a1 = j | a) for j = 1..a-1, indexed j - 1.

    Gaussian rules: Eq. 19 rounded and redrawn (module docstring); uniform: 1/(a - 1). Tail
    probabilities keep full relative precision. Empty for a = 1 (nothing to split).
    """
    a = check_size(a)
    code, c, sigma = _law(rule, zeta, sigma, prefactor)
    return _pmf_values(a, np.arange(1, a), code, c, sigma)


def _interval_prob(a, lo, hi, code, c, sigma):
    """P(lo < a1 <= hi | a) for broadcast arrays (a integer-valued >= 2, lo and hi real)."""
    a, lo, hi = np.broadcast_arrays(a, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    j1 = np.clip(np.floor(lo) + 1.0, 1.0, a)
    j2 = np.clip(np.floor(hi), 0.0, a - 1.0)
    out = np.zeros(a.shape)
    ok = j2 >= j1
    if code == UNIFORM:
        out[ok] = (j2[ok] - j1[ok] + 1.0) / (a[ok] - 1.0)
    elif ok.any():
        out[ok] = np.exp(_gaussian_log_prob(a[ok], j1[ok], j2[ok], c, sigma))
    return out


def fragment_interval(a, lo, hi, rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """P(lo < a1 <= hi | a) for arrays a (integers >= 2) and real lo, hi (floored), broadcast.

    Evaluated directly, not as a difference of cdfs, so small section masses (a sectional
    grid's tails) keep full relative precision; costs O(1) per element for any a.
    """
    code, c, sigma = _law(rule, zeta, sigma, prefactor)
    out = _interval_prob(_check_sizes(a), lo, hi, code, c, sigma)
    return out if out.ndim else float(out)


def fragment_cdf(a, j, rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """P(a1 <= j | a) for arrays a (integers >= 2) and real j (floored), broadcast; O(1) each."""
    return fragment_interval(a, 0.0, j, rule, zeta=zeta, sigma=sigma, prefactor=prefactor)


def daughter_kernel(a, rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """b(k | a) = P(k | a) + P(a - k | a), k = 1..a-1: expected fragments of size k per split.

    sum_k k b(k | a) = a (mass) and sum_k b(k | a) = 2 (two fragments), to round-off.
    """
    p = fragment_pmf(a, rule, zeta=zeta, sigma=sigma, prefactor=prefactor)
    return p + p[::-1]


def _daughter_rows(a_values, width, code, c, sigma):
    """B[i, j-1] = b(j | a_i) for j = 1..width (0 for j >= a_i); needs width >= max(a) - 1."""
    a = np.asarray(a_values, dtype=np.int64)[:, None]
    j = np.arange(1, width + 1)[None, :]
    p = _pmf_values(a, j, code, c, sigma)
    ok = j < a
    mirror = np.take_along_axis(p, np.where(ok, a - j - 1, 0), axis=1)
    return p + np.where(ok, mirror, 0.0)


def daughter_matrix(K, rule, *, zeta=None, sigma=0.2, prefactor="volume", block=256):
    """(K, K) fragmentation operator D[k-1, n-1] = b(k | n) for all n <= K (column 1 is zero).

    The mean-field gain of size k from the break-up of size n at rate F_n is D[k-1, n-1] F_n
    n_n; every column n >= 2 carries mass n (sum_k k D[k-1, n-1] = n).
    """
    K = check_size(K, "K")
    code, c, sigma = _law(rule, zeta, sigma, prefactor)
    D = np.zeros((K, K))
    for n0 in range(2, K + 1, block):
        n1 = min(n0 + block, K + 1)
        D[: n1 - 2, n0 - 1 : n1 - 1] = _daughter_rows(np.arange(n0, n1), n1 - 2, code, c, sigma).T
    return D


# ---------------------------------------------------------------------------------------
# cascades
# ---------------------------------------------------------------------------------------
def _solve_cascade(amax, m, head, code, c, sigma, *, identity_head=False, block=128):
    """Rows F[a-1] of the linear recursion F(a) = head[a-1] for a <= m, else sum_j b(j|a) F(j).

    Rows are built in blocks of sizes: contributions of rows below the block are one matrix
    product, those inside it one short product per row. With identity_head (head = I) the
    rows j <= m contribute b(j | a) itself, so no product with the identity is formed.
    """
    M = min(m, amax)
    F = np.zeros((amax, head.shape[1]))
    F[:M] = head[:M]
    for a0 in range(M + 1, amax + 1, block):
        a1 = min(a0 + block, amax + 1)
        B = _daughter_rows(np.arange(a0, a1), a1 - 2, code, c, sigma)
        if identity_head:
            R = B[:, :M].copy()
            if a0 - 1 > M:
                R += B[:, M : a0 - 1] @ F[M : a0 - 1]
        else:
            R = B[:, : a0 - 1] @ F[: a0 - 1]
        for i, a in enumerate(range(a0, a1)):
            if a > a0:
                R[i] += B[i, a0 - 1 : a - 1] @ F[a0 - 1 : a - 1]
            F[a - 1] = R[i]
    return F


def cascade_table(amax, m, rule, *, zeta=None, sigma=0.2, prefactor="volume", compact=False):
    """Expected fragments after the full cascade, T[a-1, k-1] = E_m(a, k), for all a <= amax.

    E_m(a, k) = delta_ak for a <= m, else sum_j b(j | a) E_m(j, k)
    (docs/physics.md#cascade-and-placement): every piece larger than m breaks again at the
    same shear. Only k <= m can be nonzero, so
    compact=True returns the (amax, min(m, amax)) block holding every nonzero entry; the
    default returns the full (amax, amax) array. Cost O(amax^2 m) flops in BLAS products.
    The uniform rule has E_m(a, k) = 2a / (m (m + 1)) for every k <= m < a (so a mean of
    2a / (m + 1) fragments), a check the tests use.
    """
    amax, m = check_size(amax, "amax"), check_size(m, "m")
    code, c, sigma = _law(rule, zeta, sigma, prefactor)
    M = min(m, amax)
    T = _solve_cascade(amax, m, np.eye(M), code, c, sigma, identity_head=True)
    if compact:
        return T
    full = np.zeros((amax, amax))
    full[:, :M] = T
    return full


def cascade_counts(a, m, rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """E_m(a, k) for k = 1..a, indexed k - 1: expected fragments of size k from the cascade."""
    a = check_size(a)
    T = cascade_table(a, m, rule, zeta=zeta, sigma=sigma, prefactor=prefactor, compact=True)
    out = np.zeros(a)
    out[: T.shape[1]] = T[a - 1]
    return out


def mean_fragments_per_event(a, m, rule, *, zeta=None, sigma=0.2, prefactor="volume"):
    """Mean number of fragments of one break-up event, sum_k E_m(a, k); 1 if a <= m.

    a may be an integer or an array of integers (one table up to max(a) serves them all);
    cost O(max(a)^2).
    """
    m = check_size(m, "m")
    arr = np.asarray(a)
    amax = check_size(int(arr.max()), "a")
    _check_sizes(arr, lo=1)
    code, c, sigma = _law(rule, zeta, sigma, prefactor)
    mean = _solve_cascade(amax, m, np.ones((min(m, amax), 1)), code, c, sigma)[:, 0]
    out = mean[arr.astype(np.int64) - 1]
    return out if out.ndim else float(out)


def _fragments_row(Q, lo, hi, a, p, nmax, tol):
    """Row a of Q[j-1, n-1] = P(N = n | j): N(a) = N(j) + N(a - j), j ~ P(. | a) = p.

    The row's support [lo, hi] is trimmed at both ends to entries >= tol * (row maximum).
    """
    row = Q[a - 1]
    for j in range(1, a // 2 + 1):
        k = a - j
        w = p[j - 1] + p[k - 1] if j != k else p[j - 1]
        if w == 0.0:
            continue
        for n1 in range(lo[j - 1], hi[j - 1] + 1):
            q1 = w * Q[j - 1, n1 - 1]
            if q1 == 0.0:
                continue
            top = min(hi[k - 1], nmax - n1)
            for n2 in range(lo[k - 1], top + 1):
                row[n1 + n2 - 1] += q1 * Q[k - 1, n2 - 1]
    cut = tol * row.max()
    first, last = nmax + 1, nmax
    for n in range(1, nmax + 1):
        if row[n - 1] >= cut and row[n - 1] > 0.0:
            if first > nmax:
                first = n
            last = n
    row[: first - 1] = 0.0
    row[last:] = 0.0
    lo[a - 1] = first
    hi[a - 1] = last


@functools.lru_cache(maxsize=1)
def _fragments_row_compiled():
    """`_fragments_row` compiled on first use (so importing the laws does not load Numba)."""
    from compare.base.jit import jit

    return jit(_fragments_row)


def fragments_per_event_table(amax, m, rule, *, nmax=None, tol=1e-16, zeta=None, sigma=0.2,
                              prefactor="volume"):
    """Q[a-1, n-1] = P(N = n | a): fragments of one event, n = 1..nmax, for all a <= amax.

    N = 1 for a <= m, else N(a) = N(j) + N(a - j) with j ~ P(. | a), the pieces independent.
    nmax defaults to amax (N <= a always). Truncating at nmax is exact for n <= nmax. With
    tol > 0 each row's tails below tol times its largest entry are dropped before the row is
    used further, which bounds the cost for large a (about a^2 times the squared spread of N);
    the default 1e-16 drops only entries below double precision of the mode (tol = 0 keeps
    every representable probability, at up to 50 times the cost for a ~ 1000). The mass not
    listed (N > nmax, or dropped) is 1 - Q[a-1].sum().
    """
    amax, m = check_size(amax, "amax"), check_size(m, "m")
    nmax = amax if nmax is None else check_size(nmax, "nmax")
    tol = float(tol)
    if not 0.0 <= tol < 1.0:
        raise ValueError(f"tol = {tol!r} is out of range: must be in [0, 1)")
    code, c, sigma = _law(rule, zeta, sigma, prefactor)
    Q = np.zeros((amax, nmax))
    Q[: min(m, amax), 0] = 1.0
    lo = np.ones(amax, dtype=np.int64)
    hi = np.ones(amax, dtype=np.int64)
    # every fragment has at most m primaries, so N >= a / m: beyond a = nmax m no count
    # is listed, and those rows (zero) feed no row listed either
    for a in range(m + 1, min(amax, nmax * m) + 1):
        p = _pmf_values(a, np.arange(1, a), code, c, sigma)
        _fragments_row_compiled()(Q, lo, hi, a, p, nmax, tol)
    return Q


def fragments_per_event_pmf(a, m, rule, *, nmax=None, tol=1e-16, zeta=None, sigma=0.2,
                            prefactor="volume"):
    """P(N = n) for n = 1..min(a, nmax), indexed n - 1: fragments of one event at threshold m.

    Exact for every n listed (to tol times the largest entry); the mass not listed is
    1 - sum, zero (to round-off) when nmax >= a. See `fragments_per_event_table` for tol.
    """
    a = check_size(a)
    nmax = a if nmax is None else min(a, check_size(nmax, "nmax"))
    return fragments_per_event_table(a, m, rule, nmax=nmax, tol=tol, zeta=zeta, sigma=sigma,
                                     prefactor=prefactor)[a - 1]


def fragments_per_event_mixture(a, ms, weights, rule, *, nmax=None, tol=1e-16, zeta=None,
                                sigma=0.2, prefactor="volume"):
    """P(N = n) of events of size a averaged over thresholds ms with weights (normalised).

    At a shear law, ms are m*(S) on a quadrature of S and weights the probability of each S
    among break-up events (S > S_crit(a), i.e. m < a); thresholds m >= a give N = 1.
    """
    a = check_size(a)
    ms = np.atleast_1d(np.asarray(ms))
    w = np.atleast_1d(np.asarray(weights, dtype=float))
    if ms.shape != w.shape or np.any(w < 0) or not w.sum() > 0:
        raise ValueError("weights must be non-negative, not all zero, one per threshold in ms")
    w = w / w.sum()
    nmax = a if nmax is None else min(a, check_size(nmax, "nmax"))
    out = np.zeros(nmax)
    for m in np.unique(ms):
        out += w[ms == m].sum() * fragments_per_event_pmf(
            a, int(m), rule, nmax=nmax, tol=tol, zeta=zeta, sigma=sigma, prefactor=prefactor)
    return out
