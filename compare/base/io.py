"""Results on disk, written atomically, so a half-written file never looks complete.

`atomic_open` is the one way this project writes a file: every result, page, table,
checkpoint and cache entry goes through a temporary file in the same folder, flushed to
disk, and an atomic rename; `write_dataset` does the same for netCDF.
"""

from __future__ import annotations

import contextlib
import errno
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:                                  # xarray loads only when a Dataset is written
    import xarray as xr

ENGINE = "h5netcdf"
# variables of at least this many elements are stored gzip-compressed (with the byte shuffle):
# the particle model's pair tallies (size_i, size_j) are mostly zeros, 16.8 of a 20 MB file
# uncompressed and a few hundred kB compressed; reading them back gives the same arrays
COMPRESS_FROM = 4096
COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
_KEPT_ENCODING = ("dtype", "_FillValue", "scale_factor", "add_offset", "units", "calendar")


def encoding(ds: xr.Dataset) -> dict:
    """The netCDF encoding `write_dataset` uses: compression for every numeric variable of
    at least COMPRESS_FROM elements (an encoding a variable already has for its values, such
    as its dtype or fill value, is kept)."""
    out = {}
    for name, var in ds.variables.items():
        if var.size >= COMPRESS_FROM and var.dtype.kind in "biuf":
            kept = {k: v for k, v in var.encoding.items() if k in _KEPT_ENCODING}
            out[name] = {**kept, **COMPRESSION}
    return out


def _temporary(path: Path) -> Path:
    """A temporary name beside `path`, unique to this process and call."""
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open `path` for writing through a temporary file: on a clean exit of the block the
    file is flushed to disk and renamed onto `path`; on any exception (a full disk,
    Ctrl-C) `path` is left as it was and the temporary file is removed. `mode` is "w" or
    "wb"; `kwargs` go to `open` (for text, `newline=""` for csv)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', not {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path)
    try:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> Path:
    """Write `text` to `path` atomically (`atomic_open`); returns the path."""
    with atomic_open(path) as fh:
        fh.write(text)
    return Path(path)


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write `ds` to `path` via a temporary file in the same folder (flushed to disk) and an
    atomic rename: `path` is either absent, the old file or the complete new one, and no
    temporary file is left behind, whatever stops the write (a full disk, Ctrl-C). Large
    variables are compressed (`encoding`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path)
    try:
        ds.to_netcdf(tmp, engine=ENGINE, encoding=encoding(ds))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_dataset(path: str | Path) -> xr.Dataset:
    """Load a result fully into memory (the file is closed on return)."""
    import xarray as xr
    with xr.open_dataset(path, engine=ENGINE) as ds:
        return ds.load()


# -- one-line messages for the operating system's refusals ------------------------------
def os_message(exc: OSError, doing: str) -> str:
    """`doing` (e.g. "writing X") failed: what happened and what to do, in one line."""
    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return (f"the disk is full ({why}) while {doing}: free some space or choose "
                f"another folder with --out, then run the command again")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return (f"permission denied ({why}) while {doing}: choose a folder you can write "
                f"to with --out")
    if exc.errno in (errno.ENOTDIR, errno.EEXIST):
        return (f"a file is in the way ({why}: {exc.filename}) while {doing}: choose "
                f"another folder with --out")
    return f"{why} while {doing}" + (f" ({exc.filename})" if exc.filename else "")
