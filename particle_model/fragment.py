"""Shear break-up after each step (docs/numerics.md#break-up-pass; paper Sec. 2.4, Eq. 17).

An aggregate of size a >= 2 breaks when the shear S at its centre exceeds S_crit(a); it then
breaks in a cascade at that S until every piece is at most m*(S) (`max_stable_size`). The law
of each split and the cascade are drawn by `sampling.sample_cascade` from the law of
`compare.physics.fragments`, so the particle engine and the mean-field model share one
fragment law. Placement: fragment 0
keeps the aggregate's position, fragment i >= 1 sits at distance r(a1) + r(a2) of its split
from the fragment it split off, in a uniformly random direction; all keep the velocity.

Numba's random state is seeded at the start of every pass from (seed, step), so the pass
depends only on the state and the step index (exact resume).
"""

from __future__ import annotations

import math

import numpy as np

from compare.base.jit import jit
from compare.physics import fragments as fragment_laws
from compare.physics.aggregates import max_stable_size

from .sampling import sample_cascade
from .tallies import retally

__all__ = ["break_up", "scene_law", "stable_sizes"]


@jit
def _unit_vector():
    while True:
        e0 = np.random.standard_normal()
        e1 = np.random.standard_normal()
        e2 = np.random.standard_normal()
        norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if norm > 0.0:
            return e0 / norm, e1 / norm, e2 / norm


@jit
def _break_kernel(rows, ms, x, v, a, n, code, c, sigma, r, L, seed, t, count, exposure, last,
                  ev_parent, ev_n, frag_sizes):
    """Break aggregates rows[q] at thresholds ms[q] (ascending rows). New fragments are
    appended from slot n on; returns the new number of aggregates. Per event q, ev_parent[q]
    is the parent size and ev_n[q] the number of fragments; their sizes are concatenated in
    frag_sizes."""
    np.random.seed(seed)
    big = 1
    for q in range(rows.shape[0]):
        big = max(big, a[rows[q]])
    sizes = np.empty(big, dtype=np.int64)
    parent = np.empty(big, dtype=np.int64)
    s1 = np.empty(big, dtype=np.int64)
    s2 = np.empty(big, dtype=np.int64)
    pos = np.empty((big, 3))
    used = 0
    for q in range(rows.shape[0]):
        i = rows[q]
        A = a[i]
        nf = sample_cascade(A, ms[q], code, c, sigma, sizes, parent, s1, s2)
        for d in range(3):
            pos[0, d] = x[i, d]
        for f in range(1, nf):
            p = parent[f]
            dist = r[s1[f]] + r[s2[f]]
            e0, e1, e2 = _unit_vector()
            pos[f, 0] = pos[p, 0] + dist * e0
            pos[f, 1] = pos[p, 1] + dist * e1
            pos[f, 2] = pos[p, 2] + dist * e2
        retally(count, exposure, last, A, -1, t)
        a[i] = sizes[0]
        retally(count, exposure, last, sizes[0], 1, t)
        for f in range(1, nf):
            j = n
            n += 1
            for d in range(3):
                xf = pos[f, d] - L * math.floor(pos[f, d] / L)
                x[j, d] = xf - L if xf >= L else xf
                v[j, d] = v[i, d]
            a[j] = sizes[f]
            retally(count, exposure, last, sizes[f], 1, t)
        ev_parent[q] = A
        ev_n[q] = nf
        frag_sizes[used:used + nf] = sizes[:nf]
        used += nf
    return n


def break_up(scene_law, rows, S, x, v, a, n, tables, L, seed, t, count, exposure, last,
             falling=None):
    """Break the aggregates rows (S[q] > S_crit at row q) in place; returns
    (n_new, parent sizes, fragments per event, concatenated fragment sizes).

    scene_law = (code, c, sigma, gamma, df, zeta_break). x, v, a need room for n_new rows
    (at most N0, the number of primaries). falling: -tables.s_crit[2:], when the caller
    keeps it, so that m*(S) is read from the thresholds (`stable_sizes`) instead of
    computed."""
    code, c, sigma, gamma, df, zeta = scene_law
    if falling is None:
        ms = np.atleast_1d(max_stable_size(S, gamma, df, zeta)).astype(np.int64)
    else:
        ms = stable_sizes(falling, S)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    ev_parent = np.empty(rows.shape[0], dtype=np.int64)
    ev_n = np.empty(rows.shape[0], dtype=np.int64)
    frag_sizes = np.empty(int(a[rows].sum()), dtype=np.int64)
    n_new = _break_kernel(rows, ms, x, v, a, n, code, c, sigma, tables.r, L, seed, t, count,
                          exposure, last, ev_parent, ev_n, frag_sizes)
    return n_new, ev_parent, ev_n, frag_sizes[:int(ev_n.sum())]


def stable_sizes(falling, S):
    """m*(S) of `max_stable_size` from the thresholds: one plus the number of sizes a >= 2
    with S_crit(a) >= S, falling = -S_crit(a) for a = 2.. (rising: S_crit falls with a).
    The same sizes as the formula's, since both apply the test S > S_crit(a) of Eq. 17 to
    the same thresholds (tests/particle_model/test_fragment.py); capped at the table's
    largest size, which no fragment of a breaking aggregate reaches."""
    return 1 + np.searchsorted(falling, -np.asarray(S, dtype=float), side="right")


def scene_law(scene):
    """(code, c, sigma, gamma, df, zeta_break): what `break_up` needs of the scene."""
    code, c, sigma = fragment_laws.law_parameters_from_scene(scene)
    g = scene.aggregates
    return (int(code), float(c), float(sigma), g.gamma, g.df, g.zeta_break)
