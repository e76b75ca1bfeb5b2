"""Where the project's files live in its repository: the output folder every command writes
under, the paper study's committed data, and the repository root found from any folder
inside it (so `compare calibrate` and `python -m reports.study` find their data from a
subfolder as from the root).

The floor (`compare.base`) writes wherever it is told; these places are the comparison's
and the reports', so they are named here, above the models, and nowhere below.
"""

from __future__ import annotations

from pathlib import Path

# where the project writes, relative to the folder it runs in: results, caches, checkpoints
# and pages under OUT_ROOT (not committed); the paper study's committed data in PAPER_DATA
OUT_ROOT = Path("reports") / "out"
PAPER_DATA = Path("reports") / "paper"
# what marks the root of this project's repository (a checkout, not an installed copy)
ROOT_MARKS = (Path("compare") / "scenes", Path("reports") / "study")
# the checkout this package was loaded from (a repository only where it is not installed)
OWN_CHECKOUT = Path(__file__).resolve().parents[2]


def _is_repository(folder: Path) -> bool:
    return all((folder / mark).is_dir() for mark in ROOT_MARKS)


def repository_places(start: str | Path | None = None) -> list[Path]:
    """Where `find_in_repository` looks, in order: the repository root the folder `start`
    (default: the current one) is inside (the first folder at or above it with compare/scenes
    and reports/study), then the checkout this package was loaded from."""
    root = repository_here(start)
    places = [] if root is None else [root]
    if _is_repository(OWN_CHECKOUT) and OWN_CHECKOUT not in places:
        places.append(OWN_CHECKOUT)
    return places


def repository_here(start: str | Path | None = None) -> Path | None:
    """The root of the repository the folder `start` (default: the current one) is inside."""
    here = Path.cwd() if start is None else Path(start).resolve()
    return next((f for f in (here, *here.parents) if _is_repository(f)), None)


def find_in_repository(relative: str | Path, start: str | Path | None = None) -> Path | None:
    """A repository path such as reports/paper/points.csv, from any folder: as given where
    it is absolute or exists from the current folder, else under the first of
    `repository_places` that holds it; None where none does."""
    rel = Path(relative)
    if rel.is_absolute() or rel.exists():
        return rel if rel.exists() else None
    for root in repository_places(start):
        if (root / rel).exists():
            return root / rel
    return None


def looked_for(relative: str | Path, start: str | Path | None = None) -> str:
    """Where `find_in_repository` looked, for a one-line message."""
    here = Path.cwd() if start is None else Path(start).resolve()
    places = [str(here)] + [str(p) for p in repository_places(start) if p != here]
    return f"looked for {relative} in " + " and ".join(places)
