"""The layers of the tree: every import points down (or within its own layer).

    floor        compare.scene, .field_rules, .memory, .errors, .io, .jit, .threads,
                 .options, .fields, .names, .progress, .keys, compare.physics.*
    models       particle_model.*, smoluchowski_model.* (neither imports the other)
    comparison   compare.observables, .agreement, .comparison, .measure, .measured_closure,
                 .measured_meanfield,
                 .decompose,
                 .calibrate, .calibration_solves, .sweep, .sweep_table, .cluster,
                 .runner, .folder, .answers
    reports      reports.*
    command line compare.cli, its package (the only one that knows every layer)

Imports inside functions count as much as those at the top. The check parses the source, so
it sees what a module could import on any path, not only what one run happened to load.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("compare", "particle_model", "smoluchowski_model", "reports")
FLOOR = {"compare.scene", "compare.field_rules", "compare.memory", "compare.errors",
         "compare.io", "compare.jit", "compare.threads", "compare.options", "compare.fields",
         "compare.names", "compare.physics", "compare.progress", "compare.keys", "compare"}
COMPARISON = {"compare.observables", "compare.agreement", "compare.comparison",
              "compare.measure", "compare.measured_closure", "compare.measured_meanfield",
              "compare.decompose",
              "compare.calibrate", "compare.calibration_solves", "compare.sweep",
              "compare.runner", "compare.folder", "compare.answers", "compare.cluster",
              "compare.sweep_table"}
RANK = {"floor": 0, "particle_model": 1, "smoluchowski_model": 1, "comparison": 2,
        "reports": 3, "cli": 4}


def layer(module: str) -> str:
    """The layer of a dotted module name of this project."""
    top = module.split(".")[0]
    if top in ("particle_model", "smoluchowski_model", "reports"):
        return top
    if module == "compare.cli" or module.startswith("compare.cli."):
        return "cli"
    two = ".".join(module.split(".")[:2])
    if two in COMPARISON:
        return "comparison"
    if two in FLOOR or module in FLOOR:
        return "floor"
    raise AssertionError(f"module {module} has no layer: add it to tests/test_layers.py")


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = modules()


def imported(name: str, path: Path) -> set[str]:
    """Project modules the source of `name` imports, anywhere in the file."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                up = up[: len(up) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            found.add(base)
            # `from compare import runner` imports the module compare.runner
            found.update(f"{base}.{a.name}" for a in node.names
                         if f"{base}.{a.name}" in MODULES)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def test_every_module_has_a_layer():
    for name in MODULES:
        layer(name)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_point_down(name):
    own = layer(name)
    wrong = []
    for target in sorted(imported(name, MODULES[name])):
        other = layer(target)
        if {own, other} == {"particle_model", "smoluchowski_model"}:
            wrong.append(f"{target} (the other model)")
        elif RANK[other] > RANK[own]:
            wrong.append(f"{target} ({other}, above {own})")
    assert not wrong, f"{name} ({own}) imports " + ", ".join(wrong)


def test_the_check_sees_an_upward_import(tmp_path):
    """The parser finds an import hidden in a function, relative or absolute."""
    src = tmp_path / "probe.py"
    src.write_text("def f():\n    from compare import runner\n    from . import cli\n")
    found = imported("compare.probe", src)
    assert {"compare.runner", "compare.cli"} <= found
    assert layer("compare.runner") == "comparison" and RANK["comparison"] > RANK["floor"]


# -- private names stay in their package ------------------------------------------------
# white-box tests of one module's own caches and branches, named here one by one
WHITE_BOX = {
    "tests/physics/test_shear.py": {"_crossing_one_group", "_crossing_two_groups"},
    "tests/smoluchowski_model/test_fast_start.py": {"_ghost_flux_factor", "_crossing_spline",
                                                    "_PAIR_BUCKET"},
}


def private_uses(path: Path, own: str) -> set[str]:
    """`name._private` or `from module import _private` in `path` where the module belongs
    to a project package other than `own`."""
    tree = ast.parse(path.read_text())
    modules_of = {}                                # local name -> project module
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:
                target = f"{node.module}.{a.name}"
                modules_of[a.asname or a.name] = target
                if (a.name.startswith("_") and not a.name.startswith("__")
                        and node.module.split(".")[0] in PACKAGES
                        and node.module.split(".")[0] != own):
                    found.add(a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                modules_of[a.asname or a.name.split(".")[0]] = (
                    a.name if a.asname else a.name.split(".")[0])
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in modules_of:
                top = modules_of[base.id].split(".")[0]
                if top in PACKAGES and top != own:
                    found.add(node.attr)
        # monkeypatch.setattr(module, "_private", ...) reaches in as much
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "setattr" and len(node.args) >= 2
                and isinstance(node.args[0], ast.Name) and node.args[0].id in modules_of
                and isinstance(node.args[1], ast.Constant)
                and isinstance(node.args[1].value, str)
                and node.args[1].value.startswith("_")):
            top = modules_of[node.args[0].id].split(".")[0]
            if top in PACKAGES and top != own:
                found.add(node.args[1].value)
    return found


TEST_FILES = sorted((ROOT / "tests").rglob("*.py"))


@pytest.mark.parametrize("path", [*MODULES.values(), *TEST_FILES],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_package_uses_another_packages_private_names(path):
    rel = str(path.relative_to(ROOT))
    found = private_uses(path, rel.split("/")[0]) - WHITE_BOX.get(rel, set())
    assert not found, f"{rel} uses private names of another package: {sorted(found)}"


def test_the_private_name_check_sees_a_use(tmp_path):
    src = tmp_path / "probe.py"
    src.write_text("from compare import runner\nfrom compare.scene import _hidden\n"
                   "from particle_model.engine import Simulation\n"
                   "x = runner._alpha(1)\nSimulation._break_up\n"
                   "monkeypatch.setattr(runner, '_terminal', None)\n")
    assert private_uses(src, "tests") == {"_alpha", "_hidden", "_break_up", "_terminal"}
    assert private_uses(src, "compare") == {"_break_up"}
