"""Every report module runs at tiny size, and none is left without a test."""

import pkgutil
from pathlib import Path

import pytest

import reports
from compare.scene import load_scene

TESTED: set[str] = set()


def covers(name):
    def mark(fn):
        TESTED.add(name)
        return fn
    return mark


def tiny_scene():
    return load_scene("quick").updated({"flow.kmax2": 2})


@covers("physics")
def test_physics_page(tmp_path):
    from reports import physics

    page = physics.main(tmp_path, tiny_scene())
    text = page.read_text()
    for fig in ("aggregate_laws.png", "fragment_laws.png", "shear_law.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
        assert fig in text
    assert "regenerate:" in text and "hash" in text


def report_modules():
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(reports.__file__).parent)])
                  if not m.name.startswith("_") and not m.ispkg and m.name != "registry")


def test_every_report_module_has_a_test():
    missing = set(report_modules()) - TESTED
    assert not missing, f"report modules without a test: {sorted(missing)}"


@pytest.mark.parametrize("name", report_modules())
def test_report_modules_have_main(name):
    import importlib

    module = importlib.import_module(f"reports.{name}")
    assert callable(getattr(module, "main", None))
