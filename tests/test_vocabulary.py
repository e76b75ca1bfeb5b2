"""One Dataset vocabulary for both models (`compare.base.names.VOCABULARY`), and the
pair tallies stored compactly on disk."""

import warnings

import numpy as np
import pytest
import xarray as xr

import particle_model
import smoluchowski_model as sm
from compare.analysis.sweep import get_scale
from compare.base import names as nm
from compare.base.io import read_dataset, write_dataset


@pytest.fixture(scope="module")
def scene():
    return get_scale("tiny").base_scene()


@pytest.fixture(scope="module")
def outputs(scene):
    n0 = np.zeros(64)
    n0[0] = 1.0
    with warnings.catch_warnings():   # the tiny scene's mean field has no steady state
        warnings.simplefilter("ignore", RuntimeWarning)
        solved = sm.solve(scene, snapshots=3)
    return {
        "particle_model.run": particle_model.run(scene, seed=0, t_end=1.0, average_from=0.5),
        "smoluchowski_model.solve": solved,
        "smoluchowski_model.steady_state": sm.steady_state(scene),
        "smoluchowski_model.integrate": sm.integrate(n0, sm.ConstantKernel(1.0),
                                                     t_eval=[0.0, 0.25, 0.5]),
    }


def test_both_models_outputs_follow_the_one_vocabulary(outputs, tmp_path):
    """Every variable and coordinate of the four outputs is in the vocabulary with its
    dimensions, units and long_name, also after a round trip through a file; the names both
    models write mean the same in both (mean_size and size in primaries in both)."""
    for what, ds in outputs.items():
        assert nm.check_dataset(ds) == [], what
        back = read_dataset(write_dataset(ds, tmp_path / f"{what}.nc"))
        assert nm.check_dataset(back) == [], f"{what} (from its file)"
    particle, solved = outputs["particle_model.run"], outputs["smoluchowski_model.solve"]
    shared = (set(particle.variables) & set(solved.variables))
    assert {nm.MEAN_SIZE, nm.SIZE, nm.STEADY_DISTRIBUTION, nm.N_AGGREGATES,
            nm.SIZE_SNAPSHOTS, nm.TIME, nm.SNAPSHOT_TIME} <= shared
    for name in shared:
        for key in ("units", "long_name"):
            assert particle[name].attrs[key] == solved[name].attrs[key], (name, key)
    assert particle[nm.MEAN_SIZE].attrs["units"] == nm.PRIMARIES
    assert solved[nm.SIZE].attrs["units"] == nm.PRIMARIES
    # the check itself catches a departure
    bad = solved.copy()
    bad[nm.MEAN_SIZE].attrs["units"] = "1"
    bad["extra"] = (nm.TIME, np.zeros(bad.sizes[nm.TIME]))
    problems = nm.check_dataset(bad)
    assert any(p.startswith("mean_size: units") for p in problems)
    assert any(p.startswith("extra: not in the vocabulary") for p in problems)


def test_pair_tallies_are_stored_compressed(tmp_path):
    """A 1024 x 1024 int64 pair tally with a few thousand non-zero entries (as a quick-scene
    run has) takes 8 MB in memory and well under 1 MB on disk, and reads back unchanged."""
    rng = np.random.default_rng(0)
    K = 1024
    tally = np.zeros((K, K), np.int64)
    i = rng.integers(0, 200, 6000)
    j = rng.integers(0, 400, 6000)
    np.add.at(tally, (np.minimum(i, j), np.maximum(i, j)), rng.integers(1, 3000, 6000))
    ds = xr.Dataset({nm.COLLISIONS: nm.variable(nm.COLLISIONS, tally, not_listed=0),
                     nm.BREAKUP_FRAGMENTS: nm.variable(nm.BREAKUP_FRAGMENTS, tally.T.copy(),
                                                       not_listed=0)},
                    coords={nm.SIZE_I: nm.variable(nm.SIZE_I, np.arange(1, K + 1)),
                            nm.SIZE_J: nm.variable(nm.SIZE_J, np.arange(1, K + 1))})
    path = write_dataset(ds, tmp_path / "pairs.nc")
    assert path.stat().st_size < 0.05 * ds.nbytes
    back = read_dataset(path)
    xr.testing.assert_identical(back, ds)
    assert back[nm.COLLISIONS].dtype == np.int64
