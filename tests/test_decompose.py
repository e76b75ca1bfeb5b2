"""The 2 x 2 decomposition of the mean field's error (kernel x closure, theory x measured) on
a tiny scene: the table's structure, its files, the command and the report section, and
that each cell holds the numbers of the solve it names."""

import csv
import math
import warnings

import numpy as np
import pytest

from compare import cli
from compare.analysis import decompose, runner
from compare.analysis import measured_meanfield as mmf
from compare.analysis import observables as ob
from compare.analysis.comparison import compare_scene
from compare.base.scene import Scene
from reports import scene_page

# weak aggregates (gamma = 2) in a dense suspension: the mean field is steady by t ~ 70
TINY = Scene(name="tiny_decompose").updated({
    "particles.N0": 400, "particles.r1": 0.1, "aggregates.gamma": 2.0,
    "run.t_end": 8.0, "run.dt": 0.1, "run.realizations": 2, "run.window": 1.0,
    "run.output_interval": 0.1, "flow.kmax2": 2,
    "meanfield.kernel": "ghost", "meanfield.closure": "formation_crossing",
    "meanfield.grid": "sectional", "meanfield.max_size": 200})
LIMIT = 50 * TINY.run.t_end
CELLS = [(k, c) for k in decompose.PARTS for c in decompose.PARTS]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """The tiny scene's particle runs, written where `compare run` writes them."""
    out = tmp_path_factory.mktemp("decompose")
    runs = runner.run_particle(TINY, progress=False, out_dir=out)
    return out, runs


@pytest.fixture(scope="module")
def result(folder):
    _, runs = folder
    return decompose.decompose(TINY, runs, case_timeout=None, n_boot=50,
                               steady_limit=LIMIT)


def test_the_measured_closure_is_continued_past_its_tallies(result):
    """The measured closure fed to the cells: past its last dense class the theory's, whose
    rates reach every size, with every fragment column and the formation map carrying the
    parent's mass; the page says where it is continued and at what level."""
    info = result.breakup_info
    top = info["theory_beyond_size"]
    m = result.measured
    x = np.arange(1, m["rate"].size + 1.0)
    assert 1 <= top < x.size and info["ratio_to_theory"] > 0
    assert (m["rate"][top:] > 0).all()
    breaks = m["rate"] > 0
    np.testing.assert_allclose((x @ m["daughters"])[breaks], x[breaks], rtol=1e-9)
    np.testing.assert_allclose(x @ m["formation"], x, rtol=1e-9)
    np.testing.assert_array_equal(m["formation"][:, :top], np.eye(x.size)[:, :top])
    assert f"continued past size {top} by the theory closure" in result.table()


def test_the_table_has_four_cells_and_the_particles_as_reference(result):
    assert set(result.cells) == set(CELLS)
    assert result.kernel == "ghost" and result.closure == "formation_crossing"
    # the solves ran on the discrete grid (the tallies are per size) of the scene's end
    assert result.scene.meanfield.grid == "discrete"
    assert result.scene.meanfield.max_size == 200 and result.source == TINY
    assert result.alpha_particle.n == 2 and result.seeds == [0, 1]
    assert result.steady_limit == LIMIT
    assert 0.0 <= result.tv_noise <= 1.0
    # every cell's solve ends in a steady state (by t ~ 70, within the limit of 400): a cell
    # that failed, whatever its note says, fails here
    for key, cell in result.cells.items():
        assert cell.steady and math.isfinite(cell.mean_size_end), (key, cell.note)
        assert math.isfinite(cell.alpha_inf) and math.isfinite(cell.tau_inf), key
        assert 0.0 <= cell.tv_distance <= 1.0, key
    text = result.table()
    lines = text.splitlines()
    assert lines[2].startswith("| particles | (reference) |")
    a = result.alpha_particle       # rounded to its standard error
    assert f"| {ob.format_estimate(a.value, a.stderr)} |" in lines[2]
    for label in ("| theory (`ghost`) | theory (`formation_crossing`) |",
                  "| measured | theory (`formation_crossing`) |",
                  "| theory (`ghost`) | measured |", "| measured | measured |"):
        assert sum(line.startswith(label) for line in lines) == 1, label
    assert "| kernel: measured kernel row - theory row (theory closure) |" in text
    assert "| closure: measured closure row - theory row (theory kernel) |" in text
    assert "How to read it:" in text and "kernel's share" in text


def test_shares_are_differences_of_the_cells(result):
    sh = result.shares()
    tt, mt = result.cell("theory", "theory"), result.cell("measured", "theory")
    tm, mm = result.cell("theory", "measured"), result.cell("measured", "measured")
    for q in ("alpha_inf", "tau_inf", "tv_distance"):
        v = {k: getattr(c, q) for k, c in (("tt", tt), ("mt", mt), ("tm", tm), ("mm", mm))}
        np.testing.assert_equal(sh["kernel"][q], v["mt"] - v["tt"])
        np.testing.assert_equal(sh["closure"][q], v["tm"] - v["tt"])
        np.testing.assert_equal(sh["interaction"][q],
                                v["mm"] - v["mt"] - v["tm"] + v["tt"])
    np.testing.assert_equal(sh["error of theory x theory"]["alpha_inf"],
                            tt.alpha_inf - result.alpha_particle.value)


def test_each_cell_is_the_solve_it_names(result, folder):
    """theory x theory is `smoluchowski_model.solve` of the (discrete) scene, with its TV
    distance that of the agreement page for that solve; the measured cells are the solve
    with the measured kernel / closure `compare.analysis.measure` and
    `compare.analysis.measured_closure` build."""
    import smoluchowski_model as sm

    _, runs = folder
    scene = result.scene
    K = result.measured["kernel"]
    closure = sm.MeasuredClosure(result.measured["rate"], result.measured["daughters"],
                                 result.measured["formation"])
    steady_checked = False
    cases = {("theory", "theory"): {},
             ("measured", "theory"): {"kernel": K},
             ("theory", "measured"): {"closure": closure},
             ("measured", "measured"): {"kernel": K, "closure": closure}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for cell, kwargs in cases.items():
            ds = sm.solve(scene, steady_limit=result.steady_limit, **kwargs)
            c = result.cell(*cell)
            assert c.mean_size_end == float(ds["mean_size"].values[-1]), cell
            if not ds.attrs["steady"]:
                assert not c.steady and math.isnan(c.alpha_inf), cell
                continue
            assert c.steady, cell
            assert c.alpha_inf == pytest.approx(ds.attrs["alpha_inf"], rel=1e-9), cell
            assert c.tau_inf == pytest.approx(ds.attrs["tau_inf"], rel=1e-9), cell
            if cell == ("theory", "theory"):
                steady_checked = True
                comp = compare_scene(scene, runs, ds, n_boot=50)
                assert comp.alpha_particle == result.alpha_particle
                page_tv = float(comp.verdicts[2].statistic.split()[2].rstrip(","))
                assert c.tv_distance == pytest.approx(page_tv, abs=5e-4)
    assert steady_checked       # the scene's own mean field is steady: the check is real


def test_past_the_discrete_grid_the_cells_are_solved_on_a_sectional_one(folder, monkeypatch):
    """With the discrete grid capped below the automatic end (MAX_DISCRETE 16 here, where
    the runs' tallies need 64), the tallies stop there and the four cells run on the scene's
    sectional grid to the automatic grid's first end: each cell is the solve on that grid
    of what it names, every measured column carries its parent's mass on the pivots, the
    TV distance places the pivots as the agreement page does, and both the theory cell and
    the measured one agree with the discrete grid's."""
    import smoluchowski_model as sm
    from smoluchowski_model.grid import auto_max_size, grid_from_scene

    _, runs = folder
    auto = TINY.updated({"meanfield.max_size": "auto", "meanfield.discrete_below": 8})
    discrete = decompose.decompose(auto, runs, case_timeout=None, n_boot=50,
                                   steady_limit=LIMIT)
    assert discrete.scene.meanfield.grid == "discrete"
    assert discrete.scene.meanfield.max_size == 64
    monkeypatch.setattr(mmf, "MAX_DISCRETE", 16)
    sectional = decompose.decompose(auto, runs, case_timeout=None, n_boot=50,
                                    steady_limit=LIMIT)
    mf = sectional.scene.meanfield
    assert (mf.grid, mf.discrete_below, mf.max_size) == ("sectional", 8, auto_max_size(auto))
    grid = grid_from_scene(sectional.scene)
    x = grid.x
    m = sectional.measured
    assert m["kernel"].shape == (grid.K, grid.K) and m["rate"].shape == (grid.K,)
    assert x[x <= 16].size < 16                   # the tallies' sizes are not all pivots
    breaks = m["rate"] > 0
    np.testing.assert_allclose((x @ m["daughters"])[breaks], x[breaks], rtol=1e-9)
    np.testing.assert_allclose(x @ m["formation"], x, rtol=1e-9)
    assert f"the sectional grid to {mf.max_size} ({grid.K} pivots" in sectional.table()
    closure = sm.MeasuredClosure(m["rate"], m["daughters"], m["formation"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for cell, kwargs in {("theory", "theory"): {},
                             ("measured", "measured"): {"kernel": m["kernel"],
                                                        "closure": closure}}.items():
            ds = sm.solve(sectional.scene, steady_limit=LIMIT, **kwargs)
            c = sectional.cell(*cell)
            assert ds.attrs["steady"] == 1 and c.steady, cell
            assert c.alpha_inf == pytest.approx(ds.attrs["alpha_inf"], rel=1e-9), cell
            if cell == ("theory", "theory"):
                comp = compare_scene(sectional.scene, runs, ds, n_boot=50)
                page_tv = float(comp.verdicts[2].statistic.split()[2].rstrip(","))
                assert c.tv_distance == pytest.approx(page_tv, abs=5e-4)
    for cell in (("theory", "theory"), ("measured", "measured")):
        assert sectional.cell(*cell).alpha_inf == pytest.approx(
            discrete.cell(*cell).alpha_inf, rel=0.01), cell


def test_files_round_trip_and_hold_the_scene(result, tmp_path):
    paths = result.write(tmp_path, command="compare decompose tiny.toml")
    assert set(paths) == {"md", "csv", "nc"}
    assert paths["nc"].name == f"decomposition_{TINY.content_hash()}.nc"
    again = decompose.read_decomposition(tmp_path, TINY)
    assert again.source == TINY and again.scene == result.scene
    assert again.seeds == result.seeds and again.kernel_info == result.kernel_info
    for key in CELLS:
        a, b = again.cell(*key), result.cell(*key)
        for name in decompose.NUMBERS:
            np.testing.assert_equal(getattr(a, name), getattr(b, name))
        assert a.note == b.note
    assert again.table() == result.table()
    rows = list(csv.reader(paths["csv"].open()))
    assert rows[0][:2] == ["kernel", "closure"] and len(rows) == 6
    assert rows[1][0] == "particles"
    page = paths["md"].read_text()
    assert result.table() in page and "compare decompose tiny.toml" in page
    assert decompose.read_decomposition(tmp_path, TINY.updated({"aggregates.gamma": 5.0})) \
        is None


def test_compare_decompose_reuses_the_runs_and_the_report_shows_it(folder, monkeypatch,
                                                                   capsys, tmp_path):
    out, _ = folder
    solve = mmf.solve_with_timeout
    monkeypatch.setattr(mmf, "solve_with_timeout",      # in this process: fast
                        lambda scene, k, c, limit, timeout: solve(scene, k, c, limit, None))
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.to_toml())
    before = {p: p.stat().st_mtime_ns for p in out.glob("particle_*.nc")}
    assert cli.main(["decompose", str(path), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    note, *lines = printed.splitlines()     # the file leaves the unset optional fields out
    assert note.startswith(f"note: {path} does not set 2 fields")
    assert [line.split()[0] for line in lines[:2]] == ["kept", "kept"]
    assert "| measured | measured |" in printed and "How to read it:" in printed
    assert {p: p.stat().st_mtime_ns for p in out.glob("particle_*.nc")} == before
    for p in decompose.decomposition_paths(out, TINY).values():
        assert p.exists() and f"wrote {p}" in printed
    page = scene_page.scene_report(TINY, out, progress=False).read_text()
    section = page.split("## Which part of the mean field carries the error")[1]
    assert "| measured | measured |" in section and "2 particle realizations" in section
