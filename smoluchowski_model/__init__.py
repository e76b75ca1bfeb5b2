"""Mean-field (Smoluchowski) model of aggregation and fragmentation (docs/meanfield.md).

    >>> import smoluchowski_model as sm
    >>> ds = sm.solve(load_scene("quick"))            # doctest: +SKIP
    >>> ds.attrs["alpha_inf"], ds.attrs["tau_inf"]    # doctest: +SKIP
    >>> sm.sensitivity(load_scene("quick"), ["aggregates.gamma"])   # doctest: +SKIP

float64 throughout: importing this package enables JAX's 64-bit mode, the one setting it
makes at import. It stays there because the solver's answers depend on it (mass books
closed to 1e-12, rtol down to 1e-11: float32 holds 7 digits), JAX's switch is process-wide
and must be on before the first array is made, and a switch made later, inside `solve`,
would change the type of arrays its caller already holds. The persistent compilation cache
is not switched on here: the entry points do that (`enable_compilation_cache`, bounded;
in ~/.cache/aggfrag-compare/jax, or $AGGFRAG_CACHE_DIR, see `cache`), and a library user
calls it once to have a new process load the compiled solver.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .cache import enable_compilation_cache  # noqa: E402
from .closures import CLOSURES, MeasuredClosure  # noqa: E402
from .grid import Grid, discrete_grid, grid_from_scene, sectional_grid  # noqa: E402
from .integrate import GridOverflowError, SolverError, integrate  # noqa: E402
from .kernels import AdditiveKernel, ConstantKernel, ProductKernel  # noqa: E402
from .model import build_model  # noqa: E402
from .sensitivity import SENSITIVITY_FIELDS, sensitivity  # noqa: E402
from .solve import solve  # noqa: E402
from .steady import steady_state  # noqa: E402

__all__ = [
    "enable_compilation_cache",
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
