"""The agreement tests must accept a matching case and detect a wrong one."""

import numpy as np
import pytest

from compare.analysis import agreement as ag
from compare.analysis.observables import Estimate


def _geometric(mean, k):
    p = 1.0 / mean
    return p * (1 - p) ** (k - 1)


K = np.arange(1, 200)


def test_matching_distribution_is_accepted_at_the_nominal_rate():
    q = _geometric(20.0, K)
    rng = np.random.default_rng(11)
    rejections = 0
    trials = 60
    for i in range(trials):
        sample = rng.multinomial(500, q / q.sum())
        test = ag.compare_distributions(sample, q, n_effective=500, n_boot=400, seed=i)
        rejections += test.p_value < 0.01
    # false rejections ~ Binomial(60, 0.01): 4 or more has probability < 0.3 %
    assert rejections <= 3


def test_wrong_distribution_is_detected():
    q = _geometric(20.0, K)
    wrong = _geometric(26.0, K)          # a 30 % larger mean size
    rng = np.random.default_rng(12)
    sample = rng.multinomial(500, wrong / wrong.sum())
    test = ag.compare_distributions(sample, q, n_effective=500, n_boot=1000, seed=1)
    v = ag.distribution_verdict("steady distribution", test)
    assert v.verdict == ag.DISAGREE
    assert test.ci[0] > 0.05


def test_too_few_aggregates_is_undecided():
    q = _geometric(20.0, K)
    sample = np.random.default_rng(0).multinomial(10, q / q.sum())
    test = ag.compare_distributions(sample, q, n_effective=10, n_boot=200)
    assert ag.distribution_verdict("d", test).verdict == ag.UNDECIDED


def test_a_distribution_from_an_unsteady_run_is_not_steady():
    q = _geometric(20.0, K)
    sample = np.random.default_rng(0).multinomial(5000, q / q.sum())
    test = ag.compare_distributions(sample, q, n_effective=5000, n_boot=200)
    assert ag.distribution_verdict("d", test).verdict == ag.AGREE
    assert ag.distribution_verdict("d", test, steady=False).verdict == ag.NOT_STEADY


def test_scalar_verdicts():
    mf = Estimate(30.0, 0.0, 1)
    assert ag.compare_scalars("alpha", Estimate(31.0, 1.0, 5), mf).verdict == ag.AGREE
    assert ag.compare_scalars("alpha", Estimate(36.0, 1.0, 5), mf).verdict == ag.DISAGREE
    unsteady = Estimate(31.0, 1.0, 5, steady=False)
    assert ag.compare_scalars("alpha", unsteady, mf).verdict == ag.NOT_STEADY
    # a mean field without a steady state is "not steady" too, even where the values agree
    mf_unsteady = Estimate(31.0, 0.0, 1, steady=False)
    v = ag.compare_scalars("alpha", Estimate(31.0, 1.0, 5), mf_unsteady)
    assert v.verdict == ag.NOT_STEADY and "mean field" in v.note
    few = ag.compare_scalars("alpha", Estimate(31.0, 1.0, 5), mf, n_aggregates=8)
    assert few.verdict == ag.UNDECIDED


def test_mismatched_bins_are_refused():
    with pytest.raises(ValueError, match="different bins"):
        ag.compare_distributions(np.ones(3), np.ones(4), n_effective=10)


def test_table_has_a_row_per_verdict():
    v = ag.compare_scalars("alpha", Estimate(31.0, 1.0, 5), Estimate(30.0, 0.0, 1))
    text = ag.table([v, v])
    assert text.count("\n| alpha") == 2


def test_table_rows_keep_six_cells_whatever_the_text():
    """`|z| < 2.0 agrees` in the note must not split the Markdown row (escaped pipes)."""
    v = ag.compare_scalars("alpha", Estimate(31.0, 1.0, 5), Estimate(30.0, 0.0, 1))
    assert "|z|" in v.note
    header, rule, row = ag.table([v]).splitlines()
    def cells(line):
        return [c for c in line.replace("\\|", "").split("|")][1:-1]
    assert len(cells(row)) == len(cells(header)) == 6
    assert cells(row)[-1].strip() == v.note.replace("|", "")
    assert "\\|z\\|" in row


def test_round_off_negatives_are_zeros_and_nan_is_refused():
    q = _geometric(20.0, K)
    q_noisy = q.copy()
    q_noisy[-5:] = -1e-20
    sample = np.random.default_rng(1).multinomial(300, q / q.sum())
    test = ag.compare_distributions(sample, q_noisy, n_effective=300, n_boot=200)
    assert 0 <= test.distance <= 1
    with pytest.raises(ValueError, match="NaN"):
        ag.compare_distributions(sample, np.full(K.size, np.nan), n_effective=300)
    with pytest.raises(ValueError, match="negative"):
        ag.compare_distributions(sample, q - 0.001, n_effective=300)
