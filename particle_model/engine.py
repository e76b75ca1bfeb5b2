"""One particle run: the state, the step, and the loop (paper Sec. 2.6).

A step of length h at time t = step * h:
  1. the flow velocity at every aggregate (amplitudes u_k(t) frozen over the step);
  2. break-up of the aggregates of the state at t (the end of the previous step; none at
     t = 0): S at each aggregate that may break (S_crit(a) below the box-wide bound of S),
     Eq. 17, cascade;
  3. outputs at t when t is on the output grid;
  4. motion over h (exact exponential update);
  5. contacts along the straight-line motion of the step, merged in time order (candidate
     pairs from the list of `cells`, rebuilt when its drift bound says so, `neighbours`);
  6. the exact OU update of the flow amplitudes to t + h.
Doing the break-up of the state at t at the start of the next step is the paper's "after each
step" order; the last step is followed by one more break-up pass and output at t_end.

State (structure of arrays over n slots, capacity N0 since every aggregate holds >= 1
primary): x [n, 3] in [0, L), v [n, 3], a [n] int64 (a = 0: a slot absorbed in a merge,
dropped at the next build; n_live slots hold aggregates), v_hat [M, 3] complex OU
amplitudes, and the contact-search state (candidate list, drifts since its build, dynamic
slots). Randomness is drawn per step from (seed, purpose, step), so that state at a step
boundary, the step index and the tallies determine the rest of the run: checkpoints need
nothing else.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from compare.base.jit import jit, pjit, prange

from . import flow, fragment, merge, motion, neighbours
from .initial import place
from .streams import Streams
from .tallies import Tallies
from .time_grid import TimeGrid

__all__ = ["Simulation", "Skips", "StepTooLong", "DYNAMIC_FRACTION", "SIBLING_WINDOW"]

# the candidate list is rebuilt once more than this fraction of the live aggregates has
# become dynamic since the build (each searched through the columns every step) or dead
# (skipped, but kept in the columns until a build)
DYNAMIC_FRACTION = 0.02
# ... and once the dynamic slots made since the build, summed over its steps, exceed this
# many per live aggregate: a build costs about as much as REBUILD_COST / live aggregate of
# dynamic searches (ski rental: rebuild when the extra search has cost one build)
REBUILD_COST = 0.05

# a contact between two fragments of one break-up event within this many steps of it is a
# sibling re-merge (tallied apart: `tallies`); touching fragments that approach merge in
# the first step, half of the binary break-ups (tests/cross/test_cross_models.py)
SIBLING_WINDOW = 4

# purposes of the random streams, the second word of every SeedSequence entropy
_INIT, _OU, _BREAK = 0, 1, 2


class StepTooLong(RuntimeError):
    """Aggregates would move more than L/8 in one step, beyond what the contact search
    handles. `time` is when; `largest` and `radius` the largest aggregate's size and radius
    then: a box-sized aggregate falling through the box is runaway growth, a small one a too
    long run.dt (`particle_model.realization.runaway_stop`)."""

    def __init__(self, message: str, *, time: float, largest: int, radius: float):
        super().__init__(message)
        self.time, self.largest, self.radius = time, largest, radius


@dataclass(frozen=True)
class Skips:
    """The work the engine may skip, each on by default; turning one off changes no result
    beyond round-off (tests/stress/test_particle_skips.py), only the cost.

    inertialess: velocity set to the local w where h/St > `motion.INERTIALESS_RATIO`;
    shear_bound: S evaluated only where S_crit(a) is below the box-wide bound of S;
    list_reuse: the candidate-pair list kept between builds (off: a build every step)."""

    inertialess: bool = True
    shear_bound: bool = True
    list_reuse: bool = True


COUNTERS = ("steps", "builds", "shear_points", "breakup_passes", "breakup_passes_skipped",
            "listed_pair_steps", "listed_pairs_tested", "dynamic_slot_steps", "made_dynamic")


@pjit
def _wrap_positions(x, dx, a, n, L):
    """x <- x + dx folded back into [0, L) for the live slots."""
    for i in prange(n):
        if a[i] == 0:
            continue
        for d in range(3):
            xi = x[i, d] + dx[i, d]
            xi -= L * math.floor(xi / L)
            x[i, d] = xi - L if xi >= L else xi


@pjit
def _wrap_and_drift(x, dx, a, n, L, e, r, acc_e):
    """`_wrap_positions`, and this step's |eps| = e - r added to each slot's drift A."""
    for i in prange(n):
        s = a[i]
        if s == 0:
            continue
        acc_e[i] += e[i] - r[s]
        for d in range(3):
            # |dx| <= L / 8 (`_collide`), so one fold is the floor's: the same bits
            xi = x[i, d] + dx[i, d]
            if xi < 0.0:
                xi += L
            elif xi >= L:
                xi -= L
            x[i, d] = xi - L if xi >= L else xi


@jit
def _compact(x, v, u, a, n):
    """Drop the dead slots (a = 0), keeping the order; returns the number left."""
    k = 0
    for i in range(n):
        if a[i] == 0:
            continue
        for d in range(3):
            x[k, d] = x[i, d]
            v[k, d] = v[i, d]
            u[k, d] = u[i, d]
        a[k] = a[i]
        k += 1
    return k


@jit
def _fragment_slots(rows, n_frag, parents, n, fam, fam_next, step, x, xref, acc_e, dyn,
                    dyn_list, n_dyn, L, state):
    """After a break-up pass: each event q (aggregate rows[q], its n_frag[q] - 1 new
    fragments from slot n on, in event order) gets the family fam_next + q of this step and
    its parent's size; each new fragment its parent's reference position, its drift plus
    its offset from the parent (minimum image), and the dynamic `state`. Returns the new
    number of dynamic slots."""
    j = n
    for q in range(rows.shape[0]):
        i = rows[q]
        fam[0, i] = fam_next + q
        fam[1, i] = step
        fam[2, i] = parents[q]
        for _ in range(n_frag[q] - 1):
            fam[0, j] = fam_next + q
            fam[1, j] = step
            fam[2, j] = parents[q]
            sq = 0.0
            for d in range(3):
                off = x[j, d] - x[i, d]
                off -= L * np.rint(off / L)
                sq += off * off
                xref[j, d] = xref[i, d]
            acc_e[j] = acc_e[i] + math.sqrt(sq)
            dyn[j] = state
            dyn_list[n_dyn] = j
            n_dyn += 1
            j += 1
    return n_dyn


@jit
def _sibling_merges(slots, m, fam, step, window, since, same):
    """same[k]: merge k (slots[0, k] kept, slots[1, k] absorbed) joins two fragments of one
    break-up event at most window - 1 steps old and of step >= since. In merge order, so
    that a merged slot stays in its event's family only when both halves were; every other
    merge leaves it without."""
    for k in range(m):
        i = slots[0, k]
        j = slots[1, k]
        same[k] = (fam[0, i] > 0 and fam[0, i] == fam[0, j] and step - fam[1, i] < window
                   and fam[1, i] >= since)
        if not same[k]:
            fam[0, i] = 0


class Simulation:
    """A particle run of one scene and seed; `advance` moves it on, `output.to_dataset(sim)`
    reports it."""

    def __init__(self, scene, *, seed=None, t_end=None, average_from=None,
                 snapshot_interval=None, skips: Skips = Skips(), initial="uniform"):
        """initial: "uniform" (paper Sec. 2.6: uniform positions), "separated" (uniform
        positions redrawn until no two aggregates overlap), or a mapping with arrays x [n, 3]
        in [0, L) and a [n] (sizes summing to N0) and optionally v [n, 3] (default: the
        fluid velocity). Counters of what each skip did are in `counters`."""
        self.scene = scene
        self.seed = int(scene.run.seed if seed is None else seed)
        self.time_grid = TimeGrid.from_scene(scene, t_end=t_end, average_from=average_from,
                                    snapshot_interval=snapshot_interval)
        p = scene.particles
        self.N0 = p.N0
        self.L = scene.flow.L
        self.modes = flow.modes_from_scene(scene)
        # the flow's per-step work and the run's random streams (`streams`: the
        # generator of SeedSequence([seed, purpose, step]), reseeded in place)
        self.flow = flow.StepFlow(self.modes, self.time_grid.h)
        self.streams = Streams()
        self.skips = skips
        self.tables = motion.SizeTables.build(scene, self.time_grid.h, self.N0,
                                              inertialess=skips.inertialess)
        self.fragment_law = fragment.scene_law(scene)
        # -S_crit(a) from a = 2 on, rising: the break-up pass's search table
        self._falling_s_crit = -self.tables.s_crit[2:]
        self.aggregation = scene.run.aggregation
        self.fragmentation = scene.run.fragmentation
        cap = self.N0
        self.x = np.zeros((cap, 3))
        self.v = np.zeros((cap, 3))
        self.a = np.zeros(cap, np.int64)
        self.dx = np.zeros((cap, 3))
        self.u = np.zeros((cap, 3))
        self.e = np.zeros(cap)
        # contact-search state (`cells`, `neighbours`): drifts since the build and reference
        # positions, dynamic slots
        self.acc_e = np.zeros(cap)
        self.xref = np.zeros((cap, 3))
        self.dyn = np.zeros(cap, np.uint8)
        self.dyn_list = np.zeros(cap, np.int64)
        self.n_dyn = 0
        self.nb = neighbours.NeighbourList.empty(self.L)
        # break-up family of each slot: the event its aggregate is a fragment of (0: none,
        # or merged with a non-sibling since), the event's step and its parent's size
        self.fam = np.zeros((3, cap), np.int64)
        self.fam_next = 1
        self._slots = np.zeros((2, cap), np.int64)
        self._order = np.zeros(cap, np.int64)
        self._spare = (np.zeros((cap, 3)), np.zeros((cap, 3)), np.zeros((cap, 3)),
                       np.zeros(cap, np.int64), np.zeros(cap))
        self.step = 0
        self.done = False
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._dyn_steps = 0
        self.timers = dict(flow=0.0, fragmentation=0.0, motion=0.0, collisions=0.0, other=0.0)
        self._warned_big = False
        # paper Sec. 2.6: uniform positions, velocities of the fluid, a stationary flow
        rng = self.streams.generator(self.seed, _INIT)
        self.v_hat = flow.stationary_amplitudes(self.modes, rng)
        # slots in use (a = 0: dead until the next build)
        self.n, given_v = place(initial, rng, self.x, self.a, N0=self.N0, a0=p.a0, L=self.L,
                                r0=float(self.tables.r[p.a0]), seed=self.seed)
        self.n_live = self.n
        self.flow.set(self.v_hat)
        self.flow.velocity(self.x, self.v, 0, self.n)
        if given_v is not None:
            self.v[: self.n] = given_v
        self.tallies = Tallies.start(self.N0, p.a0)
        if not isinstance(initial, str):
            sizes = self.a[: self.n]
            self.tallies.count[:] = np.bincount(sizes, minlength=self.N0 + 1)
            self.tallies.a_max = int(sizes.max())

    # -- the loop --------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.step * self.time_grid.h

    def advance(self, to_step=None, *, progress=None, on_step=None,
                on_break_up=None) -> None:
        """Run up to step `to_step` (default: the end, with its final break-up and output).

        progress: a tqdm-like object updated once per step; on_step: called after every step
        with the simulation (checkpointing); on_break_up: an audit of the break-up passes,
        called as on_break_up(sim, u_hat, bound, run) in place of each pass, where u_hat
        is the flow's projected modes, bound the box-wide bound of S the pass uses (inf
        with the shear-bound skip off) and run() performs the pass (the audit must call it
        once; what it checks around the call is its own)."""
        last = self.time_grid.n_steps
        end = last if to_step is None else min(int(to_step), last)
        while self.step < end:
            self._step(audit=on_break_up)
            if progress is not None:
                progress.update(1)
            if on_step is not None:
                on_step(self)
        if to_step is None and not self.done:
            self._step(final=True, audit=on_break_up)
            self.done = True

    def _step(self, final: bool = False, audit=None) -> None:
        clock = time.perf_counter
        T = self.timers
        tg, tal = self.time_grid, self.tallies
        h, t, n = tg.h, self.time, self.n
        t0 = clock()
        # the amplitudes projected, and the bound of |grad u| over the box: of S (break-up)
        # and of relative motion (contacts)
        grad_bound = self.flow.set(self.v_hat)
        self.flow.velocity(self.x, self.u, 0, n)
        t1 = clock()
        T["flow"] += t1 - t0
        if self.fragmentation and self.step > 0:
            bound = grad_bound if self.skips.shear_bound else math.inf
            if audit is None:
                self._break_up(bound, t)
            else:
                audit(self, self.flow.u_hat.copy(), bound, lambda: self._break_up(bound, t))
            n = self.n
        t2 = clock()
        T["fragmentation"] += t2 - t1
        s = self.step
        if s % tg.output_stride == 0:
            tal.record(s, self.n_live)
        if s % tg.snapshot_stride == 0 or s == tg.n_steps:
            tal.snapshot(s)
        if s == tg.average_from:
            tal.exposure_from = tal.closed_exposure(t)
            tal.open_window()
        t3 = clock()
        T["other"] += t3 - t2
        if final:
            return
        lipschitz = grad_bound * h < 0.5
        lip = 1.0 / (1.0 - grad_bound * h) if lipschitz else 1.0
        dx_max = motion.move(self.tables, self.a, self.v, self.u, h, self.dx, self.e, n,
                             lipschitz=lipschitz)
        t4 = clock()
        T["motion"] += t4 - t3
        if self.aggregation and self.n_live > 1:
            self._collide(dx_max, lip, grad_bound * h if lipschitz else 0.0, t)
        else:
            _wrap_positions(self.x, self.dx, self.a, n, self.L)
        t5 = clock()
        T["collisions"] += t5 - t4
        self.v_hat = self.flow.ou_step(self.v_hat, self.streams.generator(self.seed, _OU, s))
        self.step += 1
        self.counters["steps"] += 1
        T["other"] += clock() - t5

    def _break_up(self, bound, t) -> None:
        n = self.n
        s_crit = self.tables.s_crit
        # smallest size that may break anywhere in the box now (S_crit falls with a)
        a_min = 2 + int(np.searchsorted(self._falling_s_crit, -bound, side="right"))
        c = self.counters
        if a_min > self.tallies.a_max:
            c["breakup_passes_skipped"] += 1
            return
        rows = np.flatnonzero(self.a[:n] >= a_min)
        if rows.shape[0] == 0:
            c["breakup_passes_skipped"] += 1
            return
        c["breakup_passes"] += 1
        c["shear_points"] += rows.shape[0]
        S = self.flow.shear(self.x, rows)
        breaks = S > s_crit[self.a[rows]]
        if not breaks.any():
            return
        tal = self.tallies
        rows = rows[breaks]
        if n + int(self.a[rows].sum()) > self.a.shape[0]:
            # no room for the fragments next to the dead slots: drop those first (the
            # order of the live slots is kept)
            new_index = np.cumsum(self.a[:n] > 0) - 1
            self._compact_slots()
            n = self.n
            rows = new_index[rows]
        n_new, parents, n_frag, sizes = fragment.break_up(
            self.fragment_law, rows, S[breaks], self.x, self.v, self.a, n, self.tables,
            self.L, self.streams.word(self.seed, _BREAK, self.step), t, tal.count,
            tal.exposure, tal.last, falling=self._falling_s_crit)
        tal.add_breakups(parents, n_frag, sizes)
        # fragments need the fluid velocity at their own positions for the coming step
        self.flow.velocity(self.x, self.u, n, n_new)
        # the fragments are dynamic until the next build, with their parent's reference
        # position and its drift plus their offset from it; a listed parent stays listed (same
        # position, smaller extent)
        state = neighbours.SEARCHED if self.nb.usable() else neighbours.ALL_PAIRS
        self.n_dyn = _fragment_slots(rows, n_frag, parents, n, self.fam, self.fam_next,
                                     self.step, self.x, self.xref, self.acc_e, self.dyn,
                                     self.dyn_list, self.n_dyn, self.L, state)
        self.fam_next += rows.shape[0]
        self.n_live += n_new - n
        self.n = n_new

    def _compact_slots(self) -> None:
        """Drop the dead slots now; the candidate list is rebuilt at the next contact search."""
        old = self.n
        keep = np.flatnonzero(self.a[:old] > 0)
        self.fam[:, :keep.shape[0]] = self.fam[:, keep]
        self.n = _compact(self.x, self.v, self.u, self.a, old)
        self.nb = neighbours.NeighbourList.empty(self.L)
        self.n_dyn = 0
        self.dyn[:old] = neighbours.LISTED

    def _collide(self, dx_max: float, lip: float, Gh: float, t: float) -> None:
        n, tal = self.n, self.tallies
        if dx_max > 0.125 * self.L:
            a_max = int(self.a[:n].max())
            r_max = float(self.tables.r[a_max])
            raise StepTooLong(f"aggregates move up to {dx_max:.3g} in one step, more than "
                              f"L/8 = {self.L / 8:.3g} (at t = {t:.4g}; the largest holds "
                              f"{a_max} primaries, radius {r_max:.3g}): reduce run.dt",
                              time=t, largest=a_max, radius=r_max)
        if not self._warned_big and self.tables.r[tal.a_max] > 0.25 * self.L:
            warnings.warn(f"an aggregate of radius {self.tables.r[tal.a_max]:.3g} exceeds "
                          f"L/4 = {self.L / 4:.3g}: contacts across the box are taken at the "
                          f"nearest image", RuntimeWarning, stacklevel=3)
            self._warned_big = True
        nb, c = self.nb, self.counters
        M = math.inf
        if nb.usable():
            M, self.n_dyn, failed = neighbours.drift_bounds(nb, n, self.a, self.dyn, self.e,
                                                            self.acc_e, self.dyn_list,
                                                            self.n_dyn, lip)
            c["made_dynamic"] += failed
        limit = max(64, int(DYNAMIC_FRACTION * self.n_live))
        self._dyn_steps += self.n_dyn - nb.n_big
        if (not nb.usable() or not self.skips.list_reuse or n - self.n_live > limit
                or self._dyn_steps > REBUILD_COST * self.n_live):
            self._build(lip)
            n, nb = self.n, self.nb
            M, self.n_dyn, _ = neighbours.drift_bounds(nb, n, self.a, self.dyn, self.e,
                                                       self.acc_e, self.dyn_list, self.n_dyn,
                                                       lip)
        drift = (self.e, self.acc_e, self.xref, lip, M)
        c["listed_pair_steps"] += nb.pairs_i.shape[0]
        c["dynamic_slot_steps"] += self.n_dyn
        ai, aj, self.n_dyn = merge.resolve(
            nb, self.x[:n], self.dx[:n], self.v[:n], self.a[:n], self.tables.r, self.dyn,
            self.dyn_list, self.n_dyn, drift, t, self.time_grid.h, tal.count, tal.exposure,
            tal.last, slots=self._slots)
        c["listed_pairs_tested"] += nb.tested
        if len(ai):
            tal.add_collisions(ai, aj)
            self.n_live -= len(ai)
            self._siblings(ai, aj)
        _wrap_and_drift(self.x, self.dx, self.a, n, self.L, self.e, self.tables.r, self.acc_e)
        nb.advance(1.0 - Gh)

    def _siblings(self, ai, aj) -> None:
        """Tally this step's merges that join two fragments of one recent break-up event."""
        m = ai.shape[0]
        same = np.zeros(m, np.bool_)
        # once the averaging window has started only events inside it, so that no window
        # tally is corrected for an event it did not count (an earlier event's re-merge is a
        # plain contact there)
        since = self.time_grid.average_from + 1 if self.step >= self.time_grid.average_from else 0
        _sibling_merges(self._slots, m, self.fam, self.step, SIBLING_WINDOW, since, same)
        if same.any():
            self.tallies.add_sibling_merges(self.fam[2, self._slots[0, :m][same]], ai[same],
                                            aj[same])

    def _build(self, lip: float) -> None:
        """Sort the live slots into column order (dropping dead ones) and list close pairs."""
        old = (self.x, self.dx, self.v, self.a, self.e)
        nb, new, n = neighbours.build(self.L, self.n, self.n_live, old, self._spare,
                                      self.tables.r, lip, pair_cap=self.nb.pair_cap,
                                      order=self._order)
        self.x, self.dx, self.v, self.a, self.e = new
        self._spare = old
        self.fam[:, :n] = self.fam[:, self._order[:n]]
        self.dyn[:self.n] = neighbours.LISTED
        self.n = n
        self.nb = nb
        self.counters["builds"] += 1
        first = 0 if nb.grid.all_pairs else nb.first_big
        self.dyn[first:n] = neighbours.ALL_PAIRS if nb.grid.all_pairs else neighbours.SEARCHED
        self.n_dyn = n - first
        self.dyn_list[:self.n_dyn] = np.arange(first, n)
        self.acc_e[:n] = 0.0
        self.xref[:n] = self.x[:n]
        self._dyn_steps = 0

    # -- views -----------------------------------------------------------------------
    @property
    def state(self) -> dict:
        """Copies of the live state: x [n, 3], v [n, 3], a [n], v_hat [M, 3]."""
        live = self.a[: self.n] > 0
        return dict(x=self.x[: self.n][live], v=self.v[: self.n][live],
                    a=self.a[: self.n][live], v_hat=self.v_hat.copy())
