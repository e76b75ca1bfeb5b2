"""The shear rate S of the synthetic flow: mode set, strain covariance, law of S
(docs/physics.md#flow).

Paper Eqs. 18, 20-22. Units are dimensionless: lengths in l_f, times in the scene's time unit
(tau_f = 1 in the shipped scenes).

Conventions shared with the particle engine:

* wave vectors k in Z^3 \\ {0} with |k|^2 <= kmax2, one of each +/-k pair (the one whose first
  nonzero component is positive), sorted by |k|^2 and then lexicographically;
* u(x, t) = sum_k 2 Re(u_k(t) exp(i kappa.x)), kappa = 2 pi k / L, u_k = P(k) v_k with
  P = I - k k^T / |k|^2; each complex component of v_k is a stationary OU process with
  E|v_{k,c}|^2 = E(|k|) (real and imaginary parts each of variance E/2) and autocorrelation
  exp(-|t| / tau_f);
* E(k) = C (2 pi k / L)^3 exp(-beta 2 pi k / L) (Eq. 22 with l_f = 1), C fixed so that the
  ensemble mean of S = sqrt(2 S_ij S_ij) (Eq. 18) equals `flow.mean_shear`.

The strain tensor at a point is a linear function of the Gaussian amplitudes, so it is exactly
Gaussian with the covariance `strain_covariance` computes in closed form (the one place it is
computed). Then S^2 = sum_i mu_i Z_i^2 with mu_i the eigenvalues of that covariance in the
metric 2 S_ij S_ij: a generalised chi distribution, chi_5 only for an isotropic flow. Its
cdf, sf and pdf are evaluated with Ruben's series (a mixture of scaled chi-square laws with
positive weights), which keeps full relative accuracy in both tails. At a fixed point the
strain is a vector OU process with component correlation rho(t) = exp(-|t| / tau_f); the
threshold-crossing probability of the time-sampled S (closure F3,
docs/meanfield.md#f3-crossing) and the correlation times of S follow from it without Monte Carlo.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

__all__ = [
    "mode_set",
    "spectrum",
    "FlowModes",
    "flow_modes",
    "modes_from_parameters",
    "project",
    "random_amplitudes",
    "ou_coefficients",
    "strain_from_modes",
    "strain_covariance",
    "isotropic_strain_covariance",
    "velocity_covariance",
    "ChiMixture",
    "ShearLaw",
    "shear_law_from_covariance",
    "spectrum_constant",
    "shear_law",
    "crossing_probability",
    "crossing_coefficient",
    "shear_autocorrelation",
    "shear_correlation_time",
    "exceedance_correlation_time",
]

_SQRT_2PI = math.sqrt(2.0 * math.pi)


# --------------------------------------------------------------------------- mode set, Eq. 20-22
def mode_set(kmax2: int) -> np.ndarray:
    """Wave vectors k in Z^3 \\ {0}, |k|^2 <= kmax2, one of each +/-k pair: [M, 3] int64.

    The stored member of a pair is the one whose first nonzero component is positive; rows are
    sorted by |k|^2, then lexicographically by (k_x, k_y, k_z).
    """
    kmax2 = int(kmax2)
    if kmax2 < 1:
        raise ValueError(f"kmax2 = {kmax2} is out of range: must be an integer >= 1")
    r = math.isqrt(kmax2)
    axis = np.arange(-r, r + 1)
    k = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    k2 = (k * k).sum(1)
    first = np.where(k[:, 0] != 0, k[:, 0], np.where(k[:, 1] != 0, k[:, 1], k[:, 2]))
    k, k2 = k[(k2 > 0) & (k2 <= kmax2) & (first > 0)], k2[(k2 > 0) & (k2 <= kmax2) & (first > 0)]
    order = np.lexsort((k[:, 2], k[:, 1], k[:, 0], k2))
    return np.ascontiguousarray(k[order].astype(np.int64))


def spectrum(kmag, L, beta, C=1.0):
    """Eq. 22 with l_f = 1: E(k) = C (2 pi k / L)^3 exp(-beta 2 pi k / L), k = |k| on Z^3."""
    x = 2.0 * np.pi * np.asarray(kmag, dtype=float) / L
    return C * x**3 * np.exp(-beta * x)


@dataclass(frozen=True)
class FlowModes:
    """The mode set with its normalised spectrum: everything the particle engine needs.

    k [M, 3] int64 wave vectors; kappa [M, 3] = 2 pi k / L; E [M] = E(|k|) including C, the
    stationary E|v_{k,c}|^2 of each complex component; sigma [M] = sqrt(E / tau_f), the OU
    noise amplitude in dv = -v / tau_f dt + sigma dW.
    """

    k: np.ndarray
    E: np.ndarray
    sigma: np.ndarray
    C: float
    L: float
    tau_f: float
    beta: float

    @property
    def kappa(self) -> np.ndarray:
        return 2.0 * np.pi * self.k / self.L

    @property
    def M(self) -> int:
        return int(self.k.shape[0])


def modes_from_parameters(kmax2: int, L: float, beta: float, tau_f: float = 1.0,
                          C: float = 1.0) -> FlowModes:
    """FlowModes from plain parameters (C given, not normalised)."""
    k = mode_set(kmax2)
    E = spectrum(np.sqrt((k * k).sum(1)), L, beta, C)
    for a in (k, E):
        a.setflags(write=False)
    sigma = np.sqrt(E / tau_f)
    sigma.setflags(write=False)
    return FlowModes(k=k, E=E, sigma=sigma, C=float(C), L=float(L), tau_f=float(tau_f),
                     beta=float(beta))


def flow_modes(scene) -> FlowModes:
    """The scene's mode set with C = `spectrum_constant(scene)`, so that <S> = flow.mean_shear."""
    f = scene.flow
    return modes_from_parameters(f.kmax2, f.L, f.beta, f.tau_f, spectrum_constant(scene))


def project(k, v) -> np.ndarray:
    """u_k = (I - k k^T / |k|^2) v_k for v [..., M, 3] (complex or real)."""
    k = np.asarray(k, dtype=float)
    kk = k / np.sqrt((k * k).sum(-1, keepdims=True))
    v = np.asarray(v)
    return v - kk * (v * kk).sum(-1, keepdims=True)


def random_amplitudes(modes: FlowModes, rng: np.random.Generator, size=()) -> np.ndarray:
    """Projected amplitudes u_k drawn from the stationary law: complex [*size, M, 3].

    Each complex component of v_k has independent real and imaginary parts of variance E/2.
    """
    size = (size,) if np.isscalar(size) else tuple(size)
    shape = size + (modes.M, 3)
    scale = np.sqrt(modes.E / 2.0)[:, None]
    v = scale * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
    return project(modes.k, v)


def ou_coefficients(modes: FlowModes, h: float):
    """Exact OU update over a step h: v <- decay v + noise (xi_r + i xi_i), xi standard normal.

    Returns (decay, noise[M]) with decay = exp(-h / tau_f) and
    noise = sigma sqrt(tau_f (1 - exp(-2 h / tau_f)) / 2) (docs/numerics.md#flow-evaluation).
    """
    decay = math.exp(-h / modes.tau_f)
    noise = modes.sigma * math.sqrt(modes.tau_f * -math.expm1(-2.0 * h / modes.tau_f) / 2.0)
    return decay, noise


def strain_from_modes(k, u_hat, L, x):
    """Velocity and velocity gradient of u(x) = sum_k 2 Re(u_k exp(i 2 pi k.x / L)).

    k [M, 3]; u_hat [M, 3] complex amplitudes shared by all points, or [N, M, 3] one set per
    point; x [N, 3]. Returns u [N, 3] and grad [N, 3, 3] with grad[n, i, j] = du_i/dx_j.
    Plain numpy (one exponential per mode and point); the engine has its own fast version.
    """
    kappa = 2.0 * np.pi * np.asarray(k, dtype=float) / L
    x = np.atleast_2d(np.asarray(x, dtype=float))
    phase = np.exp(1j * (x @ kappa.T))                       # [N, M]
    u_hat = np.asarray(u_hat)
    if u_hat.ndim == 2:
        w = phase[:, :, None] * u_hat[None]                  # [N, M, 3]
    else:
        w = phase[:, :, None] * u_hat
    u = 2.0 * w.real.sum(1)
    # d/dx_j of 2 Re(u_i e^{i kappa.x}) = 2 Re(i kappa_j w_i) = -2 kappa_j Im(w_i)
    grad = -2.0 * np.einsum("nmi,mj->nij", w.imag, kappa)
    return u, grad


# --------------------------------------------------------------------------- covariance
def strain_covariance(k, E, L) -> np.ndarray:
    """Exact Cov(S_ij, S_lm) at a point, [3, 3, 3, 3], for the modes k [M, 3] with E [M].

    Per mode, A = grad u has Cov(A_ij, A_lm) = 2 E(k) kappa_j kappa_m P_il(k) (the phase
    exp(i kappa.x) leaves the circular law of u_k unchanged); S = (A + A^T) / 2. This is the
    single source of C, <S>, S_rms, the law of S and its isotropy.
    """
    k = np.asarray(k, dtype=float).reshape(-1, 3)
    E = np.asarray(E, dtype=float).reshape(-1)
    kappa = 2.0 * np.pi * k / L
    k2 = (k * k).sum(1)
    P = np.eye(3)[None] - k[:, :, None] * k[:, None, :] / k2[:, None, None]
    A = 2.0 * np.einsum("n,nj,nm,nil->ijlm", E, kappa, kappa, P)
    return 0.25 * (A + A.transpose(1, 0, 2, 3) + A.transpose(0, 1, 3, 2)
                   + A.transpose(1, 0, 3, 2))


def isotropic_strain_covariance(mean_square: float) -> np.ndarray:
    """Isotropic traceless strain covariance with <S^2> = mean_square, [3, 3, 3, 3].

    Cov(S_ij, S_lm) = a (d_il d_jm + d_im d_jl - 2/3 d_ij d_lm), a = <S^2> / 20; then
    <S_xx^2> / <S_xy^2> = 4/3 and S is sqrt(4 a) times a chi_5 variable.
    """
    d = np.eye(3)
    a = mean_square / 20.0
    return a * (np.einsum("il,jm->ijlm", d, d) + np.einsum("im,jl->ijlm", d, d)
                - (2.0 / 3.0) * np.einsum("ij,lm->ijlm", d, d))


def velocity_covariance(k, E) -> np.ndarray:
    """Cov(u_i, u_l) at a point, [3, 3]: sum over modes of 2 E(k) P_il(k)."""
    k = np.asarray(k, dtype=float).reshape(-1, 3)
    P = np.eye(3)[None] - k[:, :, None] * k[:, None, :] / (k * k).sum(1)[:, None, None]
    return 2.0 * np.einsum("n,nil->il", np.asarray(E, dtype=float), P)


# Orthonormal basis of symmetric 3x3 matrices (Frobenius): y_a = B_a : S gives S_ij S_ij = |y|^2.
_BASIS = np.zeros((6, 3, 3))
for _a, (_i, _j) in enumerate([(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]):
    _BASIS[_a, _i, _j] = _BASIS[_a, _j, _i] = 1.0 if _i == _j else 1.0 / math.sqrt(2.0)


def _mandel(cov4: np.ndarray) -> np.ndarray:
    return np.einsum("aij,ijlm,blm->ab", _BASIS, cov4, _BASIS)


def _from_mandel(cov6: np.ndarray) -> np.ndarray:
    return np.einsum("aij,ab,blm->ijlm", _BASIS, cov6, _BASIS)


# --------------------------------------------------------------------------- chi mixtures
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


def _group(mu, rtol=1e-8):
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


def _ruben_weights(groups):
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


# --------------------------------------------------------------------------- the law of S
class ShearLaw(ChiMixture):
    """Law of S = sqrt(2 S_ij S_ij) for a Gaussian strain of covariance `strain_covariance`.

    Attributes: strain_covariance [3, 3, 3, 3]; strain_covariance6 [6, 6] (orthonormal basis
    xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy, so S_ij S_ij = |y|^2); eigenvalues mu (nonzero
    ones, ascending) with S^2 = sum mu_i Z_i^2; groups [(mu_g, multiplicity)]; mean (Laplace
    identity, relative accuracy ~1e-14); mean_square = sum mu; rms; isotropy_ratio
    <S_xx^2> / <S_xy^2> (averaged over axes; 4/3 when isotropic); collision_weighted.
    """

    def __init__(self, cov4: np.ndarray):
        cov4 = np.array(cov4, dtype=float)
        cov6 = _mandel(cov4)
        lam, vec = np.linalg.eigh(0.5 * (cov6 + cov6.T))
        if lam.max() <= 0 or lam.min() < -1e-10 * lam.max():
            raise ValueError("strain covariance is not positive semi-definite and nonzero")
        keep = lam > 1e-12 * lam.max()
        self.strain_covariance = cov4
        self.strain_covariance6 = cov6
        self._factor = vec[:, keep] * np.sqrt(lam[keep])     # y = factor @ z
        self.eigenvalues = np.sort(2.0 * lam[keep])
        self.groups = _group(self.eigenvalues)
        beta, n, c, beyond = _ruben_weights(self.groups)
        super().__init__(beta, n, c, beyond)
        self._mean = _mean_sqrt_quadratic(self.eigenvalues)
        diag = np.mean([cov4[i, i, i, i] for i in range(3)])
        off = np.mean([cov4[i, j, i, j] for i, j in ((0, 1), (0, 2), (1, 2))])
        self.isotropy_ratio = float(diag / off) if off > 0 else math.inf

    @property
    def mean_square(self) -> float:
        return float(self.eigenvalues.sum())

    @functools.cached_property
    def collision_weighted(self) -> ChiMixture:
        """Law of S at shear-driven collisions, density s f(s) / <S>: a chi mixture with one
        more degree of freedom per term; its mean is <S^2>/<S>."""
        k = self.dof
        m1 = math.sqrt(2.0 * self.beta) * np.exp(special.gammaln((k + 1) / 2.0)
                                                 - special.gammaln(k / 2.0))
        w = self.weights * m1 / self.mean
        beyond = self._tail[-1] * m1[-1] * 2.0 / self.mean
        return ChiMixture(self.beta, self.k0 + 1.0, w, beyond)

    def sample_strain(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n independent strain tensors S_ij [n, 3, 3] from the exact Gaussian law."""
        z = rng.standard_normal((n, self._factor.shape[1]))
        y = z @ self._factor.T
        return np.einsum("na,aij->nij", y, _BASIS)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n independent draws of S, exactly: S = sqrt(sum mu_i Z_i^2), Z standard normal."""
        z = rng.standard_normal((n, self.eigenvalues.size))
        return np.sqrt((z * z) @ self.eigenvalues)


def _mean_sqrt_quadratic(mu) -> float:
    """E[sqrt(sum mu_i Z_i^2)] = (1 / (2 sqrt(pi))) int_0^inf (1 - L(t)) t^(-3/2) dt.

    L(t) = prod (1 + 2 mu_i t)^(-1/2) is the Laplace transform of S^2. With t = e^y / sum mu
    the integrand (1 - L) e^(-y/2) is analytic in |Im y| < pi and decays like e^(-|y|/2), so
    the trapezoid rule (step 0.05 on [-90, 60]) is exact to ~1e-15 relatively.
    """
    mu = np.asarray(mu, dtype=float)
    scale = float(mu.sum())
    y = np.arange(-90.0, 60.0 + 0.025, 0.05)
    t = np.exp(y) / scale
    one_minus_L = -np.expm1(-0.5 * np.log1p(2.0 * mu[None, :] * t[:, None]).sum(1))
    val = 0.05 * np.sum(one_minus_L * np.exp(-0.5 * y))
    return float(val * math.sqrt(scale) / (2.0 * math.sqrt(math.pi)))


def shear_law_from_covariance(cov) -> ShearLaw:
    """ShearLaw from a strain covariance: [3, 3, 3, 3] Cov(S_ij, S_lm), or [6, 6] in the
    orthonormal basis of `ShearLaw.strain_covariance6`."""
    cov = np.asarray(cov, dtype=float)
    if cov.shape == (6, 6):
        cov = _from_mandel(cov)
    if cov.shape != (3, 3, 3, 3):
        raise ValueError(f"strain covariance has shape {cov.shape}: must be (3,3,3,3) or (6,6)")
    return ShearLaw(cov)


@functools.lru_cache(maxsize=64)
def _unit_law(kmax2: int, L: float, beta: float) -> ShearLaw:
    k = mode_set(kmax2)
    return ShearLaw(strain_covariance(k, spectrum(np.sqrt((k * k).sum(1)), L, beta), L))


def spectrum_constant(scene) -> float:
    """C of Eq. 22 such that the ensemble mean of S equals flow.mean_shear (S scales as
    sqrt(C))."""
    f = scene.flow
    return (f.mean_shear / _unit_law(f.kmax2, f.L, f.beta).mean) ** 2


@functools.lru_cache(maxsize=64)
def _scene_law(kmax2: int, L: float, beta: float, mean_shear: float) -> ShearLaw:
    C = (mean_shear / _unit_law(kmax2, L, beta).mean) ** 2
    k = mode_set(kmax2)
    return ShearLaw(strain_covariance(k, spectrum(np.sqrt((k * k).sum(1)), L, beta, C), L))


def shear_law(scene) -> ShearLaw:
    """The law of S for the scene's normalised flow (cached by kmax2, L, beta, mean_shear)."""
    f = scene.flow
    return _scene_law(int(f.kmax2), float(f.L), float(f.beta), float(f.mean_shear))


# --------------------------------------------------------------------------- time statistics
def _lag_parameter(rho):
    rho = float(rho)
    if not 0.0 <= rho <= 1.0:
        raise ValueError(f"rho = {rho!r} is out of range: must be in [0, 1]")
    return rho, (1.0 - rho) * (1.0 + rho)


def crossing_probability(law: ShearLaw, s_c, rho: float):
    """P(S_n <= s_c < S_{n+1}) for the strain sampled at lag h, rho = exp(-h / tau_f).

    The pair is (X, rho X + sqrt(1 - rho^2) Y), X, Y independent copies of the strain.
    Exact limits: rho = 0 gives cdf(s_c) sf(s_c); rho = 1 gives 0; as rho -> 1 it equals
    `crossing_coefficient(law, s_c) * sqrt(1 - rho^2) * (1 + O(1 - rho^2))`, so the rate
    crossing_probability / h grows like h^(-1/2) (sqrt(1 - rho^2) ~ sqrt(2 h / tau_f)).

    Deterministic, vectorised over s_c. Within an eigenvalue group of multiplicity m the
    squared radius is a squared Bessel (CIR) process, so:
      one group (isotropic, or the |k| = 1 shell): Kibble's bivariate gamma series, a sum of
        positive terms, exact to ~1e-12 relatively (for 1 - rho^2 < ~c / (2e6 mu) the group
        is split in two and treated as below);
      two groups (every cubic mode set): the time-1 radii (r_1, r_2) are integrated by Gauss
        rules graded toward the boundary S = s_c, the time-2 radius of group 1 by Gauss rules
        against its noncentral chi density, and group 2 in closed form (noncentral chi_3);
        relative accuracy ~1e-7 (tested against the exact series and a 2D Kibble sum).
    More than two distinct eigenvalues are not supported.
    """
    rho, s2 = _lag_parameter(rho)
    s_c = np.asarray(s_c, dtype=float)
    flat = s_c.reshape(-1)
    out = np.zeros(flat.shape)
    if s2 > 0:
        groups = law.groups
        for i, sc in enumerate(flat):
            if sc <= 0:
                continue
            c = sc * sc
            if len(groups) == 1:
                mu, m = groups[0]
                if c / (2.0 * mu * s2) <= _KIBBLE_MAX_SHAPE or m == 1:
                    out[i] = _crossing_one_group(c, rho, s2, mu, m)
                else:     # gamma functions of huge shape lose accuracy: split the group
                    m2 = 3 if m >= 4 else 1
                    out[i] = _crossing_two_groups(c, rho, s2, [(mu, m - m2), (mu, m2)])
            elif len(groups) == 2:
                out[i] = _crossing_two_groups(c, rho, s2, groups)
            else:
                raise ValueError(f"crossing_probability supports strain covariances with "
                                 f"at most two distinct eigenvalues (every cubic mode set "
                                 f"has at most two); this one has {len(groups)}")
    return out.reshape(s_c.shape) if s_c.ndim else float(out[0])


@functools.lru_cache(maxsize=64)
def _group_law(groups) -> ChiMixture:
    """The law of S for eigenvalue groups ((mu, m), ...)."""
    return ChiMixture(*_ruben_weights(list(groups)))


_KIBBLE_MAX_SHAPE = 1e6   # beyond, scipy's regularised gamma loses ~1e-7 relatively


def _crossing_one_group(c, rho, s2, mu, m):
    """Kibble: given K ~ NB(m/2, rho^2), Q and Q' are independent mu s^2 chi^2_{m + 2K}."""
    y = c / (2.0 * mu * s2)
    # T (1 - T) confines K to y +/- O(sqrt y); below, the weights grow at most like
    # exp(s^2 (y - K)), which shifts the lower end by O(s^2 y) = O(c / mu)
    k_lo = max(0, int(y - 40.0 * math.sqrt(y) - 4.0 * c / (2.0 * mu) - 60.0))
    k_hi = int(y + 40.0 * math.sqrt(y) + 60.0)
    # the summand is analytic in K and varies on the scale sqrt(y): for large y a lattice
    # of step sqrt(y)/8 (trapezoid rule, error ~exp(-2 pi^2 64)) gives the same sum
    step = max(1, int(math.sqrt(y) / 8.0))
    K = np.arange(k_lo, k_hi + 1, step, dtype=float)
    a = 0.5 * m + K
    if rho > 0:
        # log NB(K; m/2, rho^2); poch keeps Gamma(K + m/2) / Gamma(K + 1) exact for huge K
        logw = (np.log(special.poch(K + 1.0, 0.5 * m - 1.0)) - special.gammaln(0.5 * m)
                + 0.5 * m * math.log(s2) + 2.0 * K * math.log(rho))
    else:
        logw = np.where(K == 0, 0.0, -np.inf)
    T = special.gammainc(a, y)
    U = special.gammaincc(a, y)
    return float(step * np.sum(np.exp(logw) * T * U))


_GL = {n: np.polynomial.legendre.leggauss(n) for n in (8, 10, 12, 16, 24, 32, 40, 48, 64)}


def _gauss(a, b, n):
    """Gauss-Legendre nodes and weights on [a, b] (arrays broadcast): shapes [..., n]."""
    x, w = _GL[n]
    a, b = np.asarray(a)[..., None], np.asarray(b)[..., None]
    half = 0.5 * (b - a)
    return a + half * (x + 1.0), half * w


def _chi_logpdf(r, m):
    """log density of the chi law with m degrees of freedom."""
    with np.errstate(divide="ignore"):
        logr = (m - 1.0) * np.log(r) if m != 1 else 0.0
        return logr - 0.5 * r * r - (0.5 * m - 1.0) * math.log(2.0) - special.gammaln(0.5 * m)


def _nc_chi_pdf(u, lam, m):
    """Density of |lam e + Z|, Z standard normal in R^m (noncentral chi), u, lam >= 0."""
    z = u * lam
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if m == 2:
            return u * np.exp(-0.5 * (u - lam) ** 2) * special.i0e(z)
        nu = 0.5 * m - 1.0
        big = z > 1e-8
        zs = np.where(big, z, 1.0)
        gen = (u ** (0.5 * m) * np.where(big, lam, 1.0) ** (1.0 - 0.5 * m)
               * np.exp(-0.5 * (u - lam) ** 2) * special.ive(nu, zs))
        small = np.exp(_chi_logpdf(u, m) - 0.5 * lam * lam)
        return np.where(big, gen, small)


def _nc_chi_sf(T, M, m):
    """P(|M e + Z| > T), Z standard normal in R^m; closed forms for m = 1, 3."""
    if m == 1:
        return special.ndtr(M - T) + special.ndtr(-T - M)
    if m == 3:
        base = special.ndtr(M - T) + special.ndtr(-T - M)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(M > 1e-300, -np.expm1(-2.0 * T * M) / np.where(M > 1e-300, M, 1.0),
                             2.0 * T)
        return base + np.exp(-0.5 * (T - M) ** 2) / _SQRT_2PI * ratio
    return stats.ncx2.sf(T * T, m, M * M)


def _inner_peak(lam, M, t_c, cs, mu1, mu2):
    """Maximiser and width of the inner integrand f1(t) g(T(t)) (crossing, two groups).

    With log f1 ~ -(t - lam)^2 / 2 and log g ~ -(T - M)^2 / 2 for T > M, T^2 =
    (cs - mu1 t^2) / mu2, the log-integrand has slope -h(t), h = (t - lam) + (T - M) T'
    (T' = -mu1 t / (mu2 T)); h <= 0 at lam and >= 0 at t_c, so bisection on [lam, t_c]
    finds the peak, and 1 / sqrt(h') its width (bounded to [1/4, t_c + 1]).
    """
    def h(t):
        T = np.sqrt(np.maximum(cs - mu1 * t * t, 1e-300) / mu2)
        return (t - lam) - np.maximum(T - M, 0.0) * mu1 * t / (mu2 * T)

    a = np.minimum(lam, t_c)
    b = np.maximum(lam, t_c)
    ha = h(a)
    for _ in range(60):
        m = 0.5 * (a + b)
        hm = h(m)
        left = (hm > 0) == (ha > 0)
        a = np.where(left, m, a)
        ha = np.where(left, hm, ha)
        b = np.where(left, b, m)
    t = 0.5 * (a + b)
    d = 1e-4 * np.maximum(t, 1.0)
    slope = np.abs(h(t + d) - h(np.maximum(t - d, 0.0))) / (t + d - np.maximum(t - d, 0.0))
    sig = 1.0 / np.sqrt(np.maximum(slope, 1e-300))
    return t, np.clip(sig, 0.25, t_c + 1.0)


def _crossing_two_groups(c, rho, s2, groups, n_r=8, n_phi=32, n_t=16):
    """P(Q <= c < Q') for Q = mu_1 r_1^2 + mu_2 r_2^2 (whitened radii r_g ~ chi_{m_g}).

    Outer: elliptic polar r_1 = R cos(phi) / sqrt(mu_1), r_2 = R sin(phi) / sqrt(mu_2),
    R graded toward sqrt(c). Inner: the time-2 radius t of group 1 (noncentral chi, centre
    rho r_1, scale s) by panels split where the group-2 conditional sf turns over; the event
    mu_1 t^2 + mu_2 t_2^2 > c for group 2 in closed form.
    """
    # the closed-form group goes second
    (mu1, m1), (mu2, m2) = groups
    if m1 in (1, 3) and m2 not in (1, 3):
        (mu1, m1), (mu2, m2) = (mu2, m2), (mu1, m1)
    s = math.sqrt(s2)
    sqc = math.sqrt(c)
    mu_min, mu_max = min(mu1, mu2), max(mu1, mu2)
    # R panels: widths ell, 2 ell, 4 ell, ... down from sqrt(c), capped at sqrt(mu_max) / 2
    ell = min(0.25 * s * math.sqrt(mu_min), 0.25 * mu_min / sqc, 0.5 * sqc)
    cap = 0.5 * math.sqrt(mu_max)
    edges = [sqc]
    width = ell
    while edges[-1] - width > 0:
        edges.append(edges[-1] - width)
        width = min(2.0 * width, cap)
    edges.append(0.0)
    edges = np.array(edges[::-1])
    R, wR = _gauss(edges[:-1], edges[1:], n_r)
    R, wR = R.reshape(-1), wR.reshape(-1)
    phi, wphi = _gauss(0.0, 0.5 * math.pi, n_phi)
    R, phi = R[:, None], phi[None, :]
    r1 = R * np.cos(phi) / math.sqrt(mu1)
    r2 = R * np.sin(phi) / math.sqrt(mu2)
    logw = (_chi_logpdf(r1, m1) + _chi_logpdf(r2, m2) + np.log(R)
            - 0.5 * math.log(mu1 * mu2))
    w_out = (wR[:, None] * wphi[None, :] * np.exp(logw)).reshape(-1)
    r1, r2 = r1.reshape(-1), r2.reshape(-1)
    # |rho x + s y| <= rho |x| + s |y| in the metric norm, so P(Q' > c | x) <=
    # sf_S((sqrt(c) - rho R) / s): drop nodes that cannot matter (relative 1e-18)
    gap = sqc - rho * R[:, 0]
    reach = np.where(gap > 0, _group_law(tuple(groups)).sf(np.maximum(gap, 0.0) / s), 1.0)
    bound = w_out * np.repeat(reach, n_phi)
    keep = (w_out > 0) & (bound >= 1e-18 * bound.sum())
    w_out, r1, r2 = w_out[keep], r1[keep], r2[keep]
    # inner integral over the time-2 group-1 radius t, in units of s
    lam1 = rho * r1 / s
    M2 = rho * r2 / s
    cs = c / s2                                           # threshold in units of s^2
    t_star = math.sqrt(cs / mu1)                          # group 1 alone crosses beyond here
    t_c = np.sqrt(np.maximum(cs - mu2 * M2 * M2, 0.0) / mu1)   # group-2 sf turns over here
    dt_c = mu2 * np.maximum(M2, 1.0) / (mu1 * np.maximum(t_c, 1.0))
    t_pk, sig = _inner_peak(lam1, M2, t_c, cs, mu1, mu2)
    W = 10.0
    lo = np.maximum(np.minimum(lam1 - W, t_pk - W * sig), 0.0)
    hi = np.maximum(np.sqrt(lam1 * lam1 + (m1 - 1.0)) + W, t_pk + W * sig)
    brk = np.stack([t_c - dt_c, t_c + dt_c, t_pk - 3 * sig, t_pk - sig, t_pk + sig,
                    t_pk + 3 * sig], -1)
    # t < t_star: the group-2 threshold T ~ sqrt(t_star - t) is singular at t_star, so
    # integrate in v = sqrt(t_star - t) there (T is smooth in v)
    top = np.minimum(hi, t_star)
    v_hi = np.sqrt(np.maximum(t_star - lo, 0.0))
    v_lo = np.sqrt(np.maximum(t_star - top, 0.0))
    vb = np.sort(np.clip(np.sqrt(np.maximum(t_star - brk, 0.0)), v_lo[:, None], v_hi[:, None]), -1)
    vpts = np.concatenate([v_lo[:, None], vb, v_hi[:, None]], -1)
    v, wv = _gauss(vpts[:, :-1], vpts[:, 1:], n_t)
    t_low = t_star - v * v
    w_low = wv * 2.0 * v
    T = v * np.sqrt(mu1 * (t_star + t_low) / mu2)
    low = (w_low * _nc_chi_pdf(t_low, lam1[:, None, None], m1)
           * _nc_chi_sf(T, M2[:, None, None], m2)).sum((1, 2))
    # t > t_star: group 1 alone exceeds the threshold
    bot = np.maximum(lo, t_star)
    end = np.maximum(hi, bot)
    peak = np.sqrt(lam1 * lam1 + (m1 - 1.0))
    dec = 1.0 / np.maximum(bot - lam1, 1.0)               # decay length of f1 beyond bot
    ub = np.stack([peak - 2.0, peak + 2.0, bot + dec, bot + 4.0 * dec, bot + 16.0 * dec], -1)
    ub = np.sort(np.clip(ub, bot[:, None], end[:, None]), -1)
    upts = np.concatenate([bot[:, None], ub, end[:, None]], -1)
    t, wt = _gauss(upts[:, :-1], upts[:, 1:], n_t)
    high = (wt * _nc_chi_pdf(t, lam1[:, None, None], m1)).sum((1, 2))
    return float(np.sum(w_out * (low + high)))


def crossing_coefficient(law: ShearLaw, s_c):
    """A(s_c) = lim_{rho -> 1} crossing_probability(law, s_c, rho) / sqrt(1 - rho^2).

    With Q = S^2 and whitened z, Q' - Q ~ 2 sqrt(1 - rho^2) sum mu_i z_i w_i, so
    A = (2 / sqrt(2 pi)) E[delta(Q - c) sqrt(sum_g mu_g Q_g)], Q_g the group parts of Q
    (c = s_c^2). For one group this is f_S(s_c) sqrt(mu / (2 pi)). The crossing rate per
    unit time is then ~ A sqrt(2 / (h tau_f)) for small h.
    """
    s_c = np.asarray(s_c, dtype=float)
    c = s_c.reshape(-1) ** 2
    groups = law.groups
    if len(groups) == 1:
        mu, m = groups[0]
        A = law.pdf(np.sqrt(c)) * math.sqrt(mu / (2.0 * math.pi))
    elif len(groups) == 2:
        (mu1, m1), (mu2, m2) = groups
        # u = Q_1 = c cos^2 th: f_1(u) f_2(c - u) du smooth in th
        th, w = _GL[64]
        th = 0.25 * math.pi * (th + 1.0)
        w = 0.25 * math.pi * w
        cc = c[:, None]
        u = cc * np.cos(th) ** 2
        v = cc * np.sin(th) ** 2
        with np.errstate(divide="ignore"):
            logf = (stats.gamma.logpdf(u, 0.5 * m1, scale=2 * mu1)
                    + stats.gamma.logpdf(v, 0.5 * m2, scale=2 * mu2)
                    + np.log(2.0 * cc * np.sin(th) * np.cos(th)))
        integrand = np.exp(logf) * np.sqrt(mu1 * u + mu2 * v)
        A = 2.0 / _SQRT_2PI * (integrand * w).sum(1)
        A = np.where(c > 0, A, 0.0)
    else:
        raise ValueError("crossing_coefficient supports strain covariances with at most two "
                         "distinct eigenvalues (every cubic mode set has at most two)")
    A = np.asarray(A).reshape(s_c.shape)
    return A if s_c.ndim else float(A)


def _laplace_grid(lo=-64.0, hi=40.0, step=0.25):
    """Trapezoid nodes in y = log(a sum mu): the integrand is analytic in |Im y| < pi and
    decays like exp(-|y|/2) (y -> -inf) or faster (y -> +inf)."""
    y = np.arange(lo, hi + step / 2, step)
    return y, np.full(y.size, step)


def shear_autocorrelation(law: ShearLaw, rho):
    """Corr(S(0), S(t)) of the shear at a fixed point when the strain components have
    correlation rho = exp(-|t| / tau_f).

    Cov(S, S') = (1 / 4 pi) int int [L(a, b) - L(a, 0) L(0, b)] a^-3/2 b^-3/2 da db with the
    joint Laplace transform L(a, b) = prod_i [1 + 2 mu_i (a + b) + 4 mu_i^2 a b (1 - rho^2)]^-1/2
    of (S^2, S'^2) (from sqrt(q) = (1 / 2 sqrt pi) int (1 - e^-tq) t^-3/2 dt). The double
    integral is a trapezoid rule in log a, log b (exponentially convergent for this analytic,
    exponentially decaying integrand); relative accuracy ~1e-9.
    """
    rho = np.asarray(rho, dtype=float)
    mu = law.eigenvalues
    scale = mu.sum()
    y, w = _laplace_grid()
    a = np.exp(y) / scale
    wa = w * np.exp(-0.5 * y) * math.sqrt(scale)            # a^-3/2 da = e^{-y/2} dy / sqrt..
    la = np.log1p(2.0 * mu[None, :] * a[:, None])           # [n, d]
    L1 = np.exp(-0.5 * la.sum(1))                            # L(a, 0)
    out = []
    for r in rho.reshape(-1):
        s2 = (1.0 - r) * (1.0 + r)
        ab = a[:, None, None] * a[None, :, None]
        D = (2.0 * mu[None, None, :] * (a[:, None, None] + a[None, :, None])
             + 4.0 * mu[None, None, :] ** 2 * ab * s2)
        # L(a,b) - L(a,0) L(0,b) = L(a,0) L(0,b) expm1(1/2 sum log1p(4 mu^2 a b rho^2/(1+D)))
        X = 0.5 * np.log1p(4.0 * mu[None, None, :] ** 2 * ab * r * r / (1.0 + D)).sum(-1)
        diff = L1[:, None] * L1[None, :] * np.expm1(X)
        cov = (wa[:, None] * wa[None, :] * diff).sum() / (4 * math.pi)
        out.append(cov)
    var = law.mean_square - law.mean**2
    out = np.array(out) / var
    return out.reshape(rho.shape) if rho.ndim else float(out[0])


def shear_correlation_time(law: ShearLaw, tau_f: float = 1.0) -> float:
    """Eulerian integral time of S: int_0^inf Corr(S(0), S(t)) dt = tau_f int_0^1 Corr / rho
    drho (rho = exp(-t / tau_f)). Corr(rho) ~ rho^2 at 0 and is smooth up to rho = 1 in
    theta = arccos(rho); Gauss-Legendre in theta, relative accuracy ~1e-7."""
    th, w = _GL[32]
    th = 0.25 * math.pi * (th + 1.0)
    w = 0.25 * math.pi * w
    rho = np.cos(th)
    corr = shear_autocorrelation(law, rho)
    return float(tau_f * np.sum(w * corr * np.sin(th) / rho))


def exceedance_correlation_time(law: ShearLaw, s_c, tau_f: float = 1.0, n: int = 24):
    """Integral time of the indicator 1{S > s_c} at a fixed point (renewal closure F2):
    tau = int_0^inf [P(S_0 > s_c, S_t > s_c) - sf^2] / (sf cdf) dt
        = tau_f int_0^1 (1 - crossing_probability(rho) / (sf cdf)) drho / rho.
    Gauss-Legendre in theta = arccos(rho) (the integrand has a sqrt(1 - rho) cusp at 1);
    relative accuracy ~1e-9 with n = 24 (against n = 48)."""
    s_c = np.asarray(s_c, dtype=float)
    flat = s_c.reshape(-1)
    th, w = _GL[n]
    th = 0.25 * math.pi * (th + 1.0)
    w = 0.25 * math.pi * w
    norm = law.sf(flat) * law.cdf(flat)
    acc = np.zeros(flat.shape)
    for t, wt in zip(th, w):
        r = math.cos(t)
        P = crossing_probability(law, flat, r)
        acc += wt * (1.0 - P / norm) * math.sin(t) / r
    out = tau_f * acc
    return out.reshape(s_c.shape) if s_c.ndim else float(out[0])
