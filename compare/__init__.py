"""The shared floor of both models and the comparison built on them.

The tree in layers; a module imports only from its own layer or those below it
(tests/test_layers.py checks every import):

    floor        `scene` (the one parameter schema), `field_rules` (a field's rule and the
                 check of one value), `memory` (whether a run fits this machine's memory),
                 `errors`, `io` (atomic result files),
                 `jit` (Numba flags), `threads` (one thread per process), `options` (the
                 shared command-line options), `fields` (what each scene field means),
                 `names` (the Dataset vocabulary of both models' results) and
                 `compare.physics` (the laws both models share)
    models       `particle_model`, `smoluchowski_model`: each imports the floor only, never
                 the other
    comparison   `observables` (alpha_inf, tau_inf, distributions of either model),
                 `agreement` (statistical tests), `comparison` (one scene through both),
                 `measure` (kernels measured from particle tallies), `measured_meanfield`
                 (the mean field fed them), `decompose` (kernel x closure), `calibrate`,
                 `sweep`, `runner` (results on disk, resumable)
    reports      `reports` (pages and figures; `reports.benchmarks`)
    command line `compare.cli`, the only module that knows every layer
"""
