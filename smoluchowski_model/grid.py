"""Size grids: the discrete grid 1..K and the geometric fixed-pivot sectional grid.

A grid is a set of integer pivot sizes x_1 < ... < x_K (numbers of primaries). The discrete
grid has x_k = k. The sectional grid keeps every size up to `discrete_below` and continues
with pivots spaced by the ratio `grid_ratio` (rounded to distinct integers) up to
`max_size`; a population of size v between two pivots is carried by them with the
fixed-pivot weights of Kumar & Ramkrishna (1996),

    w_lo = (x_{t+1} - v) / (x_{t+1} - x_t),   w_hi = (v - x_t) / (x_{t+1} - x_t),

which conserve number (w_lo + w_hi = 1) and mass (w_lo x_t + w_hi x_{t+1} = v) exactly.
On the discrete grid every integer is a pivot and the weights are 0 or 1, so the sectional
equations reduce to the discrete ones.

`meanfield.max_size = "auto"` (the default) sizes the grid from the physics: the first
grid reaches `auto_max_size` (twice the largest size stable at the 5 % quantile of the
law of S; `auto_grid` continues it to a multiple of 16 pivots), and `solve` /
`steady_state` extend it fourfold and solve again while more than rtol of the mass reaches
its end, up to `max_size_cap`, where the loss is reported as runaway growth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid", "discrete_grid", "sectional_grid", "grid_from_scene", "AUTO",
           "is_auto", "auto_max_size", "max_size_cap", "auto_grid", "AUTO_GROWTH"]

AUTO = "auto"
AUTO_QUANTILE = 0.05      # the grid's first end: m* at this quantile of the law of S ...
AUTO_MARGIN = 2.0         # ... times this margin
AUTO_FLOOR = 64           # and never below this
AUTO_GROWTH = 4           # each extension multiplies the end by this
AUTO_CAP_PER_N0 = 100     # the automatic grid ends at most at this many times N0 ...
AUTO_CAP = 10**8          # ... and at most here (the largest meanfield.max_size)
DISCRETE_AUTO_CAP = 4096  # ... and at most here on the discrete grid (dense, O(K^3))
SECTIONAL_BUCKET = 16     # an automatic sectional grid has a multiple of this many pivots,
DISCRETE_BUCKET = 256     # a discrete one a multiple of this: few distinct array shapes,
                          # so a new gamma reuses the compiled solver


@dataclass(frozen=True, eq=False)
class Grid:
    """Pivot sizes of a grid. `kind` is "discrete" or "sectional"; `x` float64 [K]."""

    kind: str
    x: np.ndarray

    def __post_init__(self):
        x = np.asarray(self.x, dtype=float)
        if x.ndim != 1 or x.size < 1 or x[0] != 1.0 or np.any(np.diff(x) <= 0) \
                or np.any(x != np.round(x)):
            raise ValueError("grid pivots must be increasing integers starting at 1")
        x.setflags(write=False)
        object.__setattr__(self, "x", x)

    @property
    def K(self) -> int:
        return int(self.x.size)

    @property
    def max_size(self) -> int:
        return int(self.x[-1])

    @property
    def is_discrete(self) -> bool:
        """True when every integer 1..max_size is a pivot."""
        return self.K == self.max_size

    @property
    def widths(self) -> np.ndarray:
        """Sizes represented by each pivot: (x_{k+1} - x_{k-1}) / 2, 1 on the discrete part.

        n_k / widths[k] is a number density per unit size, comparable across grids.
        """
        x = self.x
        if self.K == 1:
            return np.ones(1)
        left = np.concatenate([[x[0] - 1.0], x[:-1]])
        right = np.concatenate([x[1:], [x[-1] + (x[-1] - x[-2])]])
        return 0.5 * (right - left)

    def locate(self, v):
        """Fixed-pivot weights of sizes v: (t, w_lo, w_hi, inside).

        t is the index with x_t <= v < x_{t+1} (t = K - 1 and w_lo = 1 when v = x_K);
        `inside` is False for v > x_K (the size leaves the grid) and for v < 1.
        """
        v = np.asarray(v, dtype=float)
        x = self.x
        t = np.clip(np.searchsorted(x, v, side="right") - 1, 0, self.K - 1)
        inside = (v >= 1.0) & (v <= x[-1])
        last = t >= self.K - 1
        t_hi = np.minimum(t + 1, self.K - 1)
        span = np.where(last, 1.0, x[t_hi] - x[t])
        w_hi = np.where(last, 0.0, (v - x[t]) / span)
        w_lo = 1.0 - w_hi
        return t, w_lo, w_hi, inside

    def spread(self, sizes, counts) -> np.ndarray:
        """Number concentrations on the pivots for `counts` aggregates of given `sizes`.

        Each size is split between its two neighbouring pivots (number and mass conserved);
        sizes beyond the grid raise.
        """
        sizes = np.atleast_1d(np.asarray(sizes, dtype=float))
        counts = np.broadcast_to(np.asarray(counts, dtype=float), sizes.shape)
        t, w_lo, w_hi, inside = self.locate(sizes)
        if not np.all(inside):
            bad = sizes[~inside][0]
            raise ValueError(f"size {bad:g} lies outside the grid [1, {self.max_size}]")
        n = np.zeros(self.K)
        np.add.at(n, t, w_lo * counts)
        np.add.at(n, np.minimum(t + 1, self.K - 1), w_hi * counts)
        return n


def discrete_grid(K: int) -> Grid:
    """Every size 1..K."""
    K = int(K)
    if K < 1:
        raise ValueError(f"K = {K} is not allowed: must be an integer >= 1")
    return Grid("discrete", np.arange(1, K + 1, dtype=float))


def sectional_grid(max_size: int, ratio: float = 1.1, discrete_below: int = 32) -> Grid:
    """Sizes 1..discrete_below, then pivots round(x ratio^i) (distinct), up to max_size.

    The last pivot is max_size itself. With ratio close to 1 (or discrete_below >=
    max_size) the grid becomes the discrete grid.
    """
    max_size, discrete_below = int(max_size), int(discrete_below)
    ratio = float(ratio)
    if max_size < 1 or discrete_below < 1 or not ratio > 1.0:
        raise ValueError("sectional grid needs max_size >= 1, discrete_below >= 1, ratio > 1")
    head = np.arange(1, min(discrete_below, max_size) + 1, dtype=float)
    if head[-1] >= max_size:
        return Grid("sectional", head)
    pivots = list(head)
    v = head[-1]
    while True:
        v = v * ratio
        p = float(np.round(v))
        if p <= pivots[-1]:
            p = pivots[-1] + 1.0
            v = p
        if p >= max_size:
            break
        pivots.append(p)
    if max_size - pivots[-1] < 0.5 * (pivots[-1] - pivots[-2]) and pivots[-1] > head[-1]:
        pivots[-1] = float(max_size)
    else:
        pivots.append(float(max_size))
    return Grid("sectional", np.array(pivots))


def is_auto(scene) -> bool:
    """True when meanfield.max_size is "auto" (the grid is sized and extended by the model)."""
    return scene.meanfield.max_size == AUTO


def max_size_cap(scene) -> int:
    """Largest end an automatic grid is extended to: 100 N0 (the box holds N0 primaries:
    a distribution with mass beyond 100 N0 has left anything the box can hold, runaway
    growth), at most 1e8, at most 4000 on the discrete grid (dense matrices), never below
    `AUTO_FLOOR` or 2 a0.

    The mean field itself knows no N0: at the paper's erosion point with d_f = 2.3 its
    steady state has alpha_inf = 2.7e4 and 1e-10 of its mass beyond 1.5e6 = 15 N0."""
    p = scene.particles
    cap = min(AUTO_CAP_PER_N0 * int(p.N0), AUTO_CAP)
    if scene.meanfield.grid == "discrete":
        cap = min(cap, DISCRETE_AUTO_CAP)
    return max(cap, AUTO_FLOOR, 2 * int(p.a0))


def auto_max_size(scene, law=None) -> int:
    """The first end of an automatic grid: AUTO_MARGIN x m*(S_q), m* the largest size stable
    at shear S_q (Eq. 17 with the scene's threshold zeta, `aggregates.zeta_break`), S_q the
    AUTO_QUANTILE quantile of the law of S; clipped to [AUTO_FLOOR, `max_size_cap`].

    Larger aggregates form only in the rarer calm moments. At the paper's scale (three
    rules, gamma 4-12, d_f 1.5-2.3, closures formation and formation_crossing) the steady
    distribution holds less than 1e-10 of its mass beyond 1.8 m*(S_q), and at d_f = 2.3
    already beyond 0.11 m*(S_q) (m* varies as S^(-1/q), most steeply at high d_f)."""
    from compare.physics import aggregates as agg_laws
    from compare.physics import shear as shear_laws

    law = shear_laws.shear_law(scene) if law is None else law
    cap = max_size_cap(scene)
    S_q = float(law.quantile(AUTO_QUANTILE))
    m = int(agg_laws.AggregateLaws.from_scene(scene).max_stable_size(S_q, cap=10 * cap))
    size = int(math.ceil(AUTO_MARGIN * m))
    return int(min(max(size, AUTO_FLOOR, 2 * int(scene.particles.a0)), cap))


def auto_grid(scene, size: int) -> Grid:
    """The scene's grid (meanfield.grid, grid_ratio, discrete_below) reaching at least
    `size`, continued to a multiple of SECTIONAL_BUCKET pivots (sectional) or of
    DISCRETE_BUCKET sizes (discrete), so that nearby scenes share array shapes and with
    them the compiled solver."""
    mf = scene.meanfield
    size = int(size)
    if mf.grid == "discrete":
        return discrete_grid(-(-size // DISCRETE_BUCKET) * DISCRETE_BUCKET)
    grid = sectional_grid(size, mf.grid_ratio, mf.discrete_below)
    while grid.K % SECTIONAL_BUCKET:
        size = max(size + 1, int(math.ceil(size * mf.grid_ratio)))
        grid = sectional_grid(size, mf.grid_ratio, mf.discrete_below)
    return grid


def grid_from_scene(scene, max_size=None) -> Grid:
    """The grid named by meanfield.grid, max_size, grid_ratio and discrete_below.

    max_size overrides meanfield.max_size; "auto" gives the automatic grid's first grid,
    `auto_grid` at `auto_max_size`."""
    mf = scene.meanfield
    size = mf.max_size if max_size is None else max_size
    if size == AUTO:
        return auto_grid(scene, auto_max_size(scene))
    if mf.grid == "discrete":
        return discrete_grid(size)
    return sectional_grid(size, mf.grid_ratio, mf.discrete_below)
