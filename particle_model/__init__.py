"""Particle model of aggregation and fragmentation of fractal aggregates in a synthetic
turbulent flow (Zahnow, Maerz, Feudel, Physica D 2011, Sec. 2; docs/physics.md and
docs/numerics.md#the-particle-step).

    >>> from compare.base.scene import load_scene
    >>> import particle_model
    >>> ds = particle_model.run(load_scene("quick"), seed=0)      # doctest: +SKIP

Modules: `flow` (synthetic flow at the aggregates), `motion` (exact inertial update),
`cells` (column cells and the candidate-pair list), `neighbours` (when the list is valid),
`contact` (when two straight lines touch), `columns` (the search around one slot and its
cache), `collide` (the step's contact search), `merge` (merging the contacts in time order),
`brute_force` (the search's reference), `fragment` (shear break-up), `initial` (the initial
state), `time_grid`, `engine` (state, step, loop), `tallies`, `output` (Dataset),
`checkpoint`, `realization` (`run`: checkpoint, resume, runaway growth, progress;
`run_realization`: a realization as kept under its key, `compare.base.keys`), `api` (`run`).
Importing the package compiles nothing; kernels compile (or load from the on-disk cache) on
first use.
"""

from __future__ import annotations

__all__ = ["run", "Simulation", "Skips", "StepTooLong", "CheckpointError"]


def run(scene, **options):
    """Run the particle model on a scene; see `particle_model.realization.run`."""
    from .realization import run as _run

    return _run(scene, **options)


def __getattr__(name):
    if name in ("Simulation", "Skips", "StepTooLong"):
        from . import engine

        return getattr(engine, name)
    if name == "CheckpointError":
        from .checkpoint import CheckpointError

        return CheckpointError
    raise AttributeError(f"module 'particle_model' has no attribute {name!r}")
