"""The command line: bad input is one line naming the field, exit status 2, nothing written."""


import pytest

from compare import cli
from compare.base.errors import NotSteady, UsageError


def test_scenes_lists_the_named_scenes(capsys):
    assert cli.main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "quick" in out


def test_show_applies_overrides(capsys):
    assert cli.main(["show", "paper", "--set", "aggregates.gamma=9.5",
                     "--set", "aggregates.rule=erosion"]) == 0
    out = capsys.readouterr().out
    assert "9.5" in out and "'erosion'" in out and "zeta used: 0.6" in out


BAD_TOML = {
    "empty.toml": "",
    "corrupt.toml": "[particles\nN0 = 3",
    "nan.toml": "[aggregates]\ndf = nan\n",
    "inf.toml": "[run]\ndt = inf\n",
    "negative.toml": "[particles]\nN0 = -4\n",
    "type.toml": '[aggregates]\ngamma = "strong"\n',
    "unknown.toml": "[flow]\nviscosity = 1.0\n",
}
NEEDLES = {"empty.toml": "empty", "corrupt.toml": "not valid TOML",
           "nan.toml": "aggregates.df", "inf.toml": "run.dt", "negative.toml": "particles.N0",
           "type.toml": "aggregates.gamma", "unknown.toml": "flow.viscosity"}


@pytest.mark.parametrize("name", sorted(BAD_TOML))
@pytest.mark.parametrize("command", ["show", "run"])
def test_bad_scene_files_are_one_line_errors_and_write_nothing(name, command, tmp_path,
                                                               compare_inline, one_line_error):
    (tmp_path / name).write_text(BAD_TOML[name])
    before = sorted(p.name for p in tmp_path.rglob("*"))
    proc = compare_inline([command, name], tmp_path)
    assert proc.returncode == 2
    one_line_error(proc, NEEDLES[name])
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("args,needle", [
    (["show", "no_such_scene"], "no_such_scene"),
    (["show", "paper", "--set", "particles.N0=nan"], "particles.N0"),
    (["show", "paper", "--set", "aggregates.df=-1"], "aggregates.df"),
    (["show", "paper", "--set", "aggregates.shape=1"], "aggregates.shape"),
    (["show", "paper", "--set", "gamma"], "section.field=value"),
    (["run", "paper", "--set", "run.dt=0"], "run.dt"),
    (["sweep", "no_such_sweep"], "no_such_sweep"),
])
def test_bad_arguments_are_one_line_errors(args, needle, tmp_path, compare_inline,
                                           one_line_error):
    proc = compare_inline(args, tmp_path)
    assert proc.returncode == 2
    one_line_error(proc, needle)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["show", "run"])
def test_a_fresh_process_refuses_a_bad_scene_file_the_same_way(command, tmp_path,
                                                                compare_cli, one_line_error):
    (tmp_path / "nan.toml").write_text(BAD_TOML["nan.toml"])
    proc = compare_cli([command, "nan.toml"], tmp_path)
    assert proc.returncode == 2
    one_line_error(proc, NEEDLES["nan.toml"])
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["nan.toml"]


@pytest.mark.parametrize("error, code, prefix", [
    (UsageError("calibrate: holdout every = 1 is out of range"), 2, "compare: error: "),
    (NotSteady("scene x reaches no steady state"), 1, "compare: error: "),
    (ValueError("not a usage error: a fault of the code"), 70, "compare: internal error: "),
    (ImportError("No module named 'h5netcdf'"), 70, "compare: internal error: "),
])
def test_errors_are_told_apart_by_type(monkeypatch, capsys, error, code, prefix):
    """A ProjectError is one line with its exit status; any other exception (a bare
    ValueError included) is a fault of the code: one line naming its type and --debug, exit
    status 70, and with --debug its traceback."""
    def fail(args):
        raise error

    real = cli.build_parser

    def parser():
        p = real()
        sub = next(a for a in p._actions if a.dest == "command")
        sub.choices["show"].set_defaults(func=fail)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main(["show", "paper"]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(prefix), err
    assert str(error) in err[0]
    if code == 70:
        assert type(error).__name__ in err[0] and "--debug" in err[0]
        with pytest.raises(type(error)):
            cli.main(["--debug", "show", "paper"])
