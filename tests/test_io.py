"""The one atomic write: a file is the old one or the complete new one, never a part."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from compare.base.io import atomic_open, read_dataset, write_dataset, write_text


def test_a_completed_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "page.md"
    write_text(path, "old")
    with atomic_open(path) as fh:
        fh.write("new")
        assert path.read_text() == "old"           # not visible until the block ends
    assert path.read_text() == "new"
    assert sorted(p.name for p in path.parent.iterdir()) == ["page.md"]


@pytest.mark.parametrize("mode", ["w", "wb"])
def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, mode):
    path = tmp_path / "rows.csv"
    path.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(path, mode) as fh:
            fh.write("half" if mode == "w" else b"half")
            raise KeyboardInterrupt
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["rows.csv"]


def test_an_interrupted_first_write_leaves_nothing(tmp_path):
    path = tmp_path / "result.npz"
    with pytest.raises(OSError):
        with atomic_open(path, "wb") as fh:
            np.save(fh, np.arange(3))
            raise OSError(28, "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_only_write_modes_are_accepted(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(tmp_path / "x", "a"):
            raise AssertionError("the block must not run")
    assert list(tmp_path.iterdir()) == []


def test_a_dataset_round_trips_and_a_failed_write_keeps_the_old_one(tmp_path, monkeypatch):
    path = tmp_path / "run.nc"
    old = xr.Dataset({"n": ("t", np.arange(5.0))}, attrs={"scene": "a"})
    write_dataset(old, path)
    xr.testing.assert_identical(read_dataset(path), old)

    def full_disk(self, *args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    with pytest.raises(OSError):
        write_dataset(old.assign(n=old.n * 2), path)
    xr.testing.assert_identical(read_dataset(path), old)
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]
