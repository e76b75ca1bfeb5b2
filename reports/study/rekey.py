"""The particle rows of a study folder renamed to the key `compare run` gives a realization.

Rows computed before the study and the runner shared one key are named
particle_<point>_seed<S>, <point> the content hash of the point's scene without [meanfield]
(its run.seed and run.realizations included). `rekey` renames each to
`compare.base.keys.particle_name(scene, S)` of the scene stored with it (summaries.nc), in
points.csv, summaries.nc and rewindow.csv; every value is kept as it is, and the mean-field
rows keep their keys. It refuses (changing nothing) where a row's key is neither the old
name nor the new one of its stored scene and seed, where a row has no stored scene, or where
two rows would get one key; a folder already rekeyed is left as it is, so it can run again,
also after an interruption between its files.

    python -m reports.study rekey [--out FOLDER]
"""

from __future__ import annotations

import csv
from pathlib import Path

from compare.base import keys
from compare.base.errors import UsageError
from compare.base.io import atomic_open
from compare.base.scene import Scene
from reports.study.rewindow import REWINDOW_NAME
from reports.study.store import Store

PREFIX = "particle_"


class RekeyError(UsageError):
    """A row the renaming cannot map with certainty: nothing was changed."""


def old_name(scene: Scene, seed: int) -> str:
    """The study's earlier key of realization `seed` of a point's scene."""
    return f"{PREFIX}{scene.content_hash(without=('meanfield',))}_seed{int(seed)}"


def _seed_of(key: str) -> int:
    return int(key.rsplit("_seed", 1)[1])


def key_map(rows: dict[str, dict], sums: dict[str, dict]) -> dict[str, str]:
    """{earlier key: new key} of every particle realization in the rows and summaries,
    from the scene each summary holds; a RekeyError lists every row it cannot map."""
    pairs, problems = {}, []
    for key, summary in sums.items():
        if not key.startswith(PREFIX):
            continue
        scene = Scene.from_json(summary["scene"])
        seed = _seed_of(key)
        old, new = old_name(scene, seed), keys.particle_name(scene, seed)
        if key not in (old, new):
            problems.append(f"{key}: its stored scene gives {old} (earlier) or {new} (new)")
        pairs[old] = new
    known = set(pairs) | set(pairs.values())
    for key, row in rows.items():
        if row["model"] != "particle":
            continue
        if key not in known:
            problems.append(f"{key}: no summary holds its scene")
        elif row["seed"] != _seed_of(key):
            problems.append(f"{key}: its seed column says {row['seed']}")
    targets = {}
    for old, new in pairs.items():
        targets.setdefault(new, []).append(old)
    problems += [f"{', '.join(olds)}: all would become {new}"
                 for new, olds in targets.items() if len(olds) > 1]
    others = (set(rows) | set(sums)) - known
    problems += [f"{new}: already the key of another row" for new in targets if new in others]
    if problems:
        raise RekeyError(f"{len(problems)} rows cannot be rekeyed, nothing changed: "
                         + "; ".join(problems[:5]) + ("; ..." if len(problems) > 5 else ""))
    return pairs


def _rename(table: dict, pairs: dict[str, str], what: str) -> dict:
    out = {}
    for key, value in table.items():
        new = pairs.get(key, key)
        if isinstance(value, dict) and "key" in value:
            value = {**value, "key": new}
        out[new] = value
    if len(out) != len(table):
        raise RekeyError(f"renaming the {what} would merge rows: nothing changed")
    return out


def rekey(folder: Path) -> dict[str, str]:
    """Rename the particle rows of `folder` (points.csv, summaries.nc, rewindow.csv) to
    their new keys; returns {earlier key: new key} of the rows renamed this time."""
    folder = Path(folder)
    store = Store(folder)
    renamed: dict[str, str] = {}
    pairs = key_map(store.rows(), store.summaries())      # refused before anything is written

    def update(rows, sums):
        pairs.update(key_map(rows, sums))
        renamed.update({old: new for old, new in pairs.items() if old in rows or old in sums})
        new_rows, new_sums = _rename(rows, pairs, "rows"), _rename(sums, pairs, "summaries")
        rows.clear()
        rows.update(new_rows)
        sums.clear()
        sums.update(new_sums)

    if any(old in store.rows() or old in store.summaries() for old in pairs):
        store._write(update)            # summaries.nc, then points.csv, each atomically
    _rekey_changes(folder / REWINDOW_NAME, pairs)
    return renamed


def _rekey_changes(path: Path, pairs: dict[str, str]) -> None:
    """rewindow.csv with its keys renamed, every other field as written."""
    if not path.exists():
        return
    with path.open(newline="") as fh:
        table = list(csv.reader(fh))
    if not table:
        return
    column = table[0].index("key")
    body = [[*r[:column], pairs.get(r[column], r[column]), *r[column + 1:]] for r in table[1:]]
    if body == table[1:]:
        return
    with atomic_open(path, newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(table[0])
        w.writerows(body)
