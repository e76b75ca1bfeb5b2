"""The formulas of the variable-order NDF method (Shampine & Reichelt 1997, as scipy's
`BDF`) in backward-difference form: its coefficients for orders 1 to MAX_ORDER, the change
of the difference array with the step size, and the dense output of a step (`ndf`).

The difference array D [MAX_ORDER + 3, n] holds the state and its scaled backward
differences; kappa are the NDF's modifications of the BDF formulas (kappa = 0: BDF).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["ALPHA", "ERROR_CONST", "GAMMA", "KAPPA", "MAX_ORDER", "change_D", "interpolate",
           "rms"]

MAX_ORDER = 5
KAPPA = np.array([0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0])
GAMMA = np.hstack((0.0, np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))))
ALPHA = (1.0 - KAPPA) * GAMMA
ERROR_CONST = KAPPA * GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)


def rms(v):
    """The root mean square of v."""
    return jnp.sqrt(jnp.mean(v * v))


def change_D(D, order, factor):
    """Rescale the difference array for a step-size change by `factor` (orders <= order)."""
    i = jnp.arange(1, MAX_ORDER + 1)[:, None]
    j = jnp.arange(1, MAX_ORDER + 1)[None, :]

    def R(f):
        M = jnp.zeros((MAX_ORDER + 1, MAX_ORDER + 1))
        M = M.at[1:, 1:].set((i - 1.0 - f * j) / i).at[0].set(1.0)
        return jnp.cumprod(M, axis=0)

    RU = R(factor) @ R(1.0)
    k = jnp.arange(MAX_ORDER + 1)
    mask = (k[:, None] <= order) & (k[None, :] <= order)
    RU = jnp.where(mask, RU, jnp.eye(MAX_ORDER + 1))
    return D.at[: MAX_ORDER + 1].set(RU.T @ D[: MAX_ORDER + 1])


def interpolate(tq, t, h, order, D):
    """Dense output of the last step (scipy's BdfDenseOutput)."""
    j = jnp.arange(MAX_ORDER)
    x = (tq - (t - h * j)) / (h * (1.0 + j))
    p = jnp.where(j < order, jnp.cumprod(x), 0.0)
    return D[0] + p @ D[1 : MAX_ORDER + 1]
