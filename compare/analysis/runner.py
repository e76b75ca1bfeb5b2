"""Running the models on a scene and writing their results with the scene attached.

`run_models` (the `compare run` command) writes into one folder, under the names of
`compare.base.keys`:

    particle_<key>_seed<S>.nc    one file per realization, written as soon as it finishes
    smoluchowski_<hash>.nc       the mean-field solve
    checkpoints/particle_<key>_seed<S>.ckpt   an unfinished realization (removed once done)

<key> is the content hash of the scene the realization depends on (`keys.particle_key`: the
scene without [meanfield], with its own seed), <hash> the whole scene's: a result already
in the folder is read instead of computed again, an edited scene never resumes from another
scene's checkpoint, and a change of the mean-field options reruns only the (cheap) mean
field. A realization runs through `particle_model.realization.run_realization`, the one way
the paper study runs it too (its checkpoint, runaway rule and progress).

Every failure a user can cause while running (runaway growth, a corrupt checkpoint, a full
disk or an unwritable folder, Ctrl-C) is a `RunError` with a one-line message that names
the cause and what to do; files are written atomically, so nothing is left half-written.
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from pathlib import Path
from typing import Callable

import numpy as np

from compare.analysis import folder
from compare.analysis.answers import (
    alpha_of,
    answers,  # noqa: F401  (runner.answers, as the README calls it)
    realization_answer,
)
from compare.analysis.folder import read_result, write_result
from compare.base import errors, keys
from compare.base.errors import RunError
from compare.base.io import os_message
from compare.base.memory import warn_if_short_of_memory
from compare.base.scene import MODELS, Scene, check_runnable

MIN_REALIZATIONS = 3
MODEL_SETS = {**{m: (m,) for m in MODELS}, "both": MODELS}


class MassBeyondGrid(RunError, errors.MassBeyondGrid):
    """The mean field's mass passes its grid's end."""


def realizations_needed(alphas, target: float, minimum: int = MIN_REALIZATIONS) -> int | None:
    """The first R >= minimum at which the standard error of the mean of alphas[:R] is at
    most target times that mean (None: not within the given values)."""
    a = np.asarray(alphas, float)
    for R in range(max(2, minimum), a.size + 1):
        m = a[:R].mean()
        if a[:R].std(ddof=1) / np.sqrt(R) <= target * abs(m):
            return R
    return None


# -- the output folder ------------------------------------------------------------------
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


# -- Ctrl-C at a step boundary ----------------------------------------------------------
class _StopFlag:
    requested = False


@contextlib.contextmanager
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
def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def run_realization(scene: Scene, seed: int, *, checkpoint: Path | None = None,
                    progress: bool = True, stop: _StopFlag | None = None):
    """Realization `seed` of `scene`: `particle_model.realization.run_realization` (the
    key's scene, the runaway rule, the checkpoint and the progress bar), resumed from
    `checkpoint` when it is there, checkpointed while it runs and when `stop` asks."""
    from particle_model.realization import run_realization as realization

    return realization(scene, seed, checkpoint=checkpoint, progress=progress, stop=stop)


def run_particle(scene: Scene, *, realizations: int | None = None, progress: bool = True,
                 checkpoint_dir: Path | None = None, out_dir: Path | None = None,
                 report: Callable[[Path, bool], None] | None = None) -> list:
    """One particle run per flow realization, seeds run.seed, run.seed + 1, ...

    With run.target_error > 0 the runs stop once alpha_inf over the realizations so far
    has a relative standard error at most run.target_error (`realizations_needed`; at
    least 3 runs, at most `realizations` or run.realizations): the runs made are the
    first ones of the full set, seed for seed.

    out_dir: each realization is read from `keys.particle_path` when it is there, else run and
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
            run_scene = keys.particle_scene(scene, seed)
            ckpt = None
            if checkpoint_dir is not None:
                ckpt = Path(checkpoint_dir) / keys.checkpoint_name(scene, seed)
            path = None if out_dir is None else keys.particle_path(out_dir, scene, seed)
            # another run into the same folder computing this realization: wait for its
            # file rather than compute it a second time (compare.analysis.folder)
            with (contextlib.nullcontext() if path is None
                  else _lock_of(path, f"particle realization seed {seed}")):
                if path is not None and path.exists():
                    ds = read_result(path)
                    if "alpha_inf" not in ds.attrs:   # a file written before they were kept
                        ds.attrs.update(realization_answer(ds, run_scene))
                    computed = False
                else:
                    try:
                        ds = run_realization(scene, seed, checkpoint=ckpt,
                                             progress=progress, stop=stop)
                    except errors.RunawayGrowth:
                        if ckpt is not None:   # it would only run away again
                            ckpt.unlink(missing_ok=True)
                        raise
                    ds.attrs.update(realization_answer(ds, run_scene))
                    if path is not None:
                        write_result(ds, path)
                    computed = True
            if ckpt is not None and path is not None:
                ckpt.unlink(missing_ok=True)   # its result is on disk
            if path is not None:
                folder.update_index(out_dir, [folder.index_entry(
                    path, ds, scene_name=scene.name, key=keys.particle_key(scene, seed),
                    model="particle", seed=seed)])
            if report is not None and path is not None:
                report(path, computed)
            out.append(ds)
            if target > 0:
                alphas.append(alpha_of(out[-1], scene))
                if i + 1 < n and realizations_needed(alphas, target) == i + 1:
                    if progress:
                        a = np.asarray(alphas)
                        from compare.analysis import observables as ob

                        se = a.std(ddof=1) / np.sqrt(a.size)
                        print(f"particle {scene.name}: alpha_inf "
                              f"{ob.format_estimate(a.mean(), se)} after {i + 1} of {n} "
                              f"realizations: within run.target_error = {target:g}, the "
                              f"rest skipped", flush=True)
                    break
    return out


@contextlib.contextmanager
def _lock_of(path: Path, what: str):
    """The lock of a result file for the block; says so on stderr where it waits for
    another run that holds it."""
    import sys

    lock = path.with_name(f".{path.name}.lock")
    with folder.held(lock, wait=False) as mine:
        if mine:
            yield
            return
    print(f"waiting: another run is computing {what} into {path.parent}",
          file=sys.stderr, flush=True)
    with folder.held(lock):
        yield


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
    (`smoluchowski_model.solve(progress=True)`). Warns first where it needs more memory
    than this machine has (`warn_if_short_of_memory`)."""
    import smoluchowski_model

    warn_if_short_of_memory(scene)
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


def drop_empty_checkpoints(out_dir: Path) -> None:
    """Remove out_dir/checkpoints where it is empty (no realization left unfinished)."""
    try:
        (Path(out_dir) / "checkpoints").rmdir()
    except OSError:
        pass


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
            drop_empty_checkpoints(out_dir)
    if models in ("smoluchowski", "both"):
        path, _, computed = meanfield_into(scene, out_dir, progress=progress)
        note(path, computed)
    return paths


def reuse_plan(scene: Scene, out_dir: Path, *, models: str = "both",
               realizations: int | None = None) -> str:
    """What a run of `models` into out_dir will read and what it will compute, in words:
    "reusing 2 realizations, computing 1 realization and the mean field"."""
    def count(n: int, what: str) -> str:
        return f"{n} {what}{'s' * (n != 1)}"

    reuse, compute = [], []
    if models in ("particle", "both"):
        n = realizations or scene.run.realizations
        have = sum(keys.particle_path(out_dir, scene, scene.run.seed + i).exists()
                   for i in range(n))
        if have:
            reuse.append(count(have, "realization"))
        if have < n:
            up_to = "up to " if scene.run.target_error > 0 else ""
            compute.append(up_to + count(n - have, "realization"))
    if models in ("smoluchowski", "both"):
        (reuse if keys.smoluchowski_path(out_dir, scene).exists() else compute).append(
            "the mean field")
    parts = ([f"reusing {' and '.join(reuse)} from {out_dir}"] if reuse else []) + (
        [f"computing {' and '.join(compute)}"] if compute else [])
    return ", ".join(parts)


def meanfield_into(scene: Scene, out_dir: Path, *, progress: bool = False):
    """(path, result, computed): the mean-field solve read from out_dir where it is there,
    else solved (under its lock, `compare.analysis.folder`) and written there; the folder's index
    updated. progress: the solve's progress line where stderr is a terminal."""
    path = keys.smoluchowski_path(out_dir, scene)
    with _lock_of(path, "the mean field"):
        computed = not path.exists()
        if computed:
            ds = run_smoluchowski(scene, progress=progress and stderr_is_terminal())
            write_result(ds, path)
        else:
            ds = read_result(path)
    folder.update_index(out_dir, [folder.index_entry(
        path, ds, scene_name=scene.name, key=scene.content_hash(), model="smoluchowski")])
    return path, ds, computed
