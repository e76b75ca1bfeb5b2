"""Mean-field (Smoluchowski) model of aggregation and fragmentation (docs/meanfield.md).

    >>> import smoluchowski_model as sm
    >>> ds = sm.solve(load_scene("quick"))            # doctest: +SKIP
    >>> ds.attrs["alpha_inf"], ds.attrs["tau_inf"]    # doctest: +SKIP
    >>> sm.sensitivity(load_scene("quick"), ["aggregates.gamma"])   # doctest: +SKIP

float64 throughout: importing this package enables JAX's 64-bit mode. It also switches on
JAX's persistent compilation cache (in ~/.cache/aggfrag-compare/jax, or $AGGFRAG_CACHE_DIR;
"off" switches it off, see `cache`), so a new process loads the compiled solver.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

from .closures import CLOSURES, MeasuredClosure  # noqa: E402
from .grid import Grid, discrete_grid, grid_from_scene, sectional_grid  # noqa: E402
from .integrate import GridOverflowError, SolverError, integrate  # noqa: E402
from .kernels import AdditiveKernel, ConstantKernel, ProductKernel  # noqa: E402
from .model import build_model  # noqa: E402
from .sensitivity import SENSITIVITY_FIELDS, sensitivity  # noqa: E402
from .solve import solve  # noqa: E402
from .steady import steady_state  # noqa: E402

__all__ = [
    "integrate",
    "solve",
    "steady_state",
    "sensitivity",
    "SENSITIVITY_FIELDS",
    "build_model",
    "MeasuredClosure",
    "CLOSURES",
    "Grid",
    "discrete_grid",
    "sectional_grid",
    "grid_from_scene",
    "ConstantKernel",
    "AdditiveKernel",
    "ProductKernel",
    "GridOverflowError",
    "SolverError",
]
