"""Positive mixtures of chi laws, S = sqrt(beta X) with X ~ sum_j w_j chi^2_{k0 + 2 j}, and
Ruben's series that writes a quadratic form sum_i mu_i Z_i^2 of standard normals as one.

The law of the shear rate (`compare.physics.shear.ShearLaw`) and its collision-weighted
version are such mixtures; their cdf, sf and pdf sum positive terms only, which keeps full
relative accuracy in both tails.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import special, stats

__all__ = ["ChiMixture", "group_eigenvalues", "ruben_weights", "group_law"]


_RUBEN_TAIL = 1e-70     # weight left beyond the stored Ruben terms (majorant bound)
_RUBEN_MAX_TERMS = 50_000
_SERIES_RTOL = 1e-15    # per-point stopping rule of the mixture sums
_BLOCK = 32


class ChiMixture:
    """S = sqrt(beta X) with X ~ sum_j w_j chi^2_{k0 + 2 j}: a positive mixture of chi laws.

    Both the law of S (Ruben's series) and its collision-weighted version have this form.
    pdf, cdf and sf sum positive terms only and stop per point once the weight left over can
    change the result by less than 1e-15 relatively, so they keep full relative accuracy in
    both tails (down to values ~1e-45 of sf; below, the stored series is exhausted and the
    error is at most ~1e-70 absolute). Vectorised over s.
    """

    def __init__(self, beta: float, k0: float, weights, tail_beyond: float = 0.0):
        w = np.asarray(weights, dtype=float)
        self.beta = float(beta)
        self.k0 = float(k0)
        self.weights = w
        self.weights.setflags(write=False)
        self.dof = self.k0 + 2.0 * np.arange(w.size)
        # tail[J] = weight of the terms j > J (exact suffix sums + bound beyond the store)
        suffix = np.cumsum(w[::-1])[::-1]
        self._tail = np.append(suffix[1:], 0.0) + tail_beyond
        self._mean = None

    # ----- moments
    def moment(self, p: float) -> float:
        """E[S^p] = sum_j w_j (2 beta)^(p/2) Gamma((k_j + p)/2) / Gamma(k_j / 2)."""
        k = self.dof
        logm = special.gammaln((k + p) / 2.0) - special.gammaln(k / 2.0)
        return float((2.0 * self.beta) ** (p / 2.0) * np.sum(self.weights * np.exp(logm)))

    @property
    def mean(self) -> float:
        if self._mean is None:
            self._mean = self.moment(1.0)
        return self._mean

    @property
    def mean_square(self) -> float:
        return self.moment(2.0)

    @property
    def rms(self) -> float:
        return math.sqrt(self.mean_square)

    @property
    def std(self) -> float:
        return math.sqrt(max(self.mean_square - self.mean**2, 0.0))

    # ----- distribution
    def _series(self, s, kind: str):
        s = np.asarray(s, dtype=float)
        flat = s.reshape(-1)
        out = np.zeros(flat.shape)
        pos = flat > 0
        y = flat[pos] ** 2 / (2.0 * self.beta)           # X / 2 in gamma units
        acc = np.zeros(y.shape)
        active = np.arange(y.size)
        nterm = self.weights.size
        for j0 in range(0, nterm, _BLOCK):
            if active.size == 0:
                break
            j = np.arange(j0, min(j0 + _BLOCK, nterm))
            a = self.dof[j] / 2.0                            # gamma shapes
            ya = y[active][:, None]
            if kind == "cdf":
                t = special.gammainc(a[None], ya)
            elif kind == "sf":
                t = special.gammaincc(a[None], ya)
            else:                                            # gamma density at y
                with np.errstate(divide="ignore"):
                    t = np.exp((a[None] - 1.0) * np.log(ya) - ya - special.gammaln(a)[None])
            acc[active] += (t * self.weights[j][None]).sum(1)
            left = self._tail[j[-1]]
            if kind == "cdf":                                # cdf terms decrease with j
                bound = left * special.gammainc(a[-1] + 1.0, y[active])
            else:                                            # sf terms <= 1, densities <= 1
                bound = np.full(active.size, left)
            active = active[bound > _SERIES_RTOL * acc[active]]
        if kind == "pdf":
            # S^2 = 2 beta Y, Y ~ Gamma(k/2) with density g: f_S(s) = (s / beta) g(y)
            acc = acc * flat[pos] / self.beta
        out[pos] = acc
        if kind == "sf":
            out[~pos] = 1.0
        elif kind == "pdf" and self.k0 == 1.0:
            out[flat == 0] = self.weights[0] * math.sqrt(2.0 / (math.pi * self.beta))
        return out.reshape(s.shape) if s.ndim else float(out[0])

    def cdf(self, s):
        """P(S <= s)."""
        return self._series(s, "cdf")

    def sf(self, s):
        """P(S > s), computed directly (not 1 - cdf)."""
        return self._series(s, "sf")

    def pdf(self, s):
        """Density of S."""
        return self._series(s, "pdf")

    def logsf(self, s):
        with np.errstate(divide="ignore"):
            return np.log(self.sf(s))

    def quantile(self, p):
        """Inverse cdf (cdf for p <= 1/2, sf for p > 1/2), relative accuracy ~1e-13."""
        p = np.asarray(p, dtype=float)
        if np.any((p < 0) | (p > 1)):
            raise ValueError("quantile: p must lie in [0, 1]")
        return self._invert(p, upper=p > 0.5, target=np.where(p > 0.5, 1.0 - p, p))

    def isf(self, q):
        """Inverse sf: the s with P(S > s) = q, accurate for q down to ~1e-45."""
        q = np.asarray(q, dtype=float)
        if np.any((q < 0) | (q > 1)):
            raise ValueError("isf: q must lie in [0, 1]")
        return self._invert(1.0 - q, upper=q < 0.5, target=np.where(q < 0.5, q, 1.0 - q))

    def _invert(self, p, upper, target):
        shape = p.shape
        upper, target = np.broadcast_to(upper, shape).reshape(-1), target.reshape(-1)
        res = np.full(target.shape, np.nan)
        res[target == 0] = np.where(upper[target == 0], np.inf, 0.0)
        ok = target > 0
        if np.any(ok):
            res[ok] = self._newton(target[ok], upper[ok])
        return res.reshape(shape) if shape else float(res[0])

    def _newton(self, target, upper):
        """Safeguarded Newton on log F(s) = log target (F = cdf, or sf where upper)."""
        def F(x, up):
            out = np.empty(x.shape)
            out[up] = self.sf(x[up])
            out[~up] = self.cdf(x[~up])
            return out

        lo = np.zeros(target.shape)
        hi = np.full(target.shape, 4.0 * self.rms)
        for _ in range(200):           # bracket: grow hi until F(hi) passes the target
            Fh = F(hi, upper)
            grow = np.where(upper, Fh > target, Fh < target)
            if not grow.any():
                break
            lo = np.where(grow, hi, lo)
            hi = np.where(grow, 2.0 * hi, hi)
        x = 0.5 * (lo + hi)
        logt = np.log(target)
        active = np.arange(target.size)
        for _ in range(100):
            xa, up = x[active], upper[active]
            Fa = F(xa, up)
            with np.errstate(divide="ignore", invalid="ignore"):
                g = np.where(up, -1.0, 1.0) * (np.log(Fa) - logt[active])   # increasing in x
                step = g * Fa / self.pdf(xa)          # g' = f / F in both cases
            hi[active] = np.where(g > 0, xa, hi[active])
            lo[active] = np.where(g <= 0, xa, lo[active])
            xn = xa - step
            bad = ~np.isfinite(xn) | (xn <= lo[active]) | (xn >= hi[active])
            xn = np.where(bad, 0.5 * (lo[active] + hi[active]), xn)
            x[active] = xn
            active = active[np.abs(xn - xa) > 1e-14 * np.abs(xn)]
            if active.size == 0:
                break
        return x

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n independent draws: component j with probability w_j, then sqrt(beta chi^2_{k_j})."""
        w = self.weights / self.weights.sum()
        j = rng.choice(w.size, size=n, p=w)
        return np.sqrt(self.beta * rng.chisquare(self.dof[j]))


def group_eigenvalues(mu, rtol=1e-8):
    """Distinct eigenvalues with multiplicities, ascending: [(mu_g, m_g)]."""
    mu = np.sort(np.asarray(mu, dtype=float))
    groups = []
    for v in mu:
        if groups and abs(v - groups[-1][0]) <= rtol * max(v, groups[-1][0]):
            m = groups[-1][1] + 1
            groups[-1] = ((groups[-1][0] * groups[-1][1] + v) / m, m)
        else:
            groups.append((float(v), 1))
    return groups


def ruben_weights(groups):
    """Ruben's series: sum_g mu_g chi^2_{m_g} = beta chi^2_{n + 2J}, J with weights c_j >= 0.

    beta = min mu; gamma_g = 1 - beta / mu_g; sum_j c_j z^j = prod_g ((1 - gamma_g) /
    (1 - gamma_g z))^(m_g / 2). Returns (beta, n, c, bound on the weight beyond c).
    """
    beta = min(mu for mu, _ in groups)
    n = sum(m for _, m in groups)
    gam = [(1.0 - beta / mu, m) for mu, m in groups]
    gmax = max(g for g, _ in gam)
    logK = sum(0.5 * m * math.log1p(-g) for g, m in gam)
    if gmax <= 0.0:
        return beta, n, np.array([1.0]), 0.0
    # coefficientwise majorant: prod (1 - g z)^(-m/2) <= (1 - gmax z)^(-n/2)
    pref = math.exp(logK - 0.5 * n * math.log1p(-gmax))
    J = int(stats.nbinom.isf(_RUBEN_TAIL / pref, 0.5 * n, 1.0 - gmax)) + 8
    if J > _RUBEN_MAX_TERMS:
        raise ValueError(f"eigenvalue ratio {1.0 / (1.0 - gmax):.3g} of the strain covariance "
                         f"is too large for Ruben's series ({J} terms)")
    j = np.arange(1, J + 1)
    c = np.zeros(J + 1)
    c[0] = 1.0
    for g, m in gam:
        if g <= 0.0:
            continue
        e = np.concatenate([[1.0], np.cumprod(g * (j - 1 + 0.5 * m) / j)])
        c = np.convolve(c, e)[: J + 1]
    c *= math.exp(logK)
    beyond = pref * float(stats.nbinom.sf(J, 0.5 * n, 1.0 - gmax))
    return beta, n, c, beyond


@functools.lru_cache(maxsize=64)
def group_law(groups) -> ChiMixture:
    """The law of S for eigenvalue groups ((mu, m), ...)."""
    return ChiMixture(*ruben_weights(list(groups)))
