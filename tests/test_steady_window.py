"""The steady window on synthetic series with known plateaus (AR(1) noise, fixed seeds).

Each series is a known deterministic part f(t) that settles to a plateau A, plus AR(1)
noise of standard deviation SD and correlation phi per sample. The tolerances come from the
sampling error of the window's mean (its own standard error se):
- the deterministic bias of the window, mean of f over it minus A, is below se on average
  (the error bar covers the plateau) and below 2.5 se at worst; a slow relaxation cannot be
  told from noise much better than that, since a later start costs samples;
- the noise z-scores (mean - mean of f over the window) / se over R seeds have spread ~1
  (chi-square bounds; long runs only): the standard error is honest;
- a window never starts where f is still more than 3 SD from its plateau.
An independent equilibration detector (maximum effective samples, the rule of pymbar's
`timeseries.detect_equilibration`, written here with Geyer's initial-positive-sequence
estimate of the correlation) gives the reference the window must match within sampling
error.
"""

import warnings

import numpy as np
import pytest
from scipy.signal import lfilter

from compare.analysis import observables as ob

A, SD, PHI = 10.0, 0.3, 0.95            # plateau, noise sd (3 % of A), AR(1) per sample
DT, T, WINDOW = 0.1, 400.0, 5.0
R = 20                                  # seeds per case
t = np.arange(0.0, T + 0.5 * DT, DT)


def _ar1(seed, n=t.size):
    rng = np.random.default_rng(seed)
    e = lfilter([1.0], [1.0, -PHI], rng.normal(0.0, SD * np.sqrt(1 - PHI**2), n))
    return e + (rng.normal(0.0, SD) - e[0]) * PHI ** np.arange(n)   # stationary start


def _logistic_overshoot(t):
    """Growth to A by t ~ 30 and an overshoot of 40 % of A peaking at t = 25, decaying."""
    s = np.clip(t - 15.0, 0.0, None) / 10.0
    return A / (1.0 + np.exp(-(t - 12.0) / 2.5)) + 0.4 * A * s * np.exp(1.0 - s)


def _fast_logistic_overshoot(t):
    """Growth to A by t ~ 15 and an overshoot of 40 % of A at t = 19, settled by t ~ 50:
    a short run (T = 100) of it is where half-against-half windows start in the growth."""
    s = np.clip(t - 15.0, 0.0, None) / 4.0
    return A / (1.0 + np.exp(-(t - 10.0) / 2.0)) + 0.4 * A * s * np.exp(1.0 - s)


def _slow_relaxation(t):
    return A * (1.0 - 0.6 * np.exp(-t / 50.0))


def _overshoot_slow_settling(t):
    return A * (1.0 - np.exp(-t / 2.0)) * (1.0 + 0.3 * np.exp(-t / 60.0))


SETTLING = {"logistic growth with a decaying overshoot": (_logistic_overshoot, T),
            "the same, faster, in a short run": (_fast_logistic_overshoot, 100.0),
            "slow exponential relaxation": (_slow_relaxation, T),
            "overshoot then slow settling": (_overshoot_slow_settling, T)}


def _geyer_inefficiency(x):
    """Statistical inefficiency by Geyer's initial positive sequence: 2 sum of the pair sums
    rho_2k + rho_2k+1 while they stay positive, minus 1."""
    d = x - x.mean()
    n = d.size
    f = np.fft.rfft(d, 2 * n)
    acov = np.fft.irfft(np.abs(f) ** 2, 2 * n)[:n] / n
    pairs = (acov[0:n - 1:2] + acov[1:n:2]) / acov[0]
    stop = np.flatnonzero(pairs <= 0)
    return max(1.0, 2.0 * pairs[: stop[0] if stop.size else pairs.size].sum() - 1.0)


def _reference_start(y, stride=10):
    """The start that maximises the effective samples (n - t0) / g(t0) (pymbar's rule)."""
    starts = np.arange(0, int(0.75 * y.size), stride)
    n_eff = [(y.size - s) / _geyer_inefficiency(y[s:]) for s in starts]
    return starts[int(np.argmax(n_eff))]


def _windows(case):
    f, t_end = SETTLING[case]
    t = np.arange(0.0, t_end + 0.5 * DT, DT)
    y0 = f(t)
    out = []
    for seed in range(R):
        y = y0 + _ar1(seed, t.size)
        with warnings.catch_warnings():
            warnings.simplefilter("error", ob.NotSteadyWarning)
            out.append((y, ob.steady_window(t, y, window=WINDOW)))
    return t, y0, out


@pytest.mark.parametrize("case", list(SETTLING))
def test_the_window_leaves_out_the_transient(case):
    t, y0, runs = _windows(case)
    # where f is still more than 3 noise sd from its plateau is transient
    late = np.flatnonzero(np.abs(y0 - A) > 3 * SD)
    t_transient = t[late[-1]] if late.size else 0.0
    z, bias = [], []
    for _, w in runs:
        assert w.steady
        assert w.start >= t_transient
        assert w.end == t[-1] and w.end - w.start >= 0.25 * t[-1] - DT
        f_mean = y0[w.mask(t)].mean()
        bias.append((f_mean - A) / w.stderr)
        z.append((w.mean - f_mean) / w.stderr)
    bias, z = np.abs(bias), np.array(z)
    assert bias.mean() < 1.0 and bias.max() < 2.5
    # honest errors: 99 % chi-square bounds on the spread of R unit normals, where windows
    # hold many independent samples (in the short run about 10: Student-t tails, not normal)
    if t[-1] >= T:
        assert np.sqrt(6.84 / (R - 1)) < z.std(ddof=1) < np.sqrt(38.6 / (R - 1))


@pytest.mark.parametrize("case", list(SETTLING))
def test_the_window_matches_an_independent_equilibration_detector(case):
    t, y0, runs = _windows(case)
    diffs, bias_ref, bias = [], [], []
    for y, w in runs:
        s = _reference_start(y)
        ref = y[s:]
        se_ref = ref.std() * np.sqrt(_geyer_inefficiency(ref) / ref.size)
        # both means estimate the plateau: they differ by less than their sampling errors
        diffs.append((w.mean - ref.mean()) / np.hypot(w.stderr, se_ref))
        bias_ref.append(abs(y0[s:].mean() - A) / se_ref)
        bias.append(abs(y0[w.mask(t)].mean() - A) / w.stderr)
    assert np.max(np.abs(diffs)) < 2.0
    # and the window is no more biased than the reference's (which lets in about one
    # standard error of a slow relaxation), within a quarter of its error
    assert np.mean(bias) < np.mean(bias_ref) + 0.25


def test_a_series_that_never_settles_is_not_steady():
    for seed in range(5):
        y = A * (1.0 + t / T) + _ar1(seed)        # grows by A over the run
        with pytest.warns(ob.NotSteadyWarning, match="not steady"):
            w = ob.steady_window(t, y, window=WINDOW)
        assert not w.steady and "trend" in w.reason


def test_a_series_settled_only_at_the_end_is_not_steady():
    # logistic growth that reaches its plateau at 0.9 T: the settled part is shorter than
    # the shortest window (a quarter of the run)
    for seed in range(5):
        y = A / (1.0 + np.exp(-(t - 0.8 * T) / 8.0)) + _ar1(seed)
        with pytest.warns(ob.NotSteadyWarning):
            assert not ob.steady_window(t, y, window=WINDOW).steady


def test_a_stationary_series_is_steady_from_early_on():
    starts = []
    for seed in range(R):
        y = A + _ar1(seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error", ob.NotSteadyWarning)
            w = ob.steady_window(t, y, window=WINDOW)
        starts.append(w.start)
    # the latest start within 10 % of the smallest error keeps most of a stationary run
    assert np.median(starts) < 0.5 * T


def test_statistical_inefficiency_of_ar1_noise():
    # g = (1 + phi) / (1 - phi) = 39 for phi = 0.95; over 2e5 samples its estimate is
    # within 15 % (the truncated sum's own error, about sqrt(2 (2 K + 1) / n) g)
    rng = np.random.default_rng(11)
    e = lfilter([1.0], [1.0, -PHI], rng.normal(0.0, 1.0, 200_000))
    assert ob.statistical_inefficiency(e) == pytest.approx((1 + PHI) / (1 - PHI), rel=0.15)
    assert ob.statistical_inefficiency(rng.normal(size=10_000)) < 1.1
