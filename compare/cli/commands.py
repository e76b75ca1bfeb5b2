"""The handlers of the `compare` subcommands: each takes the parsed arguments and returns
the exit status; the user's input errors are raised as `UsageError` (one line, status 2)."""

from __future__ import annotations

import sys
from pathlib import Path

from compare.analysis.places import OUT_ROOT, PAPER_DATA, find_in_repository, looked_for
from compare.base.errors import UsageError
from compare.base.scene import load_scene, scene_names

# the fields that set a run's cost: a scene file that leaves them out is told so
COST_FIELDS = ("particles.N0", "run.t_end", "run.dt", "run.realizations")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _cluster_errors(args, run):
    """run(), with a scheduler that cannot be reached said so in one line."""
    from compare.analysis.runner import RunError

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


def cmd_scenes(args) -> int:
    for name in scene_names():
        scene = load_scene(name)
        p, g = scene.particles, scene.aggregates
        print(f"{name:<14} N0={p.N0:<8} df={g.df:<5} gamma={g.gamma:<6} rule={g.rule:<12} "
              f"dt={scene.run.dt} t_end={scene.run.t_end}")
    return 0


def cmd_show(args) -> int:
    from compare.base import fields

    scene = scene_with_overrides(args)
    if args.toml:
        print(fields.commented_toml(scene))
        return 0
    source = fields.scene_file(args.scene)
    print(fields.describe(scene, given=fields.given_fields(args.scene),
                          changed=set(parse_overrides(args.set or [])),
                          source=str(source) if source else None))
    return 0


def parse_overrides(pairs: list[str]) -> dict:
    """`section.field=value` strings, values parsed as TOML scalars (`parse_value`)."""
    changes = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"--set {pair!r} is not of the form section.field=value")
        changes[key.strip()] = parse_value(text)
    return changes


def parse_value(text: str):
    """A value on the command line: a TOML scalar (4, 0.01, 1e5, true, "x"), else the bare
    word itself (a string choice such as erosion)."""
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def scene_with_overrides(args):
    scene = load_scene(args.scene)
    if getattr(args, "set", None):
        scene = scene.updated(parse_overrides(args.set))
    return scene


def note_defaults(args) -> None:
    """Say which fields a user's scene file leaves at their defaults (the schema's, which are
    the paper scene's), every one with its value as TOML, on one line: the fields that set
    the run's cost first."""
    import dataclasses

    from compare.base import fields
    from compare.base.scene import SECTIONS, toml_value

    if args.scene in scene_names():
        return
    given = fields.given_fields(args.scene)
    if given is None:
        return
    given = given | set(parse_overrides(args.set or []))
    scene = scene_with_overrides(args)

    def shown(dotted: str) -> str:
        section, _, key = dotted.partition(".")
        value = getattr(getattr(scene, section), key)
        return f"{dotted} = {'unset' if value is None else toml_value(value)}"

    left = [f"{key}.{f.name}" for key, cls in SECTIONS.items() for f in dataclasses.fields(cls)
            if f"{key}.{f.name}" not in given]
    left = [f for f in COST_FIELDS if f in left] + [f for f in left if f not in COST_FIELDS]
    if "name" not in given:
        left.insert(0, "name")
    if left:
        values = ", ".join(f"name = {toml_value(scene.name)}" if f == "name" else shown(f)
                           for f in left)
        print(f"note: {args.scene} does not set {len(left)} fields, which take the schema's "
              f"defaults (the paper scene's; `compare show {args.scene}` marks them): "
              f"{values}", flush=True)


def cmd_run(args) -> int:
    from compare.analysis import runner

    scene = scene_with_overrides(args)
    out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name
    note_defaults(args)

    def report(path: Path, computed: bool):
        print(f"wrote {path}" if computed else f"kept {path} (computed before)", flush=True)

    paths = runner.run_models(scene, models=args.model, out_dir=out_dir,
                              realizations=args.realizations, progress=not args.quiet,
                              report=report)
    for line in runner.answers(paths, scene):
        print(line, flush=True)
    return 0


def _command(name: str, args, out_dir: Path) -> str:
    """The command line that regenerates a page (for its provenance)."""
    sets = "".join(f" --set {pair}" for pair in args.set or [])
    count = f" --realizations {args.realizations}" if args.realizations else ""
    return f"compare {name} {args.scene}{sets}{count} --out {out_dir}"


def cmd_quick(args) -> int:
    from reports.scene_page import scene_report

    scene = scene_with_overrides(args)
    note_defaults(args)
    out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name
    page = scene_report(scene, out_dir, progress=not args.quiet,
                        realizations=args.realizations, command=_command("quick", args, out_dir))
    print(f"wrote {page}")
    return 0


def cmd_decompose(args) -> int:
    from compare.analysis import runner
    from compare.analysis.decompose import decompose
    from compare.base.scene import check_runnable

    scene = scene_with_overrides(args)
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


def cmd_calibrate(args) -> int:
    from compare.analysis import calibrate as cal
    from compare.analysis import runner
    from compare.analysis.calibration_solves import SOLVES_NAME
    from reports import calibration_page

    base = scene_with_overrides(args)
    if args.points is None:
        args.points = find_in_repository(PAPER_DATA / "points.csv")
        if args.points is None:
            raise UsageError(f"no points table: {looked_for(PAPER_DATA / 'points.csv')}; "
                             f"give its path: compare calibrate POINTS.csv")
    study = args.study
    if study is None:
        paper = find_in_repository(PAPER_DATA / "points.csv")
        study = ("full" if paper is not None
                 and Path(args.points).resolve() == Path(paper).resolve() else "none")
    keys, unrun = None, ()
    if study != "none":
        from reports.study.definition import get_study

        planned = get_study(study).rows(models=("particle",))
        keys = {r.key for r in planned}
        unrun = _not_in_table(args.points, planned)
    points = cal.read_points(args.points, keys=keys)
    observations = points.observations
    every = args.holdout_every if (args.holdout_every or args.holdout) else 3
    held = cal.holdout_mask(observations, every=every, where=args.holdout)
    out_dir = runner.prepare_folder(Path(args.out) if args.out else OUT_ROOT / "calibration")
    # every solve is kept there as it finishes: an interrupted calibration run again
    # resumes from them; removed once the calibration is written
    solves = out_dir / SOLVES_NAME
    result = cal.calibrate(observations, base, parameters=_names(args.parameters),
                           targets=_names(args.targets), closure=args.closure,
                           held_out=held, left_out=(*points.left_out, *unrun), solves=solves,
                           progress=None if args.quiet else cal.print_progress())
    sets = "".join(f" --set {pair}" for pair in args.set or [])
    rule = f" --holdout {args.holdout}" if args.holdout else f" --holdout-every {every}"
    command = (f"compare calibrate {args.points} --scene {args.scene} --study {study}"
               f"{sets}{rule}"
               + (f" --closure {args.closure}" if args.closure else "")
               + f" --out {out_dir}")
    paths = calibration_page.write(result, out_dir, command=command)
    solves.unlink(missing_ok=True)
    print(result.table())
    for path in paths.values():
        print(f"wrote {path}")
    return 0


def _not_in_table(path, planned) -> tuple:
    """The planned points none of whose particle rows the table has (not run yet), each as
    "scene: why", so that the calibration names them among the points it leaves out."""
    import csv

    try:
        with open(path, newline="") as fh:
            present = {row.get("key") for row in csv.DictReader(fh)}
    except OSError:
        return ()       # read_points says why the table cannot be read
    rows: dict = {}
    for r in planned:
        rows.setdefault(r.point.key, (r.point.scene.name, []))[1].append(r.key in present)
    return tuple(f"{name}: none of its {len(found)} planned realizations in the table (not "
                 f"run yet)" for name, found in rows.values() if not any(found))


def _names(text: str) -> tuple:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def cmd_sweep(args) -> int:
    from compare.analysis import sweep

    if not args.values:
        if args.field not in sweep.SWEEP_PARAMETERS:
            raise UsageError(f"compare sweep {args.field} needs values (compare sweep "
                             f"{args.field} V1 V2 ...); without values only the paper's "
                             f"sweeps run: " + ", ".join(sweep.SWEEP_PARAMETERS))
        if args.scene or args.set or args.realizations or args.model != "both":
            raise UsageError("the paper's sweeps take no --scene, --set, --realizations or "
                             "--model; give values for a sweep of your own (compare sweep "
                             f"{args.field} V1 V2 ... --scene SCENE)")
        # the workers write the point files themselves: an absolute path, so that a worker
        # on another machine (started in another folder) writes where this process reads
        root = (Path(args.out) if args.out else sweep.DEFAULT_ROOT).resolve()
        result = _cluster_errors(args, lambda: sweep.run_sweep(
            args.field, scheduler=args.scheduler, workers=args.workers, out_dir=root,
            progress=not args.quiet, scale=args.scale or "full"))
        print(f"wrote {result}")
        return 0
    if args.scale:
        raise UsageError("--scale belongs to the paper's sweeps (no values); a field sweep "
                         "takes its scene from --scene and --set")
    args.scene = args.scene or "quick"
    base = scene_with_overrides(args)
    note_defaults(args)
    values = [parse_value(v) for v in args.values]
    spec = sweep.field_sweep(base, args.field, values, models=args.model,
                             realizations=args.realizations)
    root = (Path(args.out) if args.out else OUT_ROOT / base.name).resolve()
    n = len(spec.values) * (args.realizations or base.run.realizations)
    what = {"particle": f"{n} realizations", "smoluchowski": f"{len(spec.values)} mean-field "
            f"solves", "both": f"{n} realizations and {len(spec.values)} mean-field solves"}
    print(f"sweep of {spec.parameter} over {' '.join(map(str, spec.values))} on scene "
          f"{base.name}: {what[args.model]} (those already in {root} are read)", flush=True)
    nc = _cluster_errors(args, lambda: sweep.run_sweep(
        spec, scheduler=args.scheduler, workers=args.workers, out_dir=root,
        progress=not args.quiet))
    from compare.analysis.sweep_table import sweep_rows, write_table
    from compare.base.io import read_dataset
    from reports.sweep_figure import save_sweep_figure

    summary = read_dataset(nc)
    sets = "".join(f" --set {pair}" for pair in args.set or [])
    count = f" --realizations {args.realizations}" if args.realizations else ""
    again = (f"compare sweep {args.field} {' '.join(args.values)} --scene {args.scene}{sets} "
             f"--model {args.model}{count} --out {root}")
    _, md = write_table(summary, nc, command=again)
    png = save_sweep_figure(summary, nc.with_suffix(".png"))
    for row in sweep_rows(summary):
        value = row[spec.parameter]
        parts = [f"{q}_inf " + ", ".join(f"{who} {row[f'{q}_inf {who}']}"
                                          for who in ("particles", "mean field")
                                          if f"{q}_inf {who}" in row)
                 for q in ("alpha", "tau")]
        steady = [f"{who} steady {row[f'{who} steady']}" for who in ("particles", "mean field")
                  if f"{who} steady" in row]
        print(f"  {spec.parameter} = {value}: " + "; ".join(parts + steady))
    print(f"wrote {md}, {md.with_suffix('.csv').name}, {png.name} and {nc.name}")
    return 0


def cmd_report(args) -> int:
    if args.name == "quick" and not args.scene:
        args.name, args.scene = "scene", "quick"    # the same page as `compare quick`
    if args.name == "scene":
        if not args.scene:
            raise UsageError("compare report scene needs a scene: compare report scene "
                             "my.toml (a path or a named scene)")
        from reports.scene_page import scene_report

        scene = scene_with_overrides(args)
        note_defaults(args)
        out_dir = Path(args.out) if args.out else OUT_ROOT / scene.name
        page = scene_report(scene, out_dir, progress=not args.quiet,
                            realizations=args.realizations,
                            command=_command("report scene", args, out_dir))
        print(f"wrote {page}")
        return 0
    if args.scene or args.set or args.realizations:
        raise UsageError(f"compare report {args.name} takes no scene, --set or "
                         f"--realizations: only `compare report scene SCENE` does")
    from reports import registry

    page = _cluster_errors(args, lambda: registry.run_report(
        args.name, out_dir=Path(args.out) if args.out else None, scheduler=args.scheduler,
        scale=args.scale))
    print(f"wrote {page}")
    return 0


def cmd_bench(args) -> int:
    from reports.benchmarks import run_all

    run_all(only=args.only)
    return 0
