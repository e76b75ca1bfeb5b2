"""What a particle run counts while it runs, per periodic box (compare.base.names).

- size histogram count[a] and exposure[a] = integral of count[a] dt (aggregates x tau_f),
  closed lazily at each change (`retally`), so they cost O(events), not O(N) a step;
- collisions per size pair (i <= j) and fragments per (parent size, fragment size), sparse;
- break-up events per parent size and the number of fragments per event;
- n_aggregates on the output grid, size snapshots, and the exposure at the start of the
  averaging window (the time-averaged distribution is the exposure difference over the
  window length);
- sibling re-merges: contacts between fragments of one break-up event within
  `engine.SIBLING_WINDOW` steps of it (size pairs), and what they change in the break-up
  tallies when read as no break-up (two siblings i, j of a parent k that merge are one
  fragment i + j; when i + j = k the event is undone);
- the pair and break-up tallies at the start of the averaging window, so that the window's
  own tallies are the difference (`window`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from compare.base.jit import jit

__all__ = ["PairTally", "Tallies", "retally"]


@jit
def retally(count, exposure, last, size, delta, t):
    """Change the number of aggregates of `size` by delta at time t, closing its exposure
    (time-integrated count) up to t first."""
    exposure[size] += count[size] * (t - last[size])
    last[size] = t
    count[size] += delta


class PairTally:
    """Counts of unordered size pairs (i, j), i <= j, kept sparse as sorted int64 codes."""

    def __init__(self, base: int, keys=None, counts=None):
        self.base = int(base)
        self.keys = np.zeros(0, np.int64) if keys is None else np.asarray(keys, np.int64)
        self.counts = np.zeros(0, np.int64) if counts is None else np.asarray(counts, np.int64)
        self._pending: list[np.ndarray] = []
        self._n_pending = 0

    def add(self, i: np.ndarray, j: np.ndarray, ordered: bool = False) -> None:
        """Count pairs (i[k], j[k]); unless `ordered`, each pair is stored as (min, max)."""
        if len(i) == 0:
            return
        i = np.asarray(i, np.int64)
        j = np.asarray(j, np.int64)
        lo, hi = (i, j) if ordered else (np.minimum(i, j), np.maximum(i, j))
        self._pending.append(lo * self.base + hi)
        self._n_pending += len(lo)
        if self._n_pending > 1 << 20:
            self.compact()

    def copy(self) -> "PairTally":
        self.compact()
        return PairTally(self.base, self.keys.copy(), self.counts.copy())

    def compact(self) -> None:
        if not self._pending:
            return
        codes = np.concatenate([np.repeat(self.keys, self.counts), *self._pending])
        self.keys, self.counts = np.unique(codes, return_counts=True)
        self.counts = self.counts.astype(np.int64)
        self._pending, self._n_pending = [], 0

    @property
    def total(self) -> int:
        self.compact()
        return int(self.counts.sum())

    def max_size(self) -> int:
        self.compact()
        if not len(self.keys):
            return 0
        return int(max((self.keys // self.base).max(), (self.keys % self.base).max()))

    def dense(self, K: int) -> tuple[np.ndarray, int]:
        """(K, K) array of counts of pairs with both sizes <= K (index size - 1), and the
        number of counted pairs left out because a size exceeds K."""
        self.compact()
        i, j = self.keys // self.base, self.keys % self.base
        inside = (i <= K) & (j <= K) & (i >= 1) & (j >= 1)
        out = np.zeros((K, K), np.int64)
        out[i[inside] - 1, j[inside] - 1] = self.counts[inside]
        return out, int(self.counts[~inside].sum())


@dataclass
class Tallies:
    """The counters of one run (arrays indexed by size a = 0..N0 unless noted)."""

    N0: int
    count: np.ndarray
    exposure: np.ndarray
    last: np.ndarray
    breakups: np.ndarray
    fragments_per_event: np.ndarray     # indexed by number of fragments
    collisions: PairTally
    breakup_fragments: PairTally
    record_steps: list = field(default_factory=list)
    record_n: list = field(default_factory=list)
    snapshot_steps: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)  # (sizes, counts) of each snapshot
    exposure_from: np.ndarray | None = None
    a_max: int = 1
    sibling_merges: PairTally | None = None       # (i, j) sizes of sibling re-merges
    sibling_removed: PairTally | None = None      # (parent, fragment) entries they remove
    sibling_added: PairTally | None = None        # (parent, i + j) entries they add
    sibling_undone: np.ndarray | None = None      # [parent] events they undo
    window: dict | None = None                    # the tallies above at the window's start

    def __post_init__(self):
        base = self.N0 + 1
        for name in ("sibling_merges", "sibling_removed", "sibling_added"):
            if getattr(self, name) is None:
                setattr(self, name, PairTally(base))
        if self.sibling_undone is None:
            self.sibling_undone = np.zeros(base, np.int64)

    @classmethod
    def start(cls, N0: int, a0: int) -> "Tallies":
        count = np.zeros(N0 + 1, np.int64)
        count[a0] = N0 // a0
        return cls(N0=N0, count=count, exposure=np.zeros(N0 + 1), last=np.zeros(N0 + 1),
                   breakups=np.zeros(N0 + 1, np.int64),
                   fragments_per_event=np.zeros(N0 + 1, np.int64),
                   collisions=PairTally(N0 + 1), breakup_fragments=PairTally(N0 + 1),
                   a_max=a0)

    def closed_exposure(self, t: float) -> np.ndarray:
        """exposure[a] integrated up to time t (not modifying the running tally)."""
        return self.exposure + self.count * (t - self.last)

    def add_collisions(self, ai: np.ndarray, aj: np.ndarray) -> None:
        if len(ai):
            self.collisions.add(ai, aj)
            self.a_max = max(self.a_max, int((ai + aj).max()))

    def add_breakups(self, parents: np.ndarray, n_frag: np.ndarray, sizes: np.ndarray) -> None:
        if len(parents):
            np.add.at(self.breakups, parents, 1)
            np.add.at(self.fragments_per_event, n_frag, 1)
            self.breakup_fragments.add(np.repeat(parents, n_frag), sizes, ordered=True)

    def add_sibling_merges(self, parents, ai, aj) -> None:
        """Sibling re-merges of sizes ai, aj, fragments of events of parent sizes `parents`."""
        if not len(ai):
            return
        ai, aj, parents = (np.asarray(v, np.int64) for v in (ai, aj, parents))
        self.sibling_merges.add(ai, aj)
        self.sibling_removed.add(np.concatenate([parents, parents]), np.concatenate([ai, aj]),
                                 ordered=True)
        whole = ai + aj == parents
        self.sibling_added.add(parents[~whole], (ai + aj)[~whole], ordered=True)
        np.add.at(self.sibling_undone, parents[whole], 1)

    PAIRS = ("collisions", "breakup_fragments", "sibling_merges", "sibling_removed",
             "sibling_added")
    SIZED = ("breakups", "sibling_undone")

    def open_window(self) -> None:
        """Keep the pair and break-up tallies as they are now: the averaging window starts."""
        self.window = {name: getattr(self, name).copy() for name in self.PAIRS}
        self.window.update({name: getattr(self, name).copy() for name in self.SIZED})

    def record(self, step: int, n: int) -> None:
        self.record_steps.append(step)
        self.record_n.append(n)

    def snapshot(self, step: int) -> None:
        sizes = np.flatnonzero(self.count[: self.a_max + 1])
        self.snapshot_steps.append(step)
        self.snapshots.append((sizes, self.count[sizes].copy()))
