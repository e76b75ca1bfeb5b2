"""The reference in docs/ cannot go stale silently.

- every relative link in docs/*.md points to an existing file (and, with #anchor, to a
  heading of that page);
- every backticked name linked to a .py file is defined in that file (a function, class,
  method or assignment; `Class.member` for members);
- every pointer into the docs (`docs/`, a page, `.md`, optionally `#anchor`) in the sources,
  tests and README names an existing page and heading;
- nothing points to the physics specification outside the repository any more.
"""

from __future__ import annotations

import ast
import re
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
SOURCES = ("compare", "particle_model", "smoluchowski_model", "reports", "tests")
SKIP = ("reports/out", "reports/paper")

LINK = re.compile(r"\[([^\]]*)\]\(([^)\s]+)\)")
NAME = re.compile(r"^`([A-Za-z_][\w.]*)(\(\))?`$")
POINTER = re.compile(r"docs/([\w-]+\.md)(#[\w-]+)?")
OUTSIDE = re.compile(r"shared/MODEL\.md|MODEL\.md (section|sections|\d)")


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


@lru_cache(maxsize=None)
def _anchors(page: Path) -> frozenset:
    out, fence = set(), False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            fence = not fence
        elif not fence and re.match(r"#{1,6} ", line):
            out.add(_slug(line.lstrip("#")))
    return frozenset(out)


@lru_cache(maxsize=None)
def _definitions(path: Path) -> frozenset:
    """Names defined in a module: top-level functions, classes and assignments, and
    `Class.member` for the functions and assignments in a class body."""
    tree = ast.parse(path.read_text())
    names = set()

    def targets(node):
        if isinstance(node, ast.Assign):
            return [t.id for t in node.targets if isinstance(t, ast.Name)]
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            return [node.target.id]
        return []

    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        names.update(targets(node))
        if isinstance(node, ast.ClassDef):
            for member in node.body:
                if isinstance(member, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    names.add(f"{node.name}.{member.name}")
                for t in targets(member):
                    names.add(f"{node.name}.{t}")
    return frozenset(names)


def _links():
    for page in PAGES:
        fence = False
        for number, line in enumerate(page.read_text().splitlines(), 1):
            if line.startswith("```"):
                fence = not fence
                continue
            if fence:
                continue
            for text, target in LINK.findall(line):
                if re.match(r"[a-z]+:", target):      # http:, https:, mailto:
                    continue
                yield page, number, text, target


def test_there_are_pages_and_links():
    assert {p.name for p in PAGES} >= {"README.md", "physics.md", "meanfield.md",
                                        "numerics.md"}
    assert sum(1 for _ in _links()) > 100


def test_relative_links_point_to_existing_files_and_headings():
    bad = []
    for page, number, _, target in _links():
        path, _, anchor = target.partition("#")
        file = page if not path else (page.parent / path).resolve()
        where = f"{page.name}:{number}: {target}"
        if not file.exists():
            bad.append(f"{where} (no such file)")
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            bad.append(f"{where} (no heading with anchor #{anchor})")
    assert not bad, "\n".join(bad)


def test_linked_names_are_defined_in_the_linked_file():
    bad, checked = [], 0
    for page, number, text, target in _links():
        path = target.partition("#")[0]
        match = NAME.match(text)
        if not path.endswith(".py") or match is None:
            continue
        file = (page.parent / path).resolve()
        if not file.exists():
            continue                                   # reported by the test above
        name = match.group(1)
        defined = _definitions(file)
        if name not in defined and name.split(".", 1)[0] == file.stem:
            name = name.split(".", 1)[1] if "." in name else name  # module.function
        checked += 1
        if name not in defined:
            bad.append(f"{page.name}:{number}: `{match.group(1)}` is not defined in {path}")
    assert checked > 100
    assert not bad, "\n".join(bad)


def _source_files():
    yield ROOT / "README.md"
    for top in SOURCES:
        for path in sorted((ROOT / top).rglob("*")):
            rel = path.relative_to(ROOT).as_posix()
            if path.suffix in (".py", ".md", ".toml") and not rel.startswith(SKIP):
                yield path


@pytest.mark.parametrize("path", list(_source_files()),
                         ids=lambda p: p.relative_to(ROOT).as_posix())
def test_pointers_into_docs_exist_and_nothing_points_outside(path):
    text = path.read_text()
    bad = []
    for page, anchor in POINTER.findall(text):
        file = DOCS / page
        if not file.exists():
            bad.append(f"docs/{page} does not exist")
        elif anchor and anchor[1:] not in _anchors(file):
            bad.append(f"docs/{page}{anchor}: no such heading")
    for match in OUTSIDE.finditer(text):
        bad.append(f"points outside the repository: {match.group(0)!r} (use docs/)")
    assert not bad, f"{path.relative_to(ROOT)}: " + "; ".join(bad)
