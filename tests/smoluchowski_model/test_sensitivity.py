"""sensitivity(scene, fields): derivatives of alpha_inf, tau_inf and the steady distribution
against central finite differences of solve() and against a closed-form steady state."""

import math
import warnings

import numpy as np
import pytest

import smoluchowski_model as sm
from compare.base import names
from compare.base.scene import load_scene
from compare.physics import shear as shear_laws
from smoluchowski_model.closures import MeasuredClosure
from smoluchowski_model.kernels import ConstantKernel, scene_kernel
from smoluchowski_model.sensitivity import kernel_tables, sensitivity

FIELDS = ["aggregates.gamma", "aggregates.df", "particles.W1", "flow.mean_shear",
          "meanfield.collision_efficiency", "meanfield.breakup_rate_factor"]
STEP = 1e-4          # central differences: relative step of each field
FD_RTOL = 1e-4       # agreement asked for (1e-3); the two agree to ~1e-7 here


def _scene(**changes):
    """The quick scene on a short sectional grid (55 pivots), tight tolerance: steady
    within a few hundred tau_f, both the derivatives and the differences well conditioned."""
    base = {"meanfield.max_size": 300, "run.t_end": 50.0, "meanfield.rtol": 1e-10}
    return load_scene("quick").updated({**base, **changes})


def _central(scene, field, h, **kw):
    """(d alpha_inf, d tau_inf) / d field by central differences of solve()."""
    v = getattr(getattr(scene, field.split(".")[0]), field.split(".")[1])
    out = []
    for sign in (1, -1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ds = sm.solve(scene.updated({field: v + sign * h}), snapshots=2, **kw)
        assert ds.attrs["steady"] == 1
        out.append((ds.attrs["alpha_inf"], ds.attrs["tau_inf"]))
    return ((out[0][0] - out[1][0]) / (2 * h), (out[0][1] - out[1][1]) / (2 * h))


@pytest.mark.parametrize("name", ["shear", "settling", "additive", "quadrature", "ghost"])
def test_jax_kernel_tables_equal_the_numpy_kernels(name):
    scene = _scene()
    law = shear_laws.shear_law(scene)
    x = sm.grid_from_scene(scene).x
    ref = scene_kernel(name, scene, x, law=law)
    total, parts = kernel_tables(name, x, r1=scene.particles.r1, W1=scene.particles.W1,
                                 df=scene.aggregates.df, shear_scale=1.0, law=law)
    np.testing.assert_allclose(np.asarray(total), ref.matrix, rtol=1e-13, atol=0)
    assert [d for d, _ in parts] == [d for d, _ in ref.parts]
    for (_, got), (_, want) in zip(parts, ref.parts):
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12,
                                   atol=1e-14 * ref.matrix.max())


@pytest.fixture(scope="module")
def ghost_crossing():
    scene = _scene()
    return scene, sensitivity(scene, FIELDS)


def test_dataset_has_the_documented_variables(ghost_crossing):
    scene, ds = ghost_crossing
    assert list(ds[names.FIELD].values) == FIELDS
    assert ds[names.D_CONCENTRATION].dims == (names.FIELD, names.SIZE)
    assert ds[names.ALPHA_INF].shape == () and ds[names.TAU_INF].shape == ()
    assert names.check_dataset(ds) == []
    ref = sm.solve(scene, snapshots=2)
    assert float(ds[names.ALPHA_INF]) == ref.attrs["alpha_inf"]
    assert float(ds[names.TAU_INF]) == ref.attrs["tau_inf"]


@pytest.mark.parametrize("field", FIELDS)
def test_ghost_formation_crossing_matches_central_differences(ghost_crossing, field):
    scene, ds = ghost_crossing
    i = FIELDS.index(field)
    v = float(ds[names.FIELD_VALUE][i])
    fd_alpha, fd_tau = _central(scene, field, STEP * v)
    assert float(ds[names.D_ALPHA_INF][i]) == pytest.approx(fd_alpha, rel=FD_RTOL)
    assert float(ds[names.D_TAU_INF][i]) == pytest.approx(fd_tau, rel=FD_RTOL)


def test_renewal_closure_and_quadrature_kernel_match_central_differences():
    """The other closure (F2, renewal) and a combined kernel, with formation."""
    scene = _scene(**{"meanfield.closure": "formation_renewal",
                      "meanfield.kernel": "quadrature"})
    fields = ["aggregates.gamma", "aggregates.df", "flow.mean_shear"]
    ds = sensitivity(scene, fields)
    for i, field in enumerate(fields):
        v = float(ds[names.FIELD_VALUE][i])
        fd_alpha, fd_tau = _central(scene, field, STEP * v)
        assert float(ds[names.D_ALPHA_INF][i]) == pytest.approx(fd_alpha, rel=FD_RTOL)
        assert float(ds[names.D_TAU_INF][i]) == pytest.approx(fd_tau, rel=FD_RTOL)


# ------------------------------------------------------------------------ closed form
C, LAM, K_MAX = 1.0, 16.0, 128


def _constant_uniform(scene):
    """Constant kernel C and uniform binary break-up at rate LAM (a - 1) (every one of the
    a - 1 bonds breaks at rate LAM), on the discrete grid 1..K_MAX."""
    a = np.arange(1, K_MAX + 1, dtype=float)
    rate = LAM * (a - 1.0)
    daughters = np.zeros((K_MAX, K_MAX))
    for n in range(2, K_MAX + 1):
        daughters[: n - 1, n - 1] = 2.0 / (n - 1.0)
    return ConstantKernel(C), MeasuredClosure(rate=rate, daughters=daughters)


def _exact_steady(M, eff, factor):
    """Detailed balance (derived here, not taken from the code): a pair {i, j} merges at
    eff C n_i n_j (i != j) and an aggregate i + j splits into {i, j} at factor LAM 2 n_(i+j)
    (two of its a - 1 equally likely cuts give {i, j}), so n_(i+j) = n_i n_j / A with
    A = 2 factor LAM / (eff C): n_k = A z^k. Mass M = A z / (1 - z)^2 fixes z; then
    alpha = 1 / (1 - z), i.e. alpha (alpha - 1) = Q = M / A."""
    A = 2.0 * factor * LAM / (eff * C)
    Q = M / A
    alpha = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * Q))
    z = 1.0 - 1.0 / alpha
    return A, Q, alpha, z


def test_constant_kernel_with_uniform_breakup_against_the_closed_form():
    scene = load_scene("quick").updated({"meanfield.grid": "discrete",
                                         "meanfield.max_size": K_MAX, "run.t_end": 2.0,
                                         "meanfield.rtol": 1e-10,
                                         "meanfield.collision_efficiency": 0.8,
                                         "meanfield.breakup_rate_factor": 1.25})
    kernel, closure = _constant_uniform(scene)
    fields = ["meanfield.collision_efficiency", "meanfield.breakup_rate_factor",
              "particles.N0"]
    ds = sensitivity(scene, fields, kernel=kernel, closure=closure)
    M = scene.particles.N0 / scene.flow.L ** 3
    eff, factor = 0.8, 1.25
    A, Q, alpha, z = _exact_steady(M, eff, factor)
    assert 2.5 < alpha < 3.5                      # z^K_MAX ~ 1e-22: the grid holds it all
    assert float(ds[names.ALPHA_INF]) == pytest.approx(alpha, rel=1e-8)
    # d alpha = dQ / sqrt(1 + 4 Q); d ln Q: +1 / eff, -1 / factor, +1 / N0
    dalpha_dQ = 1.0 / math.sqrt(1.0 + 4.0 * Q)
    exact = {"meanfield.collision_efficiency": Q / eff * dalpha_dQ,
             "meanfield.breakup_rate_factor": -Q / factor * dalpha_dQ,
             "particles.N0": Q / scene.particles.N0 * dalpha_dQ}
    for i, f in enumerate(fields):
        assert float(ds[names.D_ALPHA_INF][i]) == pytest.approx(exact[f], rel=1e-7)
    # the distribution: n_k = A z^k; with dz from d alpha (z = 1 - 1/alpha) and
    # d ln A = -1/eff, +1/factor, 0
    k = np.arange(1, K_MAX + 1)
    dlnA = {"meanfield.collision_efficiency": -1.0 / eff,
            "meanfield.breakup_rate_factor": 1.0 / factor, "particles.N0": 0.0}
    for i, f in enumerate(fields):
        dz = exact[f] / alpha**2
        want = A * z**k * (dlnA[f] + k * dz / z)
        got = ds[names.D_CONCENTRATION].values[i]
        head = slice(0, 40)                       # where n_k is above round-off
        np.testing.assert_allclose(got[head], want[head], rtol=1e-6)
    # tau_inf has no closed form here: central differences of solve()
    for i, f in enumerate(fields[:2]):
        h = STEP * float(ds[names.FIELD_VALUE][i])
        _, fd_tau = _central(scene, f, h, kernel=kernel, closure=closure)
        assert float(ds[names.D_TAU_INF][i]) == pytest.approx(fd_tau, rel=FD_RTOL)


def test_unknown_field_is_refused_with_the_allowed_ones():
    with pytest.raises(ValueError, match=r"aggregates\.rule.*must be one of.*aggregates\.gamma"):
        sensitivity(_scene(), ["aggregates.rule"])
    with pytest.raises(ValueError, match="repeat"):
        sensitivity(_scene(), ["aggregates.gamma", "aggregates.gamma"])
