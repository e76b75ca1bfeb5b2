"""The speed-up tables of the first-passage closure (`smoluchowski_model.speedup`): shipped
for the scenes' flow and current with the code that makes them, read at run.dt, and what
the closure does with them."""

import numpy as np
import pytest

from compare.base.scene import load_scene
from compare.physics import sweeping
from smoluchowski_model import speedup


@pytest.mark.parametrize("name", ["paper", "quick"])
def test_the_shipped_scenes_flow_has_current_tables_at_both_check_intervals(name):
    """Found in speedup_tables.json for both check intervals (so no Monte Carlo runs for
    the shipped scenes), made by the current code of compare.physics.sweeping (its source
    hash is in the key: an edit of that code needs `python -m smoluchowski_model.speedup`)."""
    sc = load_scene(name)
    for dt in speedup.MC_DTS:
        found = speedup.shipped_table(speedup.flow_key(sc, dt))
        assert found is not None, (name, dt)
        W, g = found
        assert W[0] == 0.0 and abs(g[0] - 1.0) < 0.03 and W.size == len(sweeping.W_STEPS)
        assert g[-1] > g[len(g) // 2] > 1.0


def test_the_speedup_is_taken_at_run_dt_linearly_in_sqrt_dt():
    sc = load_scene("paper")
    W = np.array([0.6, 4.8])
    coarse, fine = (speedup.speedup_for(sc, W, dt) for dt in speedup.MC_DTS)
    scale = sc.flow.L / sc.flow.tau_f
    for dt, g in zip(speedup.MC_DTS, (coarse, fine)):
        Wt, gt = speedup.speedup_table(sc, dt)
        np.testing.assert_allclose(g, sweeping.speedup_at(Wt * scale, gt, W), rtol=1e-12)
    mid = speedup.speedup_for(sc, W, 0.005)
    u = (np.sqrt(0.005) - np.sqrt(fine_dt := speedup.MC_DTS[1])) / (
        np.sqrt(speedup.MC_DTS[0]) - np.sqrt(fine_dt))
    np.testing.assert_allclose(mid, fine + u * (coarse - fine), rtol=1e-12)
    np.testing.assert_allclose(speedup.speedup_for(sc, W, 0.05), coarse, rtol=1e-12)
    zero = speedup.speedup_for(sc, W, 0.0)
    assert np.all((zero - fine) * (fine - coarse) >= 0)      # on past the finer table


def test_sweeping_changes_the_first_passage_scenes_hash_only():
    sc = load_scene("paper")
    fp = sc.updated({"meanfield.closure": "first_passage"})
    assert sc.updated({"meanfield.sweeping": "off"}).content_hash() == sc.content_hash()
    assert fp.updated({"meanfield.sweeping": "off"}).content_hash() != fp.content_hash()


def test_the_closure_slows_nothing_at_rest_and_breaks_giants_sooner():
    """With sweeping the giants (df 2.3, settling at several L / (4 tau_f)) break sooner
    than without, and the solve says which sweeping it used; an unknown one is refused."""
    import smoluchowski_model as sm

    sc = load_scene("paper").updated({"meanfield.closure": "first_passage",
                                      "aggregates.df": 2.3})
    on = sm.solve(sc)
    off = sm.solve(sc.updated({"meanfield.sweeping": "off"}))
    assert on.attrs["sweeping"] == "passage" and off.attrs["sweeping"] == "off"
    assert on.attrs["alpha_inf"] < 0.8 * off.attrs["alpha_inf"]
    from smoluchowski_model.grid import sectional_grid
    from smoluchowski_model.shear_resolved import build_resolved

    with pytest.raises(ValueError, match="sweeping = 'fast'"):
        build_resolved(sc, sectional_grid(200), n_cells=8, sweeping="fast")


def test_a_flow_without_a_shipped_table_computes_a_smaller_one_once(monkeypatch, tmp_path):
    """Another flow (kmax2 = 2) has no shipped table: one is computed with the smaller
    Monte Carlo, with a warning, and read from the cache the second time."""
    import warnings

    monkeypatch.setenv("AGGFRAG_CACHE_DIR", str(tmp_path))
    sizes = []
    real = sweeping.passage_speedup

    def small(modes, law, dt, *, n_paths, t_total, n_flows, **kw):
        sizes.append((n_paths, t_total, n_flows))
        return real(modes, law, dt, n_paths=20, t_total=2.0, n_flows=1, **kw)   # fast stand-in

    monkeypatch.setattr(sweeping, "passage_speedup", small)
    sc = load_scene("paper").updated({"flow.kmax2": 2})
    with pytest.warns(RuntimeWarning, match="computing the first-passage speed-up"):
        W, g = speedup.speedup_table(sc, 0.01)
    assert sizes == [(speedup.COMPUTED_PATHS, speedup.COMPUTED_TIMES[0.01],
                      speedup.COMPUTED_FLOWS)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        W2, g2 = speedup.speedup_table(sc, 0.01)
    assert len(sizes) == 1
    np.testing.assert_array_equal(g, g2)
