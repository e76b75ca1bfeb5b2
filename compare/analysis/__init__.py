"""The comparison built on the two models; it may import the floor, the physics and both
models, never the reports or the command line.

`observables`         alpha_inf, tau_inf, the steady window, distributions of either model
`agreement`           where the two models agree, as statistical tests
`comparison`          one scene through both models
`answers`             a run's alpha_inf and tau_inf per realization and per model
`measure`             kernels and break-up measured from particle tallies
`measured_closure`    the closure built from those tallies
`measured_meanfield`  the mean field fed them
`decompose`           which part of the mean field (kernel x closure) carries its error
`calibrate`, `calibration_solves`
                      the mean field's correction factors fitted to particle answers
`sweep`, `sweep_table`, `cluster`
                      parameter sweeps, their table, many calls at once (dask)
`runner`, `folder`    results on disk, resumable, shared by several runs
`places`              where the project writes and reads in its repository
"""
