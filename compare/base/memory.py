"""Whether a run fits this machine's memory: an estimate from the scene and a warning where
it does not. A scene's validity never depends on the machine (`compare.base.scene.check_runnable`);
this is said at run time, by the runner, on the machine that runs it."""

from __future__ import annotations

import os
import warnings

from compare.base.scene import Scene

__all__ = ["DISCRETE_MATRICES", "MemoryShortWarning", "meanfield_memory", "physical_memory",
           "warn_if_short_of_memory"]

# dense size x size matrices the mean-field solver holds on a discrete grid (kernel,
# fragmentation, formation map, Jacobian and its LU factors, work space): about
DISCRETE_MATRICES = 8


class MemoryShortWarning(RuntimeWarning):
    """A run is estimated to need more memory than the machine has."""


def meanfield_memory(scene: Scene) -> float:
    """Bytes of the dense size x size matrices of the scene's mean-field solve: on a
    discrete grid of a given meanfield.max_size; 0 where the grid is sectional or its size
    is the model's choice ("auto")."""
    mf = scene.meanfield
    if mf.grid != "discrete" or mf.max_size == "auto":
        return 0.0
    return DISCRETE_MATRICES * 8.0 * float(mf.max_size) ** 2


def physical_memory() -> float | None:
    """This machine's memory in bytes, where the system says."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def warn_if_short_of_memory(scene: Scene) -> None:
    """A MemoryShortWarning where the scene's mean-field solve needs more memory than this
    machine has (the scene stays valid: another machine may run it)."""
    need, have = meanfield_memory(scene), physical_memory()
    if have and need > have:
        mf = scene.meanfield
        warnings.warn(f"meanfield.grid = 'discrete' with meanfield.max_size = {mf.max_size} "
                      f"needs about {need / 2**30:.0f} GiB of {mf.max_size} x {mf.max_size} "
                      f"matrices, more than this machine's {have / 2**30:.0f} GiB: the solve "
                      f"may fail or swap (meanfield.grid = 'sectional' or a smaller "
                      f"meanfield.max_size fits)", MemoryShortWarning, stacklevel=3)
