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


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One cache of tiny-scale points shared by every figure (as in a real report run)."""
    return tmp_path_factory.mktemp("cache")


TINY = dict(scale="tiny", local=True, progress=False)
FIGURES = ["fig2_mean_size", "fig3_fragments", "fig4_gamma", "fig5_distributions_gamma",
           "fig6_N0", "fig7_distributions_N0", "fig8_df", "fig9_distributions_df"]
for _name in FIGURES:
    TESTED.add(_name)
TESTED.add("study")   # tests/test_study.py


@pytest.mark.parametrize("name", FIGURES)
def test_paper_figures_at_tiny_scale(name, cache, tmp_path):
    import importlib

    module = importlib.import_module(f"reports.{name}")
    path = module.main(tmp_path, root=cache, **TINY)
    assert path.exists() and path.stat().st_size > 10_000
    assert path.name == f"{name}.png"


@covers("paper")
def test_paper_report_at_tiny_scale(cache, tmp_path):
    from reports import paper

    page = paper.main(tmp_path, root=cache, **TINY).read_text()
    assert "## Findings of the paper" in page
    # every finding row carries a verdict, and the seeds and versions are stated
    section = page.split("## Findings of the paper", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "**" in line]
    verdicts = [r.rsplit("|", 2)[-2].strip() for r in rows]
    assert len(verdicts) >= 6
    assert set(verdicts) <= {"**reproduced**", "**not reproduced**"}
    assert "seeds:" in page and "versions:" in page
    for fig in FIGURES:
        assert f"{fig}.png" in page


@covers("quick")
def test_quick_report_at_tiny_scale(tmp_path):
    from compare.sweep import get_scale
    from reports import quick

    scene = get_scale("tiny").base_scene()
    page = quick.main(tmp_path, scene, progress=False).read_text()
    assert "## Agreement" in page and "alpha_inf" in page and "tau_inf" in page
    for fig in ("mean_size.png", "distribution.png", "fragments.png", "physics.md"):
        assert (tmp_path / fig).exists()


# modules of reports/ that are not a report: the registry and the drawing code the figures
# share (tested in tests/test_figures.py)
HELPERS = {"registry", "figures", "plots"}


def report_modules():
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(reports.__file__).parent)])
                  if not m.name.startswith("_") and not m.ispkg and m.name not in HELPERS)


def test_every_report_module_has_a_test():
    missing = set(report_modules()) - TESTED
    assert not missing, f"report modules without a test: {sorted(missing)}"


@pytest.mark.parametrize("name", report_modules())
def test_report_modules_have_main(name):
    import importlib

    module = importlib.import_module(f"reports.{name}")
    assert callable(getattr(module, "main", None))


@covers("kernels")
def test_kernel_figure_at_tiny_scale(cache, tmp_path):
    from reports import kernels

    path = kernels.main(tmp_path, root=cache, **TINY)
    assert path.name == "kernels.png" and path.stat().st_size > 10_000


@covers("measured_paper")
def test_measured_paper_page_from_decompositions_computed_before(tmp_path, monkeypatch):
    """The page holds each variant's decomposition as written (without its title and its
    own command) and the command that regenerates it; nothing is run when every
    decomposition is there."""
    from compare.decompose import decomposition_paths
    from compare.scene import load_scene
    from reports import measured_paper as mp

    monkeypatch.setattr(mp, "OUT", tmp_path / "out")
    monkeypatch.setattr(mp, "PAGE", tmp_path / "measured.md")
    for name, changes in mp.VARIANTS.items():
        md = decomposition_paths(tmp_path / "out" / name,
                                 load_scene("paper").updated(changes))["md"]
        md.parent.mkdir(parents=True)
        md.write_text(f"# title {name}\n\n| table of {name} |\n\nRegenerate: `elsewhere`\n")
    assert mp.main([]) == 0
    page = (tmp_path / "measured.md").read_text()
    for name in mp.VARIANTS:
        assert f"## {name}" in page and f"| table of {name} |" in page
        assert f"# title {name}" not in page
    assert "elsewhere" not in page and "python -m reports.measured_paper" in page
