"""The study's command line: python -m reports.study fill | render | status | merge."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from compare.options import Parser, add_cluster, add_out, add_quiet, positive_int
from reports.study.definition import FOLDER, GROUPS, get_study
from reports.study.fill import fill, status
from reports.study.page import render
from reports.study.store import (
    Store,
)


# ------------------------------------------------------------------ command line
def main(out_dir: str | Path | None = None, *, study: str = "full", fill_first: bool = True,
         scheduler: str | None = None, workers: int | None = None, local: bool = False,
         progress: bool = True) -> Path:
    """Fill the missing rows (unless fill_first is false), then render the page."""
    s = get_study(study)
    folder = Path(out_dir) if out_dir else s.folder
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
    add_out(common, f"data folder (default: {FOLDER})")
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
    m = sub.add_parser("merge", parents=[common], help="add another folder's rows")
    m.add_argument("other", help="folder with the other points.csv and summaries.nc")
    return p


def cli(argv: list[str] | None = None) -> int:
    from compare.threads import set_wait_policy

    args = _parser().parse_args(argv)
    set_wait_policy()                 # this entry point's settings, before any work
    if args.command == "fill":
        from smoluchowski_model.cache import enable_compilation_cache

        enable_compilation_cache()
    try:
        study = get_study(args.study)
        folder = Path(args.out) if args.out else study.folder
        if args.command == "fill":
            models = ("meanfield", "particle") if args.model == "both" else (args.model,)
            only = tuple(g for text in args.only for g in text.split(",") if g)
            res = fill(study, folder=folder, workers=args.workers, scheduler=args.scheduler,
                       limit=args.limit, only=only, models=models, local=args.local,
                       progress=not args.quiet)
            return 1 if res["failed"] else 0
        if args.command == "render":
            print(f"wrote {render(study, folder)}")
        elif args.command == "status":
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

