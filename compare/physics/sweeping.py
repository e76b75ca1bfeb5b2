"""How much sooner an aggregate settling at W meets its first passage than one at rest: a
Monte Carlo of the flow's own modes along settling paths.

An aggregate settling at speed W crosses the frozen part of the flow's structure: along
x(t) = x0 - W t e_2 the strain of mode k turns by the phase kappa_2 W t on top of its OU
amplitude. That changes the strain it sees in two ways: the roughness of S at short lags,
which sets a first passage from just below a barrier, is the OU amplitudes' own and does
not change, while its excursions end sooner. A one-dimensional Markov model of S (the
size x shear closure, `smoluchowski_model.shear_resolved`) can only be sped up as a whole;
`passage_speedup` finds by how much, so that its mean first-passage times match those of
the flow:

    g(W) = mean over levels b of T(b; 0) / T(b; W),

T(b; W) the mean time for S seen along a path settling at W, started from its stationary
law below b, to be first seen above b at checks every `dt`; the levels are the upper
quantiles `LEVELS` of the law of S, where the barriers of the aggregates that break lie.
The paths run in `n_flows` independent realizations of the flow (`compare.physics.modes`:
the same modes, OU amplitudes and projection as the particle engine; its three largest
modes hold most of the strain, so one realization over 100 tau_f leaves g(4.8) uncertain by
about 4 %, whatever the number of paths); each is advected by the flow and settles
at W (dx/dt = u - W e_2: a tracer, inertia left out; without the advection the speed-up is
larger, 1.17 against 1.14 at W = 1.2 in the paper's flow). Trials start at every `epoch`
from the paths then below b, each ending at its first passage: T is the time at risk over
the passages. T(b; 0) pools the paths up to REF_SPEED, whose speed-up (growing like W^2) is
below the sampling error; the table's error is statistical (about 1 / sqrt(passages) per
entry).

The earlier estimate, the strain's integral time along the path
(`passage.sweeping_time_factor`), counts the excursions' shorter life as a faster process
altogether and overstates the speed-up at moderate W (1.27 at W = 0.6 in the paper's flow,
where the first passages are 4 % sooner).

Positions are not wrapped into the box: the flow is periodic, and the phases are taken of
the unwrapped positions, so nothing depends on where a path stands.
"""

from __future__ import annotations

import numpy as np

from compare.physics.modes import FlowModes, ou_coefficients, project, random_amplitudes

__all__ = ["LEVELS", "W_STEPS", "REF_SPEED", "passage_speedup", "speedup_at"]

LEVELS = (0.1, 0.03, 0.01)          # upper quantiles of the law of S: the barriers b
W_STEPS = (0.0, 0.075, 0.15, 0.3, 0.6, 1.2, 2.4, 4.8, 9.6, 19.2, 38.4)   # x L / (4 tau_f)
REF_SPEED = 0.15     # x L / (4 tau_f): the paths up to this speed are the reference at rest


def _strain_norm(w_imag, kappa):
    """S = sqrt(2 S_ij S_ij) from the imaginary parts of the phased amplitudes [N, M, 3]."""
    grad = -2.0 * np.einsum("nmi,mj->nij", w_imag, kappa)
    sym = 0.5 * (grad + np.swapaxes(grad, 1, 2))
    return np.sqrt(2.0 * (sym * sym).sum((1, 2)))


def passage_speedup(modes: FlowModes, law, dt: float, *, W=None, n_paths: int = 1000,
                    t_total: float = 100.0, epoch: float = 10.0, levels=LEVELS,
                    seed: int = 0, n_flows: int = 1):
    """(W [n], g [n], passages [len(levels), n]): the speed-up g(W) of first passage along
    paths settling at each W (default `W_STEPS` x L / (4 tau_f)), `n_paths` paths each in
    each of `n_flows` independent realizations of the flow, for `t_total` (in tau_f) at
    checks every dt (module docstring; the times at risk and passages summed over the
    flows). law: the law of S of the modes (`compare.physics.shear.ShearLaw`)."""
    tau_f = float(modes.tau_f)
    if not 0.0 < dt <= 0.1 * tau_f:
        raise ValueError(f"dt = {dt!r} is out of range: 0 < dt <= 0.1 tau_f")
    W = np.asarray(W_STEPS, float) * modes.L / (4.0 * tau_f) if W is None \
        else np.asarray(W, float)
    risk, hits = 0.0, 0.0
    for flow in range(int(n_flows)):
        r, h = _one_flow(modes, law, dt, W, n_paths, t_total, epoch, levels,
                         np.random.default_rng([seed, flow]))
        risk, hits = risk + r, hits + h
    T = risk / np.maximum(hits, 1.0)
    # the reference: every path slow enough that its speed-up is below the sampling error
    # (g - 1 grows like W^2: 0.2 % at REF_SPEED in the paper's flow), pooled
    ref = W <= REF_SPEED * modes.L / (4.0 * tau_f)
    T0 = risk[:, ref].sum(1) / np.maximum(hits[:, ref].sum(1), 1.0)
    g = (T0[:, None] / T).mean(0)
    return W, g, hits


def _one_flow(modes, law, dt, W, n_paths, t_total, epoch, levels, rng):
    """(time at risk, passages) [len(levels), len(W)] in one realization of the flow."""
    tau_f = float(modes.tau_f)
    kappa = np.asarray(modes.kappa, float)
    nW = W.size
    x = rng.random((nW * n_paths, 3)) * modes.L
    fall = np.repeat(W, n_paths) * dt
    u_hat = random_amplitudes(modes, rng)                             # [M, 3]
    decay, noise = ou_coefficients(modes, dt)

    b = np.array([float(law.isf(q)) for q in levels])
    alive = np.zeros((b.size, nW * n_paths), bool)
    risk = np.zeros((b.size, nW))
    hits = np.zeros((b.size, nW))
    steps = int(round(t_total * tau_f / dt))
    restart = max(1, int(round(epoch * tau_f / dt)))
    for s in range(steps):
        w = np.exp(1j * (x @ kappa.T))[:, :, None] * u_hat[None]      # [N, M, 3]
        S = _strain_norm(w.imag, kappa)
        if s % restart == 0:
            alive |= S[None, :] < b[:, None]
        else:
            passed = alive & (S[None, :] > b[:, None])
            hits += passed.reshape(b.size, nW, n_paths).sum(2)
            alive &= ~passed
        risk += alive.reshape(b.size, nW, n_paths).sum(2) * dt
        # advected by the flow (a tracer: inertia left out) and settling along -e_2
        x += dt * 2.0 * w.real.sum(1)
        x[:, 1] -= fall
        xi = rng.standard_normal((modes.M, 3)) + 1j * rng.standard_normal((modes.M, 3))
        u_hat = project(modes.k, decay * u_hat + noise[:, None] * xi)
    return risk, hits


def speedup_at(W_table, g_table, W):
    """g at settling speeds W from a `passage_speedup` table: linear in ln(1 + W / W_1)
    (W_1 the table's first non-zero speed), continued past its end with its last slope."""
    W_table = np.asarray(W_table, float)
    g_table = np.asarray(g_table, float)
    w1 = float(W_table[W_table > 0][0])
    lt = np.log1p(W_table / w1)
    lw = np.log1p(np.asarray(W, float) / w1)
    slope = (g_table[-1] - g_table[-2]) / (lt[-1] - lt[-2])
    inside = np.interp(lw, lt, g_table)
    return np.where(lw > lt[-1], g_table[-1] + slope * (lw - lt[-1]), inside)
