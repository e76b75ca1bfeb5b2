"""Results on disk: netCDF written atomically, so a half-written file never looks complete."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import xarray as xr

ENGINE = "h5netcdf"


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write `ds` to `path` via a temporary file in the same folder (flushed to disk) and an
    atomic rename: `path` is either absent, the old file or the complete new one, and no
    temporary file is left behind, whatever stops the write (a full disk, Ctrl-C)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        ds.to_netcdf(tmp, engine=ENGINE)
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
