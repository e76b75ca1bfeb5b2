"""The mean-field integrators that diffrax provides, by name (`meanfield.solver`, one of the
schema's `compare.base.scene.SOLVERS`): `integrate` and `solve` tell them from the project's
own without importing diffrax, which only `reference`, their one caller, loads."""

DIFFRAX_SOLVERS = ("kvaerno5", "kencarp4")
