"""The law of the shear rate S = sqrt(2 S_ij S_ij) of the synthetic flow (Eq. 18) and the
normalisation of its spectrum (docs/physics.md#flow).

S^2 = sum_i mu_i Z_i^2 with mu_i the eigenvalues of the strain covariance
(`compare.physics.modes.strain_covariance`) in the metric 2 S_ij S_ij: a generalised chi
distribution, chi_5 only for an isotropic flow, evaluated with Ruben's series
(`compare.physics.chi`). The spectrum constant C of Eq. 22 is fixed so that the ensemble mean
of S equals `flow.mean_shear`; `flow_modes` gives the scene's normalised modes. The time
statistics of S (threshold crossings, correlation times) are in `compare.physics.crossings`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import special

from compare.physics.chi import ChiMixture, group_eigenvalues, ruben_weights
from compare.physics.modes import (
    SYMMETRIC_BASIS,
    FlowModes,
    from_mandel,
    mode_set,
    modes_from_parameters,
    spectrum,
    strain_covariance,
    to_mandel,
)

__all__ = [
    "ShearLaw",
    "shear_law_from_covariance",
    "shear_law_from_parameters",
    "spectrum_constant",
    "flow_modes",
    "shear_law",
]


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
        cov6 = to_mandel(cov4)
        lam, vec = np.linalg.eigh(0.5 * (cov6 + cov6.T))
        if lam.max() <= 0 or lam.min() < -1e-10 * lam.max():
            raise ValueError("strain covariance is not positive semi-definite and nonzero")
        keep = lam > 1e-12 * lam.max()
        self.strain_covariance = cov4
        self.strain_covariance6 = cov6
        self._factor = vec[:, keep] * np.sqrt(lam[keep])     # y = factor @ z
        self.eigenvalues = np.sort(2.0 * lam[keep])
        self.groups = group_eigenvalues(self.eigenvalues)
        beta, n, c, beyond = ruben_weights(self.groups)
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
        return np.einsum("na,aij->nij", y, SYMMETRIC_BASIS)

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
        cov = from_mandel(cov)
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


def flow_modes(scene) -> FlowModes:
    """The scene's mode set with C = `spectrum_constant(scene)`, so that <S> = flow.mean_shear."""
    f = scene.flow
    return modes_from_parameters(f.kmax2, f.L, f.beta, f.tau_f, spectrum_constant(scene))


@functools.lru_cache(maxsize=64)
def shear_law_from_parameters(kmax2: int, L: float, beta: float, mean_shear: float) -> ShearLaw:
    """The law of S for plain flow parameters, normalised to <S> = mean_shear (cached)."""
    C = (mean_shear / _unit_law(kmax2, L, beta).mean) ** 2
    k = mode_set(kmax2)
    return ShearLaw(strain_covariance(k, spectrum(np.sqrt((k * k).sum(1)), L, beta, C), L))


def shear_law(scene) -> ShearLaw:
    """The law of S for the scene's normalised flow (cached by kmax2, L, beta, mean_shear)."""
    f = scene.flow
    return shear_law_from_parameters(int(f.kmax2), float(f.L), float(f.beta), float(f.mean_shear))
