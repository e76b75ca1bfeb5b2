"""Where a result lives: the one key of a particle realization and the names built on it.

A particle realization depends on the scene's physics and numerics and on its own seed,
not on the mean-field options, on how many realizations run or on the first seed. Its key
is the content hash of `particle_scene(scene, seed)`: the scene with `KEY_MEANFIELD` in
place of its [meanfield] and run.seed = seed (realizations 1, target_error 0). Every
caller names a realization through it:

    particle_<key>_seed<S>         `particle_name`: the study's row key
    particle_<key>_seed<S>.nc      `particle_file_name`: the result file of `compare run`,
                                   `compare sweep` and `report scene`
    particle_<key>_seed<S>.ckpt    `checkpoint_name`: its unfinished run
    smoluchowski_<hash>.nc         `smoluchowski_file_name`: the mean-field solve, <hash>
                                   the whole scene's

so a realization computed by one of them is found by the others.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from compare.base.scene import MeanField, Scene

__all__ = ["KEY_MEANFIELD", "particle_scene", "particle_key", "particle_name",
           "particle_file_name", "checkpoint_name", "smoluchowski_file_name",
           "particle_path", "checkpoint_path", "smoluchowski_path"]

# the mean-field options every particle realization's scene carries in place of the scene's
# own (a particle run does not depend on them): the schema's defaults when particle keys
# were introduced, written out so that a later change of the defaults keeps every key, and
# the files already on disk are still found
KEY_MEANFIELD = MeanField(kernel="shear", closure="formation", grid="discrete")


def particle_scene(scene: Scene, seed: int) -> Scene:
    """The scene one particle realization depends on: without the mean-field options
    (`KEY_MEANFIELD` in their place), with its own seed as run.seed (one realization;
    target_error only decides how many run)."""
    run = dataclasses.replace(scene.run, seed=int(seed), realizations=1, target_error=0.0)
    return dataclasses.replace(scene, meanfield=KEY_MEANFIELD, run=run)


def particle_key(scene: Scene, seed: int) -> str:
    """The content hash of realization `seed` of `scene` (`particle_scene`)."""
    return particle_scene(scene, seed).content_hash()


def particle_name(scene: Scene, seed: int) -> str:
    """particle_<key>_seed<S>: the name of realization `seed`, its files' stem."""
    return f"particle_{particle_key(scene, seed)}_seed{int(seed)}"


def particle_file_name(scene: Scene, seed: int) -> str:
    return f"{particle_name(scene, seed)}.nc"


def checkpoint_name(scene: Scene, seed: int) -> str:
    return f"{particle_name(scene, seed)}.ckpt"


def smoluchowski_file_name(scene: Scene) -> str:
    return f"smoluchowski_{scene.content_hash()}.nc"


def particle_path(out_dir: Path, scene: Scene, seed: int) -> Path:
    return Path(out_dir) / particle_file_name(scene, seed)


def checkpoint_path(out_dir: Path, scene: Scene, seed: int) -> Path:
    """The checkpoint of an unfinished realization in an output folder (its checkpoints/)."""
    return Path(out_dir) / "checkpoints" / checkpoint_name(scene, seed)


def smoluchowski_path(out_dir: Path, scene: Scene) -> Path:
    return Path(out_dir) / smoluchowski_file_name(scene)
