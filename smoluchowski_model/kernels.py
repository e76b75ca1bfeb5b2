"""Aggregation kernels K(i, j): analytic test kernels and the scene's collision kernels.

A kernel is evaluated on a grid's pivot sizes and handed to the solver as a `KernelParts`:
the (K, K) matrix, split into the parts whose collisions are driven by shear and by
settling (closure F1 weights the shear at a collision by the collision rate only for the
former), plus separable factors `K_ij = sum_r a_r(i) b_r(j)` where the kernel has them, so
the discrete gain is a few convolutions (FFT) instead of an O(K^2) sum.

Analytic kernels (docs/numerics.md#analytic-checks) carry their closed-form solutions from a
monodisperse start `n_k(0) = M delta_k1`, which the tests use.

Scene kernels (docs/meanfield.md#aggregation-kernels), with R = r_i + r_j from
`compare.physics.aggregates` and the law of S from `compare.physics.shear`:

- shear (Saffman & Turner 1956): sqrt(8 pi / 15) R^3 S_rms;
- settling: pi R^2 |W_i - W_j|;
- additive: their sum; quadrature: sqrt(shear^2 + settling^2);
- ghost: the exact mean flux of ghost particles through the collision sphere when the
  relative velocity is a Gaussian strain plus the settling difference,
  R^2 \\int_{S^2} E[(R n.S.n - dW n_up)^-] dOmega, with the flow's own strain covariance
  (for an isotropic covariance this is the closed form in docs/meanfield.md#aggregation-kernels).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import special
from scipy.interpolate import CubicSpline

from compare.physics import aggregates as agg_laws
from compare.physics import shear as shear_laws

__all__ = [
    "KernelParts",
    "ConstantKernel",
    "AdditiveKernel",
    "ProductKernel",
    "kernel_parts",
    "shear_kernel",
    "settling_kernel",
    "ghost_flux_factor",
    "scene_kernel",
    "SHEAR",
    "SETTLING",
]

SHEAR = "shear"        # collisions driven by the strain: F1 weights S by the collision rate
SETTLING = "settling"  # collisions driven by differential settling: S unweighted


@dataclass(frozen=True, eq=False)
class KernelParts:
    """A kernel on pivots: matrix [K, K] = sum of parts; optional separable factors.

    parts: tuple of (driver, matrix) with driver SHEAR or SETTLING; factors: tuple of
    (a [K], b [K]) with matrix[i, j] = sum_r a_r[i] b_r[j], or None. A separable kernel of
    one part may leave the matrices out (matrix None, parts ((driver, None),)): on grids
    too large for a K x K matrix the solver's separable path needs only the factors.
    """

    matrix: np.ndarray | None
    parts: tuple
    factors: tuple | None = None

    def __post_init__(self):
        if self.matrix is None and (self.factors is None or len(self.parts) != 1):
            raise ValueError("a kernel without its matrix needs separable factors and one part")

    @classmethod
    def single(cls, matrix, driver=SHEAR, factors=None) -> "KernelParts":
        matrix = None if matrix is None else np.asarray(matrix, dtype=float)
        return cls(matrix, ((driver, matrix),), factors)

    @property
    def size(self) -> int:
        """K, the number of pivots."""
        return int(self.matrix.shape[0] if self.matrix is not None else
                   np.shape(self.factors[0][0])[0])

    def dense(self) -> np.ndarray:
        """The matrix [K, K], formed from the factors where it was left out."""
        if self.matrix is not None:
            return self.matrix
        return sum(np.outer(a, b) for a, b in self.factors)

    def scaled(self, c: float) -> "KernelParts":
        f = None if self.factors is None else tuple((c * a, b) for a, b in self.factors)
        m = None if self.matrix is None else c * self.matrix
        return KernelParts(m, tuple((d, None if p is None else c * p) for d, p in self.parts),
                           f)


def _check_matrix(m, K):
    m = np.asarray(m, dtype=float)
    if m.shape != (K, K):
        raise ValueError(f"kernel matrix has shape {m.shape}: must be ({K}, {K})")
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise ValueError("kernel matrix must be finite and non-negative")
    if not np.allclose(m, m.T, rtol=1e-12, atol=0.0):
        raise ValueError("kernel matrix must be symmetric")
    return 0.5 * (m + m.T)


def kernel_parts(kernel, x, *, tol=None) -> KernelParts:
    """KernelParts of a user kernel on pivots x: an array, a callable k(i, j), or an object
    with `matrix(x)` (and optionally `factors(x)`) such as the analytic kernels here.

    tol: where given, a kernel without factors of its own (an array, a callable) is
    compressed to separable factors with elementwise relative error at most tol
    (`lowrank.compress`), so the solver takes its separable path; a kernel that does not
    compress to a useful rank keeps its matrix only (the dense path).
    """
    x = np.asarray(x, dtype=float)
    K = x.size
    if isinstance(kernel, KernelParts):
        if kernel.matrix is None:
            if kernel.size != K:
                raise ValueError(f"kernel factors have {kernel.size} entries: must be {K}")
        else:
            _check_matrix(kernel.matrix, K)
        return kernel
    if hasattr(kernel, "matrix") and callable(kernel.matrix):
        m = _check_matrix(kernel.matrix(x), K)
        factors = kernel.factors(x) if hasattr(kernel, "factors") else None
        return KernelParts.single(m, SHEAR, factors)
    if callable(kernel):
        m = _check_matrix(kernel(x[:, None], x[None, :]) * np.ones((K, K)), K)
    else:
        m = _check_matrix(kernel, K)
    factors = None
    if tol is not None:
        from .lowrank import compress

        factors = compress(m, tol)
    return KernelParts.single(m, SHEAR, factors)


# ------------------------------------------------------------------------ analytic kernels
@dataclass(frozen=True)
class ConstantKernel:
    """K_ij = c. From n_k(0) = M delta_k1: n_k = M tau^(k-1) / (1 + tau)^(k+1), tau = c M t/2."""

    c: float = 1.0

    def __call__(self, i, j):
        return self.c * np.ones(np.broadcast(np.asarray(i), np.asarray(j)).shape)

    def matrix(self, x):
        x = np.asarray(x, dtype=float)
        return np.full((x.size, x.size), self.c)

    def factors(self, x):
        x = np.asarray(x, dtype=float)
        return ((np.full(x.size, self.c), np.ones(x.size)),)

    def solution(self, t, sizes, M=1.0):
        """n(t, k) [len(t), len(sizes)] from the monodisperse start of concentration M."""
        t = np.atleast_1d(np.asarray(t, dtype=float))[:, None]
        k = np.asarray(sizes, dtype=float)[None, :]
        tau = 0.5 * self.c * M * t
        with np.errstate(divide="ignore", invalid="ignore"):
            logn = (np.log(M) + (k - 1.0) * np.log(tau) - (k + 1.0) * np.log1p(tau))
        out = np.exp(logn)
        return np.where((tau == 0) & (k > 1), 0.0, np.where(tau == 0, M, out))


@dataclass(frozen=True)
class AdditiveKernel:
    """K_ij = b (i + j). From n_k(0) = M delta_k1 (Golovin):
    n_k = M (1 - T) (k T)^(k-1) e^(-k T) / k!,  T = 1 - e^(-b M t)."""

    b: float = 1.0

    def __call__(self, i, j):
        return self.b * (np.asarray(i, dtype=float) + np.asarray(j, dtype=float))

    def matrix(self, x):
        x = np.asarray(x, dtype=float)
        return self.b * (x[:, None] + x[None, :])

    def factors(self, x):
        x = np.asarray(x, dtype=float)
        one = np.ones(x.size)
        return ((self.b * x, one), (self.b * one, x))

    def solution(self, t, sizes, M=1.0):
        t = np.atleast_1d(np.asarray(t, dtype=float))[:, None]
        k = np.asarray(sizes, dtype=float)[None, :]
        T = -np.expm1(-self.b * M * t)
        with np.errstate(divide="ignore", invalid="ignore"):
            logn = (np.log(M) + np.log1p(-T) + (k - 1.0) * np.log(k * T) - k * T
                    - special.gammaln(k + 1.0))
        out = np.exp(logn)
        return np.where(T == 0, np.where(k == 1, M, 0.0), out)


@dataclass(frozen=True)
class ProductKernel:
    """K_ij = b i j (gels at t = 1/(b M) from a monodisperse start; a runaway test)."""

    b: float = 1.0

    def __call__(self, i, j):
        return self.b * np.asarray(i, dtype=float) * np.asarray(j, dtype=float)

    def matrix(self, x):
        x = np.asarray(x, dtype=float)
        return self.b * x[:, None] * x[None, :]

    def factors(self, x):
        x = np.asarray(x, dtype=float)
        return ((self.b * x, x),)


# ------------------------------------------------------------------------ scene kernels
def shear_kernel(radius, S_rms):
    """Saffman-Turner: sqrt(8 pi / 15) (r_i + r_j)^3 S_rms on radii [K]; (matrix, factors).

    (r_i + r_j)^3 = sum_p C(3, p) r_i^p r_j^(3-p): four separable terms.
    """
    r = np.asarray(radius, dtype=float)
    c = math.sqrt(8.0 * math.pi / 15.0) * S_rms
    R = r[:, None] + r[None, :]
    factors = tuple((c * math.comb(3, p) * r**p, r ** (3 - p)) for p in range(4))
    return c * R**3, factors


def settling_kernel(radius, W):
    """Differential settling: pi (r_i + r_j)^2 |W_i - W_j| on radii and velocities [K]."""
    r = np.asarray(radius, dtype=float)
    W = np.asarray(W, dtype=float)
    R = r[:, None] + r[None, :]
    return math.pi * R**2 * np.abs(W[:, None] - W[None, :])


def _sphere_rule(n_per_panel=12, n_phi=64):
    """Unit vectors and weights (sum 4 pi): Gauss-Legendre in n_up = cos(theta) on panels
    graded towards n_up = 0 (where the settling term changes sign, a boundary layer of
    width ~ strain / settling), uniform in phi. The axis is "up" (x2, index 1)."""
    g, wg = np.polynomial.legendre.leggauss(n_per_panel)
    edges = np.concatenate([[0.0], np.logspace(-6, 0, 13)])
    mu, w_mu = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        mu.append(0.5 * (b - a) * g + 0.5 * (a + b))
        w_mu.append(0.5 * (b - a) * wg)
    mu = np.concatenate(mu)
    w_mu = np.concatenate(w_mu)
    mu, w_mu = np.concatenate([-mu[::-1], mu]), np.concatenate([w_mu[::-1], w_mu])
    phi = (np.arange(n_phi) + 0.5) * 2.0 * math.pi / n_phi
    s = np.sqrt(1.0 - mu**2)
    n = np.stack([np.outer(s, np.cos(phi)), np.outer(mu, np.ones(n_phi)),
                  np.outer(s, np.sin(phi))], -1).reshape(-1, 3)
    w = np.outer(w_mu, np.full(n_phi, 2.0 * math.pi / n_phi)).reshape(-1)
    return n, w


def _normal_strain_std(cov4, n):
    """sigma(n) = sqrt(Var(n.S.n)) for unit vectors n [P, 3]."""
    var = np.einsum("pi,pj,pl,pm,ijlm->p", n, n, n, n, cov4)
    return np.sqrt(np.maximum(var, 0.0))


def _mean_negative_part(mu, sigma):
    """E[max(-v, 0)] for v ~ N(mu, sigma^2): sigma phi(mu/sigma) - mu Phi(-mu/sigma)."""
    z = mu / sigma
    return sigma * np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi) - mu * special.ndtr(-z)


def ghost_flux_factor(cov4, n_nodes=481):
    """F(w) with flux(R, dW) = R^3 F(dW / R): the ghost-collision flux at unit radius.

    F(w) = \\int_{S^2} E[(n.S.n - w n_up)^-] dOmega for the strain covariance cov4
    [3, 3, 3, 3]; F(0) = E|n.S.n|-mean over the sphere (the generalised shear kernel) and
    F(w) -> pi w for w -> inf (pure settling). Returned as a vectorised callable that
    interpolates F(w) / (F(0) + pi w) (smooth, between 1/2 and 1) by a cubic spline in
    log w on nodes from 1e-6 to 1e6 times the strain scale; exact outside.

    It depends on the flow only (not on gamma or the sizes): cached in the process by the
    covariance and its node values on disk (`cache.table`).
    """
    cov4 = np.ascontiguousarray(cov4, dtype=float)
    return _ghost_flux_factor_of(cov4.tobytes(), cov4.shape, int(n_nodes))


# in-process: (covariance bytes, n_nodes) -> F; a few flows per process at most
@functools.lru_cache(maxsize=16)
def _ghost_flux_factor_of(data: bytes, shape: tuple, n_nodes: int):
    return _ghost_flux_factor(np.frombuffer(data).reshape(shape), n_nodes)


def _ghost_flux_factor(cov4, n_nodes):
    from .cache import source_hash, table

    n, wq = _sphere_rule()
    sig = _normal_strain_std(cov4, n)
    scale = float(np.sqrt(np.sum(wq * sig**2) / (4.0 * math.pi)))

    def exact(w):
        w = np.atleast_1d(np.asarray(w, dtype=float))
        mu = -w[:, None] * n[None, :, 1]
        return (_mean_negative_part(mu, sig[None, :]) * wq[None, :]).sum(1)

    logw = np.linspace(math.log(1e-6 * scale), math.log(1e6 * scale), n_nodes)
    nodes = np.exp(logw)

    def compute():
        F0 = float(exact(0.0)[0])
        return {"F0": np.asarray(F0), "ratio": exact(nodes) / (F0 + math.pi * nodes)}

    tab = table("ghost_flux", {"cov4": cov4, "n_nodes": n_nodes,
                               "source": source_hash("smoluchowski_model.kernels")}, compute)
    F0 = float(tab["F0"])
    spline = CubicSpline(logw, tab["ratio"])

    def F(w):
        w = np.abs(np.asarray(w, dtype=float))
        lw = np.log(np.clip(w, nodes[0], nodes[-1]))
        r = np.where(w <= nodes[0], 1.0, np.where(w >= nodes[-1], 1.0, spline(lw)))
        return r * (F0 + math.pi * w)

    F.F0 = F0
    F.exact = exact
    F.spline = spline          # in log w on [nodes[0], nodes[-1]]: `sensitivity` ports it to JAX
    F.nodes = (float(nodes[0]), float(nodes[-1]))
    return F


def scene_kernel(name: str, scene, x, law=None) -> KernelParts:
    """The scene's kernel `name` (meanfield.KERNELS except "measured") on pivots x.

    law: the law of S (default `compare.physics.shear.shear_law(scene)`); its rms enters
    the shear kernel, its strain covariance the ghost kernel.
    """
    x = np.asarray(x, dtype=float)
    laws = agg_laws.AggregateLaws.from_scene(scene)
    r = laws.radius(x)
    W = laws.settling_velocity(x)
    if law is None:
        law = shear_laws.shear_law(scene)
    if name == "shear":
        m, f = shear_kernel(r, law.rms)
        return KernelParts(m, ((SHEAR, m),), f)
    if name == "settling":
        m = settling_kernel(r, W)
        return KernelParts(m, ((SETTLING, m),))
    sh, _ = shear_kernel(r, law.rms)
    st = settling_kernel(r, W)
    if name == "additive":
        return KernelParts(sh + st, ((SHEAR, sh), (SETTLING, st)))
    if name == "quadrature":
        total = np.sqrt(sh**2 + st**2)
    elif name == "ghost":
        F = ghost_flux_factor(law.strain_covariance)
        R = r[:, None] + r[None, :]
        total = R**3 * F(np.abs(W[:, None] - W[None, :]) / R)
    else:
        raise ValueError(f"kernel {name!r} is not a scene kernel: must be one of 'shear', "
                         f"'settling', 'additive', 'quadrature', 'ghost' (for 'measured' pass "
                         f"the tallied matrix as kernel=)")
    # collisions attributed to shear and settling in proportion to the two mechanisms
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(sh + st > 0, sh / (sh + st), 1.0)
    return KernelParts(total, ((SHEAR, total * frac), (SETTLING, total * (1.0 - frac))))

