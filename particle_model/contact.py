"""When two aggregates moving on straight lines over a step first touch
(docs/numerics.md#contact-detection).

Over a step every aggregate moves on the straight line X(s) = x0 + s dx, s = t / h in [0, 1]
(x0 in [0, L), dx its displacement). A pair with relative position d (minimum image) and
relative displacement w touches first at the smaller root of |d + w s|^2 = R^2, R = r_i + r_j,
and only while approaching (d . w < 0 there): pairs that already overlap but separate, such as
the touching fragments of one break-up, do not merge.
"""

from __future__ import annotations

import math

from compare.base.jit import jit

__all__ = ["contact_fraction", "pair_time", "wrap_delta"]


@jit(inline="always")
def wrap_delta(d, L):
    """d folded into [-L/2, L/2] (minimum image), for |d| < 3 L / 2."""
    if d > 0.5 * L:
        return d - L
    if d < -0.5 * L:
        return d + L
    return d


@jit(inline="always")
def contact_fraction(d0, d1, d2, w0, w1, w2, R, s_max):
    """First s in [0, s_max] with |d + w s| = R while approaching; -1 if none."""
    b = d0 * w0 + d1 * w1 + d2 * w2
    if b >= 0.0:
        return -1.0
    c = d0 * d0 + d1 * d1 + d2 * d2 - R * R
    if c <= 0.0:
        return 0.0
    a = w0 * w0 + w1 * w1 + w2 * w2
    disc = b * b - a * c
    if disc < 0.0:
        return -1.0
    s = c / (math.sqrt(disc) - b)
    if s <= s_max:
        return s
    return -1.0


@jit(inline="always")
def pair_time(x0, dx, i, j, R, L, s0):
    """Contact fraction of the pair (i, j) searched from s0 on; -1 if none before s = 1."""
    w0 = dx[j, 0] - dx[i, 0]
    w1 = dx[j, 1] - dx[i, 1]
    w2 = dx[j, 2] - dx[i, 2]
    d0 = wrap_delta(x0[j, 0] - x0[i, 0] + w0 * s0, L)
    d1 = wrap_delta(x0[j, 1] - x0[i, 1] + w1 * s0, L)
    d2 = wrap_delta(x0[j, 2] - x0[i, 2] + w2 * s0, L)
    s = contact_fraction(d0, d1, d2, w0, w1, w2, R, 1.0 - s0)
    if s < 0.0:
        return -1.0
    return s0 + s

