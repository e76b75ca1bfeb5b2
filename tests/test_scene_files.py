"""Scene files a user edits: `compare show NAME --toml` loads back to the same scene, the
schema's defaults are the paper scene's, `compare run`'s note lists every default a file
leaves, and a scene's name and path are checked before anything is written."""

import dataclasses
import tomllib

import pytest

from compare import cli
from compare.base import fields, keys
from compare.base.scene import SCENES_DIR, SECTIONS, Scene, SceneError, load_scene


def _show_toml(capsys, *argv) -> str:
    assert cli.main(["show", *argv, "--toml"]) == 0
    return capsys.readouterr().out


# -- the schema's defaults are the paper scene's ------------------------------------------
def test_every_schema_default_is_the_paper_scenes_value():
    paper = tomllib.loads((SCENES_DIR / "paper.toml").read_text())
    differ = []
    for key, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            if f.name in paper.get(key, {}) and paper[key][f.name] != f.default:
                differ.append(f"{key}.{f.name}: default {f.default!r}, paper.toml "
                              f"{paper[key][f.name]!r}")
    assert not differ, "schema defaults differ from compare/scenes/paper.toml: " + "; ".join(
        differ)
    # and so a scene of nothing but defaults is the paper scene
    assert Scene(name="paper") == load_scene("paper")


def test_the_defaults_that_used_to_differ_are_the_papers():
    # the mean field of a minimal scene file is the paper's: ghost kernel, F1 + F3, sectional
    minimal = Scene.from_toml("[particles]\nN0 = 500\n")
    assert (minimal.meanfield.kernel, minimal.meanfield.closure, minimal.meanfield.grid) == (
        "ghost", "formation_crossing", "sectional")
    assert minimal.run.t_end == 500.0


def test_particle_keys_do_not_follow_the_mean_field_defaults():
    # the keys of files written before the defaults became the paper's: still found
    assert keys.particle_key(load_scene("quick"), 0) == "d02eb3dd2b9e0507"
    assert keys.particle_key(load_scene("paper"), 3) == "098ea1dc0514da53"
    assert keys.particle_key(load_scene("paper").updated({"aggregates.rule": "erosion"}),
                             1) == "111df9bc0fe7c9b5"


def test_the_docs_say_the_defaults_are_the_papers():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "physics.md").read_text()
    assert "the schema's defaults" in text
    assert "[meanfield]" in text and "tests/test_scene_files.py" in text


# -- compare show --toml -----------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper", "quick"])
def test_show_toml_is_valid_toml_of_the_same_scene(name, capsys, tmp_path):
    text = _show_toml(capsys, name)
    tomllib.loads(text)                       # valid TOML
    assert Scene.from_toml(text) == load_scene(name)
    path = tmp_path / "copy.toml"
    path.write_text(text)
    assert load_scene(path) == load_scene(name)


def test_show_toml_of_a_changed_scene_loads_back_to_it(capsys, tmp_path):
    sets = ["aggregates.rule=erosion", "aggregates.zeta=0.3", "meanfield.renewal_time=2.5",
            "meanfield.max_size=500", "particles.St1=2e-7", "run.fragmentation=false",
            "aggregates.zeta_threshold=0", "name=my_erosion"]
    argv = ["quick"] + [a for s in sets for a in ("--set", s)]
    text = _show_toml(capsys, *argv)
    expected = load_scene("quick").updated(cli.parse_overrides(sets))
    assert expected != load_scene("quick")
    assert Scene.from_toml(text) == expected
    path = tmp_path / "mine.toml"
    path.write_text(text)
    assert load_scene(path) == expected
    # and the file of a scene from a file: the user's own scene round trips too
    assert Scene.from_toml(_show_toml(capsys, str(path))) == expected


def test_show_toml_comments_every_field_with_its_meaning(capsys):
    text = _show_toml(capsys, "paper")
    lines = text.splitlines()
    for key, cls in SECTIONS.items():
        assert f"[{key}]" in lines
        for f in dataclasses.fields(cls):
            comment = [ln for ln in lines if ln.startswith(f"# {f.name}: ")]
            assert comment, f"{key}.{f.name} has no comment"
            # its meaning as `compare show` gives it (the schema's doc unless fields.py
            # says more)
            meaning = fields.MEANINGS.get(f"{key}.{f.name}", f.metadata["doc"])
            assert comment[0].startswith(f"# {f.name}: {meaning}"), comment
    # an unset optional field is there, commented out, so the user can set it
    assert any(ln.startswith("# zeta =") for ln in lines)
    assert not any(ln.startswith("zeta =") for ln in lines)


# -- the note of compare run -------------------------------------------------------------
def _note_pairs(text: str) -> dict[str, str]:
    assert text.count("\n") == 1, text          # one line
    body = text.split("marks them): ", 1)[1].strip()
    pairs = {}
    for item in body.split(", "):
        dotted, _, value = item.partition(" = ")
        pairs[dotted] = value
    return pairs


def test_run_note_lists_every_default_the_file_leaves_out(tmp_path, capsys, monkeypatch):
    (tmp_path / "mine.toml").write_text("[particles]\nN0 = 500\n\n[meanfield]\n"
                                        "closure = \"renewal\"\n")
    monkeypatch.chdir(tmp_path)
    args = cli.build_parser().parse_args(["run", "mine.toml", "--set", "run.dt=0.05"])
    cli.note_defaults(args)
    pairs = _note_pairs(capsys.readouterr().out)
    every = {f"{k}.{f.name}" for k, cls in SECTIONS.items() for f in dataclasses.fields(cls)}
    assert set(pairs) == (every | {"name"}) - {"particles.N0", "meanfield.closure", "run.dt"}
    defaults = Scene()
    for dotted, value in pairs.items():
        if dotted == "name":
            assert tomllib.loads(f"v = {value}")["v"] == defaults.name
            continue
        section, _, key = dotted.partition(".")
        want = getattr(getattr(defaults, section), key)
        got = None if value == "unset" else tomllib.loads(f"v = {value}")["v"]
        assert got == want, dotted
    assert pairs["meanfield.kernel"] == '"ghost"' and pairs["run.t_end"] == "500.0"


def test_run_note_is_quiet_for_a_file_that_sets_everything(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "all.toml").write_text(load_scene("quick").updated(
        {"name": "all"}).to_toml())
    cli.note_defaults(cli.build_parser().parse_args(["run", "all.toml"]))
    out = capsys.readouterr().out
    # the writer omits only the unset optional fields: those, and nothing else, are noted
    assert _note_pairs(out) == {"aggregates.zeta": "unset", "meanfield.renewal_time": "unset"}


# -- names and paths ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../etc", "a/b", "..", ".hidden", "x..y", "a b",
                                  "back\\slash", "x" * 101, "-flag"])
def test_a_scene_name_must_be_a_file_name_safe_word(name):
    with pytest.raises(SceneError) as info:
        Scene(name=name)
    text = str(info.value)
    assert text.startswith(f"name = {name!r} is not allowed")
    assert "file-name-safe" in text and "letters, digits" in text and "\n" not in text


@pytest.mark.parametrize("name", ["quick", "paper_erosion_gamma_2", "quick_df_uniform_2.1",
                                  "paper_N0_1e+06", "My-Scene.v2"])
def test_good_names_are_kept(name):
    assert Scene(name=name).name == name


def test_a_bad_name_in_a_file_or_a_set_is_one_line_naming_the_field(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "../../etc"\n')
    assert cli.main(["run", str(bad), "--model", "smoluchowski", "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "name = '../../etc' is not allowed" in err
    assert not (tmp_path / "o").exists()
    assert cli.main(["show", "quick", "--set", "name=a/b"]) == 2
    assert "name = 'a/b' is not allowed" in capsys.readouterr().err


def test_a_directory_is_reported_as_a_directory(tmp_path, capsys):
    folder = tmp_path / "scenes.toml"
    folder.mkdir()
    for arg in (str(folder), str(tmp_path)):
        with pytest.raises(SceneError, match="is a directory, not a scene file"):
            load_scene(arg)
    assert cli.main(["show", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_a_named_scene_is_found_beside_a_folder_of_its_name(tmp_path, monkeypatch):
    # e.g. in reports/out, where `compare run quick` wrote the folder quick/
    (tmp_path / "quick").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_scene("quick") == load_scene(SCENES_DIR / "quick.toml")
    with pytest.raises(SceneError, match="is unknown"):
        load_scene("../quick")
