"""One particle realization, run the one way every caller runs it.

`run` is `particle_model.run`: a `Simulation` advanced to its end, resumed from a checkpoint
and checkpointed while it runs, stopped at runaway growth, with a progress bar
(`compare.base.progress.bar`: lines, not carriage returns, where stderr is not a terminal), and
its Dataset (`output.to_dataset`). `run_realization` is realization `seed` of a scene as
`compare run`, `compare sweep` and the paper study keep it under its key
(`compare.base.keys.particle_scene`): the key's scene, `SNAPSHOTS` size snapshots and a stale
checkpoint replaced by a fresh run.

Runaway growth (`RunawayGrowth`, its facts in `Runaway`) has two causes, told apart by
`Runaway.settling`:
- at least `RUNAWAY_MASS` of the primaries are in aggregates of radius >= `RUNAWAY_RADIUS`
  L: the engine takes contacts at the nearest image, which needs r < L/4, so the run
  stops there;
- the engine stops on a step that moves aggregates more than L/8 (`StepTooLong`) and its
  largest aggregate is near the box size or holds most of the primaries (`runaway_stop`):
  the settling of a box-sized aggregate, not too long a run.dt. Any other such stop is a
  `TooLongStep` (run.dt too long for the fastest aggregates).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import xarray as xr

from compare.base import errors
from compare.base.errors import Interrupted, RunError
from compare.base.io import os_message
from compare.base.keys import particle_scene

from . import checkpoint as ck
from .engine import Simulation, Skips, StepTooLong
from .output import to_dataset

__all__ = ["run", "run_realization", "runaway_stop", "snapshot_interval", "Runaway",
           "RunawayGrowth", "TooLongStep", "DamagedCheckpoint", "StaleCheckpointReplaced",
           "RUNAWAY_MASS", "RUNAWAY_RADIUS", "RUNAWAY_RADIUS_AT_STOP", "CHECKPOINT_EVERY",
           "SNAPSHOTS"]

# runaway growth: this fraction of the primaries in aggregates of radius >= this fraction of
# the box period L (the engine takes contacts at the nearest image, which needs r < L/4)
RUNAWAY_MASS = 0.5
RUNAWAY_RADIUS = 0.25
# an engine stop on too large a displacement is runaway growth, not too long a step, when
# the largest aggregate has at least this radius / L
RUNAWAY_RADIUS_AT_STOP = 0.125
CHECKPOINT_EVERY = 300.0    # seconds of wall time between checkpoints of a realization
# size snapshots per keyed realization: the pair exposures int N_i N_j dt of
# compare.analysis.measure (a pair never seen together in the snapshots gets no measured kernel)
SNAPSHOTS = 500
RUNAWAY_ADVICE = ("the aggregates outgrow the periodic box: weaken them (lower "
                  "aggregates.gamma), thin the suspension (lower particles.N0 or particles.r1) "
                  "or enlarge the box (flow.L)")


@dataclass(frozen=True)
class Runaway:
    """The facts of a run stopped by runaway growth: at `time` (tau_f) a fraction `share` of
    the N0 primaries are in aggregates of radius >= `threshold`; the largest holds
    `largest` primaries and has radius `radius`; `settling`: the engine's stop on a step
    that moves it more than L/8 (else the RUNAWAY_MASS rule)."""

    time: float
    share: float
    threshold: float
    largest: int
    radius: float
    N0: int
    L: float
    settling: bool


class RunawayGrowth(RunError, errors.RunawayGrowth):
    """Most of the mass has gone into aggregates about as large as the box; `runaway` holds
    the facts."""

    def __init__(self, message: str, runaway: Runaway | None = None):
        super().__init__(message)
        self.runaway = runaway

    def __reduce__(self):
        return type(self), (str(self), self.runaway)


class TooLongStep(RunError, StepTooLong):
    """The engine's `StepTooLong` in a realization that is not runaway growth: run.dt is too
    long for the fastest aggregates. Its message names the realization."""

    def __reduce__(self):
        return _rebuild_stop, (type(self), str(self), self.time, self.largest, self.radius)


def _rebuild_stop(cls, message, time_, largest, radius):
    return cls(message, time=time_, largest=largest, radius=radius)


class DamagedCheckpoint(RunError, errors.DamagedResult, ck.CheckpointError):
    """A checkpoint that cannot be read (corrupt, not a checkpoint, incomplete): never
    deleted here; the message says how to start the realization afresh."""


class StaleCheckpointReplaced(RuntimeWarning):
    """A sound checkpoint of another engine version, scene, seed or time grid was replaced
    by a fresh run (`run(replace_stale=True)`)."""


def runaway_stop(largest: int, radius: float, N0: int, L: float) -> bool:
    """Whether the engine's stop on too large a displacement is runaway growth: its largest
    aggregate is near the box size (radius >= RUNAWAY_RADIUS_AT_STOP L) or holds at least
    RUNAWAY_MASS of the primaries; otherwise it is too long a run.dt."""
    return radius >= RUNAWAY_RADIUS_AT_STOP * L or largest >= RUNAWAY_MASS * N0


def snapshot_interval(scene) -> float:
    """About t_end / SNAPSHOTS, a whole number of output intervals."""
    out = scene.run.output_interval
    return out * max(1, round(scene.run.t_end / SNAPSHOTS / out))


def _runaway(sim, threshold: float, settling: bool) -> Runaway:
    """The facts of `sim`'s live state: the share of the primaries in aggregates of radius
    >= threshold and the largest aggregate."""
    a = sim.a[: sim.n]
    a = a[a > 0]
    if a.size == 0:
        share, largest = 0.0, 0
    else:
        share = float(a[sim.tables.r[a] >= threshold].sum()) / sim.N0
        largest = int(a.max())
    radius = float(sim.tables.r[largest]) if largest else 0.0
    return Runaway(time=sim.time, share=share, threshold=threshold, largest=largest,
                   radius=radius, N0=sim.N0, L=sim.L, settling=settling)


def _runaway_growth(sim, threshold: float, settling: bool) -> RunawayGrowth:
    f = _runaway(sim, threshold, settling)
    extra = ", settling more than L/8 in one step" if settling else ""
    return RunawayGrowth(
        f"runaway growth in particle realization seed {sim.seed} at t = {f.time:.4g} tau_f: "
        f"{f.share:.0%} of the {f.N0} primaries are in aggregates of radius >= "
        f"{threshold:.3g} (L = {f.L:g}; the largest holds {f.largest}, radius "
        f"{f.radius:.3g}){extra}; {RUNAWAY_ADVICE}", f)


def run(scene, *, seed=None, t_end=None, progress=False, checkpoint=None, average_from=None,
        snapshot_interval=None, checkpoint_every: float = CHECKPOINT_EVERY,
        skips: Skips = Skips(), initial="uniform", replace_stale: bool = False,
        stop=None, checkpoint_at_end: bool = True) -> xr.Dataset:
    """Run the particle model on `scene` and return its Dataset (`output.to_dataset`).

    seed: flow realization and every other random draw (default scene.run.seed);
    t_end: run length in tau_f (default scene.run.t_end; a whole number of steps run.dt);
    progress: a progress bar on stderr (`compare.base.progress.bar`: tqdm's on a terminal, a
        line at each tenth of the run elsewhere);
    checkpoint: path of a checkpoint file: resumed from when it exists (and belongs to this
        scene, seed and time grid: else `StaleCheckpoint`, or with replace_stale a fresh
        run and a `StaleCheckpointReplaced` warning; a file that cannot be read is a
        `DamagedCheckpoint`, left in place), written every `checkpoint_every` seconds of
        wall time, when stopped and, unless checkpoint_at_end is false, at the end (a
        finished checkpoint gives the result again without running); the result is
        identical to an uninterrupted run;
    average_from: start of the window of the time-averaged size distribution (default
        t_end / 2); snapshot_interval: spacing of the size snapshots (default about t_end/20,
        a multiple of run.output_interval);
    skips: the work the engine may skip (`Skips`: all on; off costs time, changes nothing);
    initial: "uniform", "separated" (no overlaps) or arrays x, a (, v) (`Simulation`);
    stop: an object whose `requested` turns true to stop the run at the end of a step (its
        checkpoint written): `compare.base.errors.Interrupted`.

    Runaway growth stops the run with `RunawayGrowth` (module docstring); a step too long
    for the fastest aggregates with `TooLongStep` (a `StepTooLong`); failing to write the
    checkpoint is a `RunError` naming the cause.
    """
    def simulation():
        return Simulation(scene, seed=seed, t_end=t_end, average_from=average_from,
                          snapshot_interval=snapshot_interval, skips=skips, initial=initial)

    sim = simulation()
    path = Path(checkpoint) if checkpoint is not None else None
    if path is not None and path.exists():
        try:
            ck.load(path, sim)
        except ck.StaleCheckpoint as exc:
            if not replace_stale:
                raise
            warnings.warn(f"{exc}: replaced by a fresh run", StaleCheckpointReplaced,
                          stacklevel=2)
            path.unlink(missing_ok=True)
            sim = simulation()
        except ck.CheckpointError as exc:
            raise DamagedCheckpoint(f"{exc}; delete it (rm '{path}') to run realization seed "
                                    f"{sim.seed} from the start") from None
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(os_message(exc, f"creating {path.parent}")) from None

    def save(s):
        try:
            ck.save(s, path)
        except OSError as exc:
            raise RunError(os_message(exc, f"writing the checkpoint {path}")) from None

    bar = None
    if progress:
        from compare.base.progress import bar as progress_bar

        bar = progress_bar(sim.time_grid.n_steps, initial=sim.step, unit="step",
                           desc=f"particle {scene.name} seed {sim.seed}")
    last_save = [time.monotonic()]
    stride = max(1, sim.time_grid.output_stride)
    big = RUNAWAY_RADIUS * sim.L

    def on_step(s):
        if s.step % stride == 0:
            if bar is not None:
                bar.set_postfix(N=s.n_live, mean_size=f"{s.N0 / s.n_live:.3g}", refresh=False)
            if (s.tables.r[s.tallies.a_max] >= big
                    and _runaway(s, big, settling=False).share >= RUNAWAY_MASS):
                raise _runaway_growth(s, big, settling=False)
        if path is not None and time.monotonic() - last_save[0] >= checkpoint_every:
            save(s)
            last_save[0] = time.monotonic()
        if stop is not None and stop.requested:
            where = "no checkpoint kept"
            if path is not None:
                save(s)
                where = f"its progress is saved in {path}"
            raise Interrupted(f"interrupted at t = {s.time:.4g} of {s.time_grid.t_end:g} tau_f "
                              f"in particle realization seed {s.seed}: {where}; run the same "
                              f"command again to resume")

    try:
        sim.advance(progress=bar, on_step=on_step)
    except StepTooLong as exc:
        if runaway_stop(exc.largest, exc.radius, sim.N0, sim.L):
            # the engine's "aggregates move more than L/8 in one step" is here the settling
            # of aggregates near the box size, not a too long step
            raise _runaway_growth(sim, RUNAWAY_RADIUS_AT_STOP * sim.L, settling=True) from None
        raise TooLongStep(f"particle realization seed {sim.seed} stopped at t = "
                          f"{sim.time:.4g} tau_f: {exc}", time=exc.time, largest=exc.largest,
                          radius=exc.radius) from None
    finally:
        if bar is not None:
            bar.close()
    if path is not None and checkpoint_at_end:
        save(sim)
    return to_dataset(sim)


def run_realization(scene, seed: int, *, checkpoint=None, progress: bool = False, stop=None,
                    checkpoint_every: float = CHECKPOINT_EVERY) -> xr.Dataset:
    """Realization `seed` of `scene` as it is kept under its key (`compare.base.keys`): `run` of
    the key's scene (`particle_scene`) with `snapshot_interval(scene)` and a stale
    checkpoint replaced by a fresh run (a warning); the checkpoint is not written at the
    end (the caller keeps the result and removes it)."""
    return run(particle_scene(scene, seed), seed=int(seed), progress=progress,
               checkpoint=checkpoint, snapshot_interval=snapshot_interval(scene),
               checkpoint_every=checkpoint_every, replace_stale=True, stop=stop,
               checkpoint_at_end=False)
