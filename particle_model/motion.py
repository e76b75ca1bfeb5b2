"""Motion of inertial aggregates over one step (docs/numerics.md#motion-update; paper Eq. 1).

dV/dt = (u(X, t) - V - W_a n) / St_a, dX/dt = V, n = +x2 (gravity along -x2). With u frozen
over the step h the update is exact and unconditionally stable:

    w = u - W_a n,  V' = w + (V - w) e^(-h/St),  X' = X + w h + St (V - w)(1 - e^(-h/St)).

Per-size St and W come from tables indexed by the size a (`SizeTables`). Where h/St exceeds
`INERTIALESS_RATIO`, e^(-h/St) is below 4e-18 and the aggregate is moved inertialess: its
velocity is set to w with no decay arithmetic. The position keeps the lag St (V - w)(1 -
e^(-h/St)) ~ St (V - w), V being the previous step's w, so the switch is seamless to
round-off (dropping the lag would jump by St (V - w), which is 1/40 of (V - w) h at the
switch). The scheme is first order in h (the fluid velocity is frozen at the start of the
step): `ORDER`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from compare.base.jit import pjit, prange
from compare.physics import aggregates as laws

__all__ = ["SizeTables", "move", "ORDER", "INERTIALESS_RATIO", "GRAVITY_AXIS"]

ORDER = 1
INERTIALESS_RATIO = 40.0
GRAVITY_AXIS = 1  # index of x2, the paper's vertical (n = +x2)


@dataclass(frozen=True)
class SizeTables:
    """Per-size laws of one scene at one step size h, indexed by a = 0..a_max (a = 0 unused).

    r: radius (Eq. 7); W: settling velocity (Eq. 12); decay: e^(-h/St_a) (0 where inertialess);
    lag: St_a (1 - e^(-h/St_a)); inertial: 1 where the velocity is integrated with its
    inertia (h/St below the switch);
    s_crit: break-up shear (Eq. 17, +inf for a = 1).
    """

    r: np.ndarray
    W: np.ndarray
    decay: np.ndarray
    lag: np.ndarray
    inertial: np.ndarray
    s_crit: np.ndarray

    @classmethod
    def build(cls, scene, h: float, a_max: int, inertialess: bool = True) -> "SizeTables":
        """The tables of `scene` at step h for sizes up to a_max; with inertialess = False
        every size gets the exact exponential update (no switch)."""
        p, g = scene.particles, scene.aggregates
        a = np.arange(a_max + 1, dtype=float)
        a[0] = 1.0
        St = laws.stokes_number(a, p.St1, g.df, p.density_ratio)
        ratio = np.divide(h, St, out=np.full_like(St, np.inf), where=St > 0)
        inertial = ratio <= (INERTIALESS_RATIO if inertialess else math.inf)
        decay = np.where(inertial, np.exp(-np.where(inertial, ratio, 0.0)), 0.0)
        lag = np.where(St > 0, St * -np.expm1(-np.where(St > 0, ratio, 0.0)), 0.0)
        s_crit = laws.AggregateLaws.from_scene(scene).critical_shear_on(np.arange(a_max + 1))
        return cls(r=laws.radius(a, p.r1, g.df), W=laws.settling_velocity(a, p.W1, g.df),
                   decay=decay, lag=lag, inertial=inertial.astype(np.uint8), s_crit=s_crit)


@pjit
def _move_kernel(n, a, v, u, r, W, decay, lag, inertial, h, lipschitz, dx, e):
    """One exact step for aggregates 0..n-1: v updated in place, displacement into dx.

    e receives each aggregate's extent for the contact search (`cells`): with `lipschitz`,
    r + |dx - u h - W_1 n h| (its motion apart from the flow and a primary's settling),
    else r + |dx|. Returns the largest |dx|."""
    dmax = 0.0
    W1 = W[1]
    for i in prange(n):
        s = a[i]
        if s == 0:  # dead slot (absorbed in a merge), kept until the next build
            dx[i, 0] = 0.0
            dx[i, 1] = 0.0
            dx[i, 2] = 0.0
            e[i] = 0.0
            continue
        w0 = u[i, 0]
        w1 = u[i, 1] - W[s]
        w2 = u[i, 2]
        f = lag[s]
        d0 = v[i, 0] - w0
        d1 = v[i, 1] - w1
        d2 = v[i, 2] - w2
        x0 = w0 * h + f * d0
        x1 = w1 * h + f * d1
        x2 = w2 * h + f * d2
        if inertial[s]:                 # the velocity relaxes towards w
            c = decay[s]
            v[i, 0] = w0 + d0 * c
            v[i, 1] = w1 + d1 * c
            v[i, 2] = w2 + d2 * c
        else:                           # inertialess: the velocity is w (decay < 4e-18)
            v[i, 0] = w0
            v[i, 1] = w1
            v[i, 2] = w2
        dx[i, 0] = x0
        dx[i, 1] = x1
        dx[i, 2] = x2
        step = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if lipschitz:
            q1 = (W1 - W[s]) * h + f * d1
            e[i] = r[s] + math.sqrt(f * f * (d0 * d0 + d2 * d2) + q1 * q1)
        else:
            e[i] = r[s] + step
        dmax = max(dmax, step)
    return dmax


def move(tables: SizeTables, a, v, u, h: float, dx, e, n=None, lipschitz=True) -> float:
    """Advance the velocities v of aggregates of sizes a in the frozen flow u over h; write
    their displacements to dx and contact-search extents to e; return max |dx|."""
    n = a.shape[0] if n is None else n
    return _move_kernel(n, a, v, u, tables.r, tables.W, tables.decay, tables.lag,
                        tables.inertial, h, lipschitz, dx, e)
