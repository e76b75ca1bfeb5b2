"""First passage of the shear rate above a threshold (break-up closure F4,
docs/meanfield.md#f4-first-passage).

At a fixed point the strain is a vector OU process: in the whitened coordinates of
`compare.physics.shear.ShearLaw`, S^2 = Q = sum_i mu_i Z_i^2 with every Z_i an independent
OU process of unit variance and correlation time tau_f, dZ = -Z / tau_f dt +
sqrt(2 / tau_f) dW. By Ito, the quadratic variation of S is

    d<S>_t = (2 / tau_f) sum_i mu_i^2 Z_i^2 / Q dt,

so the Markov projection of S (the one-dimensional diffusion with the same stationary law
and the same local variance E[dS^2 | S = s] = 2 D(s) dt) has the diffusivity

    D(s) = (1 / tau_f) E[sum_g mu_g Q_g | Q = s^2] / s^2,                     (P1)

Q_g = mu_g chi^2_{m_g} the part of Q in eigenvalue group g (`shear_diffusivity`). Within a
group the squared radius is a squared Bessel (CIR) process, so for one group (an isotropic
strain, or the |k| = 1 shell alone) S is exactly Markov, a radial OU process with the
constant D = mu / tau_f; for two groups D(s) lies between mu_1 / tau_f and mu_2 / tau_f and
the projection is an approximation (tested against a Monte Carlo of the strain process).

The drift follows from the stationary law p (zero probability flux): b(s) p = d(D p)/ds.
The mean time to first exceed c from s_0 < c, with S reflected at 0, is then

    T(s_0; c) = int_{s_0}^{c} F(y) / (D(y) p(y)) dy,                          (P2)

F the cdf (`mean_first_passage_time`). A threshold checked only every dt (the particle
engine's break-up test) is first exceeded later than the continuous one: for a locally
Brownian signal of local standard deviation sigma = sqrt(2 D) the discrete check at
interval dt acts like a continuous barrier raised by beta sigma sqrt(dt), with
beta = -zeta(1/2) / sqrt(2 pi) = 0.5826 (Siegmund's corrected diffusion approximation;
`checked_level`), so a first-passage closure converges to its dt -> 0 limit like sqrt(dt).
"""

from __future__ import annotations

import math

import numpy as np

from compare.physics.shear import ShearLaw

__all__ = [
    "CHECK_SHIFT",
    "shear_diffusivity",
    "checked_level",
    "mean_first_passage_time",
    "stationary_start_mean",
    "sweeping_time_factor",
]

# Siegmund's constant -zeta(1/2) / sqrt(2 pi), zeta(1/2) = -1.4603545088095868 (scipy's zeta
# is defined for arguments > 1 only)
CHECK_SHIFT = 1.4603545088095868 / math.sqrt(2.0 * math.pi)

_GL64 = np.polynomial.legendre.leggauss(64)


def shear_diffusivity(law: ShearLaw, s, tau_f: float = 1.0):
    """D(s) of Eq. P1: half the local variance rate of S given S = s, per unit time.

    One eigenvalue group: mu / tau_f exactly. Two groups: the conditional mean of
    mu_1 Q_1 + mu_2 Q_2 given Q_1 + Q_2 = s^2 by Gauss-Legendre quadrature in
    Q_1 = s^2 cos^2(theta) (smooth for the gamma densities of the groups); relative accuracy
    ~1e-12. s = 0 gets the limit s -> 0 (the group with more degrees of freedom weighs in
    with its share of the dimension).
    """
    s = np.asarray(s, dtype=float)
    flat = np.maximum(s.reshape(-1), 0.0)
    groups = law.groups
    if len(groups) == 1:
        out = np.full(flat.shape, groups[0][0])
    elif len(groups) == 2:
        (mu1, m1), (mu2, m2) = groups
        th, w = _GL64
        th = 0.25 * math.pi * (th + 1.0)
        w = 0.25 * math.pi * w
        c = np.maximum(flat, 1e-300)[:, None] ** 2
        # u = Q_1 = c cos^2, v = Q_2 = c sin^2, du = 2 c sin cos dth; the powers of c in the
        # two gamma densities cancel in the ratio, so work with the c-free shapes
        cos2, sin2 = np.cos(th) ** 2, np.sin(th) ** 2
        logw = ((0.5 * m1 - 1.0) * np.log(cos2) + (0.5 * m2 - 1.0) * np.log(sin2)
                + np.log(np.sin(th) * np.cos(th)))
        expo = -c * (cos2 / (2.0 * mu1) + sin2 / (2.0 * mu2))
        logk = logw[None, :] + expo
        logk -= logk.max(1, keepdims=True)
        k = np.exp(logk) * w[None, :]
        num = (k * (mu1 * cos2 + mu2 * sin2)[None, :]).sum(1)
        out = num / k.sum(1)
    else:
        raise ValueError("shear_diffusivity supports strain covariances with at most two "
                         "distinct eigenvalues (every cubic mode set has at most two)")
    out = out / float(tau_f)
    return out.reshape(s.shape) if s.ndim else float(out[0])


def checked_level(law: ShearLaw, c, dt: float, tau_f: float = 1.0):
    """The continuous barrier equivalent to a threshold c tested every dt:
    c + CHECK_SHIFT sqrt(2 D(c) dt) (dt = 0: c itself)."""
    c = np.asarray(c, dtype=float)
    if dt < 0:
        raise ValueError(f"dt = {dt!r} is out of range: must be >= 0")
    finite = np.isfinite(c)
    out = c.copy()
    if dt > 0 and np.any(finite):
        D = shear_diffusivity(law, c[finite], tau_f)
        out[finite] = c[finite] + CHECK_SHIFT * np.sqrt(2.0 * D * dt)
    return out if c.ndim else float(out)


def mean_first_passage_time(law: ShearLaw, s0, c: float, tau_f: float = 1.0, n: int = 400):
    """T(s0; c) of Eq. P2: mean time for S, started at s0 < c, to first exceed c.

    The integrand F / (D p) is integrable at 0 (F / p ~ y / dof) and smooth elsewhere;
    Gauss-Legendre on n / 64 panels between s0 and c (relative accuracy ~1e-10 for the
    paper's flow). s0 >= c gives 0.
    """
    s0 = np.asarray(s0, dtype=float)
    flat = s0.reshape(-1)
    out = np.zeros(flat.shape)
    x, w = _GL64
    panels = max(1, n // 64)
    for i, a in enumerate(flat):
        if a >= c:
            continue
        edges = np.linspace(max(a, 0.0), c, panels + 1)
        lo, hi = edges[:-1, None], edges[1:, None]
        y = (lo + 0.5 * (hi - lo) * (x + 1.0)).reshape(-1)
        wy = (0.5 * (hi - lo) * w).reshape(-1)
        f = law.cdf(y) / (shear_diffusivity(law, y, tau_f) * law.pdf(y))
        out[i] = float(np.sum(wy * f))
    return out.reshape(s0.shape) if s0.ndim else float(out[0])


def stationary_start_mean(law: ShearLaw, c: float, tau_f: float = 1.0) -> float:
    """E[T(S_0; c) | S_0 < c] for S_0 from the stationary law (for tests and reports):
    int_0^c F(y)^2 / (D p) dy / F(c) (Eq. P2 integrated against p on [0, c])."""
    x, w = _GL64
    edges = np.linspace(0.0, c, 9)
    lo, hi = edges[:-1, None], edges[1:, None]
    y = (lo + 0.5 * (hi - lo) * (x + 1.0)).reshape(-1)
    wy = (0.5 * (hi - lo) * w).reshape(-1)
    F = law.cdf(y)
    return float(np.sum(wy * F * F / (shear_diffusivity(law, y, tau_f) * law.pdf(y)))
                 / law.cdf(c))



def sweeping_time_factor(modes, W, tau_f: float = 1.0):
    """tau_f / tau_W: how much faster the strain decorrelates along the path of an aggregate
    settling at speed W through the frozen mode structure than at a fixed point.

    Along x(t) = x0 - W t e_2 each mode's strain turns by the phase 2 pi k_2 W t / L, so its
    correlation is exp(-t / tau_f) cos(2 pi k_2 W t / L) and its integral time
    tau_f / (1 + (2 pi k_2 W tau_f / L)^2); tau_W is their mean weighted by each mode's share
    of the strain variance (E(|k|) |k|^2). Advection by the flow itself is left out.
    """
    k = np.asarray(modes.k, dtype=float)
    w = np.asarray(modes.E, dtype=float) * (k * k).sum(1)
    w = w / w.sum()
    W = np.atleast_1d(np.asarray(W, dtype=float))   # [n]: the result is [n]
    om = 2.0 * math.pi * k[None, :, 1] * W[:, None] * tau_f / float(modes.L)
    tau_w = (w[None, :] / (1.0 + om * om)).sum(1)
    return 1.0 / tau_w
