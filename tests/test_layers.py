"""The layers of the tree: a module's folder gives its layer, and every import points down
(or within its own layer).

    floor        compare/base/**              the schema and the small utilities
    physics      compare/physics/**           the laws both models share
    models       particle_model/**, smoluchowski_model/** (neither imports the other)
    comparison   compare/analysis/**
    reports      reports/**
    command line compare/cli/**               the only package that knows every layer

`compare/__init__.py` belongs to the floor (it imports nothing); any other module directly
in compare/ has no layer and fails: a new module goes into the folder of its layer.

The rules, each with a test that shows the check sees a breach of it:
- imports point down: a module imports only from its own layer or those below it;
- no import cycle: no two modules import each other, directly or through others;
- private names stay in their module: no module or test imports a name with a leading
  underscore (a function, a constant, a module) from another module, or reaches one as
  `module._name` or through monkeypatch.setattr; the white-box tests in WHITE_BOX, named
  one by one, are the exception;
- the floor and the physics know nothing of the reports: no import of `reports`, and no
  string in their code names it (a path such as Path("reports") / "out", a module name for
  importlib). Comments and docstrings may point a reader to reports/... as prose.

Imports inside functions count as much as those at the top. The check parses the source, so
it sees what a module could import on any path, not only what one run happened to load.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path, PurePosixPath

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("compare", "particle_model", "smoluchowski_model", "reports")
# folder -> layer, the longest matching folder wins
FOLDERS = {
    "compare/base": "floor",
    "compare/physics": "physics",
    "particle_model": "particle_model",
    "smoluchowski_model": "smoluchowski_model",
    "compare/analysis": "comparison",
    "reports": "reports",
    "compare/cli": "cli",
}
RANK = {"floor": 0, "physics": 1, "particle_model": 2, "smoluchowski_model": 2,
        "comparison": 3, "reports": 4, "cli": 5}
FLOOR_LAYERS = ("floor", "physics")


def layer_of(rel: str | PurePosixPath) -> str:
    """The layer of a file, from its path relative to the repository root."""
    rel = PurePosixPath(rel)
    if rel == PurePosixPath("compare/__init__.py"):
        return "floor"
    for folder in sorted(FOLDERS, key=len, reverse=True):
        if rel.is_relative_to(folder):
            return FOLDERS[folder]
    raise AssertionError(f"{rel} is in no layer's folder ({', '.join(FOLDERS)}): "
                         f"move it into the folder of its layer")


def project_modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the packages under `root`: dotted name -> file."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = project_modules()


def package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rsplit(".", 1)[0]


def absolute(node: ast.ImportFrom, package: str) -> str:
    """The absolute module of `from ... import`, relative or not."""
    if not node.level:
        return node.module or ""
    up = package.split(".")
    up = up[: len(up) - node.level + 1]
    return ".".join(up + ([node.module] if node.module else []))


def known(target: str, modules: dict[str, Path]) -> str | None:
    """The project module `target` names, or the longest module it lies in."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target or None


def imported(name: str, path: Path, modules: dict[str, Path] = MODULES) -> set[str]:
    """Project modules the source of `name` imports, anywhere in the file (`from pkg import
    mod` counts as importing pkg.mod, not pkg: the package comes first in any case)."""
    package = package_of(name, path)
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = absolute(node, package)
            subs = {f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules}
            found.update(subs)
            if len(subs) < len(node.names):
                found.add(base)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def upward_imports(name: str, modules: dict[str, Path] = MODULES,
                   root: Path = ROOT) -> list[str]:
    """The imports of module `name` that do not point down, each with why."""
    path = modules[name]
    own = layer_of(path.relative_to(root))
    wrong = []
    for target in sorted(imported(name, path, modules)):
        where = known(target, modules)
        if where is None:
            continue
        other = layer_of(modules[where].relative_to(root))
        if other != own and RANK[other] >= RANK[own]:
            why = "beside" if RANK[other] == RANK[own] else "above"
            wrong.append(f"{target} ({other}, {why} {own})")
    return wrong


def import_graph(modules: dict[str, Path] = MODULES) -> dict[str, set[str]]:
    graph = {}
    for name, path in modules.items():
        targets = {known(t, modules) for t in imported(name, path, modules)}
        graph[name] = {t for t in targets if t is not None and t != name}
    return graph


def import_cycles(modules: dict[str, Path] = MODULES) -> list[list[str]]:
    """The strongly connected components of the import graph with more than one module
    (Tarjan's algorithm, iterative), each sorted; none where the imports form a DAG."""
    graph = import_graph(modules)
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return sorted(out)


def cycle_path(component: list[str], graph: dict[str, set[str]]) -> list[str]:
    """One cycle through the first module of a component, for the message."""
    start, inside = component[0], set(component)
    paths, seen = [[start]], {start}
    while paths:
        path = paths.pop(0)
        for nxt in sorted(graph[path[-1]] & inside):
            if nxt == start:
                return path + [start]
            if nxt not in seen:
                seen.add(nxt)
                paths.append(path + [nxt])
    return component


def test_every_module_has_a_layer():
    for path in MODULES.values():
        layer_of(path.relative_to(ROOT))


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_point_down(name):
    wrong = upward_imports(name)
    assert not wrong, f"{name} ({layer_of(MODULES[name].relative_to(ROOT))}) imports " + (
        ", ".join(wrong))


def test_no_import_cycle():
    graph = import_graph()
    cycles = [" -> ".join(cycle_path(c, graph)) for c in import_cycles()]
    assert not cycles, "modules that import each other: " + "; ".join(cycles)


def _tree(root: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return project_modules(root)


def test_the_check_sees_an_upward_import(tmp_path):
    """An import hidden in a function, relative or absolute, and one model importing the
    other; the folder alone gives each file its layer."""
    modules = _tree(tmp_path, {
        "compare/__init__.py": "",
        "compare/base/__init__.py": "",
        "compare/base/probe.py": "def f():\n    from compare.analysis import runner\n"
                                 "    from ..cli import main\n",
        "compare/analysis/__init__.py": "",
        "compare/analysis/runner.py": "from compare.base import probe\n",
        "compare/cli/__init__.py": "main = 1\n",
        "particle_model/__init__.py": "import smoluchowski_model\n",
        "smoluchowski_model/__init__.py": "",
    })
    assert upward_imports("compare.base.probe", modules, tmp_path) == [
        "compare.analysis.runner (comparison, above floor)", "compare.cli (cli, above floor)"]
    assert upward_imports("compare.analysis.runner", modules, tmp_path) == []
    assert upward_imports("particle_model", modules, tmp_path) == [
        "smoluchowski_model (smoluchowski_model, beside particle_model)"]
    with pytest.raises(AssertionError, match="no layer"):
        layer_of("compare/loose.py")


def test_the_check_sees_an_import_cycle(tmp_path):
    """A cycle through an import inside a function, across three modules, is found and
    named; a module importing its package's other modules alone is no cycle."""
    modules = _tree(tmp_path, {
        "reports/__init__.py": "",
        "reports/a.py": "def f():\n    from reports import b\n",
        "reports/b.py": "from .c import g\n",
        "reports/c.py": "import reports.a\n\ndef g():\n    pass\n",
        "reports/d.py": "from reports import a, b\n",
    })
    assert import_cycles(modules) == [["reports.a", "reports.b", "reports.c"]]
    assert cycle_path(["reports.a", "reports.b", "reports.c"], import_graph(modules)) == [
        "reports.a", "reports.b", "reports.c", "reports.a"]


# -- private names stay in their module -------------------------------------------------
# white-box tests of one module's own caches and branches, named here one by one
WHITE_BOX = {
    "tests/physics/test_shear.py": {"_crossing_one_group", "_crossing_two_groups"},
    "tests/smoluchowski_model/test_fast_start.py": {"_ghost_flux_factor", "_crossing_spline",
                                                    "_PAIR_BUCKET"},
}
OWNERS = (*PACKAGES, "tests")


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(path: Path, name: str) -> set[str]:
    """Private names that the module `name` (at `path`) takes from another project module:
    `from module import _private` (also relative, also a private module such as
    `package._module`), `module._private` and `monkeypatch.setattr(module, "_private")`
    or `monkeypatch.setattr("module._private")`."""
    tree = ast.parse(path.read_text())
    package = package_of(name, path)
    modules_of = {}                                # local name -> project module
    found = set()

    def ours(module: str) -> bool:
        return module.split(".")[0] in OWNERS

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = absolute(node, package)
            if not ours(base):
                continue
            found.update(p for p in base.split(".") if _private(p))
            for a in node.names:
                modules_of[a.asname or a.name] = f"{base}.{a.name}"
                if _private(a.name):
                    found.add(a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if ours(a.name):
                    found.update(p for p in a.name.split(".") if _private(p))
                modules_of[a.asname or a.name.split(".")[0]] = (
                    a.name if a.asname else a.name.split(".")[0])
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and ours(modules_of.get(base.id, "")):
                found.add(node.attr)
        # monkeypatch.setattr(module, "_private", ...) or ("module._private", ...)
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "setattr" and node.args):
            first, rest = node.args[0], node.args[1:]
            if (isinstance(first, ast.Name) and ours(modules_of.get(first.id, "")) and rest
                    and isinstance(rest[0], ast.Constant) and isinstance(rest[0].value, str)
                    and _private(rest[0].value)):
                found.add(rest[0].value)
            if (isinstance(first, ast.Constant) and isinstance(first.value, str)
                    and ours(first.value)):
                found.update(p for p in first.value.split(".") if _private(p))
    return found


TEST_FILES = sorted((ROOT / "tests").rglob("*.py"))


def _name_of(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@pytest.mark.parametrize("path", [*MODULES.values(), *TEST_FILES],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_uses_another_modules_private_names(path):
    rel = str(path.relative_to(ROOT))
    found = private_uses(path, _name_of(path)) - WHITE_BOX.get(rel, set())
    assert not found, (f"{rel} uses private names of another module: {sorted(found)} "
                       f"(make them public where they belong)")


def test_the_private_name_check_sees_a_use(tmp_path):
    src = tmp_path / "probe.py"
    src.write_text("from compare.analysis import runner\nfrom compare.base.scene import _hidden\n"
                   "from particle_model.engine import Simulation\n"
                   "from .data import _primary, rows\nfrom reports._page import provenance\n"
                   "import numpy as np\n"
                   "x = runner._alpha(1)\nSimulation._break_up\nnp._private_of_numpy\n"
                   "monkeypatch.setattr(runner, '_terminal', None)\n"
                   "monkeypatch.setattr('compare.analysis.runner._cache', None)\n"
                   "self._own\n")
    assert private_uses(src, "reports.study.probe") == {
        "_alpha", "_hidden", "_break_up", "_terminal", "_cache", "_primary", "_page"}


# -- the floor knows nothing of the reports ---------------------------------------------
def docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring nodes of a module, its classes and functions."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                out.add(id(body[0].value))
    return out


REPORTS = re.compile(r"\breports\b")


def reports_mentions(path: Path) -> list[str]:
    """Where the code of `path` names the reports: an import of them, or a string (not a
    docstring) that holds the word, such as a path or a module name."""
    tree = ast.parse(path.read_text())
    prose = docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, f"import {a.name}") for a in node.names
                      if a.name.split(".")[0] == "reports"]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "reports":
            found.append((node.lineno, f"from {node.module} import"))
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and id(node) not in prose and REPORTS.search(node.value)):
            found.append((node.lineno, repr(node.value)))
    return [f"line {n}: {what}" for n, what in sorted(found)]


FLOOR_MODULES = [p for p in MODULES.values() if layer_of(p.relative_to(ROOT)) in FLOOR_LAYERS]


@pytest.mark.parametrize("path", FLOOR_MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_floor_knows_nothing_of_the_reports(path):
    found = reports_mentions(path)
    assert not found, (f"{path.relative_to(ROOT)} names the reports (their places belong "
                       f"to compare.analysis.places): " + "; ".join(found))


def test_the_reports_check_sees_a_path(tmp_path):
    src = tmp_path / "probe.py"
    src.write_text('"""Pages go to reports/out (prose, allowed)."""\n'
                   "from pathlib import Path\n\nimport reports.pages\n"
                   'OUT = Path("reports") / "out"\n'
                   "def f():\n    '''the reports (prose)'''\n"
                   "    return 'reports.study', 'the reporter', 'reportsx'\n")
    assert reports_mentions(src) == ["line 4: import reports.pages", "line 5: 'reports'",
                                     "line 8: 'reports.study'"]
    assert FLOOR_MODULES and all("compare/base/" in str(p) or "compare/physics/" in str(p)
                                 or p.name == "__init__.py" for p in FLOOR_MODULES)
