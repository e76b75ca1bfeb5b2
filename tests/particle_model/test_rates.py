"""Early-time collision rate of primaries against the ghost-collision shear kernel.

The ghost rate counts every inward crossing of the contact sphere by pairs that stay
uniformly distributed: per unit volume (n^2 / 2) R^3 <(1/2) oint |n.s.n| dOmega>, s the
strain, which is (n^2 / 2) sqrt(8 pi / 15) R^3 S_rms for isotropic Gaussian strain
(docs/meanfield.md#aggregation-kernels). Real first contacts remove the pairs that touched,
so pairs that leave and come back (the flow decorrelates over tau_f) are not counted again,
and the rate falls below the ghost rate as the pair distribution near contact is depleted;
at t -> 0 from uniform,
non-overlapping positions the two agree. So over the first half tau_f the measured rate must
lie a little below the ghost rate: we assert 0.75 <= measured / ghost <= 1 + 3 sigma, sigma
the Poisson error. The ghost rate is evaluated for each realization's own strain at the
particles (so flow-to-flow variation of <S^2> and the anisotropy of the small mode set cancel).
"""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from compare.base.scene import Scene
from compare.physics import modes as mode_laws
from compare.physics import shear
from particle_model import flow
from particle_model.engine import Simulation


def _sphere(nq):
    """Fibonacci points on the unit sphere (equal weights)."""
    i = np.arange(nq) + 0.5
    z = 1.0 - 2.0 * i / nq
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    rr = np.sqrt(1.0 - z * z)
    return np.stack([rr * np.cos(phi), rr * np.sin(phi), z], 1)


def _ghost_factor(G, directions):
    """(1/2) oint |n.s.n| dOmega for each strain s = sym(G): the ghost flux per R^3."""
    s = 0.5 * (G + G.transpose(0, 2, 1))
    q = np.einsum("qi,pij,qj->pq", directions, s, directions)
    return 2.0 * math.pi * np.abs(q).mean(1)


def _non_overlapping(rng, n, L, dmin):
    """Uniform positions redrawn until no two centres are closer than dmin (periodic)."""
    x = rng.uniform(0.0, L, (n, 3))
    while True:
        pairs = cKDTree(x, boxsize=L).query_pairs(dmin, output_type="ndarray")
        if len(pairs) == 0:
            return x
        bad = np.unique(pairs[:, 1])
        x[bad] = rng.uniform(0.0, L, (len(bad), 3))


def measure_early_rate(seeds, *, N0=20000, r1=0.025, dt=0.02, T=0.5, points=256):
    """Primary-primary collisions over [0, T] and the ghost expectations for them."""
    scene = Scene(name="test").updated({
        "particles.N0": N0, "particles.r1": r1, "run.dt": dt, "run.t_end": T,
        "run.output_interval": dt, "run.fragmentation": False})
    L, R = scene.flow.L, 2.0 * r1
    V = L ** 3
    law = shear.shear_law(scene)
    k_formula = math.sqrt(8.0 * math.pi / 15.0) * R ** 3 * law.rms
    directions = _sphere(400)
    measured = ghost = formula = 0.0
    for seed in seeds:
        rng = np.random.default_rng([seed, 99])
        sim = Simulation(scene, seed=seed, initial=dict(x=_non_overlapping(rng, N0, L, R),
                                                        a=np.ones(N0, np.int64)))
        for step in range(sim.time_grid.n_steps):
            N1 = float(sim.tallies.count[1])
            u_hat = flow.projected(sim.modes, sim.v_hat)
            _, G = flow.velocity_gradient(sim.modes, u_hat, sim.x[rng.integers(0, sim.n,
                                                                             points)])
            pairs = dt * N1 * (N1 - 1.0) / 2.0 / V
            ghost += pairs * R ** 3 * _ghost_factor(G, directions).mean()
            formula += pairs * k_formula
            sim.advance(step + 1)
        tal = sim.tallies.collisions
        tal.compact()
        measured += float(tal.counts[tal.keys == 1 * tal.base + 1].sum())
    return measured, ghost, formula


def test_ghost_factor_of_isotropic_strain_is_the_saffman_turner_constant():
    law = shear.shear_law_from_covariance(mode_laws.isotropic_strain_covariance(1.0))
    rng = np.random.default_rng(0)
    s = law.sample_strain(20000, rng)
    g = _ghost_factor(s, _sphere(400))
    assert abs(g.mean() - math.sqrt(8.0 * math.pi / 15.0)) < 4.0 * g.std() / math.sqrt(g.size)


def test_early_collision_rate_of_primaries_is_just_below_the_ghost_rate():
    measured, ghost, formula = measure_early_rate(range(4))
    sigma = math.sqrt(measured) / ghost
    ratio = measured / ghost
    assert measured > 600
    assert 0.75 <= ratio <= 1.0 + 3.0 * sigma, (ratio, sigma, measured / formula)
    # against the ensemble formula sqrt(8 pi / 15) R^3 S_rms: the same within the flow's
    # realization-to-realization spread of <S^2> (4 realizations)
    assert 0.6 <= measured / formula <= 1.15


@pytest.mark.slow
def test_early_collision_rate_with_more_realizations():
    measured, ghost, formula = measure_early_rate(range(16), T=0.5)
    ratio = measured / ghost
    sigma = math.sqrt(measured) / ghost
    print(f"measured / ghost = {ratio:.3f} +- {sigma:.3f}; "
          f"measured / sqrt(8 pi/15) R^3 S_rms = {measured / formula:.3f}")
    assert 0.8 <= ratio <= 1.0 + 3.0 * sigma
