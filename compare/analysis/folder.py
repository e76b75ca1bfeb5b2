"""An output folder that several runs share: its result files (read and written with one-line
errors), its index of what is there, and the locks that keep two runs into one folder from
computing the same realization.

    index.csv                     one row per result file: scene, hash, seed, model, file,
                                  alpha_inf, tau_inf, steady (`INDEX_COLUMNS`)
    .<result>.lock                held (fcntl) by the run computing that result, and
                                  removed by it when it is done

The index is rewritten whole under the folder's lock (`.index.lock`, removed likewise),
through a temporary file and an atomic rename (`compare.base.io.atomic_open`), so a reader never
sees half of it and two runs never lose each other's rows. A lock is released by the
operating system when its holder ends, however it ends, so a crashed run leaves at most an
unlocked file that blocks nothing.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from compare.base import errors
from compare.base.errors import RunError
from compare.base.io import atomic_open, os_message, read_dataset, write_dataset

INDEX_NAME = "index.csv"
INDEX_LOCK = ".index.lock"
INDEX_COLUMNS = ("scene", "hash", "seed", "model", "file", "alpha_inf", "tau_inf", "steady")


@contextlib.contextmanager
def held(path: Path, *, wait: bool = True) -> Iterator[bool]:
    """Hold the exclusive lock of the file `path` (created) for the block; yields True once
    held, or, with wait=False, False at once where another process holds it. The holder
    removes the file as it lets go; a process that was waiting on the removed file sees
    that the path no longer names the file it locked and locks again, so two processes
    never both hold `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            yield False
            return
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)                # the file was removed while we waited: lock anew
    try:
        yield True
    finally:
        try:
            path.unlink(missing_ok=True)
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


class DamagedResult(RunError, errors.DamagedResult):
    """A result file or checkpoint that cannot be read: delete it to compute it again."""


def read_result(path: Path):
    """A result written before; a damaged one is a one-line `DamagedResult` saying what to
    do, the system's refusal (no permission, a missing file) a `RunError` naming it, and
    anything else (an ImportError) is let through."""
    try:
        return read_dataset(path)
    except OSError as exc:
        if exc.errno is not None:          # the system's refusal, not the file's content
            raise RunError(os_message(exc, f"reading {path}")) from None
        damage = exc                       # h5py: no HDF5 file, or a cut one
    except (ValueError, KeyError) as exc:  # h5netcdf / xarray: HDF5 but no sound netCDF
        damage = exc
    why = " ".join(str(damage).split())
    raise DamagedResult(f"result {path} cannot be read ({why}): it is damaged; delete it "
                        f"(rm '{path}') to compute it again") from None


def write_result(ds, path: Path) -> Path:
    """Write a result atomically; an OS error is a one-line RunError naming the path."""
    try:
        return write_dataset(ds, path)
    except OSError as exc:
        raise RunError(os_message(exc, f"writing {path}")) from None


def read_index(out_dir: Path) -> list[dict]:
    """The rows of out_dir/index.csv ([] where there is none)."""
    path = Path(out_dir) / INDEX_NAME
    try:
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    except FileNotFoundError:
        return []


def index_entry(path: Path, ds, *, scene_name: str, key: str, model: str,
                seed: int | None = None) -> dict:
    """The index row of a result file: its scene's name and hash (a particle file's key),
    seed, model, file name and the answers its attributes carry."""
    at = ds.attrs
    return {"scene": scene_name, "hash": key, "seed": "" if seed is None else int(seed),
            "model": model, "file": Path(path).name,
            "alpha_inf": repr(float(at.get("alpha_inf", float("nan")))),
            "tau_inf": repr(float(at.get("tau_inf", float("nan")))),
            "steady": "true" if int(at.get("steady", 1)) else "false"}


def update_index(out_dir: Path, entries: list[dict]) -> Path:
    """Add or replace (by file name) the rows of `entries` in out_dir/index.csv, atomically
    and under the folder's lock; rows of files no longer in the folder are dropped."""
    out_dir = Path(out_dir)
    path = out_dir / INDEX_NAME
    with held(out_dir / INDEX_LOCK):
        rows = {r["file"]: r for r in read_index(out_dir)}
        rows.update({str(e["file"]): e for e in entries})
        kept = [r for name, r in sorted(rows.items()) if (out_dir / name).exists()]
        with atomic_open(path, newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=INDEX_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept)
    return path


__all__ = ["DamagedResult", "read_result", "write_result", "INDEX_NAME", "INDEX_COLUMNS",
           "held", "read_index", "index_entry", "update_index"]
