"""Cross-model checks: where the mean-field closure is exact, both models must agree.

- One break-up check of a monodisperse population (no aggregation): the particle model's
  fragment sizes against the Smoluchowski formation operator (the cascade averaged over the
  one-point law of S), by a Hotelling T^2 test on the realization spread.
- Early pure aggregation from separated primaries: collision rates per size pair against
  the mean field's shear and ghost kernels, in the band of the particle engine's test
  (tests/particle_model/test_rates.py: 0.75 .. 1 + 3 sigma); and the early growth of <a>
  through `compare.analysis.agreement`, which accepts the right kernel and rejects twice the shear
  kernel.
- Where the closure is not exact: touching fragments re-merge. After a binary break-up the
  two pieces touch; by the symmetry of the Gaussian flow (u -> -u, and x -> -x with
  u -> -u) they approach, and so merge in the next step, with probability exactly 1/2. No
  mean-field closure has this.
- The decisive test (slow): the mean field fed the kernel and break-up closure measured in
  particle runs of the quick scene, against each theoretical kernel x closure.
"""

import math

import numpy as np
import pytest
from scipy import stats

from compare.analysis import agreement as agr
from compare.analysis import measure
from compare.analysis import measured_meanfield as mmf
from compare.analysis.observables import Estimate
from compare.base.scene import Scene, load_scene
from compare.physics import aggregates, fragments, shear

# ------------------------------------------------------------------------ fragmentation
A0, N_AGG, REALIZATIONS = 128, 40, 1000
EDGES = np.array([1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, A0, A0 + 1])


def one_check_scene(**changes):
    dt = 0.05
    return load_scene("quick").updated({
        "particles.a0": A0, "particles.N0": A0 * N_AGG, "run.aggregation": False,
        "run.dt": dt, "run.t_end": dt, "run.output_interval": dt, **changes})


def meanfield_one_check(scene, law):
    """Expected aggregates of each size per initial aggregate after one check at S ~ law:
    column a0 of the Smoluchowski formation operator."""
    import smoluchowski_model  # noqa: F401  (float64 JAX before the closures)
    from smoluchowski_model import closures
    from smoluchowski_model.grid import discrete_grid

    grid = discrete_grid(A0)
    B = closures.daughters_on_grid(grid, fragments.law_kwargs_from_scene(scene))
    laws = aggregates.AggregateLaws.from_scene(scene)
    s_crit = np.where(grid.x >= 2, laws.critical_shear(np.maximum(grid.x, 2.0)), np.inf)
    return closures.formation_map(B, law, s_crit)[:, A0 - 1]


def shared_physics_one_check(scene, law):
    """The same from the shared laws alone: sum over m of P(m*(S) = m) E_m(a0, .)."""
    laws = aggregates.AggregateLaws.from_scene(scene)
    kw = fragments.law_kwargs_from_scene(scene)
    out = np.zeros(A0)
    out[A0 - 1] = law.cdf(laws.critical_shear(float(A0)))
    for m in range(1, A0):
        lo = laws.critical_shear(float(m + 1))
        hi = math.inf if m == 1 else laws.critical_shear(float(m))
        p = (law.sf(lo) - (law.sf(hi) if math.isfinite(hi) else 0.0))
        out += p * fragments.cascade_counts(A0, m, **kw)
    return out


def binned(v):
    return np.add.reduceat(np.asarray(v, float), EDGES[:-1] - 1, axis=-1)


def hotelling(Y, predicted):
    """Hotelling T^2 of the realization means of Y [R, p] against `predicted` [p]:
    (F statistic, p-value, z-scores per bin)."""
    R, p = Y.shape
    d = Y.mean(0) - predicted
    cov = np.cov(Y.T) / R
    T2 = float(d @ np.linalg.solve(cov, d))
    F = (R - p) / (p * (R - 1)) * T2
    return F, float(stats.f.sf(F, p, R - p)), d / np.sqrt(np.diag(cov))


@pytest.fixture(scope="module")
def one_check_counts():
    import particle_model

    scene = one_check_scene()
    Y = np.zeros((REALIZATIONS, A0))
    for r in range(REALIZATIONS):
        ds = particle_model.run(scene, seed=r)
        last = ds["size_snapshots"].values[-1]
        Y[r, : last.size] = last[:A0]
    return scene, Y / N_AGG


def test_mean_field_one_check_operator_is_the_shared_cascade_over_the_law_of_S():
    scene = one_check_scene()
    law = shear.shear_law(scene)
    np.testing.assert_allclose(meanfield_one_check(scene, law),
                               shared_physics_one_check(scene, law), rtol=1e-9, atol=1e-13)


def test_fragments_after_one_check_match_the_mean_field_cascade(one_check_counts):
    scene, Y = one_check_counts
    law = shear.shear_law(scene)
    predicted = meanfield_one_check(scene, law)
    assert np.arange(1, A0 + 1) @ predicted == pytest.approx(A0, rel=1e-12)
    np.testing.assert_allclose(Y @ np.arange(1, A0 + 1), A0)      # mass, every realization
    Yb = binned(Y)
    F, p, z = hotelling(Yb, binned(predicted))
    print(f"\none check, a0 = {A0}, {REALIZATIONS} x {N_AGG} aggregates: P(break) "
          f"{1 - Y[:, -1].mean():.4f} (mean field {1 - predicted[-1]:.4f}); aggregates per "
          f"initial one {Y.sum(1).mean():.4f} ({predicted.sum():.4f}); Hotelling F = {F:.3f},"
          f" p = {p:.3g}; z = {np.array2string(z, precision=2)}")
    assert p > 1e-3
    assert np.abs(z).max() < 4.0
    # the test has power: the collision-weighted law of S (F1 at a shear-driven
    # collision) or the printed Eq. 19 prefactor predict something else
    for wrong in (meanfield_one_check(scene, law.collision_weighted),
                  meanfield_one_check(scene.updated({"aggregates.eq19_prefactor": "printed"}),
                                      law)):
        assert hotelling(Yb, binned(wrong))[1] < 1e-8


# ------------------------------------------------------------------------ early aggregation
EARLY_T, EARLY_SEEDS = 1.0, 8


def early_scene():
    return Scene(name="early").updated({
        "particles.N0": 20000, "particles.r1": 0.025, "run.dt": 0.02, "run.t_end": EARLY_T,
        "run.output_interval": 0.02, "run.fragmentation": False})


@pytest.fixture(scope="module")
def early_runs():
    scene = early_scene()
    return scene, [measure.separated_start_run(scene, seed=s) for s in range(EARLY_SEEDS)]


def _kernels(scene, S):
    from smoluchowski_model.kernels import scene_kernel

    x = np.arange(1.0, S + 1.0)
    return {k: scene_kernel(k, scene, x) for k in ("shear", "ghost")}


def capture_volume(r1, df, *, n=400_000, seed=0):
    """Volume a fresh doublet's collision sphere with a primary covers beyond what the two
    touching primaries excluded: |y| < r_1 + r_2 and |y -+ r_1 e| > 2 r_1."""
    r2 = aggregates.radius(2.0, r1, df)
    R = r1 + r2
    y = np.random.default_rng(seed).uniform(-R, R, (n, 3))
    free = (np.sum(y * y, 1) < R * R)
    for sgn in (1.0, -1.0):
        free &= np.sum((y - sgn * np.array([r1, 0.0, 0.0])) ** 2, 1) > (2 * r1) ** 2
    return float(free.mean()) * (2 * R) ** 3


def test_early_collision_rates_per_pair_match_the_mean_field_kernels(early_runs):
    scene, runs = early_runs
    kernels = _kernels(scene, 2)
    mk = measure.measured_kernel(runs, scene, max_size=2, tallies="all")
    assert mk.exposure_method == "snapshots"
    per_run = [measure.measured_kernel([r], scene, max_size=2, tallies="all") for r in runs]
    V = scene.flow.L ** 3
    lines = []
    for (i, j) in ((1, 1), (1, 2)):
        C = mk.collisions[i - 1, j - 1]
        for name, kp in kernels.items():
            K = kp.matrix
            ratio = C / mk.expected(K)[i - 1, j - 1]
            each = [m.collisions[i - 1, j - 1] / m.expected(K)[i - 1, j - 1] for m in per_run]
            sigma = max(np.std(each, ddof=1) / math.sqrt(len(runs)), ratio / math.sqrt(C))
            lines.append(f"({i},{j}) {name}: {ratio:.3f} +- {sigma:.3f} ({C:.0f} collisions)")
            if (i, j) == (1, 1):
                assert 0.75 <= ratio <= 1.0 + 3.0 * sigma, lines[-1]
            elif name == "ghost":
                # a fresh doublet captures at once the primaries its larger sphere covers
                # (merge-again rule): at most C_11 n_1 dV more than the ghost rate
                n1 = np.mean([r["exposure"].values[0] for r in runs]) / (EARLY_T * V)
                dV = capture_volume(scene.particles.r1, scene.aggregates.df)
                upper = 1.0 + mk.collisions[0, 0] * n1 * dV / mk.expected(K)[0, 1]
                lines[-1] += f", capture bound {upper:.3f}"
                assert 0.75 <= ratio <= upper + 3.0 * sigma, lines[-1]
            else:
                # the Saffman-Turner kernel has no settling: (1, 2) pairs settle apart
                assert ratio > 1.0 + 3.0 * sigma, lines[-1]
    print("\nmeasured / mean-field kernel, [0, %g] tau_f, %d realizations:\n  " % (
        EARLY_T, len(runs)) + "\n  ".join(lines))
    assert mk.collisions[0, 0] > 3000 and mk.collisions[0, 1] > 150


def _meanfield_growth(scene, kernel):
    """d<a>/dt over [0, T] of the Smoluchowski solution from N0 primaries."""
    from smoluchowski_model import integrate

    S = kernel.matrix.shape[0]
    n0 = np.zeros(S)
    n0[0] = scene.particles.N0 / scene.flow.L ** 3
    ds = integrate(n0, kernel, t_eval=[0.0, EARLY_T], strict=True)
    a = ds["mean_size"].values
    return float((a[-1] - a[0]) / EARLY_T)


def test_agreement_accepts_the_right_kernel_and_detects_a_wrong_one(early_runs):
    scene, runs = early_runs
    slopes = np.array([(r["mean_size"].values[-1] - r["mean_size"].values[0]) / EARLY_T
                       for r in runs])
    particle = Estimate(float(slopes.mean()), float(slopes.std(ddof=1) / math.sqrt(len(runs))),
                        len(runs))
    kernels = _kernels(scene, 24)
    cases = {"ghost": kernels["ghost"], "shear": kernels["shear"],
             "2 x shear": kernels["shear"].scaled(2.0)}
    verdicts = {}
    for name, k in cases.items():
        mf = Estimate(_meanfield_growth(scene, k), 0.0, 1)
        verdicts[name] = agr.compare_scalars(f"d<a>/dt, {name}", particle, mf)
    print("\n" + agr.table(list(verdicts.values())))
    assert verdicts["ghost"].verdict == agr.AGREE
    assert verdicts["shear"].verdict == agr.AGREE
    assert verdicts["2 x shear"].verdict == agr.DISAGREE


# ------------------------------------------------------------------------ where it is not
def test_half_of_the_binary_breakups_re_merge_in_the_next_step():
    """Dilute, separated doublets (gamma such that about half break), one check, then one
    step of motion: every collision of two primaries undoes a binary break-up, and does so
    with probability 1/2 (module docstring); the mean-field closures assume none. (With
    cascades, a0 = 128, chains of re-merges rebuild the parent in about 58 % of the binary
    events.)"""
    base = load_scene("quick").updated({
        "particles.a0": 2, "particles.N0": 400, "aggregates.gamma": 1.2, "run.dt": 0.05,
        "run.t_end": 0.05, "run.output_interval": 0.05})
    twice = base.updated({"run.t_end": 0.1})
    binary = remerged = siblings = skipped = 0
    for seed in range(150):
        first = measure.separated_start_run(base, seed=seed)
        if first["collisions"].values.sum():     # a doublet pair met before the check
            skipped += 1
            continue
        binary += int(first["breakups"].values[1])
        second = measure.separated_start_run(twice, seed=seed, average_from=0.0)
        met = int(second["collisions"][0, 0])
        remerged += met
        # the engine's sibling re-merges (fragments of one event; a rare contact of two
        # primaries of different doublets is not one): its window tallies, net of them,
        # hold neither their contacts nor their break-ups
        sib = int(second["steady_sibling_merges"][0, 0])
        siblings += sib
        assert int(second["steady_collisions"][0, 0]) == met - sib
        assert int(second["steady_breakups"][1]) == int(second["breakups"][1]) - sib
    assert skipped < 15
    z_sib = (siblings - binary / 2) / math.sqrt(binary / 4)
    print(f"engine's sibling re-merges {siblings} ({siblings / binary:.4f}; z = "
          f"{z_sib:+.2f})")
    assert abs(z_sib) < 4.0
    z = (remerged - binary / 2) / math.sqrt(binary / 4)
    print(f"\nbinary break-ups {binary}, re-merged in the next step {remerged} "
          f"({remerged / binary:.4f}; z = {z:+.2f} against 1/2)")
    assert binary > 5000
    assert abs(z) < 4.0


# ------------------------------------------------------------------------ the decisive test
@pytest.fixture(scope="module")
def decisive_table():
    import particle_model

    scene = load_scene("quick")
    runs = [particle_model.run(scene, seed=s, snapshot_interval=0.5) for s in range(2)]
    table = mmf.measured_meanfield(scene, runs)
    print("\n" + table.table())
    print(f"kernel: {table.kernel_info}\nbreak-up: {table.breakup_info}")
    table.runs = runs
    return table


@pytest.mark.slow
def test_mean_field_with_measured_kernel_and_closure_against_the_theoretical_ones(
        decisive_table):
    """The quick scene's particle runs, their measured kernel and closure in the mean field,
    and every theoretical kernel x closure (the table is printed): every row is there, a
    row either has a result or says why not, and the measured kernel with the particle
    model's own mechanism (F1 at formation, F3 at the checks) reproduces alpha_inf."""
    table = decisive_table
    # the measured kernel with each closure, and the theoretical ones with the scene's
    # closure, are solved (the rows the decisive comparison reads)
    for kernel in ("measured", table.scene.meanfield.kernel):
        for closure in ("measured", "formation_crossing"):
            assert math.isfinite(table.row(kernel, closure).mean_size_end), (kernel, closure)
    assert len(table.rows) == 1 + 1 + 1 + 2 * len(mmf.THEORETICAL_CLOSURES)
    assert table.alpha_particle.n == 2 and table.alpha_particle.stderr > 0
    for row in table.rows:
        # a row without a result says why: its solve ran past the time limit or the solver
        # gave up (a fault of the code is raised, not noted)
        assert math.isfinite(row.mean_size_end) or row.note.startswith(
            ("no result in", "SolverError:", "GridOverflowError:")), row
        if row.steady:
            assert math.isfinite(row.alpha) and 0.0 <= row.tv <= 1.0, row
    a = table.alpha_particle.value
    row = table.row("measured", "formation_crossing")
    assert row.steady and abs(row.alpha - a) <= 0.1 * a, row


@pytest.mark.slow
def test_mean_field_with_measured_kernel_and_closure_reproduces_the_particles(
        decisive_table):
    """Measured net of sibling re-merges (compare.analysis.measure, tallies="net"), the mean field's
    alpha_inf and tau_inf agree with the particles' within 2 standard errors of theirs and
    3 %."""
    t = decisive_table
    measured = t.row("measured", "measured")
    assert t.kernel_info["tallies"] == "net" and t.kernel_info["sibling_merges_removed"] > 0
    assert measured.steady, measured
    for value, particle in ((measured.alpha, t.alpha_particle), (measured.tau, t.tau_particle)):
        assert abs(value - particle.value) <= 2.0 * particle.stderr + 0.03 * particle.value, (
            value, particle)


@pytest.mark.slow
def test_sibling_re_merges_left_out_bring_the_mean_field_closer_to_the_particles(
        decisive_table):
    """The same runs measured with every contact (sibling re-merges read as K_ij n_i n_j):
    the mean field's steady distribution lies farther from the particles' (total variation,
    beyond both bootstrap intervals) and so does its alpha_inf."""

    t = decisive_table
    raw = mmf.measured_meanfield(t.scene, t.runs, kernels=(), closures=(), hybrids=(),
                                 measured_closure_with=(), tallies="all")
    print("\nevery contact measured:\n" + raw.table())
    every = raw.row("measured", "measured")
    net = t.row("measured", "measured")
    assert every.steady and net.steady
    assert every.tv_ci[0] > net.tv_ci[1], (every, net)
    a = t.alpha_particle.value
    assert abs(every.alpha - a) > abs(net.alpha - a), (every, net)
