"""Running the models on a scene and writing their results with the scene attached.

`run_models` (the `compare run` command) writes into one folder:

    particle_<key>_seed<S>.nc    one file per realization, written as soon as it finishes
    smoluchowski_<hash>.nc       the mean-field solve
    checkpoints/particle_<key>_seed<S>.ckpt   an unfinished realization (removed once done)

<key> is the content hash of the scene the realization depends on (the scene without
[meanfield], with its own seed), <hash> the whole scene's: a result already in the folder is
read instead of computed again, an edited scene never resumes from another scene's
checkpoint, and a change of the mean-field options reruns only the (cheap) mean field.

Every failure a user can cause while running (runaway growth, a corrupt checkpoint, a full
disk or an unwritable folder, Ctrl-C) is a `RunError` with a one-line message that names
the cause and what to do; files are written atomically, so nothing is left half-written.
"""

from __future__ import annotations

import dataclasses
import errno
import os
import signal
import tempfile
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import numpy as np

from compare import errors
from compare.errors import ProjectError
from compare.io import read_dataset, write_dataset
from compare.scene import MODELS, MeanField, Scene, check_runnable

MIN_REALIZATIONS = 3
MODEL_SETS = {**{m: (m,) for m in MODELS}, "both": MODELS}

# runaway growth: this fraction of the primaries in aggregates of radius >= this fraction of
# the box period L (the engine takes contacts at the nearest image, which needs r < L/4)
RUNAWAY_MASS = 0.5
RUNAWAY_RADIUS = 0.25
# an engine stop on too large a displacement is runaway growth, not too long a step, when
# the largest aggregate has at least this radius / L
RUNAWAY_RADIUS_AT_STOP = 0.125
CHECKPOINT_EVERY = 300.0    # seconds of wall time between checkpoints of a realization
# size snapshots per realization: the pair exposures int N_i N_j dt of compare.measure (a
# pair never seen together in the snapshots gets no measured kernel)
SNAPSHOTS = 500
RUNAWAY_ADVICE = ("the aggregates outgrow the periodic box: weaken them (lower "
                  "aggregates.gamma), thin the suspension (lower particles.N0 or particles.r1) "
                  "or enlarge the box (flow.L)")


class RunError(ProjectError, RuntimeError):
    """A run that cannot go on for a reason the user can act on; the message is one line
    that names the cause and what to do."""

    exit_code = 1


class RunawayGrowth(RunError, errors.RunawayGrowth):
    """Most of the mass has gone into aggregates about as large as the box."""


class DamagedResult(RunError, errors.DamagedResult):
    """A result file or checkpoint that cannot be read: delete it to compute it again."""


class MassBeyondGrid(RunError, errors.MassBeyondGrid):
    """The mean field's mass passes its grid's end."""


class Interrupted(RunError):
    """Ctrl-C: the running realization's progress is in its checkpoint."""

    exit_code = 130


def realizations_needed(alphas, target: float, minimum: int = MIN_REALIZATIONS) -> int | None:
    """The first R >= minimum at which the standard error of the mean of alphas[:R] is at
    most target times that mean (None: not within the given values)."""
    a = np.asarray(alphas, float)
    for R in range(max(2, minimum), a.size + 1):
        m = a[:R].mean()
        if a[:R].std(ddof=1) / np.sqrt(R) <= target * abs(m):
            return R
    return None


# -- where results live -----------------------------------------------------------------
def particle_scene(scene: Scene, seed: int) -> Scene:
    """The scene one particle realization depends on: without the mean-field options, with
    its own seed as run.seed (one realization; target_error only decides how many run)."""
    run = dataclasses.replace(scene.run, seed=int(seed), realizations=1, target_error=0.0)
    return dataclasses.replace(scene, meanfield=MeanField(), run=run)


def particle_key(scene: Scene, seed: int) -> str:
    return particle_scene(scene, seed).content_hash()


def particle_path(out_dir: Path, scene: Scene, seed: int) -> Path:
    return Path(out_dir) / f"particle_{particle_key(scene, seed)}_seed{seed}.nc"


def checkpoint_path(out_dir: Path, scene: Scene, seed: int) -> Path:
    return (Path(out_dir) / "checkpoints"
            / f"particle_{particle_key(scene, seed)}_seed{seed}.ckpt")


def smoluchowski_path(out_dir: Path, scene: Scene) -> Path:
    return Path(out_dir) / f"smoluchowski_{scene.content_hash()}.nc"


# -- one-line messages for the operating system's refusals ------------------------------
def os_message(exc: OSError, doing: str) -> str:
    """`doing` (e.g. "writing X") failed: what happened and what to do, in one line."""
    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return (f"the disk is full ({why}) while {doing}: free some space or choose "
                f"another folder with --out, then run the command again")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return (f"permission denied ({why}) while {doing}: choose a folder you can write "
                f"to with --out")
    if exc.errno in (errno.ENOTDIR, errno.EEXIST):
        return (f"a file is in the way ({why}: {exc.filename}) while {doing}: choose "
                f"another folder with --out")
    return f"{why} while {doing}" + (f" ({exc.filename})" if exc.filename else "")


def prepare_folder(out_dir: Path) -> Path:
    """Create the output folder and check that a file can be written there (before any
    computing, so that an unwritable folder costs nothing)."""
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=out_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise RunError(os_message(exc, f"preparing the output folder {out_dir}")) from None
    return out_dir


def read_result(path: Path):
    """A result written before; a damaged one is a one-line error saying what to do."""
    try:
        return read_dataset(path)
    except OSError as exc:
        if exc.errno is not None:          # the system's refusal, not the file's content
            raise RunError(os_message(exc, f"reading {path}")) from None
        damage = exc                       # h5py: no HDF5 file, or a cut one
    except (ValueError, KeyError) as exc:  # h5netcdf / xarray: HDF5 but no sound netCDF
        damage = exc
    raise DamagedResult(f"result {path} cannot be read ({_one_line(damage)}): it is "
                        f"damaged; delete it (rm '{path}') to compute it again") from None


def write_result(ds, path: Path) -> Path:
    """Write a result atomically; an OS error is a one-line RunError naming the path."""
    try:
        return write_dataset(ds, path)
    except OSError as exc:
        raise RunError(os_message(exc, f"writing {path}")) from None


# -- Ctrl-C at a step boundary ----------------------------------------------------------
class _StopFlag:
    requested = False


@contextmanager
def _deferred_interrupt():
    """The first Ctrl-C asks the running realization to stop at the end of its step (its
    checkpoint is then written); a second one stops at once."""
    flag = _StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag.requested:
            raise KeyboardInterrupt
        flag.requested = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


# -- the particle model -----------------------------------------------------------------
def _big_aggregates(sim, radius: float) -> tuple[float, int, float]:
    """(fraction of the primaries in aggregates of radius >= radius, largest size, its
    radius) in the live state of `sim`."""
    a = sim.a[: sim.n]
    a = a[a > 0]
    if a.size == 0:
        return 0.0, 0, 0.0
    r = sim.tables.r[a]
    largest = int(a.max())
    return float(a[r >= radius].sum()) / sim.N0, largest, float(sim.tables.r[largest])


def _runaway_message(sim, seed: int, radius: float, extra: str = "") -> str:
    frac, largest, r = _big_aggregates(sim, radius)
    return (f"runaway growth in particle realization seed {seed} at t = {sim.time:.4g} "
            f"tau_f: {frac:.0%} of the {sim.N0} primaries are in aggregates of radius >= "
            f"{radius:.3g} (L = {sim.L:g}; the largest holds {largest}, radius {r:.3g})"
            f"{extra}; {RUNAWAY_ADVICE}")


def runaway_stop(largest: int, radius: float, N0: int, L: float) -> bool:
    """Whether the engine's stop on too large a displacement is runaway growth: its largest
    aggregate is near the box size (radius >= RUNAWAY_RADIUS_AT_STOP L) or holds at least
    RUNAWAY_MASS of the primaries; otherwise it is too long a run.dt."""
    return radius >= RUNAWAY_RADIUS_AT_STOP * L or largest >= RUNAWAY_MASS * N0


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def snapshot_interval(scene: Scene) -> float:
    """About t_end / SNAPSHOTS, a whole number of output intervals."""
    out = scene.run.output_interval
    return out * max(1, round(scene.run.t_end / SNAPSHOTS / out))


def run_realization(scene: Scene, seed: int, *, checkpoint: Path | None = None,
                    progress: bool = True, stop: _StopFlag | None = None,
                    checkpoint_every: float = CHECKPOINT_EVERY):
    """One particle realization (`particle_model.run` with runaway detection, a clean
    Ctrl-C and one-line errors): resumed from `checkpoint` when it is there, checkpointed
    every `checkpoint_every` seconds and when stopped."""
    import particle_model
    from particle_model import checkpoint as ck
    from particle_model.output import to_dataset

    sim = particle_model.Simulation(scene, seed=seed,
                                    snapshot_interval=snapshot_interval(scene))
    path = Path(checkpoint) if checkpoint is not None else None
    if path is not None and path.exists():
        try:
            ck.load(path, sim)
        except ck.StaleCheckpoint as exc:
            warnings.warn(f"{exc}: replaced by a fresh run", RuntimeWarning, stacklevel=2)
            path.unlink(missing_ok=True)
            sim = particle_model.Simulation(scene, seed=seed,
                                            snapshot_interval=snapshot_interval(scene))
        except ck.CheckpointError as exc:
            raise DamagedResult(f"{exc}; delete it (rm '{path}') to run realization seed "
                                f"{seed} from the start") from None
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
        from tqdm.auto import tqdm

        bar = tqdm(total=sim.time_grid.n_steps, initial=sim.step, unit="step",
                   desc=f"particle {scene.name} seed {seed}")
    last_save = [time.monotonic()]
    stride = max(1, sim.time_grid.output_stride)
    big = RUNAWAY_RADIUS * sim.L

    def on_step(s):
        if s.step % stride == 0:
            if bar is not None:
                bar.set_postfix(N=s.n_live, mean_size=f"{s.N0 / s.n_live:.3g}", refresh=False)
            if (s.tables.r[s.tallies.a_max] >= big
                    and _big_aggregates(s, big)[0] >= RUNAWAY_MASS):
                raise RunawayGrowth(_runaway_message(s, seed, big))
        if path is not None and time.monotonic() - last_save[0] >= checkpoint_every:
            save(s)
            last_save[0] = time.monotonic()
        if stop is not None and stop.requested:
            where = "no checkpoint kept"
            if path is not None:
                save(s)
                where = f"its progress is saved in {path}"
            raise Interrupted(f"interrupted at t = {s.time:.4g} of {s.time_grid.t_end:g} tau_f in "
                              f"particle realization seed {seed}: {where}; run the same "
                              f"command again to resume")

    try:
        sim.advance(progress=bar, on_step=on_step)
    except particle_model.StepTooLong as exc:
        if runaway_stop(exc.largest, exc.radius, sim.N0, sim.L):
            # the engine's "aggregates move more than L/8 in one step" is here the settling
            # of aggregates near the box size, not a too long step
            raise RunawayGrowth(_runaway_message(
                sim, seed, RUNAWAY_RADIUS_AT_STOP * sim.L,
                extra=", settling more than L/8 in one step")) from None
        raise RunError(f"particle realization seed {seed} stopped at t = {sim.time:.4g} "
                       f"tau_f: {exc}") from None
    finally:
        if bar is not None:
            bar.close()
    return to_dataset(sim)


def run_particle(scene: Scene, *, realizations: int | None = None, progress: bool = True,
                 checkpoint_dir: Path | None = None, out_dir: Path | None = None,
                 report: Callable[[Path, bool], None] | None = None) -> list:
    """One particle run per flow realization, seeds run.seed, run.seed + 1, ...

    With run.target_error > 0 the runs stop once alpha_inf over the realizations so far
    has a relative standard error at most run.target_error (`realizations_needed`; at
    least 3 runs, at most `realizations` or run.realizations): the runs made are the
    first ones of the full set, seed for seed.

    out_dir: each realization is read from `particle_path` when it is there, else run and
    written there as soon as it finishes (its checkpoint, in out_dir/checkpoints unless
    checkpoint_dir says otherwise, is then removed); report(path, computed) is called for
    each."""
    n = realizations or scene.run.realizations
    target = scene.run.target_error
    if out_dir is not None and checkpoint_dir is None:
        checkpoint_dir = Path(out_dir) / "checkpoints"
    out, alphas = [], []
    with _deferred_interrupt() as stop:
        for i in range(n):
            seed = scene.run.seed + i
            run_scene = particle_scene(scene, seed)
            ckpt = None
            if checkpoint_dir is not None:
                ckpt = (Path(checkpoint_dir)
                        / f"particle_{run_scene.content_hash()}_seed{seed}.ckpt")
            path = None if out_dir is None else particle_path(out_dir, scene, seed)
            if path is not None and path.exists():
                ds = read_result(path)
                computed = False
            else:
                try:
                    ds = run_realization(run_scene, seed, checkpoint=ckpt,
                                         progress=progress, stop=stop)
                except RunawayGrowth:
                    if ckpt is not None:   # it would only run away again
                        ckpt.unlink(missing_ok=True)
                    raise
                if path is not None:
                    write_result(ds, path)
                computed = True
            if ckpt is not None and path is not None:
                ckpt.unlink(missing_ok=True)   # its result is on disk
            if report is not None and path is not None:
                report(path, computed)
            out.append(ds)
            if target > 0:
                alphas.append(_alpha(out[-1], scene))
                if i + 1 < n and realizations_needed(alphas, target) == i + 1:
                    if progress:
                        a = np.asarray(alphas)
                        print(f"particle {scene.name}: alpha_inf {a.mean():.4g} ± "
                              f"{a.std(ddof=1) / np.sqrt(a.size):.2g} after {i + 1} of {n} "
                              f"realizations: within run.target_error = {target:g}, the "
                              f"rest skipped", flush=True)
                    break
    return out


def _alpha(ds, scene: Scene) -> float:
    from compare import observables as ob

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        return ob.alpha_inf(ds, window=scene.run.window).value


# -- the mean field ---------------------------------------------------------------------
def stderr_is_terminal() -> bool:
    """Whether stderr is a terminal (where progress lines go)."""
    import sys

    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def run_smoluchowski(scene: Scene, *, progress: bool = False):
    """The mean-field solve; progress: a line on stderr while it runs longer than a second
    (`smoluchowski_model.solve(progress=True)`)."""
    import smoluchowski_model

    try:
        return smoluchowski_model.solve(scene, progress=progress)
    except errors.MassBeyondGrid as exc:
        raise MassBeyondGrid(f"the mean-field solve of scene {scene.name!r} failed: "
                             f"{_one_line(exc)}; raise meanfield.max_size or set it to "
                             f"\"auto\"") from None
    except smoluchowski_model.SolverError as exc:
        raise RunError(f"the mean-field solve of scene {scene.name!r} failed: "
                       f"{_one_line(exc)}; try meanfield.solver = \"kvaerno5\" or a looser "
                       f"meanfield.rtol") from None


def run_models(scene: Scene, *, models: str, out_dir: Path, realizations: int | None = None,
               progress: bool = True, report: Callable[[Path, bool], None] | None = None,
               ) -> list[Path]:
    """Run `models` ("particle", "smoluchowski" or "both") and write netCDF files into
    out_dir (created); results already there are kept and not computed again.
    report(path, computed) is called as each result is written or found. progress: bars
    for the particle runs, and the mean field's progress line when stderr is a terminal."""
    if models not in MODEL_SETS:
        raise ValueError(f"models = {models!r} is unknown: must be one of "
                         + ", ".join(MODEL_SETS))
    check_runnable(scene, MODEL_SETS[models])
    out_dir = prepare_folder(out_dir)
    paths: list[Path] = []

    def note(path: Path, computed: bool):
        paths.append(path)
        if report is not None:
            report(path, computed)

    if models in ("particle", "both"):
        try:
            run_particle(scene, realizations=realizations, progress=progress,
                         out_dir=out_dir, report=note)
        finally:
            try:
                (out_dir / "checkpoints").rmdir()   # only when no realization is unfinished
            except OSError:
                pass
    if models in ("smoluchowski", "both"):
        path = smoluchowski_path(out_dir, scene)
        computed = not path.exists()
        if computed:
            write_result(run_smoluchowski(scene, progress=progress and stderr_is_terminal()),
                         path)
        note(path, computed)
    return paths
