"""The first-passage speed-up of settling aggregates (`compare.physics.sweeping`): the
Monte Carlo's reference point, its direction, its input checks, and the table's reading."""

import numpy as np
import pytest

from compare.base.scene import load_scene
from compare.physics import passage, shear, sweeping


@pytest.fixture(scope="module")
def small():
    """A short Monte Carlo of the paper's flow at three speeds (fixed seed)."""
    sc = load_scene("paper")
    return sweeping.passage_speedup(shear.flow_modes(sc), shear.shear_law(sc), 0.02,
                                    W=[0.0, 2.4, 38.4], n_paths=300, t_total=30.0, seed=3)


def test_at_rest_the_speedup_is_one_and_fast_settling_passes_sooner(small):
    """g(0) = 1 by construction (the reference is the paths at rest); a path settling at
    38 L / (4 tau_f) crosses the flow's structure many times per tau_f and passes every
    level at least 1.5 times sooner (2.9 in the shipped table), 2.4 between the two; every
    level has hundreds of passages."""
    W, g, hits = small
    assert g[0] == 1.0
    assert hits.min() > 150
    assert g[2] > 1.5 and g[2] > g[1] > 1.0


def test_the_integral_time_overstates_the_speedup_at_moderate_speeds():
    """The strain's integral time along a path (`passage.sweeping_time_factor`) is 1.27
    shorter at W = 0.6 in the paper's flow, while first passages there come at most a few
    per cent sooner (the shipped table: 1.02)."""
    from smoluchowski_model.speedup import speedup_table

    sc = load_scene("paper")
    f = float(passage.sweeping_time_factor(shear.flow_modes(sc), 0.6, 1.0)[0])
    W, g = speedup_table(sc, 0.01)
    g06 = float(sweeping.speedup_at(W * sc.flow.L, g, 0.6))
    assert f > 1.2 and g06 < 1.06


def test_a_check_interval_out_of_range_is_refused():
    sc = load_scene("paper")
    with pytest.raises(ValueError, match=r"dt = 0.5 is out of range: 0 < dt <= 0.1 tau_f"):
        sweeping.passage_speedup(shear.flow_modes(sc), shear.shear_law(sc), 0.5)


def test_the_table_is_read_linearly_in_log_speed_and_continued_with_its_last_slope():
    W = np.array([0.0, 0.5, 1.0, 2.0])
    g = np.array([1.0, 1.1, 1.3, 1.6])
    np.testing.assert_allclose(sweeping.speedup_at(W, g, W), g)
    mid = sweeping.speedup_at(W, g, 1.5)
    u = (np.log1p(1.5 / 0.5) - np.log1p(2.0)) / (np.log1p(4.0) - np.log1p(2.0))
    assert mid == pytest.approx(1.3 + u * 0.3, rel=1e-12)
    far = sweeping.speedup_at(W, g, 8.0)
    slope = 0.3 / (np.log1p(4.0) - np.log1p(2.0))
    assert far == pytest.approx(1.6 + slope * (np.log1p(16.0) - np.log1p(4.0)), rel=1e-12)
