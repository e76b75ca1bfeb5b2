"""The synthetic flow's Fourier modes: mode set, spectrum, OU amplitudes and the covariances
of velocity and strain at a point (docs/physics.md#flow).

Paper Eqs. 20-22. Units are dimensionless: lengths in l_f, times in the scene's time unit
(tau_f = 1 in the shipped scenes). Conventions shared with the particle engine:

* wave vectors k in Z^3 \\ {0} with |k|^2 <= kmax2, one of each +/-k pair (the one whose first
  nonzero component is positive), sorted by |k|^2 and then lexicographically;
* u(x, t) = sum_k 2 Re(u_k(t) exp(i kappa.x)), kappa = 2 pi k / L, u_k = P(k) v_k with
  P = I - k k^T / |k|^2; each complex component of v_k is a stationary OU process with
  E|v_{k,c}|^2 = E(|k|) (real and imaginary parts each of variance E/2) and autocorrelation
  exp(-|t| / tau_f);
* E(k) = C (2 pi k / L)^3 exp(-beta 2 pi k / L) (Eq. 22 with l_f = 1); the C that makes the
  ensemble mean of S equal `flow.mean_shear` is `compare.physics.shear.spectrum_constant`.

The strain tensor at a point is a linear function of the Gaussian amplitudes, so it is exactly
Gaussian with the covariance `strain_covariance` computes in closed form (the one place it is
computed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "mode_set",
    "spectrum",
    "FlowModes",
    "modes_from_parameters",
    "project",
    "random_amplitudes",
    "ou_coefficients",
    "strain_from_modes",
    "strain_covariance",
    "isotropic_strain_covariance",
    "velocity_covariance",
    "SYMMETRIC_BASIS",
    "to_mandel",
    "from_mandel",
]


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


# -- covariances at a point ---------------------------------------------------------------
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
SYMMETRIC_BASIS = np.zeros((6, 3, 3))
for _a, (_i, _j) in enumerate([(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]):
    SYMMETRIC_BASIS[_a, _i, _j] = SYMMETRIC_BASIS[_a, _j, _i] = (
        1.0 if _i == _j else 1.0 / math.sqrt(2.0))


def to_mandel(cov4: np.ndarray) -> np.ndarray:
    """[3, 3, 3, 3] covariance of a symmetric matrix -> [6, 6] in `SYMMETRIC_BASIS`."""
    return np.einsum("aij,ijlm,blm->ab", SYMMETRIC_BASIS, cov4, SYMMETRIC_BASIS)


def from_mandel(cov6: np.ndarray) -> np.ndarray:
    """[6, 6] covariance in `SYMMETRIC_BASIS` -> [3, 3, 3, 3]."""
    return np.einsum("aij,ab,blm->ijlm", SYMMETRIC_BASIS, cov6, SYMMETRIC_BASIS)
