"""meanfield.collision_efficiency and meanfield.breakup_rate_factor: neutral at 1 (the scene
hash of results computed before they existed is kept), and what they scale in the model."""

import numpy as np
import pytest

from compare.base.scene import SceneError, load_scene
from smoluchowski_model.model import build_model

# the content hash of a paper-study scene as stored with its rows in reports/paper/points.csv,
# computed before the correction factors existed
PAPER_LARGE_SCALE_CROSSING = "4e9660e2d7a128a4"


def test_neutral_factors_keep_the_scene_hash():
    scene = load_scene("paper").updated({"meanfield.closure": "formation_crossing"})
    assert scene.meanfield.collision_efficiency == 1.0
    assert scene.meanfield.breakup_rate_factor == 1.0
    assert scene.content_hash() == PAPER_LARGE_SCALE_CROSSING
    moved = scene.updated({"meanfield.collision_efficiency": 0.9})
    assert moved.content_hash() != PAPER_LARGE_SCALE_CROSSING
    assert moved.updated({"meanfield.collision_efficiency": 1.0}).content_hash() \
        == PAPER_LARGE_SCALE_CROSSING
    # the particle model ignores [meanfield]: its hash does not move with a factor
    other = scene.updated({"meanfield.breakup_rate_factor": 2.0})
    assert other.content_hash(without=("meanfield",)) == scene.content_hash(
        without=("meanfield",))


@pytest.mark.parametrize("field", ["meanfield.collision_efficiency",
                                   "meanfield.breakup_rate_factor"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_factor_must_be_positive(field, value):
    with pytest.raises(SceneError, match=rf"{field} = {value!r} is out of range: must be a "
                                         r"finite number in \(0.0, inf\)"):
        load_scene("quick").updated({field: value})


def test_factors_scale_the_kernel_and_the_breakup_rate_only():
    base = load_scene("quick").updated({"meanfield.max_size": 300})
    ref = build_model(base)
    eff, brk = 0.6, 1.7
    m = build_model(base.updated({"meanfield.collision_efficiency": eff,
                                  "meanfield.breakup_rate_factor": brk}))
    np.testing.assert_allclose(m.kernel.matrix, eff * ref.kernel.matrix, rtol=1e-15)
    for (d1, a), (d2, b) in zip(m.kernel.parts, ref.kernel.parts):
        assert d1 == d2
        np.testing.assert_allclose(a, eff * b, rtol=1e-15)
    np.testing.assert_allclose(m.closure.operator, brk * ref.closure.operator, rtol=1e-15)
    np.testing.assert_allclose(m.closure.rate, brk * ref.closure.rate, rtol=1e-15)
    assert set(m.closure.maps) == set(ref.closure.maps)
    for d in ref.closure.maps:                  # F1 at formation is not a rate: unchanged
        np.testing.assert_array_equal(m.closure.maps[d], ref.closure.maps[d])
    assert m.closure.info["breakup_rate_factor"] == brk
