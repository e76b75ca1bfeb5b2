"""Shear break-up with the shared cascade sampler: fragment tallies under a prescribed shear
match the exact expected cascade counts; placement and velocities follow the paper."""

import math

import numpy as np
import pytest

from compare.base.scene import Scene
from compare.physics import aggregates as laws
from compare.physics import fragments as frag_law
from particle_model import fragment, motion

L = 4.0


def _break_all(scene, a0, N, S0, seed):
    tables = motion.SizeTables.build(scene, scene.run.dt, a0)
    cap = N * a0
    x = np.zeros((cap, 3))
    v = np.zeros((cap, 3))
    a = np.zeros(cap, np.int64)
    rng = np.random.default_rng(seed)
    x[:N] = rng.uniform(0.0, L, (N, 3))
    v[:N] = rng.normal(size=(N, 3))
    a[:N] = a0
    count = np.zeros(a0 + 1, np.int64)
    count[a0] = N
    exposure, last = np.zeros(a0 + 1), np.zeros(a0 + 1)
    x_parent, v_parent = x[:N].copy(), v[:N].copy()
    n_new, parents, n_frag, sizes = fragment.break_up(
        fragment.scene_law(scene), np.arange(N), np.full(N, S0), x, v, a, N, tables, L,
        seed, 0.0, count, exposure, last)
    return dict(x=x, v=v, a=a, n=n_new, parents=parents, n_frag=n_frag, sizes=sizes,
                count=count, x_parent=x_parent, v_parent=v_parent, tables=tables)


@pytest.mark.parametrize("rule", ["large_scale", "erosion", "uniform"])
def test_fragment_tallies_match_the_exact_cascade_counts(rule):
    scene = Scene(name="test").updated({"aggregates.rule": rule})
    g = scene.aggregates
    a0, N = 48, 4000
    m = 6
    # a shear at which exactly sizes up to m are stable
    S0 = 0.5 * (laws.critical_shear(m, g.gamma, g.df, g.zeta_break)
                + laws.critical_shear(m + 1, g.gamma, g.df, g.zeta_break))
    assert laws.max_stable_size(S0, g.gamma, g.df, g.zeta_break) == m
    out = _break_all(scene, a0, N, S0, seed=11)
    assert np.all(out["parents"] == a0)
    event = np.repeat(np.arange(N), out["n_frag"])
    per_event = np.zeros((N, a0 + 1))
    np.add.at(per_event, (event, out["sizes"]), 1.0)
    assert np.all((per_event * np.arange(a0 + 1)).sum(1) == a0)  # mass per event
    expected = frag_law.cascade_counts(a0, m, **frag_law.law_kwargs_from_scene(scene))
    mean = per_event[:, 1:].mean(0)
    se = per_event[:, 1:].std(0, ddof=1) / math.sqrt(N)
    assert np.all(mean[m:] == 0.0)  # nothing above the threshold survives
    check = expected > 0.02
    z = (mean[check] - expected[check]) / se[check]
    assert np.abs(z).max() < 4.5, z
    # the engine's size histogram follows the break-ups
    assert np.array_equal(out["count"][1:], per_event[:, 1:].sum(0).astype(np.int64))
    assert out["n"] == N + out["n_frag"].sum() - N


def test_fragments_are_placed_touching_with_the_parent_velocity():
    scene = Scene(name="test")
    N = 3000
    g = scene.aggregates
    S0 = 1.01 * laws.critical_shear(2, g.gamma, g.df, g.zeta_break)
    out = _break_all(scene, 2, N, S0, seed=12)
    assert np.all(out["n_frag"] == 2)
    x, v, n = out["x"], out["v"], out["n"]
    # fragment 0 keeps the slot and position; fragment 1 is appended in event order
    assert np.array_equal(x[:N], out["x_parent"])
    assert np.array_equal(v[:N], out["v_parent"]) and np.array_equal(v[N:n], out["v_parent"])
    d = (x[N:n] - x[:N] + L / 2) % L - L / 2
    dist = np.sqrt((d ** 2).sum(1))
    assert np.allclose(dist, 2 * out["tables"].r[1], rtol=1e-12)
    # directions uniform on the sphere: mean zero, second moment I / 3
    u = d / dist[:, None]
    assert np.abs(u.mean(0)).max() < 4.0 / math.sqrt(3 * N)
    assert np.abs(u.T @ u / N - np.eye(3) / 3).max() < 4.0 * math.sqrt(2.0 / 15.0 / N)


def test_same_seed_same_fragments_other_seed_other_fragments():
    scene = Scene(name="test")
    g = scene.aggregates
    S0 = 2.0 * laws.critical_shear(30, g.gamma, g.df, g.zeta_break)
    one = _break_all(scene, 30, 200, S0, seed=5)
    two = _break_all(scene, 30, 200, S0, seed=5)
    three = _break_all(scene, 30, 200, S0, seed=6)
    assert np.array_equal(one["sizes"], two["sizes"]) and np.array_equal(one["x"], two["x"])
    assert not np.array_equal(one["sizes"], three["sizes"])


@pytest.mark.parametrize("updates", [{}, {"aggregates.df": 1.5},
                                     {"aggregates.rule": "erosion", "aggregates.zeta": 0.3,
                                      "aggregates.df": 2.9}])
def test_stable_sizes_from_the_thresholds_are_max_stable_size(updates):
    """m*(S) read from the engine's thresholds against the formula with its exact
    correction (`laws.max_stable_size`), at shears on, just above and just below the
    thresholds of many sizes and between them."""
    scene = Scene(name="test").updated(updates)
    g = scene.aggregates
    N0 = 20_000
    tables = motion.SizeTables.build(scene, scene.run.dt, N0)
    s_crit = tables.s_crit
    rng = np.random.default_rng(3)
    a = rng.integers(2, N0 // 2, 5000)     # m* stays inside the table
    S = np.concatenate([s_crit[a], np.nextafter(s_crit[a], np.inf),
                        np.nextafter(s_crit[a], 0.0),
                        s_crit[a] * rng.uniform(1.0, 4.0, a.shape[0])])
    ours = fragment.stable_sizes(-s_crit[2:], S)
    assert np.array_equal(ours, laws.max_stable_size(S, g.gamma, g.df, g.zeta_break))
