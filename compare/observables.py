"""Observables of either model: running mean, steady window, alpha_inf, tau_inf, distributions.

Steady-window criterion (stated once, used everywhere): a window [t_s, T] ending at the end of
the run is steady when the means of its two halves agree, |m1 - m2| <= z * sqrt(se1^2 +
se2^2) + rel_tol * m, with the standard errors from block averages (block length = the
running-mean window, at least `min_blocks` blocks per half), and it is at least
`min_fraction` of the run long. Among the candidate starts t_s that pass, a noisy series
takes the one with the most effective samples var/se^2 (the relaxing start inflates se, so
this keeps it out of the mean); a smooth series (an ODE solution) takes the earliest. A
series with no steady window raises `NotSteadyWarning` and is returned flagged
`steady = False` with its last `min_fraction`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import xarray as xr

from compare import names

__all__ = [
    "NotSteadyWarning",
    "FewAggregatesWarning",
    "running_mean",
    "SteadyWindow",
    "steady_window",
    "block_standard_error",
    "Estimate",
    "alpha_inf",
    "tau_inf",
    "relaxation",
    "stack_realizations",
    "radius_bins",
    "distribution_by_radius",
    "fragments_histogram",
]


class NotSteadyWarning(UserWarning):
    """A run never reached a steady window: its alpha_inf is not a steady value."""


class FewAggregatesWarning(UserWarning):
    """Too few aggregates for meaningful statistics (paper Sec. 3.5)."""


def running_mean(t: np.ndarray, y: np.ndarray, window: float) -> np.ndarray:
    """Centred running mean of y over a time window; the window shrinks at the ends.

    A centred window leaves a linear trend and the integral of Eq. 24 unbiased; on a regular
    grid it is a cumulative-sum difference, O(n).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if window <= 0 or y.size < 2:
        return y.copy()
    half = 0.5 * window
    eps = 1e-9 * (t[-1] - t[0]) / (t.size - 1)  # keeps the window symmetric on a grid
    csum = np.concatenate([[0.0], np.cumsum(y)])
    lo = np.searchsorted(t, t - half - eps, side="left")
    hi = np.searchsorted(t, t + half + eps, side="right")
    return (csum[hi] - csum[lo]) / (hi - lo)


def block_standard_error(y: np.ndarray, block: int) -> float:
    """Standard error of the mean of a correlated series from non-overlapping block means."""
    y = np.asarray(y, float)
    block = max(1, int(block))
    nb = y.size // block
    if nb < 2:
        return float("nan")
    means = y[: nb * block].reshape(nb, block).mean(axis=1)
    return float(means.std(ddof=1) / np.sqrt(nb))


@dataclass(frozen=True)
class SteadyWindow:
    start: float
    end: float
    steady: bool
    mean: float
    stderr: float

    def mask(self, t):
        t = np.asarray(t)
        return (t >= self.start) & (t <= self.end)


def steady_window(t, y, *, window: float, z: float = 2.0, rel_tol: float = 1e-4,
                  min_fraction: float = 0.25, min_blocks: int = 4, candidates: int = 60,
                  warn: bool = True) -> SteadyWindow:
    """The steady window of a series (criterion in the module docstring)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    T = t[-1]
    dt = np.median(np.diff(t)) if t.size > 1 else 1.0
    block = max(1, int(round(window / dt)))
    # noise level from second differences, which a smooth trend does not feed
    smooth = y.size < 3 or np.std(np.diff(y, 2)) <= 1e-9 * max(np.abs(y).max(), 1e-300)
    best = None
    for t_s in np.linspace(t[0], T - min_fraction * (T - t[0]), candidates):
        sel = y[t >= t_s]
        n_half = sel.size // 2
        if n_half < 2:
            break
        b = min(block, max(1, n_half // min_blocks))
        first, second = sel[:n_half], sel[-n_half:]
        se1 = block_standard_error(first, b)
        se2 = block_standard_error(second, b)
        noise = np.sqrt(np.nan_to_num(se1) ** 2 + np.nan_to_num(se2) ** 2)
        m = sel.mean()
        if abs(first.mean() - second.mean()) > z * noise + rel_tol * abs(m):
            continue
        se = block_standard_error(sel, b)
        var = sel.var()
        if smooth or not se > 0:
            # a smooth series (an ODE solution): the earliest window that passes
            return SteadyWindow(float(t_s), float(T), True, float(m), float(se))
        # a noisy one: among windows that pass, the one with the most effective samples
        # var / se^2, which keeps the relaxing start (a trend inflates se) out of the mean
        n_eff = var / se**2
        if best is None or n_eff > best[0]:
            best = (n_eff, SteadyWindow(float(t_s), float(T), True, float(m), float(se)))
    if best is not None:
        return best[1]
    t_s = T - min_fraction * (T - t[0])
    sel = y[t >= t_s]
    if warn:
        warnings.warn(f"no steady window found up to t = {T:g}: the last "
                      f"{min_fraction:.0%} of the run is used, and its mean is not a steady "
                      f"value (run longer)", NotSteadyWarning, stacklevel=2)
    return SteadyWindow(float(t_s), float(T), False, float(sel.mean()),
                        block_standard_error(sel, block))


@dataclass(frozen=True)
class Estimate:
    """A value with its standard error and how many independent samples it came from."""

    value: float
    stderr: float
    n: int
    steady: bool = True

    def __format__(self, spec):
        spec = spec or ".4g"
        return f"{self.value:{spec}} ± {self.stderr:{spec}}"


def stack_realizations(runs) -> xr.Dataset:
    """One Dataset with mean_size(realization, time) from several runs on the same grid."""
    runs = list(runs)
    ys = [r[names.MEAN_SIZE] for r in runs]
    stacked = xr.concat(ys, dim=names.REALIZATION, join="inner")
    return stacked.to_dataset(name=names.MEAN_SIZE).assign_attrs(runs[0].attrs)


def _series(ds):
    """(time, mean_size) with a realization axis first: shape (R, n)."""
    y = ds[names.MEAN_SIZE]
    if names.REALIZATION not in y.dims:
        y = y.expand_dims(names.REALIZATION)
    y = y.transpose(names.REALIZATION, names.TIME)
    return ds[names.TIME].values, y.values


def relaxation(t, y, *, window: float, **kwargs):
    """alpha_inf and tau_inf of one series: (alpha, alpha_se, tau, tau_se, SteadyWindow).

    alpha_inf (Eq. 25) is the mean of <a>(t) over the steady window; tau_inf (Eq. 24) is
    int_0^T (1 - ybar(t)/alpha_inf) dt with ybar the running mean. The error of tau_inf here
    is what alpha's error alone implies (d tau / d alpha = int ybar / alpha^2 dt); across
    realizations the spread is used instead.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    win = steady_window(t, y, window=window, **kwargs)
    alpha = win.mean
    ybar = running_mean(t, y, window)
    tau = float(np.trapezoid(1.0 - ybar / alpha, t))
    dtau = float(np.trapezoid(ybar, t)) / alpha**2
    return alpha, win.stderr, tau, abs(dtau) * np.nan_to_num(win.stderr), win


def alpha_inf(ds, *, window: float | None = None, **kwargs) -> Estimate:
    """alpha_inf with its standard error across realizations (within-run if only one)."""
    return _relax_all(ds, window, kwargs)[0]


def tau_inf(ds, *, window: float | None = None, **kwargs) -> Estimate:
    """tau_inf (Eq. 24) with its standard error across realizations."""
    return _relax_all(ds, window, kwargs)[1]


def _relax_all(ds, window, kwargs):
    from compare.scene import Scene

    if window is None:
        window = Scene.from_json(ds.attrs[names.ATTR_SCENE]).run.window
    t, ys = _series(ds)
    rows = [relaxation(t, y, window=window, **kwargs) for y in ys]
    alphas = np.array([r[0] for r in rows])
    taus = np.array([r[2] for r in rows])
    steady = all(r[4].steady for r in rows)
    R = len(rows)
    if R > 1:
        a_se = alphas.std(ddof=1) / np.sqrt(R)
        t_se = taus.std(ddof=1) / np.sqrt(R)
    else:
        a_se, t_se = rows[0][1], rows[0][3]
    return (Estimate(float(alphas.mean()), float(a_se), R, steady),
            Estimate(float(taus.mean()), float(t_se), R, steady))


def radius_bins(r1: float, df: float, max_size: int, *, per_decade: int = 12) -> np.ndarray:
    """Radius bin edges shared by both models: geometric in r, each holding whole sizes.

    Edges sit at the radii of half-integer sizes, so an integer size never lies on an edge.
    """
    r_max = r1 * (max_size + 0.5) ** (1.0 / df)
    n = max(1, int(np.ceil(per_decade * np.log10(r_max / (r1 * 0.5 ** (1 / df))))))
    geo = np.geomspace(r1 * 0.5 ** (1 / df), r_max, n + 1)
    # snap each edge to the radius of the nearest half-integer size
    sizes = np.unique(np.maximum(0.5, np.round((geo / r1) ** df - 0.5) + 0.5))
    return r1 * sizes ** (1.0 / df)


def distribution_by_radius(counts_by_size, r1: float, df: float, edges=None, sizes=None):
    """Sum counts per size into radius bins: (edges, counts per bin).

    `sizes` are the sizes the counts belong to (default 1..K; a sectional grid gives its
    pivots, each count being every aggregate of its section)."""
    counts = np.asarray(counts_by_size, float)
    k = np.arange(1, counts.size + 1) if sizes is None else np.asarray(sizes, float)
    if edges is None:
        edges = radius_bins(r1, df, int(np.ceil(k.max())))
    r = r1 * k ** (1.0 / df)
    idx = np.searchsorted(edges, r, side="right") - 1
    ok = (idx >= 0) & (idx < edges.size - 1)
    out = np.zeros(edges.size - 1)
    np.add.at(out, idx[ok], counts[ok])
    return edges, out


def fragments_histogram(n_fragments, events) -> np.ndarray:
    """Percentage of break-up events that produced each number of fragments (paper Fig. 3).

    Entries with fewer than 2 fragments are not break-ups and are dropped before normalising.
    """
    n = np.asarray(n_fragments)
    ev = np.where(n >= 2, np.asarray(events, float), 0.0)
    total = ev.sum()
    return 100.0 * ev / total if total > 0 else ev
