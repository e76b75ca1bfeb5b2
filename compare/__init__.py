"""The shared floor of both models and the comparison built on them.

The tree in layers, each a folder; a module imports only from its own layer or those below
it (tests/test_layers.py maps every folder to its layer and checks every import):

    compare/base/       the floor: the one parameter schema and the small utilities both
                        models stand on (`compare.base`)
    compare/physics/    the laws both models share; imports the floor's schema only
    particle_model/, smoluchowski_model/
                        the two models: each imports the two folders above, never the other
    compare/analysis/   the comparison built on the models: observables, agreement, sweeps,
                        calibration, results on disk (`compare.analysis`)
    reports/            pages and figures (`reports.benchmarks`, `reports.study`)
    compare/cli/        the command line, the only package that knows every layer

Importing `compare` (or the schema, `compare.base.scene`) compiles no engine: this package
imports nothing itself.
"""
