"""The initial state of a particle run: uniform positions (paper Sec. 2.6), uniform positions
without overlaps, or positions and sizes given by the caller."""

from __future__ import annotations

import numpy as np

from compare.base.jit import jit

__all__ = ["INITIAL_STATES", "place"]

INITIAL_STATES = ("uniform", "separated")


def place(initial, rng, x, a, *, N0: int, a0: int, L: float, r0: float, seed: int):
    """Fill the slots x [n, 3], a [n] with the initial state; returns (n, the given
    velocities [n, 3] or None).

    initial: "uniform" (N0 // a0 aggregates of a0 primaries at positions drawn from rng),
    "separated" (the same, redrawn until no two of radius r0 overlap), or a mapping with
    arrays x [n, 3] in [0, L) and a [n] (sizes summing to N0) and optionally v [n, 3]."""
    if not isinstance(initial, str):
        return _given(initial, x, a, N0, L)
    if initial not in INITIAL_STATES:
        raise ValueError(f"initial = {initial!r} is unknown: must be one of "
                         f"{', '.join(map(repr, INITIAL_STATES))} or a mapping of "
                         f"arrays x, a (and v)")
    n = N0 // a0
    x[:n] = rng.uniform(0.0, L, (n, 3))
    _initial_sizes(a, n, a0)
    if initial == "separated":
        _separate(x[:n], 2.0 * r0, L, np.random.default_rng([seed, 0x5E9]))
    return n, None


@jit
def _initial_sizes(a, n, a0):
    for i in range(n):
        a[i] = a0


def _separate(x, dmin, L, rng) -> None:
    """Redraw positions x [n, 3] (in place, uniform in the box) until no two lie closer than
    dmin (periodic)."""
    from scipy.spatial import cKDTree

    while True:
        pairs = cKDTree(x, boxsize=L).query_pairs(dmin, output_type="ndarray")
        if len(pairs) == 0:
            return
        bad = np.unique(pairs[:, 1])
        x[bad] = rng.uniform(0.0, L, (bad.size, 3))


def _given(initial, x_out, a_out, N0, L):
    """The caller's state copied into the slots: (n, velocities or None)."""
    try:
        x = np.asarray(initial["x"], dtype=float)
        a = np.asarray(initial["a"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"initial state needs arrays 'x' [n, 3] and 'a' [n]: {exc}") from None
    n = a.shape[0] if a.ndim == 1 else -1
    if x.shape != (n, 3) or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"initial state: x must be [n, 3] and a [n] integers, got x "
                         f"{x.shape}, a {a.shape} {a.dtype}")
    if (a < 1).any() or int(a.sum()) != N0:
        raise ValueError(f"initial state: sizes must be >= 1 and sum to particles.N0 = "
                         f"{N0}, got sum {int(a.sum())}")
    if not (np.isfinite(x).all() and (x >= 0).all() and (x < L).all()):
        raise ValueError(f"initial state: positions must lie in [0, L = {L})")
    x_out[:n] = x
    a_out[:n] = a
    if "v" not in initial:
        return n, None
    v = np.asarray(initial["v"], dtype=float)
    if v.shape != (n, 3) or not np.isfinite(v).all():
        raise ValueError(f"initial state: v must be finite [n, 3], got {v.shape}")
    return n, v
