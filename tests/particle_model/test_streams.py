"""The run's random streams: each (seed, purpose, step) gives NumPy's own
Generator(PCG64(SeedSequence([seed, purpose, step]))) to the bit, and the Numba pass seed its
first 32-bit word, whatever was drawn before."""

import numpy as np
import pytest

from particle_model.streams import Streams


def _numpy_stream(seed, purpose, step):
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, purpose, step])))


def _keys():
    rng = np.random.default_rng(2026)
    keys = [(0, 0, 0), (0, 1, 0), (1, 1, 1), (2 ** 32 - 1, 2, 2 ** 32 - 1), (12, 1, 49_999)]
    keys += [(int(rng.integers(0, 2 ** 32)), int(rng.integers(0, 3)),
              int(rng.integers(0, 10 ** 7))) for _ in range(400)]
    # entropy words of 2^32 and more take NumPy's own sequence
    keys += [(2 ** 32, 1, 5), (2 ** 40 + 3, 2, 7), (3, 1, 2 ** 33)]
    return keys


def test_a_stream_draws_what_numpys_seed_sequence_gives():
    streams = Streams()
    for seed, purpose, step in _keys():
        ours = streams.generator(seed, purpose, step)
        ref = _numpy_stream(seed, purpose, step)
        assert np.array_equal(ours.standard_normal((13, 3, 2)), ref.standard_normal((13, 3, 2)))
        assert np.array_equal(ours.uniform(size=7), ref.uniform(size=7))


def test_the_pass_seed_is_the_seed_sequences_first_word():
    for seed, purpose, step in _keys():
        ref = int(np.random.SeedSequence([seed, purpose, step]).generate_state(1)[0])
        assert Streams.word(seed, purpose, step) == ref


def test_reseeding_forgets_what_was_drawn_before():
    streams = Streams()
    first = streams.generator(5, 1, 10).standard_normal(20)
    streams.generator(5, 1, 11).standard_normal(1000)
    assert np.array_equal(streams.generator(5, 1, 10).standard_normal(20), first)


def test_a_negative_entropy_word_is_refused_as_numpy_refuses_it():
    with pytest.raises(ValueError):
        np.random.SeedSequence([-1, 1, 0])
    with pytest.raises(ValueError):
        Streams().generator(-1, 1, 0)
