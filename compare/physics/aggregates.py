"""Fractal aggregate laws (Eqs. 7, 10-12, 17), one small pure function each.

All functions take plain numbers or numpy arrays of sizes `a` (number of primaries) and use
only arithmetic, so the same source serves NumPy, Numba and JAX. Lengths are in l_f; densities
are relative to the primary density rho1; `density_ratio` is rhoF / rho1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "radius",
    "density",
    "stokes_number",
    "settling_velocity",
    "strength_prefactor",
    "critical_shear",
    "shear_exponent",
    "max_stable_size",
    "AggregateLaws",
]


def radius(a, r1, df):
    """Eq. 7: r_a = a^(1/df) r1."""
    return r1 * a ** (1.0 / df)


def density(a, df, density_ratio):
    """Eq. 10 over rho1: rho_a / rho1 = rhoF/rho1 + (1 - rhoF/rho1) a^(1 - 3/df)."""
    return density_ratio + (1.0 - density_ratio) * a ** (1.0 - 3.0 / df)


def stokes_number(a, St1, df, density_ratio):
    """Eq. 11: St_a = St1 a^(2/df) rho_a / rho1."""
    return St1 * a ** (2.0 / df) * density(a, df, density_ratio)


def settling_velocity(a, W1, df):
    """Eq. 12: W_a = W1 a^(1 - 1/df) (r_a^2 (rho_a - rhoF) scales as a^(2/df + 1 - 3/df))."""
    return W1 * a ** (1.0 - 1.0 / df)


def strength_prefactor(gamma, df, zeta):
    """G = gamma (1 - zeta^2)^(df/3) / (1 - zeta), the size-free part of Eq. 17."""
    return gamma * (1.0 - zeta * zeta) ** (df / 3.0) / (1.0 - zeta)


def shear_exponent(df):
    """q = 2/df - 2/3, so that S_crit(a) = G a^(-q) (q > 0 for df < 3)."""
    return 2.0 / df - 2.0 / 3.0


def critical_shear(a, gamma, df, zeta=0.0):
    """Eq. 17: an aggregate of size a >= 2 breaks when S > S_crit(a) = G a^(2/3 - 2/df)."""
    return strength_prefactor(gamma, df, zeta) * a ** (2.0 / 3.0 - 2.0 / df)


def max_stable_size(S, gamma, df, zeta=0.0, *, cap=np.iinfo(np.int64).max // 4):
    """Largest size stable at shear S, m*(S) = floor((G/S)^(1/q)), consistent with Eq. 17.

    The floor is corrected by one where rounding puts it on the wrong side of the exact test
    `S > critical_shear(a)`, so `m*` and `critical_shear` never disagree. S <= 0 (or any S so
    small that m* would exceed `cap`) gives `cap`. Size 1 is always stable, so m* >= 1.
    """
    S = np.asarray(S, dtype=float)
    G = strength_prefactor(gamma, df, zeta)
    q = shear_exponent(df)
    with np.errstate(divide="ignore", over="ignore"):
        raw = np.where(S > 0, (G / np.where(S > 0, S, 1.0)) ** (1.0 / q), np.inf)
    m = np.floor(np.minimum(raw, float(cap))).astype(np.int64)
    m = np.maximum(m, 1)
    # exact correction against Eq. 17 at the boundary
    up = (m + 1 <= cap) & ~(S > critical_shear((m + 1).astype(float), gamma, df, zeta))
    m = np.where(up, m + 1, m)
    down = (m > 1) & (S > critical_shear(m.astype(float), gamma, df, zeta))
    m = np.where(down, m - 1, m)
    return m if m.ndim else int(m)


@dataclass(frozen=True)
class AggregateLaws:
    """The laws above bound to one scene's parameters."""

    r1: float
    St1: float
    W1: float
    density_ratio: float
    df: float
    gamma: float
    zeta: float

    @classmethod
    def from_scene(cls, scene) -> "AggregateLaws":
        p, g = scene.particles, scene.aggregates
        return cls(r1=p.r1, St1=p.St1, W1=p.W1, density_ratio=p.density_ratio, df=g.df,
                   gamma=g.gamma, zeta=g.zeta_break)

    def radius(self, a):
        return radius(a, self.r1, self.df)

    def density(self, a):
        return density(a, self.df, self.density_ratio)

    def stokes_number(self, a):
        return stokes_number(a, self.St1, self.df, self.density_ratio)

    def settling_velocity(self, a):
        return settling_velocity(a, self.W1, self.df)

    def critical_shear(self, a):
        return critical_shear(a, self.gamma, self.df, self.zeta)

    def critical_shear_on(self, x):
        """Eq. 17 on a size grid `x`: the threshold of each size, inf below size 2 (a
        primary particle never breaks)."""
        x = np.asarray(x, dtype=float)
        return np.where(x >= 2, self.critical_shear(np.maximum(x, 2.0)), np.inf)

    def max_stable_size(self, S, **kwargs):
        return max_stable_size(S, self.gamma, self.df, self.zeta, **kwargs)
