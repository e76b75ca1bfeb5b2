"""The `compare` command line.

    compare scenes                       list the named scenes
    compare show SCENE                   every field of a scene: meaning, unit, range, equation
    compare run SCENE --model MODEL      run one model (or both) and write netCDF
    compare quick [SCENE]                both models and the agreement page (default: quick)
    compare decompose SCENE              which part of the mean field carries its error
    compare sweep NAME                   a parameter sweep on dask.distributed
    compare report NAME                  regenerate a report page (`report scene FILE`: any scene)
    compare bench                        the benchmarks
    compare calibrate [POINTS]           fit the mean field's correction factors to particles

Errors in the user's input are one line on stderr and exit status 2, never a traceback; a
run that cannot go on (runaway growth, a corrupt checkpoint, a full disk, Ctrl-C) is one line
naming the cause and what to do, exit status 1 (130 for Ctrl-C). Each is a
`compare.errors.ProjectError`, told apart by its type. Any other exception is a fault of the
code: one line, exit status 70, and its traceback with `compare --debug ...`.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

from compare.errors import ProjectError, UsageError
from compare.io import OUT_ROOT, PAPER_DATA
from compare.options import (
    SET_HELP,
    Parser,
    add_cluster,
    add_out,
    add_quiet,
    add_realizations,
    add_set,
    positive_float,
    positive_int,
)
from compare.scene import CALIBRATED, THEORETICAL_CLOSURES, load_scene, scene_names
from compare.scene import MODELS as SCENE_MODELS

MODELS = (*SCENE_MODELS, "both")
SCALES = ("full", "reduced", "tiny")
# the fields that set a run's cost: a scene file that leaves them out is told so
COST_FIELDS = ("particles.N0", "run.t_end", "run.dt", "run.realizations")

SCENE_HELP = ("a named scene (`compare scenes`: paper, quick) or the path of a .toml file "
              "with any of the sections [particles] [aggregates] [flow] [run] [meanfield]; "
              "fields it leaves out take the defaults `compare show` marks")


def _cluster_errors(args, run):
    """run(), with a scheduler that cannot be reached said so in one line."""
    from compare.runner import RunError

    try:
        return run()
    except OSError as exc:
        if getattr(args, "scheduler", None) and ("connect" in str(exc).lower()
                                                  or isinstance(exc, TimeoutError)):
            raise RunError(f"cannot reach the dask scheduler at {args.scheduler} "
                           f"({_one_line(exc)}): start it there with `dask scheduler` and "
                           f"its workers with `dask worker` (compare sweep --help), or leave "
                           f"out --scheduler to run on this machine") from None
        raise


def _cmd_scenes(args) -> int:
    for name in scene_names():
        scene = load_scene(name)
        p, g = scene.particles, scene.aggregates
        print(f"{name:<14} N0={p.N0:<8} df={g.df:<5} gamma={g.gamma:<6} rule={g.rule:<12} "
              f"dt={scene.run.dt} t_end={scene.run.t_end}")
    return 0


def _cmd_show(args) -> int:
    from compare import fields

    scene = _scene_with_overrides(args)
    source = fields.scene_file(args.scene)
    print(fields.describe(scene, given=fields.given_fields(args.scene),
                          changed=set(_parse_overrides(args.set or [])),
                          source=str(source) if source else None))
    return 0


def _parse_overrides(pairs: list[str]) -> dict:
    """`section.field=value` strings, values parsed as TOML scalars."""
    import tomllib

    changes = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"--set {pair!r} is not of the form section.field=value")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # a bare word: a string choice such as rule=erosion
        changes[key.strip()] = value
    return changes


def _scene_with_overrides(args):
    scene = load_scene(args.scene)
    if getattr(args, "set", None):
        scene = scene.updated(_parse_overrides(args.set))
    return scene


def note_defaults(args) -> None:
    """Say which cost-setting fields a user's scene file leaves at their defaults."""
    from compare import fields

    if args.scene in scene_names():
        return
    given = fields.given_fields(args.scene)
    if given is None:
        return
    changed = set(_parse_overrides(args.set or []))
    left = [f for f in COST_FIELDS if f not in given and f not in changed]
    if left:
        scene = _scene_with_overrides(args)
        values = ", ".join(f"{f} = {getattr(getattr(scene, f.split('.')[0]), f.split('.')[1])!r}"
                           for f in left)
        print(f"note: {args.scene} does not set {values}: the defaults (`compare show "
              f"{args.scene}` marks every default)", flush=True)


def _cmd_run(args) -> int:
    from compare import runner

    scene = _scene_with_overrides(args)
    out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name
    note_defaults(args)

    def report(path: Path, computed: bool):
        print(f"wrote {path}" if computed else f"kept {path} (computed before)", flush=True)

    runner.run_models(scene, models=args.model, out_dir=out_dir,
                      realizations=args.realizations, progress=not args.quiet, report=report)
    return 0


def _command(name: str, args, out_dir: Path) -> str:
    """The command line that regenerates a page (for its provenance)."""
    sets = "".join(f" --set {pair}" for pair in args.set or [])
    return f"compare {name} {args.scene}{sets} --out {out_dir}"


def _cmd_quick(args) -> int:
    from reports.scene_page import scene_report

    scene = _scene_with_overrides(args)
    note_defaults(args)
    out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name
    page = scene_report(scene, out_dir, progress=not args.quiet,
                        realizations=args.realizations, command=_command("quick", args, out_dir))
    print(f"wrote {page}")
    return 0


def _cmd_decompose(args) -> int:
    from compare import runner
    from compare.decompose import decompose
    from compare.scene import check_runnable

    scene = _scene_with_overrides(args)
    note_defaults(args)
    check_runnable(scene)
    out_dir = runner.prepare_folder(Path(args.out) if args.out else OUT_ROOT / scene.name)

    def report(path: Path, computed: bool):
        print(f"wrote {path}" if computed else f"kept {path} (computed before)", flush=True)

    runs = runner.run_particle(scene, realizations=args.realizations,
                               progress=not args.quiet, out_dir=out_dir, report=report)
    try:
        (out_dir / "checkpoints").rmdir()
    except OSError:
        pass

    def step(kernel, closure, previous):
        if not args.quiet and kernel is not None:
            print(f"mean field: kernel {kernel}, closure {closure}", file=sys.stderr,
                  flush=True)

    result = decompose(scene, runs, case_timeout=args.case_timeout, progress=step)
    sets = "".join(f" --set {pair}" for pair in args.set or [])
    command = (f"compare decompose {args.scene}{sets} --out {out_dir}"
               + (f" --realizations {args.realizations}" if args.realizations else ""))
    try:
        paths = result.write(out_dir, command=command)
    except OSError as exc:
        raise runner.RunError(runner.os_message(exc, f"writing into {out_dir}")) from None
    print(result.table())
    for path in paths.values():
        print(f"wrote {path}")
    return 0


def _cmd_calibrate(args) -> int:
    from compare import calibrate as cal

    base = _scene_with_overrides(args)
    study = args.study or ("full" if Path(args.points).resolve()
                           == (PAPER_DATA / "points.csv").resolve() else "none")
    keys = None
    if study != "none":
        from reports.study.definition import get_study

        keys = {r.key for r in get_study(study).rows(models=("particle",))}
    points = cal.read_points(args.points, keys=keys)
    observations = points.observations
    every = args.holdout_every if (args.holdout_every or args.holdout) else 3
    held = cal.holdout_mask(observations, every=every, where=args.holdout)
    result = cal.calibrate(observations, base, parameters=_names(args.parameters),
                           targets=_names(args.targets), closure=args.closure,
                           held_out=held, left_out=points.left_out,
                           progress=None if args.quiet else cal.print_progress())
    out_dir = Path(args.out) if args.out else OUT_ROOT / "calibration"
    sets = "".join(f" --set {pair}" for pair in args.set or [])
    rule = f" --holdout {args.holdout}" if args.holdout else f" --holdout-every {every}"
    command = (f"compare calibrate {args.points} --scene {args.scene} --study {study}"
               f"{sets}{rule}"
               + (f" --closure {args.closure}" if args.closure else "")
               + f" --out {out_dir}")
    paths = result.write(out_dir, command=command)
    print(result.table())
    for path in paths.values():
        print(f"wrote {path}")
    return 0


def _names(text: str) -> tuple:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _cmd_sweep(args) -> int:
    from compare import sweep

    # the workers write the point files themselves: an absolute path, so that a worker on
    # another machine (started in another folder) writes where this process reads
    root = (Path(args.out) if args.out else sweep.DEFAULT_ROOT).resolve()
    result = _cluster_errors(args, lambda: sweep.run_sweep(
        args.name, scheduler=args.scheduler, workers=args.workers, out_dir=root,
        progress=not args.quiet, scale=args.scale))
    print(f"wrote {result}")
    return 0


def _cmd_report(args) -> int:
    if args.name == "quick" and not args.scene:
        args.name, args.scene = "scene", "quick"    # the same page as `compare quick`
    if args.name == "scene":
        if not args.scene:
            raise UsageError("compare report scene needs a scene: compare report scene "
                             "my.toml (a path or a named scene)")
        from reports.scene_page import scene_report

        scene = _scene_with_overrides(args)
        note_defaults(args)
        out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name
        page = scene_report(scene, out_dir, progress=not args.quiet,
                            command=_command("report scene", args, out_dir))
        print(f"wrote {page}")
        return 0
    if args.scene or args.set:
        raise UsageError(f"compare report {args.name} takes no scene: only `compare report "
                         f"scene SCENE` does")
    from reports import registry

    page = _cluster_errors(args, lambda: registry.run_report(
        args.name, out_dir=Path(args.out) if args.out else None, scheduler=args.scheduler,
        scale=args.scale))
    print(f"wrote {page}")
    return 0


def _cmd_bench(args) -> int:
    from reports.benchmarks import run_all

    run_all(only=args.only)
    return 0


RUN_EPILOG = """\
files written into the output folder (created if missing):
  particle_<key>_seed<S>.nc  one per realization, written as soon as it finishes
  smoluchowski_<hash>.nc     the mean-field solve
  checkpoints/               the unfinished realization (resumed by running again)
A result already in the folder is kept, not computed again; <key> leaves out [meanfield],
so a change of the mean-field options reruns only the mean field. Ctrl-C stops at the end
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
`compare report scene`); the page is report.md there, with its figures and physics.md.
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
scales (compare/sweep.py):
  full     the paper's own parameters (scene paper, 5 realizations): hours on 2 cores,
           meant for a cluster
  reduced  the quick scene's denser, weaker system, fewer values: about a minute per point
  tiny     a few hundred primaries for a few tau_f: checks the machinery, numbers mean nothing

Every point (scene, model, seed) is its own netCDF file under OUT/points/, named by the
scene's content hash and written atomically: an interrupted sweep run again computes only
the missing points. Without --scheduler a local cluster with one single-threaded worker
per core (or --workers) runs them.

on a dask cluster, step by step:
  1. on the scheduler machine:  dask scheduler            (prints tcp://HOST:8786)
  2. on each worker machine, with this project installed in its Python environment
     (a clone of the same commit and `python -m pip install -e .` in it):
       NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 dask worker tcp://HOST:8786 \\
           --nworkers 16 --nthreads 1
     (one single-threaded worker per core: the points are the parallelism)
  3. choose an output folder on a filesystem every worker and this machine share (NFS or
     similar, the same path everywhere): the workers write the point files themselves
  4. here:  compare sweep gamma --scale full --scheduler tcp://HOST:8786 --out /shared/sweeps
The summary sweep_<name>_<hash>.nc is written here into the same folder.

examples:
  compare sweep gamma --scale tiny --workers 2
  compare sweep df --scale reduced --out /tmp/sweeps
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


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = Parser(prog="compare", description=__doc__.split("\n\n")[0] + "\n\n"
                     + __doc__.split("\n\n")[1], formatter_class=fmt)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error (default: one line)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)

    p = sub.add_parser("scenes", help="list the named scenes",
                       description="List the named scenes (compare/scenes/*.toml) with their "
                                   "main fields.")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser(
        "show", help="every field of a scene: meaning, unit, allowed values, equation",
        description="Print every field of a scene: its value, meaning, unit, allowed values "
                    "or range and where it enters the model (equation numbers of the paper). "
                    "Fields a scene file leaves out are marked as defaults.",
        epilog="examples:\n  compare show paper\n  compare show my.toml --set "
               "aggregates.gamma=9", formatter_class=fmt)
    p.add_argument("scene", help=SCENE_HELP)
    add_set(p)
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("run", help="run a model on a scene and write netCDF",
                       description="Run the particle model, the mean field or both on a "
                                   "scene and write their results as netCDF.",
                       epilog=RUN_EPILOG, formatter_class=fmt)
    p.add_argument("scene", help=SCENE_HELP)
    p.add_argument("--model", choices=MODELS, default="both",
                   help="particle (the simulation), smoluchowski (the mean field) or both "
                        "(default: both)")
    add_set(p)
    add_realizations(p, "particle realizations, seeds run.seed .. run.seed + R - 1 "
                        "(default: run.realizations of the scene; with run.target_error "
                        "fewer may run)")
    add_out(p, "output folder, created if missing (default: reports/out/<scene "
               "name> under the current folder)")
    add_quiet(p, "no progress bars, and no progress line (time reached, steps, mass "
                 "on the grid) while a mean-field solve runs longer than a second "
                 "(default: shown; the line on a terminal only)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("quick", help="both models and the agreement page for a scene "
                                     "(default: the quick scene)",
                       description="Both models on a scene, the agreement table and the "
                                   "figures, in minutes for the embedded quick scene.",
                       epilog=QUICK_EPILOG, formatter_class=fmt)
    p.add_argument("scene", nargs="?", default="quick",
                   help="a named scene or a .toml file (default: quick)")
    add_set(p)
    add_realizations(p, "particle realizations (default: run.realizations of the scene)")
    add_out(p, "output folder (default: reports/out/quick, or reports/out/<scene "
               "name> for another scene)")
    add_quiet(p, "no progress bars (default: shown)")
    p.set_defaults(func=_cmd_quick)

    p = sub.add_parser("decompose", help="which part of the mean field carries its error "
                                         "(kernel x closure, theory x measured)",
                       description="The 2 x 2 table aggregation kernel {theory, measured} x "
                                   "break-up closure {theory, measured} of a scene against "
                                   "its particle runs.",
                       epilog=DECOMPOSE_EPILOG, formatter_class=fmt)
    p.add_argument("scene", help=SCENE_HELP)
    add_set(p)
    add_realizations(p, "particle realizations, seeds run.seed .. run.seed + R - 1 "
                        "(default: run.realizations of the scene)")
    add_out(p, "output folder, where `compare run` wrote the particle results "
               "(default: reports/out/<scene name>)")
    p.add_argument("--case-timeout", type=positive_float, default=300.0, metavar="S",
                   help="stop a mean-field solve after S seconds of wall time; its cell then "
                        "says so (default: 300)")
    add_quiet(p, "no progress (default: shown)")
    p.set_defaults(func=_cmd_decompose)

    p = sub.add_parser("sweep", help="a parameter sweep (dask.distributed)",
                       description="One of the paper's sweeps (gamma: Figs. 4-5, N0: Figs. "
                                   "6-7, df: Figs. 8-9) for the three fragmentation rules "
                                   "with both models, on dask.distributed.",
                       epilog=SWEEP_EPILOG, formatter_class=fmt)
    p.add_argument("name", help="the swept field: gamma, N0 or df")
    p.add_argument("--scale", choices=SCALES, default="full",
                   help="full, reduced or tiny (default: full, the paper's own parameters: "
                        "hours; try --scale tiny first)")
    add_cluster(p, scheduler_help="address of a running dask scheduler, e.g. tcp://HOST:8786 "
                                  "(default: a local cluster on this machine; see the steps "
                                  "below)",
                workers_help="workers of the local cluster (default: one per core; ignored "
                             "with --scheduler)")
    add_out(p, "result folder: points in FOLDER/points/, the summary in FOLDER "
               "(default: reports/out/cache)")
    add_quiet(p, "no progress bar (default: shown)")
    p.set_defaults(func=_cmd_sweep)

    from reports.registry import REPORTS

    p = sub.add_parser("report", help="regenerate a report page",
                       description="Regenerate a report page (Markdown and figures).",
                       epilog=REPORT_EPILOG, formatter_class=fmt)
    p.add_argument("name", choices=["scene", *REPORTS], metavar="NAME",
                   help="scene, " + ", ".join(REPORTS) + " (see below)")
    p.add_argument("scene", nargs="?", default=None,
                   help="for `report scene` only, and needed there (no default): a named scene "
                        "or a .toml file")
    add_set(p, "for `report scene` only: " + SET_HELP)
    p.add_argument("--scale", choices=SCALES, default="reduced",
                   help="full, reduced or tiny, for paper, fig2..fig9 and kernels (default: "
                        "reduced)")
    add_out(p, "output folder (default: reports/out/<name>_<scale>, reports/out/"
               "<name>, or reports/out/<scene name> for `report scene`)")
    add_cluster(p, scheduler_help="a running dask scheduler for the points of paper and "
                                  "fig2..fig9 (default: a local cluster; see `compare sweep "
                                  "--help`)")
    add_quiet(p, "for `report scene` only: no progress bars (default: shown)")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("calibrate", help="fit the mean field's correction factors to "
                                         "particle runs, with held-out points",
                       description="Fit meanfield.collision_efficiency and "
                                   "meanfield.breakup_rate_factor (mean field only) to the "
                                   "particle alpha_inf and tau_inf of a points table by "
                                   "least squares with exact gradients, and compare the "
                                   "calibrated mean field with the particles on held-out "
                                   "points.", epilog=CALIBRATE_EPILOG, formatter_class=fmt)
    p.add_argument("points", nargs="?", default=str(PAPER_DATA / "points.csv"),
                   help="points table with particle rows (default: reports/paper/points.csv, "
                        "the paper study's; read only)")
    p.add_argument("--scene", default="paper",
                   help="base scene the points' fields are set on (default: paper)")
    p.add_argument("--study", default=None, metavar="NAME",
                   help="read only the particle rows that this study's plan has (its points "
                        "at their current t_end; the studies of reports/study/definition.py), "
                        "or every row: none (default: full for reports/paper/points.csv, "
                        "else none)")
    add_set(p)
    p.add_argument("--closure", default=None, choices=[c for c in THEORETICAL_CLOSURES],
                   help="mean-field closure (default: the scene's meanfield.closure)")
    p.add_argument("--parameters", default=",".join(CALIBRATED),
                   metavar="FIELD,FIELD",
                   help="comma-separated fields to fit (default: "
                        + ",".join(CALIBRATED) + ")")
    p.add_argument("--targets", default="alpha_inf,tau_inf", metavar="NAME,NAME",
                   help="particle results to fit, alpha_inf and/or tau_inf (default: "
                        "alpha_inf,tau_inf)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--holdout-every", type=positive_int, default=None, metavar="K",
                       help="hold out every K-th point (K >= 2) (default: 3 when neither "
                            "option is given)")
    group.add_argument("--holdout", default=None, metavar="COLUMN=VALUE",
                       help="hold out the points with this column value, e.g. "
                            "variant=uniform or gamma=4 (default: every 3rd point)")
    add_out(p, "output folder for calibration.md, .png and .csv (default: "
               "reports/out/calibration)")
    add_quiet(p, "no line per mean-field solve (default: shown)")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("bench", help="run the speed benchmarks",
                       description="Run the speed benchmarks (reports/benchmarks/).")
    p.add_argument("--only", choices=["particle", "smoluchowski"], default=None,
                   help="one model's benchmarks only (default: both)")
    p.set_defaults(func=_cmd_bench)
    return parser


def show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line each: no source line, no path of the installed package."""
    text = " ".join(str(message).split())
    print(f"compare: warning: {text}", file=sys.stderr if file is None else file, flush=True)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def configure(args) -> None:
    """The process settings this entry point makes, before any work: how idle OpenMP threads
    wait, and for commands that solve the mean field its (bounded) compilation cache."""
    from compare.threads import set_wait_policy

    set_wait_policy()
    if args.command not in ("scenes", "show") and getattr(args, "model", "") != "particle":
        from smoluchowski_model.cache import enable_compilation_cache

        enable_compilation_cache()


def main(argv: list[str] | None = None) -> int:
    from compare.runner import os_message

    parser = build_parser()
    args = parser.parse_args(argv)
    configure(args)
    shown = warnings.showwarning
    warnings.showwarning = show_warning
    try:
        code = args.func(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # the reader went away (`compare show paper | head -1`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except FileNotFoundError as exc:
        print(f"compare: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except ProjectError as exc:        # UsageError 2, RunError and the others 1, Ctrl-C 130
        print(f"compare: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        print(f"compare: error: {os_message(exc, f'running compare {args.command}')}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("compare: interrupted: results finished so far are kept; run the same command "
              "again to go on", file=sys.stderr)
        return 130
    except Exception as exc:           # a fault of the code: its traceback with --debug
        if args.debug:
            raise
        print(f"compare: internal error: {type(exc).__name__}: {_one_line(exc)} (run again "
              f"with --debug for the traceback)", file=sys.stderr)
        return 70
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
