"""The argument parser of the `compare` command line: one subcommand per handler of
`compare.cli.commands`, its help texts from `compare.cli.texts`."""

from __future__ import annotations

import argparse

from compare.analysis.places import PAPER_DATA
from compare.base.options import (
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
from compare.base.scene import CALIBRATED, THEORETICAL_CLOSURES
from compare.base.scene import MODELS as SCENE_MODELS
from compare.cli import commands as cmd
from compare.cli.texts import (
    CALIBRATE_EPILOG,
    DECOMPOSE_EPILOG,
    QUICK_EPILOG,
    REPORT_EPILOG,
    RUN_EPILOG,
    SCENE_HELP,
    SWEEP_EPILOG,
    USAGE,
)

MODELS = (*SCENE_MODELS, "both")
SCALES = ("full", "reduced", "tiny")


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = Parser(prog="compare", description=USAGE, formatter_class=fmt)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error (default: one line)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)

    p = sub.add_parser("scenes", help="list the named scenes",
                       description="List the named scenes (compare/scenes/*.toml) with their "
                                   "main fields.")
    p.set_defaults(func=cmd.cmd_scenes)

    p = sub.add_parser(
        "show", help="every field of a scene: meaning, unit, allowed values, equation",
        description="Print every field of a scene: its value, meaning, unit, allowed values "
                    "or range and where it enters the model (equation numbers of the paper). "
                    "Fields a scene file leaves out are marked as defaults.",
        epilog="examples:\n  compare show paper\n  compare show my.toml --set "
               "aggregates.gamma=9\n  compare show quick --toml --set aggregates.rule=erosion "
               "> mine.toml", formatter_class=fmt)
    p.add_argument("scene", help=SCENE_HELP)
    add_set(p)
    p.add_argument("--toml", action="store_true",
                   help="print the scene as an editable TOML file instead, each field's "
                        "meaning, unit and allowed values as comments (compare show paper "
                        "--toml > mine.toml; it loads back to the same scene) (default: the "
                        "readable listing)")
    p.set_defaults(func=cmd.cmd_show)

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
    p.set_defaults(func=cmd.cmd_run)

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
    p.set_defaults(func=cmd.cmd_quick)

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
    p.set_defaults(func=cmd.cmd_decompose)

    p = sub.add_parser("sweep", help="a sweep of any scene field, or one of the paper's",
                       description="Run one model or both over the values of any scene "
                                   "field (compare sweep FIELD VALUE...), or one of the "
                                   "paper's sweeps (gamma: Figs. 4-5, N0: Figs. 6-7, df: "
                                   "Figs. 8-9; no values) for the three fragmentation rules; "
                                   "a table and a figure with error bars come out.",
                       epilog=SWEEP_EPILOG, formatter_class=fmt)
    p.add_argument("field", help="the swept field: section.field (aggregates.gamma), a "
                                 "field name one section alone has (dt), or gamma, N0, df")
    p.add_argument("values", nargs="*", metavar="VALUE",
                   help="its values, as TOML scalars or bare words (e.g. 4 6 8, or "
                        "large_scale erosion); none: the paper's sweep of gamma, N0 or df")
    p.add_argument("--scene", default=None,
                   help="the base scene of a field sweep: a named scene or a .toml file "
                        "(default: quick)")
    add_set(p)
    p.add_argument("--model", choices=MODELS, default="both",
                   help="particle, smoluchowski or both (default: both)")
    add_realizations(p, "particle realizations per value (default: run.realizations of "
                        "the scene)")
    p.add_argument("--scale", choices=SCALES, default=None,
                   help="of a paper sweep: full, reduced or tiny (default: full, the "
                        "paper's own parameters: hours; try --scale tiny first)")
    add_cluster(p, scheduler_help="address of a running dask scheduler, e.g. tcp://HOST:8786 "
                                  "(default: a local cluster on this machine; see the steps "
                                  "below)",
                workers_help="workers of the local cluster (default: one per core; ignored "
                             "with --scheduler)")
    add_out(p, "result folder (default: reports/out/<scene name> for a field sweep, where "
               "`compare run` of the scene writes, so each reuses the other's results; "
               "reports/out/cache for a paper sweep, its points in FOLDER/points/)")
    add_quiet(p, "no progress (default: shown; a line per tenth of the points where the "
                 "output is not a terminal)")
    p.set_defaults(func=cmd.cmd_sweep)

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
    add_realizations(p, "for `report scene` only: particle realizations, seeds run.seed .. "
                        "run.seed + R - 1, as `compare run --realizations R` ran them "
                        "(default: run.realizations of the scene)")
    p.add_argument("--scale", choices=SCALES, default="reduced",
                   help="full, reduced or tiny, for paper, fig2..fig9 and kernels (default: "
                        "reduced)")
    add_out(p, "output folder (default: reports/out/<name>_<scale>, reports/out/"
               "<name>, or reports/out/<scene name> for `report scene`)")
    add_cluster(p, scheduler_help="a running dask scheduler for the points of paper and "
                                  "fig2..fig9 (default: a local cluster; see `compare sweep "
                                  "--help`)")
    add_quiet(p, "for `report scene` only: no progress bars (default: shown)")
    p.set_defaults(func=cmd.cmd_report)

    p = sub.add_parser("calibrate", help="fit the mean field's correction factors to "
                                         "particle runs, with held-out points",
                       description="Fit meanfield.collision_efficiency and "
                                   "meanfield.breakup_rate_factor (mean field only) to the "
                                   "particle alpha_inf and tau_inf of a points table by "
                                   "least squares with exact gradients, and compare the "
                                   "calibrated mean field with the particles on held-out "
                                   "points.", epilog=CALIBRATE_EPILOG, formatter_class=fmt)
    p.add_argument("points", nargs="?", default=None,
                   help="points table with particle rows (default: the paper study's "
                        f"{PAPER_DATA / 'points.csv'} of the repository the current folder is "
                        "inside, else of this package's checkout; read only)")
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
    p.set_defaults(func=cmd.cmd_calibrate)

    p = sub.add_parser("bench", help="run the speed benchmarks",
                       description="Run the speed benchmarks (reports/benchmarks/).")
    p.add_argument("--only", choices=["particle", "smoluchowski"], default=None,
                   help="one model's benchmarks only (default: both)")
    p.set_defaults(func=cmd.cmd_bench)
    return parser

