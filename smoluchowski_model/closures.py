"""Fragmentation closures of the mean-field model (docs/meanfield.md#fragmentation-closures).

The particle model breaks an aggregate of size a whenever the local shear S exceeds
S_crit(a) (Eq. 17) at a check, and every piece is re-checked at the same S (the cascade).
A mean-field closure must say how often that happens and what comes out. All closures are
built from `compare.physics.shear` (the law of S, its collision-weighted version),
`compare.physics.crossings` (the crossing probability, the correlation time of S) and
`compare.physics.fragments` (the exact split laws), on the grid's pivots:

- `formation` (F1): an aggregate formed at shear S with S > S_crit breaks at once and
  cascades at that S. The S at a shear-driven collision has the collision-weighted law
  (density s f(s) / <S>); at a settling-driven collision the unweighted one (a combined
  kernel is split in proportion to the two mechanisms, see `kernels`). The result of
  forming size a is the formation map Phi[:, a] = sum_m w_m E_m(a, .), w_m = P(m*(S) = m)
  and E_m the cascade at threshold m, so sum_k x_k Phi[k, a] = x_a.
- `renewal` (F2): S seen by an aggregate is renewed after the Eulerian correlation time of S
  (`shear.shear_correlation_time`, or meanfield.renewal_time); an aggregate of size a
  breaks at rate P(S > S_crit(a)) / tau_L, and its fragments are the cascade at the new S
  conditional on S > S_crit(a).
- `crossing` (F3): checks every run.dt, as in the particle model: the rate is
  P(S_n <= S_crit < S_{n+1}) / dt (`shear.crossing_probability` at lag dt, which grows like
  dt^(-1/2)). The fragments are one binary split: S_{n+1} exceeds S_crit by O(dt^(1/2)),
  so the pieces, whose thresholds are larger by (a / a_1)^q, are stable (exact as dt -> 0;
  a cascade needs an overshoot of 26 % for a half-size piece at d_f = 2).
- `formation_renewal`, `formation_crossing`: F1 for new aggregates together with F2 or F3
  for existing ones. formation_crossing is the particle model's own mechanism.
- `measured`: rates and fragment matrices given as arrays (`MeasuredClosure`).

The cascade averaged over thresholds is computed for all thresholds at once. With
H[:, a] = sum_{m < a} w_m E_m(a, .) (the break-up part of Phi),

    H[:, a] = sum_{j < a} b(j | a) [ P(j <= m* < a) e_j + H[:, j] ],

one triangular solve with K right-hand sides (O(K^3), BLAS), instead of one cascade table
per threshold; `cascade_table` from the shared fragment laws checks it in the tests. On a
sectional grid b is the fixed-pivot daughter matrix and "size" means pivot.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.interpolate import CubicSpline

from compare.base.errors import UsageError
from compare.base.scene import CLOSURES
from compare.physics import aggregates as agg_laws
from compare.physics import crossings as crossing_laws
from compare.physics import fragments as frag_laws
from compare.physics import shear as shear_laws

from .grid import Grid
from .kernels import SHEAR

__all__ = [
    "CLOSURES",
    "Closure",
    "MeasuredClosure",
    "daughters_on_grid",
    "threshold_probabilities",
    "cascade_at_shear",
    "formation_map",
    "fragmentation_operator",
    "check_fragments",
    "renewal_closure",
    "crossing_rates",
    "crossing_rate_slope",
    "build_closure",
]

_CROSSING_NODES = 192    # nodes of the crossing probability's table, equispaced in log S
_CROSSING_TAIL = 1e-40   # the table spans the thresholds where cdf and sf exceed this
_SUBCELLS = 16           # sub-intervals per sectional cell for the fragment mean


@dataclass(frozen=True, eq=False)
class Closure:
    """What a closure adds to the equations on one grid.

    maps: per driver (SHEAR / SETTLING) the formation map [K, K] or absent (identity);
    operator: the constant fragmentation operator F [K, K] (or None); rate: break-up rate
    per pivot [K] (zeros where none); info: closure parameters for the Dataset attrs.
    """

    name: str
    maps: dict = field(default_factory=dict)
    operator: np.ndarray | None = None
    rate: np.ndarray | None = None
    info: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class MeasuredClosure:
    """Closure from tallies: rate[k-1] per unit time for size k and daughters[k-1, n-1]
    the expected fragments of size k per break-up of size n (discrete grid; on a sectional
    grid the same per pivot, each column carrying its parent's mass on the pivots);
    optionally a formation map [K, K] applied to every newly formed aggregate."""

    rate: np.ndarray
    daughters: np.ndarray
    formation: np.ndarray | None = None


# ------------------------------------------------------------------------ split laws on a grid
def daughters_on_grid(grid: Grid, law_kwargs: dict) -> np.ndarray:
    """B[k, n]: expected fragments at pivot k from one binary split of pivot size x_n.

    Discrete grid: `fragments.daughter_matrix`. Sectional grid: the split law of
    `fragments.fragment_interval`, each cell between pivots cut into up to 16 integer
    sub-intervals whose mass sits at their mean size, spread on the two pivots with the
    fixed-pivot weights; number (2) and mass (x_n) of every column are then exact.
    """
    if grid.is_discrete:
        return frag_laws.daughter_matrix(grid.K, **law_kwargs)
    x = grid.x
    K = grid.K
    u = np.linspace(0.0, 1.0, _SUBCELLS + 1)
    # every column n >= 1 at once: cells k = 0..n, (x_{k-1}, min(x_k, a - 1)], x_{-1} = 0,
    # a = x_n, each cut at the rounded points of 16 equal parts; empty parts (repeated
    # edges) hold no integer: dropped
    n_all, k_all = np.nonzero(np.tri(K, dtype=bool)[1:])
    n_all += 1
    a_all = x[n_all]
    lo = np.where(k_all == 0, 0.0, x[np.maximum(k_all - 1, 0)])
    hi = np.minimum(x[k_all], a_all - 1.0)
    keep = hi > lo
    n_all, k_all, a_all, lo, hi = n_all[keep], k_all[keep], a_all[keep], lo[keep], hi[keep]
    edges = np.round(lo[:, None] + (hi - lo)[:, None] * u[None, :])
    edges[:, 0], edges[:, -1] = lo, hi
    width = edges[:, 1:] > edges[:, :-1]
    p = edges[:, :-1][width]
    q = edges[:, 1:][width]
    kk = np.broadcast_to(k_all[:, None], width.shape)[width]
    nn = np.broadcast_to(n_all[:, None], width.shape)[width]
    a = x[nn]
    first = frag_laws.fragment_interval(a, p, q, **law_kwargs)
    second = frag_laws.fragment_interval(a, a - q - 1.0, a - p - 1.0, **law_kwargs)
    count = first + second
    v = 0.5 * (p + 1.0 + q)                           # mean of the integers p+1 .. q
    # sub-interval (p, q] lies in the cell (x_{k-1}, x_k]: weights on pivots k-1, k
    left = np.where(kk == 0, 0, kk - 1)
    span = np.where(kk == 0, 1.0, x[kk] - x[left])
    w_hi = np.where(kk == 0, 1.0, (v - x[left]) / span)
    # per column, its upper pivots' shares then its lower ones', in the order of the cells
    B = np.zeros((K, K))
    flat = B.reshape(-1)
    order = np.argsort(nn, kind="stable")
    for idx, w in ((kk, w_hi), (left, 1.0 - w_hi)):
        np.add.at(flat, (idx * K + nn)[order], (count * w)[order])
    for n in range(1, K):
        _fix_column(B[:, n], x, x[n])
    return B


def _fix_column(col, x, a):
    """Restore the exact number (2) and mass (a) of a split column by moving a little
    number between the pivot that carries the most mass and its heavier neighbour (a
    change at the level of the sub-interval quadrature error)."""
    col *= 2.0 / col.sum()
    err = a - np.dot(x, col)
    if abs(err) <= 1e-13 * a:
        return
    k = int(np.argmax(col * x))
    nbrs = [j for j in (k - 1, k + 1) if 0 <= j < col.size and col[j] > 0]
    if not nbrs:
        return
    j = max(nbrs, key=lambda i: col[i])
    delta = err / (x[j] - x[k])
    if col[j] + delta >= 0 and col[k] - delta >= 0:
        col[j] += delta
        col[k] -= delta


# ------------------------------------------------------------------------ law of S on pivots
def threshold_probabilities(law, s_crit):
    """(P_stable [K], P_between [K, K]) for critical shears s_crit [K] (inf: never breaks).

    P_stable[n] = P(S <= s_n); P_between[k, n] = P(s_n < S <= s_k) for s_k >= s_n, the
    probability that pivot k is stable but pivot n is not (0 otherwise). Differences are
    taken in the sf where both thresholds lie above the median, so the tails keep their
    relative precision.
    """
    s = np.asarray(s_crit, dtype=float)
    finite = np.isfinite(s)
    cdf = np.ones(s.shape)
    sf = np.zeros(s.shape)
    cdf[finite] = law.cdf(s[finite])
    sf[finite] = law.sf(s[finite])
    upper = sf < 0.5
    # P(s_n < S <= s_k): rows k, columns n
    by_sf = sf[None, :] - sf[:, None]
    by_cdf = cdf[:, None] - cdf[None, :]
    between = np.where(upper[None, :], by_sf, by_cdf)
    between = np.where(s[:, None] >= s[None, :], np.maximum(between, 0.0), 0.0)
    return cdf, between


def cascade_at_shear(B, between):
    """H[:, n] = sum_{m < x_n} w_m E_m(x_n, .): the cascade at a random threshold, for every
    pivot n, from the split matrix B [K, K] and P_between of `threshold_probabilities`.

    Solves H (diag(1 - B_nn) - triu(B, 1)) = R, R[k, n] = B[k, n] P_between[k, n] (k < n);
    the diagonal term is the share of a split that the fixed-pivot rule gives back to the
    parent's own pivot (zero on the discrete grid).
    """
    K = B.shape[0]
    A = np.triu(B, 1)
    R = A * between
    M = np.diag(1.0 - np.diag(B)) - A
    Ht = scipy.linalg.solve_triangular(M.T, R.T, lower=True, check_finite=False)
    return Ht.T.reshape(K, K)


def formation_map(B, law, s_crit):
    """Phi [K, K]: what forming pivot size n turns into when S has law `law` (F1)."""
    stable, between = threshold_probabilities(law, s_crit)
    return np.diag(stable) + cascade_at_shear(B, between)


def fragmentation_operator(rate, daughters):
    """F = B diag(rate) - diag(rate): gain of fragments minus loss of the parents."""
    rate = np.asarray(rate, dtype=float)
    return np.asarray(daughters, dtype=float) * rate[None, :] - np.diag(rate)


def check_fragments(rate, daughters, x, rtol=1e-8):
    """Raise unless every size that breaks (rate > 0) gives fragments of its own mass."""
    rate = np.asarray(rate, dtype=float)
    mass = np.asarray(x, dtype=float) @ np.asarray(daughters, dtype=float)
    bad = (rate > 0) & (np.abs(mass - x) > rtol * x)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"size {x[k]:g} breaks (rate {rate[k]:.3g}) but its fragments carry "
                         f"mass {mass[k]:.6g}: daughters[:, {k}] must carry the parent's mass")


def renewal_closure(B, law, s_crit, tau):
    """F2 operator and rates: rate P(S > s_n) / tau, fragments H[:, n] / P(S > s_n)."""
    s = np.asarray(s_crit, dtype=float)
    _, between = threshold_probabilities(law, s)
    H = cascade_at_shear(B, between)
    finite = np.isfinite(s)
    sf = np.zeros(s.shape)
    sf[finite] = law.sf(s[finite])
    rate = sf / tau
    return H / tau - np.diag(rate), rate


def clear_caches() -> None:
    """Forget the flow tables this process computed (the crossing-rate spline), so that the
    next closure costs what a new flow's costs; compiled code is kept."""
    _crossing_spline.cache_clear()


@functools.lru_cache(maxsize=32)
def _crossing_spline(kmax2, L, beta, mean_shear, rho):
    """P(S_n <= s < S_{n+1}) at lag parameter rho as a vectorised function of s, tabulated
    once per flow and check interval on the fixed range where it can exceed 1e-40.

    P <= min(cdf(s), sf(s)), so outside [quantile(1e-40), isf(1e-40)] of the law of S it
    is below 1e-40 (a break-up rate of 1e-40 / dt) and is set to 0. Inside, the smooth
    log(P / (cdf sf)) (P / (cdf sf) = 1 at rho = 0) is a cubic spline in log s on
    `_CROSSING_NODES` equispaced nodes (relative error ~1e-5 for the paper's flow). The
    thresholds, and with them gamma, d_f and the rule, do not enter: a new scene of a sweep
    reuses the table (kept on disk by `cache.table`)."""
    from .cache import source_hash, table

    law = shear_laws.shear_law_from_parameters(kmax2, L, beta, mean_shear)
    lo, hi = float(law.quantile(_CROSSING_TAIL)), float(law.isf(_CROSSING_TAIL))
    logs = np.linspace(math.log(lo), math.log(hi), _CROSSING_NODES)

    def log_cs(s):
        with np.errstate(divide="ignore"):
            return np.log(law.cdf(s)) + np.log(law.sf(s))

    def compute():
        s = np.exp(logs)
        P = crossing_laws.crossing_probability(law, s, rho)
        return {"g": np.log(np.maximum(P, 1e-300)) - log_cs(s)}

    key = {"flow": [int(kmax2), float(L), float(beta), float(mean_shear)], "rho": float(rho),
           "range": [lo, hi], "nodes": _CROSSING_NODES,
           "source": source_hash("compare.physics.crossings", "compare.physics.chi",
                                 "compare.physics.shear", "compare.physics.modes")}
    spline = CubicSpline(logs, table("crossing", key, compute)["g"])

    def P(s):
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape)
        inside = (s > lo) & (s < hi)
        if np.any(inside):
            v = s[inside]
            out[inside] = np.exp(spline(np.log(v)) + log_cs(v))
        return out

    def slope(s):
        """dP/ds of the table: P (g'(log s) / s + pdf / cdf - pdf / sf), 0 outside."""
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape)
        inside = (s > lo) & (s < hi)
        if np.any(inside):
            v = s[inside]
            f = law.pdf(v)
            dlog = spline(np.log(v), 1) / v + f / law.cdf(v) - f / law.sf(v)
            out[inside] = np.exp(spline(np.log(v)) + log_cs(v)) * dlog
        return out

    P.range = (lo, hi)
    P.slope = slope
    return P


def crossing_rates(s_crit, dt, rho, *, law=None, scene=None, exact=None):
    """F3 rates P(S_n <= s < S_{n+1}) / dt at the critical shears s_crit [K] (inf: 0).

    With `scene`, the scene's law is used and, for more than 48 distinct thresholds, P is
    interpolated in a table of the flow (`_crossing_spline`: 0 where it is below 1e-40;
    the shared crossing probability costs ~0.01-0.1 s per threshold for a cubic mode set);
    otherwise `law` is evaluated at every threshold (exact=True forces that).
    """
    s = np.asarray(s_crit, dtype=float)
    finite = np.isfinite(s)
    P = np.zeros(s.shape)
    vals = s[finite]
    if vals.size == 0:
        return P
    use_spline = scene is not None and not exact and np.unique(vals).size > 48
    if use_spline:
        f = scene.flow
        table = _crossing_spline(int(f.kmax2), float(f.L), float(f.beta),
                                 float(f.mean_shear), float(rho))
        P[finite] = table(vals)
    else:
        if law is None:
            law = shear_laws.shear_law(scene)
        P[finite] = crossing_laws.crossing_probability(law, vals, rho)
    return P / dt


def crossing_rate_slope(s_crit, dt, rho, *, scene):
    """d(rate)/d(s_crit) of the F3 rates `crossing_rates(s_crit, dt, rho, scene=scene)`
    [K] (0 where s_crit is inf): the derivative of the flow's crossing table
    (`_crossing_spline`), used for the rates' sensitivities (`sensitivity`)."""
    s = np.asarray(s_crit, dtype=float)
    finite = np.isfinite(s)
    out = np.zeros(s.shape)
    if np.any(finite):
        f = scene.flow
        table = _crossing_spline(int(f.kmax2), float(f.L), float(f.beta),
                                 float(f.mean_shear), float(rho))
        out[finite] = table.slope(s[finite])
    return out / dt


# ------------------------------------------------------------------------ from a scene
def build_closure(scene, grid: Grid, drivers, name=None, *, law=None) -> Closure:
    """The closure `name` (default meanfield.closure) for `scene` on `grid`.

    drivers: the drivers (SHEAR / SETTLING) of the kernel parts, for F1's maps. A
    `MeasuredClosure` may be passed as name. run.fragmentation = false gives "none".
    """
    name = scene.meanfield.closure if name is None else name
    if isinstance(name, MeasuredClosure):
        return _measured(name, grid, drivers)
    if name not in CLOSURES:
        raise ValueError(f"closure = {name!r} is unknown: must be one of "
                         + ", ".join(repr(c) for c in CLOSURES))
    if name == "measured":
        raise ValueError("closure 'measured' needs the tallies: pass "
                         "closure=MeasuredClosure(rate, daughters)")
    if name == "first_passage":
        raise UsageError("closure 'first_passage' is a balance in size x shear, not a rate "
                         "per size: smoluchowski_model.solve runs it "
                         "(smoluchowski_model.resolved_solve); steady_state, sensitivity and "
                         "integrate take the size-only closures")
    if not scene.run.fragmentation or name == "none":
        return Closure("none", info={"closure": "none"})
    if law is None:
        law = shear_laws.shear_law(scene)
    laws = agg_laws.AggregateLaws.from_scene(scene)
    x = grid.x
    s_crit = laws.critical_shear_on(x)
    B = daughters_on_grid(grid, frag_laws.law_kwargs_from_scene(scene))
    info = {"closure": name}
    maps = {}
    operator = None
    rate = np.zeros(grid.K)
    if name.startswith("formation"):
        for d in set(drivers):
            maps[d] = formation_map(B, law.collision_weighted if d == SHEAR else law, s_crit)
        info["formation_shear_law"] = "collision-weighted (shear), unweighted (settling)"
    if name.endswith("renewal"):
        mf = scene.meanfield
        tau = mf.renewal_time
        if tau is None:
            tau = crossing_laws.shear_correlation_time(law, scene.flow.tau_f)
        operator, rate = renewal_closure(B, law, s_crit, tau)
        info["renewal_time"] = float(tau)
    if name.endswith("crossing"):
        dt = scene.run.dt
        rho = crossing_laws.check_correlation(dt, scene.flow.tau_f)
        rate = crossing_rates(s_crit, dt, rho, law=law, scene=scene)
        operator = fragmentation_operator(rate, B)
        info["check_interval"] = float(dt)
    return Closure(name, maps=maps, operator=operator, rate=rate, info=info)


def _measured(mc: MeasuredClosure, grid: Grid, drivers) -> Closure:
    K = grid.K
    rate = np.asarray(mc.rate, dtype=float)
    B = np.asarray(mc.daughters, dtype=float)
    if rate.shape != (K,) or B.shape != (K, K):
        where = "" if grid.is_discrete else (
            " (its values are per pivot of the sectional grid: give meanfield.max_size "
            "as an integer, so that the grid is the one they were made on)")
        raise ValueError(f"measured closure needs rate [{K}] and daughters [{K}, {K}], got "
                         f"{rate.shape} and {B.shape}{where}")
    if np.any(rate < 0) or np.any(B < 0) or not np.all(np.isfinite(B)):
        raise ValueError("measured rates and daughters must be finite and non-negative")
    check_fragments(rate, B, grid.x)
    maps = {}
    if mc.formation is not None:
        Phi = np.asarray(mc.formation, dtype=float)
        if Phi.shape != (K, K):
            raise ValueError(f"measured formation map must be [{K}, {K}]")
        maps = {d: Phi for d in set(drivers)}
    return Closure("measured", maps=maps, operator=fragmentation_operator(rate, B),
                   rate=rate, info={"closure": "measured"})

