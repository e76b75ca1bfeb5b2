"""Observables on synthetic series whose alpha_inf and tau_inf are known exactly."""

import warnings

import numpy as np
import pytest
import xarray as xr

from compare.analysis import observables as ob
from compare.base import names
from compare.base.scene import load_scene


def _relaxing(t, alpha, t_r):
    return alpha * (1.0 - np.exp(-t / t_r))


def test_running_mean_of_a_line_is_the_line():
    t = np.linspace(0, 10, 1001)
    y = 3.0 + 2.0 * t
    ybar = ob.running_mean(t, y, 1.0)
    inner = (t > 0.6) & (t < 9.4)
    np.testing.assert_allclose(ybar[inner], y[inner], rtol=1e-12)


def test_running_mean_removes_a_fast_oscillation():
    t = np.linspace(0, 100, 10001)
    y = 5.0 + np.sin(2 * np.pi * t)           # period 1, window 5 periods
    ybar = ob.running_mean(t, y, 5.0)
    assert np.max(np.abs(ybar[1000:-1000] - 5.0)) < 2e-3


def test_exponential_relaxation_gives_tau_equal_t_r():
    # Eq. 24 for <a> = alpha (1 - exp(-t/t_R)) gives tau_inf = t_R (paper Sec. 3.1)
    for alpha, t_r in [(50.0, 10.0), (7.0, 30.0)]:
        t = np.linspace(0, 40 * t_r, 40001)
        a, a_se, tau, tau_se, win = ob.relaxation(t, _relaxing(t, alpha, t_r), window=2.0)
        assert win.steady
        assert a == pytest.approx(alpha, rel=1e-3)
        assert tau == pytest.approx(t_r, rel=5e-3)


def test_noisy_relaxation_recovers_alpha_within_its_error():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 300, 3001)
    alpha, t_r = 40.0, 15.0
    values = []
    for _ in range(30):
        # AR(1) noise with correlation time ~1 (10 samples)
        e = np.zeros(t.size)
        for i in range(1, t.size):
            e[i] = 0.9 * e[i - 1] + rng.normal(0, 1.0)
        a, a_se, *_ = ob.relaxation(t, _relaxing(t, alpha, t_r) + e, window=2.0)
        values.append((a, a_se))
    a = np.array(values)
    z = (a[:, 0] - alpha) / a[:, 1]
    # block standard errors are honest: z-scores have mean ~0 and spread ~1. With 30
    # samples the sample spread of a unit normal lies in [0.72, 1.28] with probability
    # 0.995 (chi-square, 29 degrees of freedom); a standard error wrong by 2x gives 0.5 or 2
    assert abs(z.mean()) < 3 / np.sqrt(len(z)) + 0.35
    assert 0.72 < z.std(ddof=1) < 1.28


def test_a_run_that_never_settles_warns():
    t = np.linspace(0, 100, 1001)
    y = 1.0 + 0.5 * t                          # still growing at the end
    with pytest.warns(ob.NotSteadyWarning):
        win = ob.steady_window(t, y, window=2.0)
    assert not win.steady


def test_dataset_estimates_use_the_realization_spread():
    scene = load_scene("quick")
    t = np.linspace(0, 200, 2001)
    rng = np.random.default_rng(5)
    alphas = 30.0 + rng.normal(0, 1.0, 5)
    y = np.stack([_relaxing(t, a, 12.0) for a in alphas])
    ds = xr.Dataset({names.MEAN_SIZE: ((names.REALIZATION, names.TIME), y)},
                    coords={names.TIME: t}, attrs={names.ATTR_SCENE: scene.to_json()})
    est = ob.alpha_inf(ds)
    assert est.n == 5
    assert est.value == pytest.approx(alphas.mean(), rel=1e-3)
    assert est.stderr == pytest.approx(alphas.std(ddof=1) / np.sqrt(5), rel=1e-2)
    tau = ob.tau_inf(ds)
    assert tau.value == pytest.approx(12.0, rel=1e-2)


def test_radius_bins_hold_whole_sizes_and_conserve_counts():
    counts = np.random.default_rng(0).integers(0, 100, 500)
    edges, binned = ob.distribution_by_radius(counts, 0.004, 2.0)
    assert binned.sum() == counts.sum()
    sizes_at_edges = (edges / 0.004) ** 2.0
    np.testing.assert_allclose(sizes_at_edges % 1.0, 0.5, atol=1e-9)
    assert np.all(np.diff(edges) > 0)


def test_fragments_histogram_drops_non_events():
    pct = ob.fragments_histogram([1, 2, 3, 4], [10, 30, 10, 0])
    np.testing.assert_allclose(pct, [0, 75, 25, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ob.fragments_histogram([2], [0]).sum() == 0


@pytest.mark.parametrize("value, stderr, text", [
    (4.698, 0.08803, "4.698 ± 0.088"),
    (12346.0, 678.0, "12350 ± 680"),
    (1.23456, 0.996, "1.2 ± 1.0"),
    (237.31, 3.84, "237.3 ± 3.8"),
    (-0.0123, 0.00045, "-0.01230 ± 0.00045"),
    (5.0, 0.0, "5 (no error estimate)"),
])
def test_a_value_is_rounded_to_its_standard_error(value, stderr, text):
    assert ob.format_estimate(value, stderr) == text


def test_a_deterministic_value_says_so_instead_of_a_zero_error():
    assert ob.format_estimate(31.2851, 0.0, deterministic=True) == "31.29 (deterministic)"
    assert f"{ob.Estimate(31.2851, 0.0, 1, deterministic=True)}" == "31.29 (deterministic)"
    assert f"{ob.Estimate(4.698, 0.08803, 5)}" == "4.698 ± 0.088"
