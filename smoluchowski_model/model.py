"""A scene's mean-field model: grid, kernel, closure and initial state, ready to solve."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from compare.physics import shear as shear_laws

from .closures import Closure, build_closure
from .grid import Grid, grid_from_scene, is_auto
from .kernels import KernelParts, kernel_parts, scene_kernel
from .lowrank import kernel_tolerance
from .operators import System, build_system

__all__ = ["MeanFieldModel", "build_model", "initial_state", "given_size", "auto_grids",
           "scaled_breakup"]


@dataclass(frozen=True, eq=False)
class MeanFieldModel:
    """Everything `solve` and `steady_state` need for one scene."""

    scene: object
    grid: Grid
    kernel: KernelParts | None
    kernel_name: str
    closure: Closure
    system: System
    n0: np.ndarray             # initial concentrations on the pivots, per l_f^3

    @property
    def total_mass(self) -> float:
        return float(np.dot(self.grid.x, self.n0))

    @property
    def box_volume(self) -> float:
        return float(self.scene.flow.L) ** 3


def initial_state(scene, grid: Grid) -> np.ndarray:
    """N0 / a0 aggregates of size a0 in the box L^3, as concentrations on the pivots."""
    p = scene.particles
    count = (p.N0 / p.a0) / scene.flow.L ** 3
    if p.a0 > grid.max_size:
        raise ValueError(f"particles.a0 = {p.a0} exceeds meanfield.max_size = {grid.max_size}")
    return grid.spread([float(p.a0)], [count])


def _kernel(scene, grid, kernel, law):
    """(KernelParts or None, name) from the kernel argument or meanfield.kernel."""
    if not scene.run.aggregation:
        return None, "none"
    if kernel is None:
        kernel = scene.meanfield.kernel
    if isinstance(kernel, str):
        if kernel == "measured":
            raise ValueError("kernel 'measured' needs the tallied matrix: pass kernel=K_ij "
                             "(an array over sizes 1..max_size)")
        return scene_kernel(kernel, scene, grid.x, law=law), kernel
    array = not (callable(kernel) or isinstance(kernel, KernelParts) or hasattr(kernel, "matrix"))
    shape = np.shape(kernel) if array else None
    if not grid.is_discrete and array and shape != (grid.K, grid.K):
        raise ValueError(f"a measured or user kernel is given per pivot: [{grid.K}, {grid.K}] "
                         f"on this sectional grid, got {list(shape)}; use meanfield.grid = "
                         f"'discrete', or give meanfield.max_size as the integer the kernel "
                         f"was made for")
    # compressed to separable factors where its rank is low (`lowrank.compress`), as
    # `integrate` does: the discrete grid's gain then takes O(r K log K)
    return kernel_parts(kernel, grid.x, tol=kernel_tolerance(scene.meanfield.rtol)), "measured"


def scaled_breakup(closure: Closure, factor: float) -> Closure:
    """The closure with the break-up rate of existing aggregates (the operator F = B
    diag(rate) - diag(rate), linear in the rate) times `factor`; the formation maps (F1)
    unchanged. meanfield.breakup_rate_factor; factor 1 returns the closure itself."""
    if factor == 1.0 or closure.operator is None:
        return closure
    info = {**closure.info, "breakup_rate_factor": factor}
    return replace(closure, operator=factor * np.asarray(closure.operator),
                   rate=None if closure.rate is None else factor * np.asarray(closure.rate),
                   info=info)


def given_size(kernel=None, closure=None) -> int | None:
    """The grid size fixed by a kernel or closure given per size (an array, `KernelParts`,
    `MeasuredClosure`), or None when both can be evaluated on any grid."""
    from .closures import MeasuredClosure

    if isinstance(closure, MeasuredClosure):
        return int(np.asarray(closure.rate).size)
    if kernel is None or isinstance(kernel, str):
        return None
    if isinstance(kernel, KernelParts):
        return int(kernel.matrix.shape[0])
    if callable(kernel) or (hasattr(kernel, "matrix") and callable(kernel.matrix)):
        return None
    return int(np.shape(kernel)[0])


def auto_grids(scene, *, kernel=None, closure=None, law=None):
    """The grids an automatic (meanfield.max_size = "auto") solve tries, first to last:
    `grid.auto_grid` from `grid.auto_max_size`, each next one reaching `grid.AUTO_GROWTH`
    times further than the last, up to `grid.max_size_cap`.
    A kernel or closure given per size fixes the grid: then that one grid only; so does
    aggregation without fragmentation (it has no steady state on any grid)."""
    from .grid import AUTO_GROWTH, auto_grid, auto_max_size, max_size_cap

    fixed = given_size(kernel, closure)
    if fixed is not None:
        yield grid_from_scene(scene, fixed)
        return
    cap = max_size_cap(scene)
    size = auto_max_size(scene, law)
    name = scene.meanfield.closure if closure is None else closure
    if not scene.run.fragmentation or (isinstance(name, str) and name == "none"):
        cap = size
    while True:
        grid = auto_grid(scene, size)
        yield grid
        if grid.max_size >= cap:
            return
        size = min(AUTO_GROWTH * grid.max_size, cap)


def build_model(scene, *, kernel=None, closure=None, grid: Grid | None = None,
                law=None, track_mean=True) -> MeanFieldModel:
    """The scene's model. kernel: a name of meanfield.KERNELS, or an array/function over
    sizes (measured); closure: a closure name or a `MeasuredClosure`; law: the law of S
    (default `compare.physics.shear.shear_law(scene)`)."""
    if grid is None:
        fixed = given_size(kernel, closure) if is_auto(scene) else None
        grid = grid_from_scene(scene, fixed)
    if law is None:
        law = shear_laws.shear_law(scene)
    parts, kname = _kernel(scene, grid, kernel, law)
    efficiency = float(scene.meanfield.collision_efficiency)
    if parts is not None and efficiency != 1.0:
        parts = parts.scaled(efficiency)
    drivers = [] if parts is None else [d for d, _ in parts.parts]
    if closure is None:
        closure = scene.meanfield.closure
    clo = build_closure(scene, grid, drivers, closure, law=law) \
        if not isinstance(closure, Closure) else closure
    clo = scaled_breakup(clo, float(scene.meanfield.breakup_rate_factor))
    maps = None if parts is None else [clo.maps.get(d) for d in drivers]
    system = build_system(grid, parts, maps=maps, fragmentation=clo.operator,
                          track_mean=track_mean)
    return MeanFieldModel(scene=scene, grid=grid, kernel=parts, kernel_name=kname,
                          closure=clo, system=system, n0=initial_state(scene, grid))

