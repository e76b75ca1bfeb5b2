"""Break-up events of the mean field at its steady state: how many fragments each gives.

The particle model tallies the number of fragments of every break-up event (paper Fig. 3,
`fragments_per_event`). The mean field has no events, but its closure says which break-ups
happen at a state n and at which shear, and the shared cascade law
(`compare.physics.fragments.fragments_per_event_table`) says how many fragments one of
them gives at a threshold m = m*(S):

- on a threshold crossing (closures `crossing`, `formation_crossing`): rate_a n_a events
  per unit time at pivot a, each one binary split (S exceeds S_crit(a) by O(dt^(1/2)), so
  the pieces are stable): N = 2;
- at formation (`formation*`): the formation rate g_a of each kernel part (shear or
  settling), of which the fraction P(S > S_crit(a)) breaks at once, S having the part's
  law (collision-weighted for shear);
- on renewal (`renewal`, `formation_renewal`): rate_a n_a events at S conditional on
  S > S_crit(a), the unweighted law.

A cascade at S has the threshold m*(S) = m with probability P(S_crit(m+1) < S <= S_crit(m))
(S_crit decreasing, S_crit(1) = inf), the same for every parent a > m, so the events of all
pivots at one threshold share one table of the cascade law. Thresholds above
`exact_below` are grouped geometrically (ratio `group_ratio`, the group's weight put on
its weighted mean threshold). With the defaults, on the quick scene with erosion (the
widest cascades), every listed share above 1e-6 of the events is within 3 % of the one
with every threshold exact (0.02 percentage points at most), at a sixth of the cost
(about 30 s there; a second for the tiny test scenes).
"""

from __future__ import annotations

import numpy as np

from compare.base import names
from compare.physics import aggregates as agg_laws
from compare.physics import fragments as frag_laws
from compare.physics import shear as shear_laws

from .grid import Grid
from .kernels import SHEAR

__all__ = ["fragments_per_event", "model_of"]


def model_of(scene, ds, *, law=None):
    """The mean-field model of `scene` on the grid of its result `ds` (pivots and kind)."""
    from .model import build_model

    grid = Grid(str(ds.attrs.get("grid", "sectional")),
                np.asarray(ds[names.SIZE].values, dtype=float))
    return build_model(scene, grid=grid, law=law)


def _cascade_weights(law, s_crit_int):
    """w[m-1] = P(m*(S) = m) for m = 1..M under `law`, from S_crit at the integers 1..M+1
    (index 0: size 1, infinite), as differences of the survival function."""
    sf = np.zeros(s_crit_int.size)
    finite = np.isfinite(s_crit_int)
    sf[finite] = law.sf(s_crit_int[finite])
    return np.maximum(sf[1:] - sf[:-1], 0.0)


def _threshold_groups(ms, w, exact_below, ratio):
    """(representative thresholds, weights): m >= exact_below grouped geometrically."""
    key = np.where(ms < exact_below, ms.astype(float),
                   exact_below * ratio ** np.floor(np.log(ms / exact_below) / np.log(ratio)))
    out_m, out_w = [], []
    for k in np.unique(key):
        sel = key == k
        W = w[sel].sum()
        if W > 0:
            out_m.append(int(round(float((ms[sel] * w[sel]).sum() / W))))
            out_w.append(W)
    return np.asarray(out_m, dtype=np.int64), np.asarray(out_w)


def fragments_per_event(scene, ds, *, nmax: int = 40, model=None, law=None,
                        cut: float = 1e-9, exact_below: int = 32, group_ratio: float = 1.05,
                        tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """(n = 2..nmax, expected break-up events per tau_f in the box giving n fragments) at the
    steady state of the mean-field result `ds` of `scene` (`solve` or `steady_state`).

    Events with more than nmax fragments are not listed. Parent pivots, thresholds and pairs
    of the two whose events are below `cut` of all events are left out. A closure without
    break-up (none) gives zeros; a measured closure, whose events are not resolved by
    shear, is refused.
    """
    from .closures import MeasuredClosure

    if isinstance(scene.meanfield.closure, MeasuredClosure) or \
            scene.meanfield.closure == "measured":
        raise ValueError("a measured closure gives no law of the fragments per event")
    law = shear_laws.shear_law(scene) if law is None else law
    model = model_of(scene, ds, law=law) if model is None else model
    nmax = max(2, int(nmax))
    n_frag = np.arange(2, nmax + 1)
    events = np.zeros(n_frag.size)
    closure = model.closure
    if closure.name == "none":
        return n_frag, events
    x = model.grid.x
    conc = np.asarray(ds[names.STEADY_DISTRIBUTION].values, dtype=float) / model.box_volume
    conc = np.clip(conc, 0.0, None)
    laws = agg_laws.AggregateLaws.from_scene(scene)
    s_crit = laws.critical_shear_on(x)

    # cascades: {law key: (law, weight per pivot: events per unit volume and time)}
    cascades: dict[str, tuple] = {}
    rate = np.zeros(x.size) if closure.rate is None else np.asarray(closure.rate, float)
    if closure.name.endswith("crossing"):
        events[0] += float(np.dot(rate, conc))
    if closure.name.endswith("renewal"):
        cascades["unweighted"] = (law, rate * conc)
    if closure.name.startswith("formation") and model.kernel is not None:
        import jax.numpy as jnp

        agg = model.system.agg
        for c, (driver, _) in enumerate(model.kernel.parts):
            g = np.clip(np.asarray(agg._gain_part(c, jnp.asarray(conc))), 0.0, None)
            key, part_law = (("collision-weighted", law.collision_weighted) if driver == SHEAR
                             else ("unweighted", law))
            sf = np.zeros(x.size)
            finite = np.isfinite(s_crit)
            sf[finite] = part_law.sf(s_crit[finite])
            w = g * sf                      # formed at pivot a and broken at once
            if key in cascades:
                cascades[key] = (part_law, cascades[key][1] + w)
            else:
                cascades[key] = (part_law, w)

    total = events[0] + sum(float(w.sum()) for _, w in cascades.values())
    if total <= 0:
        return n_frag, events * model.box_volume
    rule_kwargs = frag_laws.law_kwargs_from_scene(scene)
    for part_law, w in cascades.values():
        parents = np.flatnonzero(w > cut * total)
        if parents.size == 0:
            continue
        a = x[parents].astype(np.int64)
        amax = int(a.max())
        ints = np.arange(1, amax + 1, dtype=float)
        sc_int = np.where(ints >= 2, laws.critical_shear(np.maximum(ints, 2.0)), np.inf)
        # P(m* = m) for m = 1..amax-1, and the probability of breaking at each pivot
        wm = _cascade_weights(part_law, sc_int)
        sf_a = np.concatenate([[0.0], np.cumsum(wm)])[a - 1]       # P(m* < a)
        # each pivot's events, spread over its thresholds m < a: w_a P(m) / P(m* < a)
        per_event = np.where(sf_a > 0, w[parents] / np.where(sf_a > 0, sf_a, 1.0), 0.0)
        ms = np.arange(1, amax, dtype=np.int64)
        by_size = np.zeros(amax + 1)
        np.add.at(by_size, a, per_event)
        reach = np.cumsum(by_size[::-1])[::-1][ms + 1]        # sum over parents a > m
        keep = wm * reach > cut * total
        if not keep.any():
            continue
        reps, weights = _threshold_groups(ms[keep], wm[keep], exact_below, group_ratio)
        for m, wgt in zip(reps, weights):
            above = (a > m) & (wgt * per_event > cut * total)
            if not above.any():
                continue
            top = int(a[above].max())
            Q = frag_laws.fragments_per_event_table(top, int(m), nmax=nmax, tol=tol,
                                                    **rule_kwargs)
            rows = Q[a[above] - 1, 1:nmax]              # n = 2..nmax
            events += wgt * (per_event[above][:, None] * rows).sum(0)
    return n_frag, events * model.box_volume
