"""The scene schema: named scenes, round trips, hashing and validation of bad input."""

import json
import math

import pytest

from compare.base.scene import Scene, SceneError, load_scene, scene_names


def test_named_scenes_ship_and_load():
    names = scene_names()
    assert {"paper", "quick"} <= set(names)
    for name in names:
        assert load_scene(name).name == name


def test_paper_scene_has_the_paper_defaults():
    s = load_scene("paper")
    assert s.particles.N0 == 100_000
    assert s.particles.r1 == pytest.approx(0.004)
    assert (s.particles.St1, s.particles.W1) == (1e-5, 0.1)
    assert s.particles.density_ratio == pytest.approx(1000 / 2500)
    assert (s.flow.L, s.flow.beta, s.run.dt) == (4.0, 5.2, 0.01)
    assert (s.aggregates.gamma, s.aggregates.df, s.aggregates.sigma_F) == (8.0, 2.0, 0.2)
    assert s.aggregates.eq19_prefactor == "volume"


@pytest.mark.parametrize("name", ["paper", "quick"])
def test_round_trips_are_exact(name, tmp_path):
    s = load_scene(name)
    assert Scene.from_dict(s.to_dict()) == s
    assert Scene.from_toml(s.to_toml()) == s
    assert Scene.from_json(s.to_json()) == s
    assert load_scene(s.save(tmp_path / "s.toml")) == s
    # JSON is plain data usable as an xarray attribute
    assert json.loads(s.to_json())["aggregates"]["gamma"] == s.aggregates.gamma


def test_round_trip_keeps_set_optional_fields():
    s = load_scene("paper").updated({"aggregates.zeta": 0.3, "meanfield.renewal_time": 2.5})
    assert Scene.from_toml(s.to_toml()) == s
    assert Scene.from_toml(s.to_toml()).aggregates.zeta == 0.3


def test_zeta_defaults_follow_the_rule():
    s = load_scene("paper")
    assert s.aggregates.zeta_value == 0.0
    assert s.updated({"aggregates.rule": "erosion"}).aggregates.zeta_value == 0.6
    assert s.updated({"aggregates.rule": "uniform"}).aggregates.zeta_value == 0.0
    assert s.updated({"aggregates.rule": "erosion", "aggregates.zeta": 0.4}
                     ).aggregates.zeta_value == 0.4


def test_updated_returns_a_new_validated_scene():
    s = load_scene("paper")
    t = s.updated({"aggregates.gamma": 9.0, "particles.N0": 1000})
    assert (t.aggregates.gamma, t.particles.N0) == (9.0, 1000)
    assert s.aggregates.gamma == 8.0
    with pytest.raises(SceneError, match="aggregates.gamma"):
        s.updated({"aggregates.gamma": -1.0})


def test_content_hash_is_stable_and_sensitive():
    s = load_scene("paper")
    assert s.content_hash() == load_scene("paper").content_hash()
    assert s.content_hash() == s.updated({"name": "renamed"}).content_hash()
    assert s.content_hash() != s.updated({"aggregates.gamma": 8.5}).content_hash()
    assert len(s.content_hash()) == 16


BAD = [
    ({"particles.N0": 0}, "particles.N0"),
    ({"particles.N0": -5}, "particles.N0"),
    ({"particles.N0": 1e5}, "particles.N0"),
    ({"particles.N0": "100"}, "particles.N0"),
    ({"aggregates.df": 1.0}, "aggregates.df"),
    ({"aggregates.df": 3.0}, "aggregates.df"),
    ({"aggregates.df": math.nan}, "aggregates.df"),
    ({"aggregates.zeta": 1.0}, "aggregates.zeta"),
    ({"aggregates.zeta": -0.1}, "aggregates.zeta"),
    ({"aggregates.sigma_F": 0.0}, "aggregates.sigma_F"),
    ({"aggregates.rule": "shatter"}, "aggregates.rule"),
    ({"aggregates.eq19_prefactor": "4/3"}, "aggregates.eq19_prefactor"),
    ({"run.dt": 0.0}, "run.dt"),
    ({"run.dt": math.inf}, "run.dt"),
    ({"run.dt": -0.01}, "run.dt"),
    ({"run.aggregation": 1}, "run.aggregation"),
    ({"flow.mean_shear": math.inf}, "flow.mean_shear"),
    ({"flow.kmax2": 2.5}, "flow.kmax2"),
    ({"aggregates.gamma": True}, "aggregates.gamma"),
    ({"flow.viscosity": 1.0}, "flow.viscosity"),
    ({"particles.a0": 3}, "particles.a0"),
    ({"meanfield.kernel": "brownian"}, "meanfield.kernel"),
]


@pytest.mark.parametrize("change,field", BAD, ids=[f for _, f in BAD])
def test_bad_values_name_the_field_value_and_range(change, field):
    with pytest.raises(SceneError) as info:
        load_scene("paper").updated(change)
    msg = str(info.value)
    assert field in msg
    assert repr(next(iter(change.values()))) in msg or "unknown key" in msg
    assert isinstance(info.value, ValueError)


def test_unknown_section_and_key_in_toml():
    with pytest.raises(SceneError, match="colour"):
        Scene.from_toml('[colour]\nred = 1\n')
    with pytest.raises(SceneError, match="particles.radius"):
        Scene.from_toml('[particles]\nradius = 1.0\n')


@pytest.mark.parametrize("text,needle", [("", "empty"), ("   \n", "empty"),
                                         ("[particles\nN0 = 1", "not valid TOML"),
                                         ("particles = 3", "[particles]")])
def test_empty_or_corrupt_toml(text, needle):
    with pytest.raises(SceneError) as info:
        Scene.from_toml(text, source="x.toml")
    assert needle in str(info.value)


def test_unknown_scene_name_lists_the_known_ones(tmp_path):
    with pytest.raises(SceneError, match="quick"):
        load_scene("no_such_scene")
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "missing.toml")


def test_corrupt_json():
    with pytest.raises(SceneError, match="corrupt"):
        Scene.from_json("{not json")


def test_hash_without_a_section_ignores_only_that_section():
    s = load_scene("paper")
    t = s.updated({"meanfield.closure": "renewal"})
    assert s.content_hash() != t.content_hash()
    assert s.content_hash(without=("meanfield",)) == t.content_hash(without=("meanfield",))
    u = s.updated({"aggregates.gamma": 9.0})
    assert s.content_hash(without=("meanfield",)) != u.content_hash(without=("meanfield",))
