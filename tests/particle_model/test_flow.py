"""The synthetic flow at the aggregates: against the plain-numpy reference, incompressible,
normalised to the scene's <S>, OU amplitudes correlated as exp(-t / tau_f)."""

import math

import numpy as np
import pytest

from compare.base.scene import Scene
from compare.physics import modes as mode_laws
from compare.physics import shear as shear_law_module
from particle_model import flow


def _scene(kmax2=3):
    return Scene(name="test").updated({"flow.kmax2": kmax2})


@pytest.mark.parametrize("kmax2", [3, 9])
def test_velocity_and_gradient_match_reference_and_divergence_vanishes(kmax2):
    scene = _scene(kmax2)
    modes = flow.modes_from_scene(scene)
    rng = np.random.default_rng(1)
    u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
    x = rng.uniform(0.0, scene.flow.L, (1000, 3))
    u_ref, g_ref = mode_laws.strain_from_modes(modes.k, u_hat, modes.L, x)
    u = flow.velocity(modes, u_hat, x)
    S, G = flow.velocity_gradient(modes, u_hat, x)
    scale_u = np.abs(u_ref).max()
    scale_g = np.abs(g_ref).max()
    assert np.abs(u - u_ref).max() < 1e-13 * scale_u
    assert np.abs(G - g_ref).max() < 1e-13 * scale_g
    strain = 0.5 * (g_ref + g_ref.transpose(0, 2, 1))
    S_ref = np.sqrt(2.0 * (strain ** 2).sum((1, 2)))
    assert np.abs(S - S_ref).max() < 1e-13 * S_ref.max()
    # incompressible to round-off (k . u_k = 0 mode by mode)
    assert np.abs(np.trace(G, axis1=1, axis2=2)).max() < 1e-13 * scale_g
    # the subset evaluation used by the break-up test agrees with the full one
    rows = np.array([5, 17, 999, 0])
    assert np.array_equal(flow.shear(modes, u_hat, x, rows), S[rows])
    # the box-wide bound of S holds
    assert S.max() <= flow.shear_bound(modes, u_hat)


@pytest.mark.slow   # 10-13 s; run with make test-slow
def test_unit_wave_numbers_give_the_bits_of_the_general_tables():
    """Where every |k_d| <= 1 the kernels multiply only a mode's nonzero axis factors; one
    extra mode with k = (2, 0, 0) and zero amplitude sends the same modes through the general
    phase tables, which must give the same bits (the paper study's rows were computed by
    both)."""
    from dataclasses import replace

    modes = flow.modes_from_scene(_scene(3))
    assert np.abs(modes.k).max() == 1
    rng = np.random.default_rng(7)
    u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
    wide = replace(modes, k=np.vstack([modes.k, [[2, 0, 0]]]), E=np.append(modes.E, 0.0),
                   sigma=np.append(modes.sigma, 0.0))
    u_wide = np.vstack([u_hat, np.zeros((1, 3))])
    x = rng.uniform(0.0, modes.L, (700, 3))         # several blocks, the last one partial
    rows = rng.permutation(700)[:333]
    assert np.array_equal(flow.velocity(modes, u_hat, x), flow.velocity(wide, u_wide, x))
    S, G = flow.velocity_gradient(modes, u_hat, x)
    S_w, G_w = flow.velocity_gradient(wide, u_wide, x)
    assert np.array_equal(S, S_w) and np.array_equal(G, G_w)
    assert np.array_equal(flow.shear(modes, u_hat, x, rows), flow.shear(wide, u_wide, x, rows))


def test_positions_outside_the_box_are_periodic_images():
    scene = _scene()
    modes = flow.modes_from_scene(scene)
    rng = np.random.default_rng(2)
    u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
    x = rng.uniform(0.0, scene.flow.L, (200, 3))
    shifted = x + scene.flow.L * rng.integers(-2, 3, x.shape)
    assert np.allclose(flow.velocity(modes, u_hat, shifted), flow.velocity(modes, u_hat, x),
                       rtol=0, atol=1e-12)


def test_mean_shear_over_points_and_realizations_equals_scene_mean_shear():
    scene = _scene()
    modes = flow.modes_from_scene(scene)
    law = shear_law_module.shear_law(scene)
    rng = np.random.default_rng(3)
    R, P = 600, 64
    means = np.empty(R)
    squares = np.empty(R)
    for k in range(R):
        u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
        S = flow.shear(modes, u_hat, rng.uniform(0.0, scene.flow.L, (P, 3)))
        means[k] = S.mean()
        squares[k] = (S * S).mean()
    # realizations are independent: the spread of their means gives the sampling error
    se = means.std(ddof=1) / math.sqrt(R)
    assert abs(means.mean() - scene.flow.mean_shear) < 4.0 * se
    assert se < 0.02 * scene.flow.mean_shear
    se2 = squares.std(ddof=1) / math.sqrt(R)
    assert abs(squares.mean() - law.mean_square) < 4.0 * se2


def test_ou_amplitudes_are_stationary_with_autocorrelation_exp_minus_t_over_tau():
    scene = _scene().updated({"flow.tau_f": 2.0})
    modes = flow.modes_from_scene(scene)
    rng = np.random.default_rng(4)
    h, steps = 0.1, 6000
    v = flow.stationary_amplitudes(modes, rng)
    series = np.empty((steps,) + v.shape, dtype=complex)
    for s in range(steps):
        series[s] = v
        v = flow.ou_step(v, modes, h, rng)
    # each real component normalised by its stationary std sqrt(E / 2)
    z = series / np.sqrt(modes.E / 2.0)[None, :, None]
    z = np.concatenate([z.real.reshape(steps, -1), z.imag.reshape(steps, -1)], axis=1)
    assert abs((z * z).mean() - 1.0) < 0.03
    for lag_t in (0.5, 1.0, 2.0, 4.0):
        lag = int(round(lag_t / h))
        per_series = (z[:-lag] * z[lag:]).mean(0)
        se = per_series.std(ddof=1) / math.sqrt(per_series.size)
        expected = math.exp(-lag_t / scene.flow.tau_f)
        assert abs(per_series.mean() - expected) < 4.0 * se + 1e-3, lag_t


@pytest.mark.parametrize("kmax2", [3, 9, 60])
def test_the_step_flow_gives_the_bits_of_the_plain_functions(kmax2):
    """StepFlow (one compiled call per step) against projected, shear_bound, velocity, shear
    and ou_step, bit for bit; kmax2 = 60 (967 modes) sums the bound's terms past NumPy's
    128-term block."""
    scene = _scene(kmax2)
    modes = flow.modes_from_scene(scene)
    h = scene.run.dt
    step = flow.StepFlow(modes, h)
    rng = np.random.default_rng(11)
    x = rng.uniform(0.0, scene.flow.L, (300, 3))
    rows = np.arange(1, 300, 7)
    for trial in range(40):
        v = flow.stationary_amplitudes(modes, rng)
        u_hat = flow.projected(modes, v)
        kn = np.sqrt((modes.k.astype(float) ** 2).sum(1))
        plain = np.sqrt((u_hat.real ** 2 + u_hat.imag ** 2).sum(1))
        numpy_bound = float(2.0 * (2.0 * np.pi / modes.L) * (kn * plain).sum()) * (1.0 + 1e-12)
        assert flow.shear_bound(modes, u_hat) == numpy_bound
        assert step.set(v) == numpy_bound
        assert np.array_equal(step.u_hat, u_hat)
        if trial % 10 == 0:
            out = np.zeros((300, 3))
            step.velocity(x, out, 0, 300)
            assert np.array_equal(out, flow.velocity(modes, u_hat, x))
            assert np.array_equal(step.shear(x, rows), flow.shear(modes, u_hat, x, rows))
        ours, ref = np.random.default_rng(trial), np.random.default_rng(trial)
        assert np.array_equal(step.ou_step(v, ours), flow.ou_step(v, modes, h, ref))
