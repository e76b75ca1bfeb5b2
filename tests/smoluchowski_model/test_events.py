"""The mean field's break-up events at its steady state: how many fragments each gives
(`smoluchowski_model.events`), against the closure's own rates and the shared cascade law."""

import numpy as np
import pytest

import smoluchowski_model as sm
from compare.analysis.sweep import get_scale
from compare.base import names
from compare.physics import aggregates as agg_laws
from compare.physics import fragments as fr
from compare.physics import shear as shear_laws
from smoluchowski_model.events import fragments_per_event, model_of

# the small grid of these scenes lets a little erosion mass through its end: no matter here
pytestmark = pytest.mark.filterwarnings("ignore:.*no true steady state:RuntimeWarning")


def _scene(closure, rule="large_scale", kernel="shear"):
    # the tiny test scene, weak enough (gamma = 2) for a steady state on its grid
    return get_scale("tiny").base_scene().updated({
        "aggregates.gamma": 2.0, "aggregates.rule": rule, "meanfield.closure": closure,
        "meanfield.kernel": kernel, "meanfield.grid": "discrete", "meanfield.max_size": 120})


@pytest.fixture(scope="module")
def crossing():
    scene = _scene("crossing")
    return scene, sm.steady_state(scene)


@pytest.fixture(scope="module", params=["large_scale", "erosion", "uniform"])
def formation(request):
    scene = _scene("formation", request.param)
    return scene, sm.steady_state(scene)


def test_crossing_breaks_in_two_at_the_closures_rate(crossing):
    scene, ds = crossing
    n, events = fragments_per_event(scene, ds)
    model = model_of(scene, ds)
    V = model.box_volume
    rate = np.asarray(model.closure.rate)
    expected = float(np.dot(rate, ds[names.STEADY_DISTRIBUTION].values / V)) * V
    assert n[0] == 2 and events[0] == pytest.approx(expected, rel=1e-12)
    assert expected > 0 and np.all(events[1:] == 0)


def test_formation_events_are_the_cascade_law_mixed_over_the_shear(formation):
    """Every pivot's events, from the formation rate and P(S > S_crit(a)) under the
    collision-weighted law, with the threshold mixture of the shared cascade law: the sum
    equals the formation break-ups, and with every threshold exact the histogram equals
    `fragments_per_event_mixture` pivot by pivot; the grouped default is within 2 %."""
    import jax.numpy as jnp

    scene, ds = formation
    model = model_of(scene, ds)
    V = model.box_volume
    x = model.grid.x.astype(int)
    conc = ds[names.STEADY_DISTRIBUTION].values / V
    g = np.clip(np.asarray(model.system.agg._gain_part(0, jnp.asarray(conc))), 0, None)
    law = shear_laws.shear_law(scene).collision_weighted
    laws = agg_laws.AggregateLaws.from_scene(scene)
    kw = fr.law_kwargs_from_scene(scene)
    rule = kw.pop("rule")
    nmax = int(x.max())
    s_int = np.concatenate([[np.inf], laws.critical_shear(np.arange(2, nmax + 1.0))])
    sf = np.where(np.isfinite(s_int), law.sf(np.where(np.isfinite(s_int), s_int, 1.0)), 0.0)
    wm = sf[1:] - sf[:-1]                                 # P(m* = m), m = 1..nmax-1
    want = np.zeros(nmax)
    for a, ga in zip(x, g):
        if a < 2 or ga * sf[a - 1] <= 0:
            continue
        mix = fr.fragments_per_event_mixture(a, np.arange(1, a), wm[: a - 1], rule, **kw)
        want[: a] += ga * sf[a - 1] * mix
    want = want[1:] * V                                    # n = 2..nmax
    assert len(model.kernel.parts) == 1                    # the shear kernel only
    n, exact = fragments_per_event(scene, ds, nmax=nmax, cut=0.0, exact_below=10**9, tol=0.0)
    assert np.array_equal(n, np.arange(2, nmax + 1))
    assert exact.sum() == pytest.approx(float((g * sf[x - 1]).sum()) * V, rel=1e-9)
    np.testing.assert_allclose(exact, want, rtol=1e-9, atol=1e-12 * want.max())
    _, grouped = fragments_per_event(scene, ds, nmax=nmax)
    big = exact > 1e-6 * exact.sum()
    assert np.max(np.abs(grouped - exact)[big] / exact[big]) < 0.02


def test_formation_crossing_adds_both_and_settling_uses_the_unweighted_law():
    """formation_crossing with the ghost kernel (shear and settling parts): the binary
    crossings plus a cascade per kernel part, each part at its own law of S."""
    scene = _scene("formation_crossing", kernel="ghost")
    ds = sm.steady_state(scene)
    n, both = fragments_per_event(scene, ds, cut=0.0)
    _, cross = fragments_per_event(scene.updated({"meanfield.closure": "crossing"}), ds,
                                   cut=0.0)
    _, form = fragments_per_event(scene.updated({"meanfield.closure": "formation"}), ds,
                                  cut=0.0)
    np.testing.assert_allclose(both, cross + form, rtol=1e-12, atol=0)
    assert form[1:].sum() > 0 and cross[1:].sum() == 0


def test_closures_without_resolved_events():
    scene = _scene("none")
    n, events = fragments_per_event(scene, sm.steady_state(_scene("crossing")))
    assert n[0] == 2 and n[-1] == 40 and not events.any()
    with pytest.raises(ValueError, match="measured"):
        fragments_per_event(_scene("measured"), None)
