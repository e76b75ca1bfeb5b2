"""The run's random streams, one per (seed, purpose, step), cheap enough to open every step.

A stream is what `np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, purpose,
step])))` gives, bit for bit; building those three objects costs about 16 us, more than a
small scene's whole step. Here the seed sequence's hash (M. E. O'Neill's seed_seq
alternative, as NumPy implements it: a pool of four 32-bit words mixed from the entropy,
then hashed out) runs compiled, and PCG64's seeding from its words is a few operations on
128-bit integers, set into one generator the run keeps (`Streams.generator`). Numba's own
generator, which the break-up pass uses, is seeded with the first 32-bit word of the same
sequence (`Streams.word`).

Entropy words outside [0, 2^32) take NumPy's own SeedSequence (the same bits, the slow way).
tests/particle_model/test_streams.py checks both against NumPy on many keys.
"""

from __future__ import annotations

import numpy as np

from compare.base.jit import jit

__all__ = ["Streams"]

_MASK = 0xFFFFFFFF
_MASK64 = (1 << 64) - 1
# PCG64's 128-bit LCG multiplier
_PCG_MULT = 0x2360ED051FC65DA44385DF649FCCF645
_MASK128 = (1 << 128) - 1


@jit(inline="always")
def _hashmix(value, hc):
    # int64 arithmetic: products of two 32-bit words wrap modulo 2^64, whose low 32 bits
    # are the uint32 product's
    value = (value ^ hc) & 0xFFFFFFFF
    hc = (hc * 0x931E8875) & 0xFFFFFFFF
    value = (value * hc) & 0xFFFFFFFF
    return value ^ (value >> 16), hc


@jit(inline="always")
def _mix(x, y):
    result = (0xCA01F9DD * x - 0x4973F715 * y) & 0xFFFFFFFF
    return result ^ (result >> 16)


@jit
def _pool(e0, e1, e2):
    """SeedSequence([e0, e1, e2]).pool, entropy words in [0, 2^32)."""
    ent = (e0, e1, e2, 0)
    pool = np.zeros(4, np.int64)
    hc = 0x43B0D7E5
    for i in range(4):
        pool[i], hc = _hashmix(ent[i], hc)
    for i_src in range(4):
        for i_dst in range(4):
            if i_src != i_dst:
                hm, hc = _hashmix(pool[i_src], hc)
                pool[i_dst] = _mix(pool[i_dst], hm)
    return pool


@jit(inline="always")
def _hash_out(pool, i, hc):
    """Word i of generate_state and the next hash constant."""
    v = pool[i % 4] ^ hc
    hc = (hc * 0x58F38DED) & 0xFFFFFFFF
    v = (v * hc) & 0xFFFFFFFF
    return v ^ (v >> 16), hc


@jit
def _pcg_words(e0, e1, e2):
    """SeedSequence([e0, e1, e2]).generate_state(4, np.uint64) as four int64 (the same 64
    bits)."""
    pool = _pool(e0, e1, e2)
    hc = 0x8B51F9DD
    w = np.empty(8, np.int64)
    for i in range(8):
        w[i], hc = _hash_out(pool, i, hc)
    return (w[0] | (w[1] << 32), w[2] | (w[3] << 32), w[4] | (w[5] << 32),
            w[6] | (w[7] << 32))


@jit
def _first_word(e0, e1, e2):
    """SeedSequence([e0, e1, e2]).generate_state(1)[0]."""
    return _hash_out(_pool(e0, e1, e2), 0, 0x8B51F9DD)[0]


def _in_range(*values) -> bool:
    for v in values:
        if not 0 <= v <= _MASK:
            return False
    return True


def _seed_words(seed: int, purpose: int, step: int) -> list[int]:
    """SeedSequence([seed, purpose, step]).generate_state(4, np.uint64) as ints: the words
    PCG64 seeds itself from."""
    if _in_range(seed, purpose, step):
        return [w & _MASK64 for w in _pcg_words(seed, purpose, step)]
    ss = np.random.SeedSequence([seed, purpose, step])
    return [int(w) for w in ss.generate_state(4, np.uint64)]


def _pcg64_state(w64: list[int]) -> dict:
    """PCG64's state after seeding from these four 64-bit words (its srandom: state 0,
    one step, the initial state added, one more step)."""
    initstate = (w64[0] << 64) | w64[1]
    initseq = (w64[2] << 64) | w64[3]
    inc = ((initseq << 1) | 1) & _MASK128
    state = (inc + initstate) & _MASK128      # state 0 stepped once is inc
    state = (state * _PCG_MULT + inc) & _MASK128
    return {"bit_generator": "PCG64", "state": {"state": state, "inc": inc},
            "has_uint32": 0, "uinteger": 0}


class Streams:
    """The streams of one run: `generator(seed, purpose, step)` reseeds and returns the
    run's one NumPy generator (valid until the next call), `word` the 32-bit seed of a
    Numba pass."""

    def __init__(self):
        self._bits = np.random.PCG64(0)
        self._gen = np.random.Generator(self._bits)

    def generator(self, seed: int, purpose: int, step: int = 0) -> np.random.Generator:
        self._bits.state = _pcg64_state(_seed_words(int(seed), int(purpose), int(step)))
        return self._gen

    @staticmethod
    def word(seed: int, purpose: int, step: int) -> int:
        seed, purpose, step = int(seed), int(purpose), int(step)
        if _in_range(seed, purpose, step):
            return int(_first_word(seed, purpose, step))
        return int(np.random.SeedSequence([seed, purpose, step]).generate_state(1)[0])
