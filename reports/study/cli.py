"""The study's command line: python -m reports.study fill | render | status | merge |
rewindow | rekey."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from compare.analysis.places import find_in_repository, looked_for, repository_here
from compare.base.options import Parser, add_cluster, add_out, add_quiet, positive_int
from reports.study.definition import CSV_NAME, FOLDER, GROUPS, NC_NAME, Study, get_study
from reports.study.fill import fill, status
from reports.study.page import render
from reports.study.store import (
    Store,
)


# ------------------------------------------------------------------ where the data is
def locate(study: Study, out: str | Path | None = None) -> tuple[Study, bool]:
    """(the study with its data folder and checkpoints where they are, whether its data was
    found). out: the folder given by --out (taken as it is). Else the study's own folder
    (reports/paper for the full study) is looked for from the current folder: in the
    repository it is inside, then in the checkout this package was loaded from
    (`compare.analysis.places.find_in_repository`); where there is none, the repository's (or,
    outside one, the current folder's) is where `fill` starts it. The checkpoints go with it."""
    if out is not None:
        folder = Path(out)
        return replace(study, folder=folder), (folder / CSV_NAME).exists()
    rel = Path(study.folder)
    found = find_in_repository(rel / CSV_NAME)
    if found is not None:
        folder = found.parent
    else:
        root = repository_here()
        folder = rel if root is None or rel.is_absolute() else root / rel
    if rel.is_absolute() or folder == rel:
        return replace(study, folder=folder), found is not None
    root = folder
    for _ in rel.parts:
        root = root.parent
    checkpoints = Path(study.checkpoints)
    if not checkpoints.is_absolute():
        checkpoints = root / checkpoints
    return replace(study, folder=folder, checkpoints=checkpoints), found is not None


def no_data(study: Study, out: str | Path | None) -> str:
    """The one line that says where the study's data was looked for and not found."""
    if out is not None:
        return (f"no study data in {out} (no {CSV_NAME}): point --out to the folder that "
                f"holds {CSV_NAME} and {NC_NAME}")
    return (f"no study data found: {looked_for(Path(study.folder) / CSV_NAME)}; run from "
            f"inside the repository, or point to the data with --out FOLDER")


# ------------------------------------------------------------------ command line
def main(out_dir: str | Path | None = None, *, study: str = "full", fill_first: bool = True,
         scheduler: str | None = None, workers: int | None = None, local: bool = False,
         progress: bool = True) -> Path:
    """Fill the missing rows (unless fill_first is false), then render the page."""
    s, _ = locate(get_study(study), out_dir)
    folder = s.folder
    if fill_first:
        fill(s, folder=folder, scheduler=scheduler, workers=workers, local=local,
             progress=progress)
    return render(s, folder)


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m reports.study",
               description="the paper's study at full scale, as data")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--study", default="full",
                        help="full or tiny (default: full)")
    add_out(common, f"data folder (default: {FOLDER} of the repository the current folder "
                    f"is inside, else of this package's checkout)")
    f = sub.add_parser("fill", parents=[common], help="compute the missing rows")
    add_cluster(f, scheduler_help="address of a running dask scheduler (default: a local "
                                  "cluster)",
                workers_help="local dask workers (default: one per core)")
    f.add_argument("--limit", type=positive_int, help="compute at most this many rows")
    f.add_argument("--only", action="append", default=[], metavar="GROUP",
                   help="only this group's rows: " + ", ".join(GROUPS) + " (repeatable)")
    f.add_argument("--model", choices=["particle", "meanfield", "both"], default="both")
    f.add_argument("--local", action="store_true", help="in this process, no dask")
    add_quiet(f, "no progress bar (default: shown)")
    sub.add_parser("render", parents=[common], help="write report.md and the figures")
    sub.add_parser("status", parents=[common], help="rows present, per group")
    sub.add_parser("rewindow", parents=[common],
                   help="recompute the particle rows' alpha_inf and tau_inf from their stored "
                        "<a>(t) under the current steady-window rule")
    sub.add_parser("rekey", parents=[common],
                   help="rename the particle rows to the key `compare run` gives a realization "
                        "(compare.base.keys; rows of an earlier version of the study)")
    m = sub.add_parser("merge", parents=[common], help="add another folder's rows")
    m.add_argument("other", help="folder with the other points.csv and summaries.nc")
    return p


def cli(argv: list[str] | None = None) -> int:
    from compare.base.threads import set_wait_policy

    args = _parser().parse_args(argv)
    set_wait_policy()                 # this entry point's settings, before any work
    if args.command == "fill":
        from smoluchowski_model.cache import enable_compilation_cache

        enable_compilation_cache()
    try:
        study, found = locate(get_study(args.study), args.out)
        folder = study.folder
        if not found and args.command in ("render", "rewindow", "rekey"):
            print(f"reports.study: error: {no_data(study, args.out)}", file=sys.stderr)
            return 2
        if args.command == "fill":
            models = ("meanfield", "particle") if args.model == "both" else (args.model,)
            only = tuple(g for text in args.only for g in text.split(",") if g)
            res = fill(study, folder=folder, workers=args.workers, scheduler=args.scheduler,
                       limit=args.limit, only=only, models=models, local=args.local,
                       progress=not args.quiet)
            return 1 if res["failed"] else 0
        if args.command == "render":
            print(f"wrote {render(study, folder)}")
        elif args.command == "rewindow":
            from reports.study.rewindow import REWINDOW_NAME, rewindow

            changes = rewindow(folder)
            print(f"recomputed {len(changes)} particle rows; the changes are in "
                  f"{folder / REWINDOW_NAME}")
        elif args.command == "rekey":
            from reports.study.rekey import rekey

            renamed = rekey(folder)
            print(f"rekeyed {len(renamed)} particle rows in {folder}"
                  + ("" if renamed else " (all had their keys already)"))
        elif args.command == "status":
            if not found:
                print(no_data(study, args.out))
                return 1
            print(f"data in {folder}")
            print("\n".join(status(study, folder)))
        else:
            print(f"added {Store(folder).merge(Path(args.other))} rows from {args.other}")
        return 0
    except ValueError as exc:
        print(f"reports.study: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("reports.study: interrupted (the rows finished so far are kept)",
              file=sys.stderr)
        return 130

