"""The study's two files, points.csv and summaries.nc: read, written atomically, merged."""

from __future__ import annotations

import contextlib
import csv
import math
from pathlib import Path

import numpy as np

from compare.base import names
from compare.base.io import atomic_open
from reports.study.definition import (
    CSV_NAME,
    LOCK_NAME,
    NC_NAME,
)

COLUMNS = ("key", "point", "scene_hash", "model", "closure", "variant", "rule",
           "zeta_threshold", "zeta_break", "gamma", "N0", "df", "dt", "W1", "t_end", "seed",
           "alpha_inf", "alpha_inf_se", "tau_inf", "tau_inf_se", "steady", "n_aggregates",
           "wall_s", "resumed", "version", "finished", "note")
_FLOATS = ("zeta_break", "gamma", "df", "dt", "W1", "t_end", "alpha_inf", "alpha_inf_se",
           "tau_inf", "tau_inf_se", "n_aggregates", "wall_s")
_INTS = ("N0", "seed")
_BOOLS = ("steady", "resumed")


# ---------------------------------------------------------------------- the two files
def _format(name: str, value) -> str:
    if value is None:
        return ""
    if name in _BOOLS:
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return "nan" if math.isnan(value) else repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


def _parse(name: str, text: str):
    if name in _FLOATS:
        return float(text) if text not in ("", "nan") else math.nan
    if name in _INTS:
        return int(text) if text else None
    if name in _BOOLS:
        return text == "true"
    return text


def read_csv(path: Path) -> dict[str, dict]:
    """{key: row} of a points.csv (typed values); empty when there is no file."""
    path = Path(path)
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        return {r["key"]: {c: _parse(c, r.get(c, "")) for c in COLUMNS}
                for r in csv.DictReader(fh)}


def _sort_key(row: dict):
    return (row["model"], row["variant"], row["gamma"], row["N0"], row["df"], row["dt"],
            row["W1"], row["closure"], -1 if row["seed"] is None else row["seed"], row["key"])


def write_csv(rows: dict[str, dict], path: Path) -> Path:
    """Write the rows (sorted, so two machines' files differ only where their rows do)
    through a temporary file and an atomic rename."""
    path = Path(path)
    with atomic_open(path, newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for row in sorted(rows.values(), key=_sort_key):
            w.writerow([_format(c, row.get(c)) for c in COLUMNS])
    return path


def _pad(arrays, fill, dtype=float) -> np.ndarray:
    n = max([0, *(len(a) for a in arrays)])
    out = np.full((len(arrays), max(n, 1)), fill, dtype=dtype)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
    return out


def summaries_dataset(summaries: dict[str, dict]):
    """The per-row summaries as one Dataset (dimension `row`; padding NaN or 0)."""
    import xarray as xr

    keys = sorted(summaries)
    S = [summaries[k] for k in keys]
    F = max([2, *(int(s["fragments"].max()) for s in S if len(s["fragments"]))])
    frag = np.zeros((len(S), F - 1), np.int64)
    for i, s in enumerate(S):
        n = np.asarray(s["fragments"], np.int64)
        ok = n >= 2
        np.add.at(frag[i], n[ok] - 2, np.asarray(s["fragment_events"], np.int64)[ok])
    A = names.attrs
    ds = xr.Dataset(
        {"radius_edge": (("row", "edge"), _pad([s["edges"] for s in S], np.nan),
                         A("l_f", "edges of the shared radius bins (NaN: padding)")),
         "distribution": (("row", "bin"), _pad([s["distribution"] for s in S], np.nan),
                          A("1", "steady aggregates per box in each radius bin")),
         names.FRAGMENTS_PER_EVENT: (("row", names.FRAGMENTS), frag,
                                     A("1", "break-up events with this many fragments")),
         "sample_time": (("row", "sample"), _pad([s["time"] for s in S], np.nan),
                         A("tau_f", "mean time of each block of the <a>(t) samples")),
         names.MEAN_SIZE: (("row", "sample"), _pad([s["mean_size"] for s in S], np.nan),
                           A("primaries", "block mean of <a>(t) (Eq. 23)")),
         "scene_json": (("row",), np.array([s["scene"] for s in S], dtype=object),
                        A("1", "the scene of the row (JSON)"))},
        coords={"row": ("row", np.array(keys, dtype=object), A("1", "row key (points.csv)")),
                names.FRAGMENTS: (names.FRAGMENTS, np.arange(2, F + 1),
                                  A("1", "fragments of one break-up event"))})
    ds.attrs = {"description": "per-row summaries of the paper study (reports.study)"}
    for v in ("radius_edge", "distribution", "sample_time", names.MEAN_SIZE,
              names.FRAGMENTS_PER_EVENT):
        ds[v].encoding = {"zlib": True, "complevel": 4}
    return ds


def summaries_from_dataset(ds) -> dict[str, dict]:
    """Inverse of `summaries_dataset` (padding removed)."""
    out = {}
    n = ds[names.FRAGMENTS].values
    for i, key in enumerate(ds["row"].values):
        e = ds["radius_edge"].values[i]
        nb = int(np.isfinite(e).sum())
        t = ds["sample_time"].values[i]
        ok = np.isfinite(t)
        ev = ds[names.FRAGMENTS_PER_EVENT].values[i]
        out[str(key)] = {"edges": e[:nb], "distribution": ds["distribution"].values[i][
                             : max(nb - 1, 0)],
                         "fragments": n[ev > 0], "fragment_events": ev[ev > 0],
                         "time": t[ok], "mean_size": ds[names.MEAN_SIZE].values[i][ok],
                         "scene": str(ds["scene_json"].values[i])}
    return out


class Store:
    """points.csv and summaries.nc in one folder, changed only together and under a lock."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.csv = self.folder / CSV_NAME
        self.nc = self.folder / NC_NAME

    @contextlib.contextmanager
    def locked(self):
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        with open(self.folder / LOCK_NAME, "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def rows(self) -> dict[str, dict]:
        return read_csv(self.csv)

    def summaries(self) -> dict[str, dict]:
        from compare.base.io import read_dataset

        return summaries_from_dataset(read_dataset(self.nc)) if self.nc.exists() else {}

    def done(self) -> set[str]:
        """Keys of the rows in both files."""
        if not self.nc.exists():
            return set()
        import xarray as xr

        with xr.open_dataset(self.nc, engine="h5netcdf") as ds:
            have = {str(k) for k in ds["row"].values}
        return set(self.rows()) & have

    def add(self, entries: list[tuple[dict, dict]]) -> None:
        """Add (row, summary) pairs by key: the summaries first, then the rows, so a row in
        points.csv always has its summary."""
        def update(rows, sums):
            for row, summary in entries:
                rows[row["key"]], sums[row["key"]] = row, summary
        self._write(update)

    def merge(self, other: Path) -> int:
        """Add the rows of another folder's points.csv + summaries.nc that are not here."""
        theirs = Store(other)
        their_rows, their_sums = theirs.rows(), theirs.summaries()
        added = []

        def update(rows, sums):
            for key in sorted(set(their_rows) & set(their_sums)):
                if key not in rows or key not in sums:
                    rows[key], sums[key] = their_rows[key], their_sums[key]
                    added.append(key)
        self._write(update)
        return len(added)

    def _write(self, update) -> None:
        from compare.base.io import write_dataset

        with self.locked():
            rows, sums = self.rows(), self.summaries()
            update(rows, sums)
            if sums:
                write_dataset(summaries_dataset(sums), self.nc)
            write_csv(rows, self.csv)

