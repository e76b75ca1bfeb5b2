"""The `compare` command line.

    compare scenes                       list the named scenes
    compare show SCENE                   print every field of a scene
    compare run SCENE --model MODEL      run one model (or both) and write netCDF
    compare quick                        the main job on the embedded `quick` scene
    compare sweep NAME                   a parameter sweep on dask.distributed
    compare report NAME                  regenerate a report page
    compare bench                        the benchmarks

Errors in the user's input are one line on stderr and exit status 2, never a traceback; a
run that cannot go on (runaway growth, a corrupt checkpoint, a full disk, Ctrl-C) is one line
naming the cause and what to do, exit status 1 (130 for Ctrl-C).
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

from compare.scene import SceneError, load_scene, scene_names

OUT_ROOT = Path("reports") / "out"


def _cmd_scenes(args) -> int:
    for name in scene_names():
        scene = load_scene(name)
        p, g = scene.particles, scene.aggregates
        print(f"{name:<14} N0={p.N0:<8} df={g.df:<5} gamma={g.gamma:<6} rule={g.rule:<12} "
              f"dt={scene.run.dt} t_end={scene.run.t_end}")
    return 0


def _cmd_show(args) -> int:
    scene = _scene_with_overrides(args)
    print(scene.describe())
    return 0


def _parse_overrides(pairs: list[str]) -> dict:
    """`section.field=value` strings, values parsed as TOML scalars."""
    import tomllib

    changes = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise SceneError(f"--set {pair!r} is not of the form section.field=value")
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


def _cmd_run(args) -> int:
    from compare import runner

    scene = _scene_with_overrides(args)
    out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name

    def report(path: Path, computed: bool):
        print(f"wrote {path}" if computed else f"kept {path} (computed before)", flush=True)

    runner.run_models(scene, models=args.model, out_dir=out_dir,
                      realizations=args.realizations, progress=not args.quiet, report=report)
    return 0


def _cmd_quick(args) -> int:
    from compare import runner

    scene = load_scene("quick")
    print(scene.describe())
    out_dir = Path(args.out) if args.out else OUT_ROOT / "quick"
    page = runner.quick(scene, out_dir, progress=not args.quiet)
    print(f"wrote {page}")
    return 0


def _cmd_sweep(args) -> int:
    from compare import sweep

    result = sweep.run_sweep(args.name, scheduler=args.scheduler, workers=args.workers,
                             out_dir=Path(args.out) if args.out else None,
                             progress=not args.quiet, scale=args.scale)
    print(f"wrote {result}")
    return 0


def _cmd_report(args) -> int:
    from reports import registry

    page = registry.run_report(args.name, out_dir=Path(args.out) if args.out else None,
                               scheduler=args.scheduler, scale=args.scale)
    print(f"wrote {page}")
    return 0


def _cmd_bench(args) -> int:
    from reports.benchmarks import run_all

    run_all(only=args.only)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="compare", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenes", help="list the named scenes")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser("show", help="print a scene")
    p.add_argument("scene", help="scene name or path to a .toml file")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE")
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("run", help="run a model on a scene and write netCDF")
    p.add_argument("scene", help="scene name or path to a .toml file")
    p.add_argument("--model", choices=["particle", "smoluchowski", "both"], default="both")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE")
    p.add_argument("--realizations", type=int, default=None,
                   help="particle realizations (default: run.realizations)")
    p.add_argument("--out", help="output folder (default reports/out/SCENE)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("quick", help="the main job on the embedded quick scene")
    p.add_argument("--out", help="output folder (default reports/out/quick)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_quick)

    p = sub.add_parser("sweep", help="a parameter sweep (dask.distributed)")
    p.add_argument("name", help="gamma, N0 or df")
    p.add_argument("--scale", default="full", help="full, reduced or tiny (compare/sweep.py)")
    p.add_argument("--scheduler", help="address of an existing dask scheduler")
    p.add_argument("--workers", type=int, default=None, help="local workers (default: cores)")
    p.add_argument("--out", help="result folder")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("report", help="regenerate a report page")
    p.add_argument("name", help="report name (paper, quick, benchmarks, or a figure)")
    p.add_argument("--scale", default="reduced", help="full, reduced or tiny")
    p.add_argument("--out", help="output folder")
    p.add_argument("--scheduler", help="address of an existing dask scheduler")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("bench", help="run the benchmarks")
    p.add_argument("--only", choices=["particle", "smoluchowski"], default=None)
    p.set_defaults(func=_cmd_bench)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line each: no source line, no path of the installed package."""
    text = " ".join(str(message).split())
    print(f"compare: warning: {text}", file=sys.stderr if file is None else file, flush=True)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def main(argv: list[str] | None = None) -> int:
    from compare.runner import RunError, os_message

    parser = build_parser()
    args = parser.parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        code = args.func(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # the reader went away (`compare show paper | head -1`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except (SceneError, FileNotFoundError, ValueError) as exc:
        print(f"compare: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RunError as exc:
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
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
