"""The physics both models share, one idea per module (docs/physics.md):

`aggregates`   fractal aggregate laws: radius, Stokes number, settling, break-up threshold
               (Eqs. 7, 10-12, 17)
`fragments`    the fragment laws of one break-up and of a cascade (Eq. 19, the uniform rule)
`modes`        the synthetic flow's Fourier modes, OU amplitudes, velocity and strain
               covariances (Eqs. 20-22)
`chi`          positive chi mixtures and Ruben's series
`shear`        the law of the shear rate S and the spectrum's normalisation (Eq. 18)
`crossings`    time statistics of S: threshold crossings, correlation times

Importing any of them loads numpy and scipy only: the one Numba kernel here (a row of the
cascade table in `fragments`) compiles on first use, and the samplers the particle engine
compiles live in `particle_model.sampling`.
"""
