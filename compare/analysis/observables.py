"""Observables of either model: running mean, steady window, alpha_inf, tau_inf, distributions.

Steady-window rule (stated once, used everywhere). The series is cut into blocks of the
running-mean window (at least `4 min_blocks` blocks in all); a window [t_s, T] ends at the
end of the run, starts on a block boundary and is at least `min_fraction` of the run (and
`4 min_blocks` blocks) long. The standard error of a mean over m block means with standard
deviation sd is sd sqrt(g / m), g their statistical inefficiency (1 + 2 sum of the
autocorrelation up to its first non-positive lag).
1. Start (marginal standard error rule with correlation): for a noisy series, each start's
   se^2 = var(w) g(w) / m of the window's block means w; a transient raises both var and g,
   so windows that hold it have a large se. The start is the latest one whose se is within
   `se_margin` (10 %) of the smallest: a few blocks later costs little precision and leaves
   out what remains of a slow relaxation, which the smallest se still lets in at about one
   standard error. A smooth series (an ODE solution, no noise) starts at the first block.
2. From that start on, the first window that passes both tests is the steady window (noise:
   its block means about a quadratic fit, so that a transient's curvature is not noise):
   - no trend: the least-squares slope b of its block means over its length D satisfies
     |b| D <= z se(b) D + rel_tol |m|;
   - no transient at its start: the mean of its first quarter agrees with the mean of its
     last quarter, |m_1 - m_4| <= z sqrt(se_1^2 + se_4^2) + rel_tol |m|.
3. No window passes: the series is not steady (it does not settle, or its settled part is
   shorter than the shortest window). `NotSteadyWarning` says why, and the last
   `min_fraction` of the run is returned flagged `steady = False`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import xarray as xr

from compare.base import names

__all__ = [
    "NotSteadyWarning",
    "FewAggregatesWarning",
    "running_mean",
    "SteadyWindow",
    "steady_window",
    "block_standard_error",
    "statistical_inefficiency",
    "Estimate",
    "format_estimate",
    "alpha_inf",
    "tau_inf",
    "relaxation",
    "stack_realizations",
    "radius_bins",
    "distribution_by_radius",
    "fragments_histogram",
]


# blocks are the running-mean window, or shorter where the run holds fewer than this many
BLOCKS = 100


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


def statistical_inefficiency(x) -> float:
    """g = 1 + 2 sum_k (1 - k/n) rho_k of a series, summed up to the first lag whose
    autocorrelation rho_k is not positive (at least 1): the number of correlated samples
    worth one independent one, so that se(mean) = sd sqrt(g / n)."""
    x = np.asarray(x, float)
    n = x.size
    if n < 3:
        return 1.0
    d = x - x.mean()
    var = float(d @ d) / n
    if not var > 0:
        return 1.0
    f = np.fft.rfft(d, 2 * n)
    acov = np.fft.irfft(f * np.conj(f), 2 * n)[:n] / np.arange(n, 0, -1)
    rho = acov[1:] / var
    stop = np.flatnonzero(rho <= 0)
    k = stop[0] if stop.size else rho.size
    lags = np.arange(1, k + 1)
    return max(1.0, 1.0 + 2.0 * float(np.sum((1.0 - lags / n) * rho[:k])))


@dataclass(frozen=True)
class SteadyWindow:
    start: float
    end: float
    steady: bool
    mean: float
    stderr: float
    reason: str = ""       # why a series is not steady ("" when it is)

    def mask(self, t):
        t = np.asarray(t)
        return (t >= self.start) & (t <= self.end)


def _block_means(t, y, block):
    """Block means of (t, y) in blocks of `block` samples ending at the last sample."""
    nb = y.size // block
    cut = y.size - nb * block
    return (t[cut:].reshape(nb, block).mean(axis=1), y[cut:].reshape(nb, block).mean(axis=1),
            t[cut])


def _tail_noise(tb, tail):
    """(sd, g) of the last part's block means about their straight-line fit: the noise the
    tests measure every window against."""
    x = tb - tb.mean()
    res = tail - tail.mean() - x * float(x @ tail) / float(x @ x)
    return float(np.sqrt(res @ res / (tail.size - 2))), statistical_inefficiency(res)


def _window_test(tb, w, tail_size, noise, *, z, rel_tol, min_blocks):
    """'' when the window of block means w (at block times tb) has no trend, no transient
    at its start and no offset from the run's last part (its last `tail_size` blocks)
    within the noise (sd, g) of one block mean, else the reason it fails."""
    sd, g = noise
    m = w.mean()
    tol = rel_tol * abs(m)
    x = tb - tb.mean()
    sxx = float(x @ x)
    drift = float(x @ (w - m)) / sxx * (tb[-1] - tb[0])
    se_drift = sd * np.sqrt(g / sxx) * (tb[-1] - tb[0])
    if abs(drift) > z * se_drift + tol:
        return f"a trend of {drift:+.3g} over its length (standard error {se_drift:.2g})"
    q = max(min_blocks, w.size // 4)
    first, last = w[:q].mean(), w[-q:].mean()
    se_q = sd * np.sqrt(2.0 * g / q)
    if abs(first - last) > z * se_q + tol:
        return (f"its first quarter's mean {first:.4g} against its last quarter's "
                f"{last:.4g} (standard error {se_q:.2g})")
    head = w.size - tail_size
    if head > 0:
        m_head, m_tail = w[:head].mean(), w[head:].mean()
        se_h = sd * np.sqrt(g * (1.0 / head + 1.0 / tail_size))
        if abs(m_head - m_tail) > z * se_h + tol:
            return (f"a mean {m_head:.4g} before the run's last part against {m_tail:.4g} "
                    f"in it (standard error {se_h:.2g})")
    return ""


def steady_window(t, y, *, window: float, z: float = 3.0, rel_tol: float = 1e-4,
                  min_fraction: float = 0.25, min_blocks: int = 4, candidates: int = 200,
                  se_margin: float = 0.1, warn: bool = True) -> SteadyWindow:
    """The steady window of a series (rule in the module docstring)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    T = t[-1]
    dt = np.median(np.diff(t)) if t.size > 1 else 1.0
    block = max(1, min(int(round(window / dt)), y.size // BLOCKS))
    # noise level from second differences, which a smooth trend does not feed
    smooth = y.size < 3 or np.std(np.diff(y, 2)) <= 1e-9 * max(np.abs(y).max(), 1e-300)
    reason = "too few samples for a steady window"
    if y.size >= 4 * min_blocks:
        tb, yb, t_first = _block_means(t, y, block)
        nb = yb.size
        shortest = min(nb, max(4 * min_blocks,
                               int(np.ceil(min_fraction * (T - t[0]) / (block * dt)))))
        starts = np.unique(np.linspace(0, nb - shortest, candidates).round().astype(int))
        if smooth:
            first, noise = 0, (0.0, 1.0)
        else:
            se2 = np.array([np.var(yb[d:]) * statistical_inefficiency(yb[d:]) / (nb - d)
                            for d in starts])
            first = int(np.flatnonzero(se2 <= (1.0 + se_margin) ** 2 * se2.min())[-1])
            noise = _tail_noise(tb[-shortest:], yb[-shortest:])
        for d in starts[first:]:
            w = yb[d:]
            reason = _window_test(tb[d:], w, shortest, noise, z=z, rel_tol=rel_tol,
                                  min_blocks=min_blocks)
            if not reason:
                t_s = t_first if d == 0 else 0.5 * (tb[d - 1] + tb[d])
                sel = y[t >= t_s]
                # the error from the samples' own correlation, not from the block means
                # whose se chose the start (which would favour an underestimate)
                se = 0.0 if smooth else float(np.std(sel) * np.sqrt(
                    statistical_inefficiency(sel) / sel.size))
                return SteadyWindow(float(t_s), float(T), True, float(sel.mean()), se)
    t_s = T - min_fraction * (T - t[0])
    sel = y[t >= t_s]
    if warn:
        warnings.warn(f"not steady: no window up to t = {T:g} is free of trend and "
                      f"transient within its noise (the last one tried has {reason}); the "
                      f"last {min_fraction:.0%} of the run is used, and its mean is not a "
                      f"steady value (run longer)", NotSteadyWarning, stacklevel=2)
    return SteadyWindow(float(t_s), float(T), False, float(sel.mean()),
                        block_standard_error(sel, block), reason)


def format_estimate(value: float, stderr: float, *, deterministic: bool = False) -> str:
    """A value rounded to its standard error: the error to two significant figures, the
    value to the same decimal place ("4.698 ± 0.088", 12346 ± 678 as "12350 ± 680"); a deterministic
    value (a mean-field solve) has no error and says so ("31.29 (deterministic)")."""
    value, stderr = float(value), float(stderr)
    if not math.isfinite(value):
        return "nan" if math.isnan(value) else f"{value}"
    if deterministic:
        return f"{value:.4g} (deterministic)"
    if not (math.isfinite(stderr) and stderr > 0):
        return f"{value:.4g} (no error estimate)"
    places = 1 - math.floor(math.log10(stderr))
    if round(stderr, places) >= 10.0 ** (2 - places):     # 99.6 -> 100: one place fewer
        places -= 1

    def text(x):
        return f"{x:.{places}f}" if places > 0 else f"{round(x, places):.0f}"
    return f"{text(value)} ± {text(stderr)}"


@dataclass(frozen=True)
class Estimate:
    """A value with its standard error and how many independent samples it came from;
    `deterministic`: a value without sampling error (a mean-field solve)."""

    value: float
    stderr: float
    n: int
    steady: bool = True
    deterministic: bool = False

    def __format__(self, spec):
        return format_estimate(self.value, self.stderr, deterministic=self.deterministic)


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
    from compare.base.scene import Scene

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
