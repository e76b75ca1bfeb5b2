"""The help texts of the `compare` command line: what each command writes, how it reuses,
and examples (the epilogs of `compare COMMAND --help`)."""

# what the command line is and its commands: the description of `compare --help`
USAGE = """\
The `compare` command line.

    compare scenes                       list the named scenes
    compare show SCENE                   every field of a scene: meaning, unit, range, equation
    compare run SCENE --model MODEL      run one model (or both) and write netCDF
    compare quick [SCENE]                both models and the agreement page (default: quick)
    compare decompose SCENE              which part of the mean field carries its error
    compare sweep NAME                   a parameter sweep on dask.distributed
    compare report NAME                  regenerate a report page (`report scene FILE`: any scene)
    compare bench                        the benchmarks
    compare calibrate [POINTS]           fit the mean field's correction factors to particles"""

SCENE_HELP = ("a named scene (`compare scenes`: paper, quick) or the path of a .toml file "
              "with any of the sections [particles] [aggregates] [flow] [run] [meanfield]; "
              "fields it leaves out take the defaults `compare show` marks")


RUN_EPILOG = """\
files written into the output folder (created if missing):
  particle_<key>_seed<S>.nc  one per realization, written as soon as it finishes
  smoluchowski_<hash>.nc     the mean-field solve
  checkpoints/               the unfinished realization (resumed by running again)
  index.csv                  every result there: scene, hash, seed, model, file,
                             alpha_inf, tau_inf, steady (rewritten atomically)
A result already in the folder is kept, not computed again; <key> leaves out [meanfield],
so a change of the mean-field options reruns only the mean field. Two runs into one folder
share it: a realization the other run is computing is waited for and read, not computed
twice. Ctrl-C stops at the end
of the current step and saves its checkpoint; the same command resumes.

examples:
  compare run quick --model both
  compare run my_scene.toml --model smoluchowski --set meanfield.closure=formation
  compare run paper --set particles.N0=20000 --realizations 2 --out /tmp/paper20k
"""

QUICK_EPILOG = """\
`compare quick` runs the embedded quick scene (minutes on 2 cores) into reports/out/quick/;
`compare quick my.toml` does the same for any scene into reports/out/<name>/. Results that
`compare run` wrote into that folder are reused, not computed again (the same as
`compare report scene`), and the first line says which ("reusing 2 realizations from
FOLDER, computing 1 realization and the mean field"); the page is report.md there, with its
figures and physics.md.
"""

DECOMPOSE_EPILOG = """\
The mean field is solved four times: the scene's kernel and closure (theory) and those
measured in the particle runs, crossed. Each cell gives alpha_inf, tau_inf and the TV
distance of the steady distribution against the particles (the reference row, with its
standard errors). The change from the theory row to the measured-kernel row is the
kernel's share of the error, to the measured-closure row the closure's share; what is
left with both measured is what no rate kernel and closure expresses.

Particle realizations that `compare run` wrote into the output folder are reused, the
missing ones run and written there. Written there: decomposition_<hash>.md (the table),
.csv and .nc (the numbers with the scene); `compare report scene` and `compare quick` put
the table on the agreement page.

examples:
  compare decompose quick
  compare decompose my_scene.toml --realizations 5 --out /tmp/mine
"""

CALIBRATE_EPILOG = """\
Each particle point (realizations pooled into a mean with its standard error) becomes a
mean-field scene: the base scene with the point's rule, zeta_threshold, gamma, N0, df, dt,
W1 and t_end; a point with a realization that has no steady state (not settled, or stopped
by runaway growth) is left out, as the study's page leaves it out. The factors start at the
base scene's values (1: no correction) and are fitted in their logarithms; their standard
errors come from the realization errors through the Jacobian. A fit solves the mean field
with its sensitivities (smoluchowski_model.sensitivity) a few times per fitted point:
seconds per solve on small scenes, longer at the paper's scale. Written: calibration.md (the
fitted values, the held-out errors before and after, every point), calibration.png
(particles, uncorrected and calibrated mean field, fitted and held-out points) and
calibration.csv.

examples:
  compare calibrate
  compare calibrate reports/paper/points.csv --holdout variant=uniform
  compare calibrate mine.csv --scene mine.toml --holdout-every 2 --out /tmp/cal
"""

SWEEP_EPILOG = """\
a field sweep (compare sweep FIELD VALUE...):
  runs --model over the values on the scene (--scene, with --set), its rule as it is, and
  writes into the output folder sweep_<field>_<key>.md (the table, rounded to the errors),
  .csv (every number), .png (alpha_inf and tau_inf against the value, particles with error
  bars of one standard error) and .nc (with the base scene). Each realization is the file
  `compare run` would write for that scene, so both commands reuse each other's results in
  one folder; an interrupted sweep run again computes only what is missing. A value the
  schema refuses stops the sweep before anything runs. Each warning of the points is said
  once, with the number of points that gave it.

the paper's sweeps (compare sweep gamma|N0|df, no values), at a scale (compare/analysis/sweep.py):
  full     the paper's own parameters (scene paper, 5 realizations): hours on 2 cores,
           meant for a cluster
  reduced  the quick scene's denser, weaker system, fewer values: about a minute per point
  tiny     a few hundred primaries for a few tau_f: checks the machinery, numbers mean nothing
  Their points are kept under OUT/points/.

Without --scheduler a local cluster with one single-threaded worker per core (or --workers)
runs the points. On a dask cluster, step by step:
  1. on the scheduler machine:  dask scheduler            (prints tcp://HOST:8786)
  2. on each worker machine, with this project installed in its Python environment
     (a clone of the same commit and `python -m pip install -e .` in it):
       NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 dask worker tcp://HOST:8786 \\
           --nworkers 16 --nthreads 1
     (one single-threaded worker per core: the points are the parallelism)
  3. choose an output folder on a filesystem every worker and this machine share (NFS or
     similar, the same path everywhere): the workers write the point files themselves
  4. here:  compare sweep gamma --scale full --scheduler tcp://HOST:8786 --out /shared/sweeps
The summary sweep_<name>_<key>.nc is written here into the same folder.

examples:
  compare sweep aggregates.gamma 4 6 8 --scene quick --realizations 2
  compare sweep dt 0.02 0.01 0.005 --scene my.toml --model smoluchowski
  compare sweep aggregates.rule large_scale uniform erosion --model both --workers 2
  compare sweep gamma --scale tiny --workers 2
"""

REPORT_EPILOG = """\
names:
  scene       the agreement page of any scene: compare report scene my.toml (reuses the
              results `compare run my.toml` wrote into the same folder)
  quick       the quick scene's page (the same as compare quick)
  physics     the shared physics of the quick scene
  paper       the paper's figures and findings (--scale reduced: about an hour; full: the
              study kept as data in reports/paper/, see `python -m reports.study`)
  fig2..fig9  one of the paper's figures at --scale
  kernels     measured collision kernels and break-up rates of the three rules against
              the mean field's (particle runs at --scale)
  benchmarks  run time against error for both models (reuses reports/out/benchmarks/)
  study       the paper's study at its own scale (same as paper --scale full)

examples:
  compare report scene my_scene.toml --set aggregates.gamma=5
  compare report paper --scale reduced --scheduler tcp://HOST:8786
"""
