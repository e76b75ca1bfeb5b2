"""Results on disk: netCDF written atomically, so a half-written file never looks complete."""

from __future__ import annotations

import os
from pathlib import Path

import xarray as xr

ENGINE = "h5netcdf"


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write `ds` to `path` via a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        ds.to_netcdf(tmp, engine=ENGINE)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_dataset(path: str | Path) -> xr.Dataset:
    """Load a result fully into memory (the file is closed on return)."""
    with xr.open_dataset(path, engine=ENGINE) as ds:
        return ds.load()
