"""Results on disk: netCDF written atomically, so a half-written file never looks complete."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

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


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write `ds` to `path` via a temporary file in the same folder (flushed to disk) and an
    atomic rename: `path` is either absent, the old file or the complete new one, and no
    temporary file is left behind, whatever stops the write (a full disk, Ctrl-C). Large
    variables are compressed (`encoding`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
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
    with xr.open_dataset(path, engine=ENGINE) as ds:
        return ds.load()
