"""The xarray Dataset of a particle run (names from `compare.physics.names`).

Counts are per periodic box of volume L^3, so they compare directly with the mean-field model
(which multiplies its concentrations by L^3). Every variable and coordinate carries `units`
and `long_name`; the scene (JSON), its hash and the seed are in the attributes.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from compare.physics import names as nm

__all__ = ["to_dataset", "PAIR_SIZE_CAP", "VERSION"]

VERSION = "1"
# largest size kept on the (size_i, size_j) tallies; pairs beyond are counted in attributes
PAIR_SIZE_CAP = 1024


def to_dataset(sim, *, pair_size_cap: int = PAIR_SIZE_CAP) -> xr.Dataset:
    """The Dataset of a finished (or partly run) `engine.Simulation`."""
    tal, plan, scene = sim.tallies, sim.plan, sim.scene
    h = plan.h
    K = int(tal.a_max)
    sizes = np.arange(1, K + 1)
    t_rec = np.asarray(tal.record_steps, dtype=float) * h
    n_rec = np.asarray(tal.record_n, dtype=np.int64)

    snaps = np.zeros((len(tal.snapshots), K), np.int64)
    for row, (s, c) in enumerate(tal.snapshots):
        snaps[row, s - 1] = c
    t_snap = np.asarray(tal.snapshot_steps, dtype=float) * h

    t_now = sim.time
    exposure = tal.closed_exposure(t_now)[1:K + 1]
    t_from = plan.average_from * h
    if tal.exposure_from is not None and t_now > t_from:
        steady = (exposure - tal.exposure_from[1:K + 1]) / (t_now - t_from)
    else:
        steady = np.full(K, np.nan)

    n_frag = tal.fragments_per_event
    F = int(np.flatnonzero(n_frag).max()) if n_frag.any() else 1
    frag_coord = np.arange(2, F + 1)

    Kp = max(1, min(pair_size_cap, max(tal.collisions.max_size(),
                                       tal.breakup_fragments.max_size())))
    coll, coll_out = tal.collisions.dense(Kp)
    bfrag, bfrag_out = tal.breakup_fragments.dense(Kp)

    size_attrs = nm.attrs("1", "aggregate size (number of primaries)")
    coords = {
        nm.TIME: (nm.TIME, t_rec, nm.attrs("tau_f", "time")),
        nm.SNAPSHOT_TIME: (nm.SNAPSHOT_TIME, t_snap, nm.attrs("tau_f", "time of size snapshot")),
        nm.SIZE: (nm.SIZE, sizes, size_attrs),
        nm.SIZE_I: (nm.SIZE_I, np.arange(1, Kp + 1), nm.attrs("1", "first size of a pair")),
        nm.SIZE_J: (nm.SIZE_J, np.arange(1, Kp + 1), nm.attrs("1", "second size of a pair")),
        nm.FRAGMENTS: (nm.FRAGMENTS, frag_coord,
                       nm.attrs("1", "number of fragments of a break-up event")),
    }
    data = {
        nm.N_AGGREGATES: (nm.TIME, n_rec, nm.attrs("1", "number of aggregates in the box")),
        nm.MEAN_SIZE: (nm.TIME, sim.N0 / n_rec,
                       nm.attrs("1", "mean aggregate size <a> = N0 / N (Eq. 23)")),
        nm.SIZE_SNAPSHOTS: ((nm.SNAPSHOT_TIME, nm.SIZE), snaps,
                            nm.attrs("1", "aggregates of each size in the box")),
        nm.STEADY_DISTRIBUTION: (nm.SIZE, steady, nm.attrs(
            "1", "time-averaged aggregates of each size in the box", t_from=t_from,
            t_to=t_now)),
        nm.FRAGMENTS_PER_EVENT: (nm.FRAGMENTS, n_frag[2:F + 1].copy(),
                                 nm.attrs("1", "break-up events with this many fragments")),
        nm.COLLISIONS: ((nm.SIZE_I, nm.SIZE_J), coll, nm.attrs(
            "1", "collisions (merges) of sizes i <= j in the box",
            not_listed=coll_out)),
        nm.EXPOSURE: (nm.SIZE, exposure, nm.attrs(
            "tau_f", "time-integrated number of aggregates of each size in the box")),
        nm.BREAKUPS: (nm.SIZE, tal.breakups[1:K + 1].copy(),
                      nm.attrs("1", "break-up events of each parent size in the box")),
        nm.BREAKUP_FRAGMENTS: ((nm.SIZE_I, nm.SIZE_J), bfrag, nm.attrs(
            "1", "fragments of size j from break-ups of parent size i",
            not_listed=bfrag_out)),
    }
    attrs = {
        nm.ATTR_MODEL: "particle",
        nm.ATTR_VERSION: VERSION,
        nm.ATTR_SCENE: scene.to_json(),
        nm.ATTR_SCENE_HASH: scene.content_hash(),
        nm.ATTR_SEED: sim.seed,
        "t_end": plan.t_end,
        "dt": h,
        "average_from": t_from,
        "box_volume": sim.L ** 3,
        "N0": sim.N0,
        "completed": int(sim.done),
        "pair_size_cap": Kp,
    }
    return xr.Dataset(data_vars=data, coords=coords, attrs=attrs)
