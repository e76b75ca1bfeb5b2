"""A module is one idea: no module of the packages runs past MAX_LINES lines."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("compare", "particle_model", "smoluchowski_model", "reports")
MAX_LINES = 500


def lines(path: Path) -> int:
    return len(path.read_text().splitlines())


MODULES = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_is_longer_than_the_limit(path):
    n = lines(path)
    assert n <= MAX_LINES, (f"{path.relative_to(ROOT)} has {n} lines, more than "
                            f"{MAX_LINES}: split it where a second idea moved in")


def test_the_count_sees_a_long_module(tmp_path):
    long = tmp_path / "long.py"
    long.write_text("x = 1\n" * (MAX_LINES + 1))
    assert lines(long) == MAX_LINES + 1 > MAX_LINES
    assert len(MODULES) > 50 and all(p.suffix == ".py" for p in MODULES)
