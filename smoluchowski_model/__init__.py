"""Mean-field (Smoluchowski) model of aggregation and fragmentation (MODEL.md section 8).

    >>> import smoluchowski_model as sm
    >>> ds = sm.solve(load_scene("quick"))            # doctest: +SKIP
    >>> ds.attrs["alpha_inf"], ds.attrs["tau_inf"]    # doctest: +SKIP

float64 throughout: importing this package enables JAX's 64-bit mode.
"""

import jax

jax.config.update("jax_enable_x64", True)
