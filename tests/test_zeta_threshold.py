"""aggregates.zeta_threshold: the zeta of the break-up threshold (Eq. 17), apart from the
zeta that sizes the fragments (Eq. 19), and that both models follow it."""

import math

import numpy as np
import pytest

from compare.base.scene import Scene, SceneError, load_scene
from compare.physics import aggregates as agg_laws
from compare.physics import fragments as frag_laws


def _paper(**changes):
    return load_scene("paper").updated({f"aggregates.{k}": v for k, v in changes.items()})


def test_default_is_the_rule_zeta():
    for rule, zeta in (("large_scale", 0.0), ("uniform", 0.0), ("erosion", 0.6)):
        g = _paper(rule=rule).aggregates
        assert g.zeta_threshold == "rule"
        assert g.zeta_break == g.zeta_value == zeta
    g = _paper(rule="erosion", zeta=0.4).aggregates
    assert g.zeta_break == 0.4


def test_a_number_sets_the_threshold_zeta_only():
    g = _paper(rule="erosion", zeta_threshold=0).aggregates
    assert g.zeta_threshold == 0.0 and isinstance(g.zeta_threshold, float)
    assert (g.zeta_break, g.zeta_value) == (0.0, 0.6)
    g = _paper(rule="large_scale", zeta_threshold=0.3).aggregates
    assert (g.zeta_break, g.zeta_value) == (0.3, 0.0)


@pytest.mark.parametrize("value,why", [(1.0, "out of range"), (-0.1, "out of range"),
                                       (math.nan, "not finite"), ("rules", "unknown"),
                                       ("", "unknown"), (True, "wrong type"),
                                       (None, "not allowed"), ([0.0], "wrong type")])
def test_bad_values_name_the_field_the_value_and_what_is_allowed(value, why):
    with pytest.raises(SceneError) as info:
        _paper(zeta_threshold=value)
    msg = str(info.value)
    assert msg.startswith(f"aggregates.zeta_threshold = {value!r}")
    assert why in msg
    assert "'rule' or a finite number in [0.0, 1.0)" in msg


@pytest.mark.parametrize("value", ["rule", 0.0, 0.6, 0.25])
def test_round_trips(value, tmp_path):
    s = _paper(rule="erosion", zeta_threshold=value)
    assert Scene.from_dict(s.to_dict()) == s
    assert Scene.from_toml(s.to_toml()) == s
    assert Scene.from_json(s.to_json()) == s
    assert load_scene(s.save(tmp_path / "s.toml")) == s
    assert Scene.from_toml(s.to_toml()).aggregates.zeta_threshold == value


def test_toml_accepts_the_word_and_a_number():
    text = load_scene("paper").to_toml()
    assert 'zeta_threshold = "rule"' in text
    without = text.replace('zeta_threshold = "rule"\n', "")
    assert Scene.from_toml(without).aggregates.zeta_threshold == "rule"  # older files
    for line, value in (("zeta_threshold = 0", 0.0), ("zeta_threshold = 0.5", 0.5)):
        s = Scene.from_toml(text.replace('zeta_threshold = "rule"', line))
        assert s.aggregates.zeta_threshold == value


def test_hash_unchanged_at_the_default():
    s = load_scene("paper")
    # the hashes from before the field existed (cached results stay valid)
    assert s.content_hash(without=("meanfield",)) == "2cf6a8ad955185a0"
    assert (s.updated({"aggregates.rule": "erosion"}).content_hash(without=("meanfield",))
            == "360f23e95a828291")
    assert load_scene("quick").content_hash(without=("meanfield",)) == "3a77ba664d67f50a"
    assert s.updated({"aggregates.zeta_threshold": "rule"}).content_hash() == s.content_hash()
    e = s.updated({"aggregates.rule": "erosion"})
    assert e.updated({"aggregates.zeta_threshold": 0.0}).content_hash() != e.content_hash()
    assert (e.updated({"aggregates.zeta_threshold": 0.0}).content_hash()
            != e.updated({"aggregates.zeta_threshold": 0.1}).content_hash())


def test_show_explains_the_field(capsys):
    from compare.cli import main

    assert main(["show", "paper", "--set", "aggregates.zeta_threshold=0",
                 "--set", "aggregates.rule=erosion"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "zeta_threshold" in x)
    assert "Eq. 17" in line and "Eq. 19" in line and "0.0" in line
    assert "0.6 in the fragment sizes (Eq. 19), 0.0 in the break-up threshold" in out
    assert main(["show", "paper", "--set", "aggregates.zeta_threshold=2"]) == 2
    assert "aggregates.zeta_threshold = 2.0 is out of range" in capsys.readouterr().err


def test_zeta_free_erosion_breaks_at_the_large_scale_threshold():
    a = np.arange(2, 500, dtype=float)
    large = agg_laws.AggregateLaws.from_scene(_paper(rule="large_scale"))
    eros = agg_laws.AggregateLaws.from_scene(_paper(rule="erosion"))
    free = agg_laws.AggregateLaws.from_scene(_paper(rule="erosion", zeta_threshold=0))
    np.testing.assert_array_equal(free.critical_shear(a), large.critical_shear(a))
    S = np.array([0.3, 1.0, 2.5])
    np.testing.assert_array_equal(free.max_stable_size(S), large.max_stable_size(S))
    # the rule's own zeta = 0.6 makes erosion (1 - 0.36)^(2/3) / 0.4 = 1.857x stronger
    np.testing.assert_allclose(eros.critical_shear(a) / large.critical_shear(a),
                               0.64 ** (2 / 3) / 0.4, rtol=1e-12)


def test_fragments_keep_the_rule_zeta():
    eros, free = _paper(rule="erosion"), _paper(rule="erosion", zeta_threshold=0)
    assert frag_laws.law_kwargs_from_scene(free) == frag_laws.law_kwargs_from_scene(eros)
    assert frag_laws.law_kwargs_from_scene(free)["zeta"] == 0.6


def test_the_particle_model_follows_the_threshold():
    from particle_model import fragment, motion

    large, eros = _paper(rule="large_scale"), _paper(rule="erosion")
    free = _paper(rule="erosion", zeta_threshold=0)
    t = {k: motion.SizeTables.build(s, 0.01, 300).s_crit
         for k, s in (("large", large), ("eros", eros), ("free", free))}
    np.testing.assert_array_equal(t["free"], t["large"])
    assert np.all(t["eros"][2:] > 1.8 * t["large"][2:])
    law_free, law_eros = fragment.scene_law(free), fragment.scene_law(eros)
    assert law_free[:3] == law_eros[:3]          # the Eq. 19 fragment law: zeta 0.6
    assert (law_free[5], law_eros[5]) == (0.0, 0.6)  # the Eq. 17 threshold


def test_the_mean_field_follows_the_threshold():
    from smoluchowski_model.closures import build_closure
    from smoluchowski_model.grid import discrete_grid

    grid = discrete_grid(300)
    base = {"meanfield.grid": "discrete", "meanfield.max_size": 300}
    large = _paper(rule="large_scale").updated(base)
    eros = _paper(rule="erosion").updated(base)
    free = _paper(rule="erosion", zeta_threshold=0).updated(base)
    rate = {k: build_closure(s, grid, (), "crossing").rate
            for k, s in (("large", large), ("eros", eros), ("free", free))}
    # the crossing rate depends on the threshold only: zeta-free erosion = large-scale
    np.testing.assert_allclose(rate["free"], rate["large"], rtol=1e-12, atol=0)
    assert rate["eros"][50:].sum() < 0.5 * rate["large"][50:].sum()
