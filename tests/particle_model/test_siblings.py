"""Sibling re-merges and the averaging window's tallies (particle_model.tallies).

The window's tallies, net of sibling re-merges, must still balance every size exactly:
the change of the number of aggregates of size k over the window equals the merges that
make k, less those that consume k, plus the fragments of size k, less the break-ups of k.
The counts at both ends come from the size snapshots, which the engine writes apart from
the tallies."""

import numpy as np
import pytest

import particle_model
from compare.base import names
from compare.base.scene import load_scene


def small_scene():
    return load_scene("quick").updated({"particles.N0": 4000, "aggregates.gamma": 1.2,
                                       "run.t_end": 10.0})


def balance(ds) -> np.ndarray:
    """Net change of each size's count implied by the window tallies (index size - 1)."""
    C = np.triu(ds[names.STEADY_COLLISIONS].values)
    F = ds[names.STEADY_BREAKUP_FRAGMENTS].values
    B = ds[names.STEADY_BREAKUPS].values
    K = 2 * max(C.shape[0], B.size) + 2
    out = np.zeros(K)
    i, j = np.nonzero(C)
    np.add.at(out, i + j + 1, C[i, j])
    np.add.at(out, i, -C[i, j])
    np.add.at(out, j, -C[i, j])
    out[: F.shape[1]] += F.sum(0)
    out[: B.size] -= B
    return out


@pytest.fixture(scope="module")
def runs():
    scene = small_scene()
    whole = particle_model.run(scene, seed=3, average_from=0.0)
    half = particle_model.run(scene, seed=3, snapshot_interval=0.5)
    return scene, whole, half


def _counts(ds, t, K):
    snaps = ds[names.SIZE_SNAPSHOTS]
    row = int(np.flatnonzero(np.isclose(snaps[names.SNAPSHOT_TIME].values, t))[0])
    out = np.zeros(K)
    out[: snaps.shape[1]] = snaps.values[row]
    return out


@pytest.mark.parametrize("which", ["whole", "half"])
def test_window_tallies_net_of_sibling_re_merges_balance_every_size(runs, which):
    scene, whole, half = runs
    ds = whole if which == "whole" else half
    t0 = float(ds[names.STEADY_COLLISIONS].attrs["t_from"])
    t1 = float(ds[names.STEADY_COLLISIONS].attrs["t_to"])
    implied = balance(ds)
    K = implied.size
    if which == "whole":
        start = np.zeros(K)
        start[scene.particles.a0 - 1] = scene.particles.N0 // scene.particles.a0
    else:
        start = _counts(ds, t0, K)
    np.testing.assert_array_equal(_counts(ds, t1, K) - start, implied)
    # the window saw break-ups and sibling re-merges, so the balance had something to check
    assert ds[names.STEADY_SIBLING_MERGES].values.sum() > 20
    assert ds[names.STEADY_BREAKUPS].values.sum() > 20


def test_sibling_re_merges_are_a_subset_of_the_contacts(runs):
    _, whole, half = runs
    sib = whole[names.STEADY_SIBLING_MERGES].values
    net = whole[names.STEADY_COLLISIONS].values
    # over the whole run the window's contacts plus the re-merges are every contact
    np.testing.assert_array_equal(net + sib, whole[names.COLLISIONS].values)
    assert (net >= 0).all() and (whole[names.STEADY_BREAKUPS].values >= 0).all()
    # break-ups undone or shortened: never more than there were
    assert whole[names.STEADY_BREAKUPS].values.sum() < whole[names.BREAKUPS].values.sum()
    # the run's own net tallies: the window's when the window is the whole run
    for run_var, window_var in ((names.NET_COLLISIONS, names.STEADY_COLLISIONS),
                                (names.SIBLING_MERGES, names.STEADY_SIBLING_MERGES),
                                (names.NET_BREAKUPS, names.STEADY_BREAKUPS),
                                (names.NET_BREAKUP_FRAGMENTS, names.STEADY_BREAKUP_FRAGMENTS)):
        np.testing.assert_array_equal(whole[run_var].values, whole[window_var].values)
    np.testing.assert_array_equal(half[names.NET_COLLISIONS].values
                                  + half[names.SIBLING_MERGES].values,
                                  half[names.COLLISIONS].values)


def test_net_run_tallies_balance_every_size(runs):
    scene, _, half = runs
    ds = half.copy()
    for run_var, window_var in ((names.NET_COLLISIONS, names.STEADY_COLLISIONS),
                                (names.NET_BREAKUPS, names.STEADY_BREAKUPS),
                                (names.NET_BREAKUP_FRAGMENTS, names.STEADY_BREAKUP_FRAGMENTS)):
        ds[window_var] = half[run_var]
    implied = balance(ds)
    start = np.zeros(implied.size)
    start[scene.particles.a0 - 1] = scene.particles.N0 // scene.particles.a0
    t1 = float(half[names.STEADY_COLLISIONS].attrs["t_to"])
    np.testing.assert_array_equal(_counts(half, t1, implied.size) - start, implied)
