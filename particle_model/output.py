"""The xarray Dataset of a particle run (names, dims, units and long names from the shared
vocabulary, `compare.base.names.VOCABULARY`).

Counts are per periodic box of volume L^3, so they compare directly with the mean-field model
(which multiplies its concentrations by L^3). Every variable and coordinate carries `units`
and `long_name`; the scene (JSON), its hash and the seed are in the attributes.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from compare.base import names as nm

from .engine import SIBLING_WINDOW

__all__ = ["to_dataset", "PAIR_SIZE_CAP", "VERSION"]

VERSION = "3"   # 2: sizes in units "primaries"; 3: tallies net of sibling re-merges
# largest size kept on the (size_i, size_j) tallies; pairs beyond are counted in attributes
PAIR_SIZE_CAP = 1024


def to_dataset(sim, *, pair_size_cap: int = PAIR_SIZE_CAP) -> xr.Dataset:
    """The Dataset of a finished (or partly run) `engine.Simulation`."""
    tal, tg, scene = sim.tallies, sim.time_grid, sim.scene
    h = tg.h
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
    t_from = tg.average_from * h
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

    net_coll, sib, net_breaks, net_frag, _ = _net_tallies(tal, Kp)
    window = _net_tallies(tal, Kp, since=tal.window) if tal.window is not None else None

    coords = {
        nm.TIME: nm.variable(nm.TIME, t_rec),
        nm.SNAPSHOT_TIME: nm.variable(nm.SNAPSHOT_TIME, t_snap),
        nm.SIZE: nm.variable(nm.SIZE, sizes),
        nm.SIZE_I: nm.variable(nm.SIZE_I, np.arange(1, Kp + 1)),
        nm.SIZE_J: nm.variable(nm.SIZE_J, np.arange(1, Kp + 1)),
        nm.FRAGMENTS: nm.variable(nm.FRAGMENTS, frag_coord),
    }
    data = {
        nm.N_AGGREGATES: nm.variable(nm.N_AGGREGATES, n_rec),
        nm.MEAN_SIZE: nm.variable(nm.MEAN_SIZE, sim.N0 / n_rec),
        nm.SIZE_SNAPSHOTS: nm.variable(nm.SIZE_SNAPSHOTS, snaps),
        nm.STEADY_DISTRIBUTION: nm.variable(
            nm.STEADY_DISTRIBUTION, steady, t_from=t_from, t_to=t_now,
            comment="time average over [t_from, t_to]"),
        nm.FRAGMENTS_PER_EVENT: nm.variable(nm.FRAGMENTS_PER_EVENT, n_frag[2:F + 1].copy()),
        nm.COLLISIONS: nm.variable(nm.COLLISIONS, coll, not_listed=coll_out),
        nm.EXPOSURE: nm.variable(nm.EXPOSURE, exposure),
        nm.BREAKUPS: nm.variable(nm.BREAKUPS, tal.breakups[1:K + 1].copy()),
        nm.BREAKUP_FRAGMENTS: nm.variable(nm.BREAKUP_FRAGMENTS, bfrag, not_listed=bfrag_out),
    }
    data.update({
        nm.NET_COLLISIONS: nm.variable(nm.NET_COLLISIONS, net_coll),
        nm.SIBLING_MERGES: nm.variable(nm.SIBLING_MERGES, sib, window_steps=SIBLING_WINDOW),
        nm.NET_BREAKUPS: nm.variable(nm.NET_BREAKUPS, net_breaks[1:K + 1]),
        nm.NET_BREAKUP_FRAGMENTS: nm.variable(nm.NET_BREAKUP_FRAGMENTS, net_frag),
    })
    if window is not None:
        coll_w, sib_w, breaks_w, frag_w, out_w = window
        span = dict(t_from=t_from, t_to=t_now)
        data.update({
            nm.STEADY_COLLISIONS: nm.variable(nm.STEADY_COLLISIONS, coll_w, **span,
                                              not_listed=out_w),
            nm.STEADY_SIBLING_MERGES: nm.variable(nm.STEADY_SIBLING_MERGES, sib_w, **span),
            nm.STEADY_BREAKUPS: nm.variable(nm.STEADY_BREAKUPS, breaks_w[1:K + 1], **span),
            nm.STEADY_BREAKUP_FRAGMENTS: nm.variable(nm.STEADY_BREAKUP_FRAGMENTS, frag_w,
                                                     **span),
        })
    attrs = {
        nm.ATTR_MODEL: "particle",
        nm.ATTR_VERSION: VERSION,
        nm.ATTR_SCENE: scene.to_json(),
        nm.ATTR_SCENE_HASH: scene.content_hash(),
        nm.ATTR_SEED: sim.seed,
        "t_end": tg.t_end,
        "dt": h,
        "average_from": t_from,
        "box_volume": sim.L ** 3,
        "N0": sim.N0,
        "completed": int(sim.done),
        "pair_size_cap": Kp,
    }
    return xr.Dataset(data_vars=data, coords=coords, attrs=attrs)


def _net_tallies(tal, Kp: int, since=None):
    """The pair and break-up tallies net of sibling re-merges on sizes <= Kp, of the run or,
    with since = the tallies at the window's start, of the averaging window: (collisions,
    sibling merges, break-ups [size], fragments, contacts left out)."""

    def diff(name):
        now, out_now = getattr(tal, name).dense(Kp)
        if since is None:
            return now, out_now
        then, out_then = since[name].dense(Kp)
        return now - then, out_now - out_then

    def sized(name):
        return getattr(tal, name) - (since[name] if since is not None else 0)

    coll, coll_out = diff("collisions")
    sib, sib_out = diff("sibling_merges")
    frag = diff("breakup_fragments")[0] - diff("sibling_removed")[0] + diff("sibling_added")[0]
    breaks = sized("breakups") - sized("sibling_undone")
    return coll - sib, sib, breaks, frag, coll_out - sib_out
