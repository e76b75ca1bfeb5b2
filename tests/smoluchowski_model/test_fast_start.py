"""Fast start: persistent caches, tables that depend on the flow only, lazy imports."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compare.base.scene import load_scene
from compare.physics import crossings as crossing_laws
from compare.physics import shear as shear_laws
from smoluchowski_model import cache, closures, kernels
from smoluchowski_model.model import build_model

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------------ the cache directory
def test_cache_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.ENV, str(tmp_path / "c"))
    assert cache.cache_root() == tmp_path / "c"
    for off in ("off", "0", "none", ""):
        monkeypatch.setenv(cache.ENV, off)
        assert cache.cache_root() is None
    monkeypatch.delenv(cache.ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_root() == tmp_path / "xdg" / "aggfrag-compare"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache.cache_root() == Path.home() / ".cache" / "aggfrag-compare"


def test_tables_are_computed_once_and_keyed_by_content(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.ENV, str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return {"v": np.arange(3.0)}

    key = {"a": np.ones(4), "b": 2}
    first = cache.table("t", key, compute)
    again = cache.table("t", {"a": np.ones(4), "b": 2}, compute)
    np.testing.assert_array_equal(again["v"], first["v"])
    assert len(calls) == 1 and len(list((tmp_path / "tables").glob("t-*.npz"))) == 1
    cache.table("t", {"a": np.ones(4) * 2, "b": 2}, compute)      # other content: computed
    assert len(calls) == 2
    monkeypatch.setenv(cache.ENV, "off")
    cache.table("t", key, compute)
    assert len(calls) == 3


def _fresh(code: str, **env) -> list[str]:
    """The lines `code` prints in a fresh process, with JAX's own settings and the cache
    location unset, and the given environment variables."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")
            and k not in (cache.ENV, "XDG_CACHE_HOME")}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, env={**base, **env}).stdout
    return out.strip().splitlines()


def test_importing_the_package_leaves_the_compilation_cache_off(tmp_path):
    code = "import jax, smoluchowski_model; print(jax.config.jax_compilation_cache_dir)"
    assert _fresh(code, AGGFRAG_CACHE_DIR=str(tmp_path)) == ["None"]


def test_the_entry_points_call_switches_the_compilation_cache_on_where_told(tmp_path):
    code = ("import jax, smoluchowski_model as sm; print(sm.enable_compilation_cache()); "
            "print(jax.config.jax_compilation_cache_dir); "
            "print(jax.config.jax_persistent_cache_min_compile_time_secs)")
    assert _fresh(code, AGGFRAG_CACHE_DIR=str(tmp_path)) == [str(tmp_path / "jax")] * 2 + ["0.0"]
    assert _fresh(code, AGGFRAG_CACHE_DIR="off") == ["None", "None", "1.0"]
    home = tmp_path / "home"
    where = str(home / ".cache" / "aggfrag-compare" / "jax")
    assert _fresh(code, HOME=str(home)) == [where, where, "0.0"]


def test_the_compilation_cache_is_pruned_to_its_bound_oldest_use_first(tmp_path):
    folder = tmp_path / "jax"
    folder.mkdir()
    for k, age in enumerate((50, 10, 40, 20, 30)):        # minutes since last use
        f = folder / f"entry{k}-cache"
        f.write_bytes(b"x" * 1000)
        stamp = 1.7e9 - 60 * age
        os.utime(f, (stamp, stamp))
    assert cache.prune(folder, 5000) == 0
    # 2500 bytes allowed: the three used longest ago (50, 40, 30 minutes) go
    assert cache.prune(folder, 2500) == 3000
    assert sorted(f.name for f in folder.iterdir()) == ["entry1-cache", "entry3-cache"]
    assert cache.prune(tmp_path / "absent", 0) == 0


# ------------------------------------------------------------------------ flow-only tables
def test_ghost_kernel_is_built_once_per_flow(monkeypatch):
    scene = load_scene("paper")
    law = shear_laws.shear_law(scene)
    F = kernels.ghost_flux_factor(law.strain_covariance)
    built = []
    monkeypatch.setattr(kernels, "_ghost_flux_factor",
                        lambda *a: built.append(1) or pytest.fail("rebuilt"))
    x = np.arange(1.0, 50.0)
    a = kernels.scene_kernel("ghost", scene, x)
    b = kernels.scene_kernel("ghost", scene.updated({"aggregates.gamma": 9.0}), x)
    assert not built and kernels.ghost_flux_factor(law.strain_covariance) is F
    np.testing.assert_array_equal(a.matrix, b.matrix)


def test_ghost_factor_from_disk_equals_the_computed_one(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.ENV, str(tmp_path))
    cov = shear_laws.shear_law(load_scene("quick")).strain_covariance
    fresh = kernels._ghost_flux_factor(np.ascontiguousarray(cov), 481)
    assert len(list((tmp_path / "tables").glob("ghost_flux-*.npz"))) == 1
    loaded = kernels._ghost_flux_factor(np.ascontiguousarray(cov), 481)
    w = np.logspace(-4, 3, 50)
    np.testing.assert_array_equal(loaded(w), fresh(w))
    np.testing.assert_allclose(fresh(w), fresh.exact(w), rtol=1e-6)


def test_crossing_table_does_not_depend_on_gamma():
    scene = load_scene("paper").updated({"meanfield.max_size": 20000})
    build_model(scene)
    before = closures._crossing_spline.cache_info()
    for gamma in (6.0, 9.5, 12.0):
        build_model(scene.updated({"aggregates.gamma": gamma, "aggregates.rule": "erosion"}))
    after = closures._crossing_spline.cache_info()
    assert after.misses == before.misses and after.hits >= before.hits + 3


def test_crossing_table_matches_the_exact_probability():
    scene = load_scene("paper")
    law = shear_laws.shear_law(scene)
    rho = math.exp(-scene.run.dt / scene.flow.tau_f)
    f = scene.flow
    P = closures._crossing_spline(int(f.kmax2), float(f.L), float(f.beta),
                                  float(f.mean_shear), rho)
    lo, hi = P.range
    assert law.cdf(lo) == pytest.approx(1e-40, rel=1e-6)
    assert law.sf(hi) == pytest.approx(1e-40, rel=1e-6)
    s = np.array([1e-6, 1e-3, 0.05, 0.3, 0.77, 1.0, 1.41, 2.2, 3.3, 5.0, 7.0])
    exact = crossing_laws.crossing_probability(law, s, rho)
    np.testing.assert_allclose(P(s), exact, rtol=2e-5)
    # outside the table the probability is below 1e-40: zero
    out = np.array([0.5 * lo, 1.2 * hi, 20.0])
    assert np.all(P(out) == 0.0)
    assert np.all(crossing_laws.crossing_probability(law, out, rho) < 1e-40)


# ------------------------------------------------------------------------ imports
def test_importing_the_package_leaves_diffrax_xarray_and_numba_alone():
    """Numba belongs to the particle engine (and one compiled loop of the fragment laws,
    compiled on first use): the mean field does not load it."""
    code = ("import sys, smoluchowski_model; "
            "print(sorted(m for m in ('diffrax', 'xarray', 'numba') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == "[]"


def test_reference_solvers_still_load_diffrax_when_asked():
    import smoluchowski_model as sm

    n0 = np.zeros(40)
    n0[0] = 1.0
    ds = sm.integrate(n0, sm.ConstantKernel(1.0), t_eval=[0.0, 0.5], solver="kvaerno5")
    assert "diffrax" in sys.modules and ds.attrs["solver"] == "kvaerno5"


def test_nearby_scenes_share_array_shapes():
    """The automatic grid's pivot count and the padded pair lists make a new gamma reuse
    the compiled solver (same shapes), and the padding changes nothing."""
    import jax

    base = load_scene("paper")
    a, b = (build_model(base.updated({"aggregates.gamma": g})) for g in (8.5, 8.75))
    assert a.grid.max_size != b.grid.max_size and a.grid.K == b.grid.K
    shapes = [jax.tree_util.tree_map(lambda v: v.shape, m.system) for m in (a, b)]
    assert shapes[0] == shapes[1]
    assert a.system.agg.pairs[0].shape[0] % 512 == 0
    # the padded pairs carry weight 0: the same rates as the pairs alone
    from smoluchowski_model import operators

    monkey = operators._PAIR_BUCKET
    try:
        operators._PAIR_BUCKET = 1
        plain = build_model(base.updated({"aggregates.gamma": 8.5}))
    finally:
        operators._PAIR_BUCKET = monkey
    assert plain.system.agg.pairs[0].shape[0] < a.system.agg.pairs[0].shape[0]
    y = np.concatenate([a.n0 * 0 + 1e-3 / np.arange(1, a.grid.K + 1), [0.0, 0.0]])
    np.testing.assert_allclose(a.system.rhs(y), plain.system.rhs(y), rtol=1e-13, atol=1e-25)
    np.testing.assert_allclose(a.system.jac(y), plain.system.jac(y), rtol=1e-13, atol=1e-25)
