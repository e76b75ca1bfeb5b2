"""Help that teaches: `compare show` gives every field's meaning, unit, allowed values and
where it enters; every option of every subcommand says its default; `sweep --help` says how
to run on a dask cluster."""

import argparse
import dataclasses
import inspect

import pytest

from compare import cli
from compare.base import fields
from compare.base import scene as sc
from compare.cli import commands


def _all_fields():
    for key, cls in sc.SECTIONS.items():
        for f in dataclasses.fields(cls):
            yield f"{key}.{f.name}", f


def test_every_field_has_a_unit_and_a_place_and_every_choice_a_meaning():
    for dotted, f in _all_fields():
        assert dotted in fields.FIELDS, f"{dotted} has no unit / place in compare/base/fields.py"
        unit, enters = fields.FIELDS[dotted]
        assert unit and enters
        if f.metadata["choices"] is not None:
            notes = fields.CHOICES.get(dotted, {})
            missing = [c for c in f.metadata["choices"] if not notes.get(c)]
            assert not missing, f"{dotted}: no meaning for {missing}"
    assert set(fields.FIELDS) == {d for d, _ in _all_fields()}


def test_show_lists_meaning_unit_range_choices_and_equations(capsys):
    assert cli.main(["show", "paper"]) == 0
    out = capsys.readouterr().out
    for dotted, f in _all_fields():
        assert f"  {f.name} = " in out, dotted
    for choice in sc.CLOSURES + sc.KERNELS + sc.RULES + sc.GRIDS + sc.SOLVERS:
        assert f"'{choice}':" in out, choice
    assert "'formation_crossing': F1 for new aggregates, F3" in out
    assert "unit l_f / tau_f" in out                     # W1
    assert "unit 1; allowed: a finite number in (1.0, 3.0)" in out   # df
    assert "allowed: 'auto' or an integer in [2, 100000000]" in out   # max_size
    assert "(Eq. 17)" in out and "(Eq. 19" in out and "(Eq. 22)" in out and "Eq. 24" in out
    assert "MODEL.md" not in out


def test_show_marks_what_a_partial_file_leaves_to_the_defaults(tmp_path, capsys, monkeypatch):
    (tmp_path / "mine.toml").write_text("[particles]\nN0 = 500\n[run]\nt_end = 4.0\n")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["show", "mine.toml", "--set", "aggregates.gamma=5"]) == 0
    out = capsys.readouterr().out
    lines = [line.split("   #")[0] for line in out.splitlines()]
    assert "  N0 = 500" in lines and "  t_end = 4.0" in lines
    assert "  gamma = 5.0   (set by --set)" in lines
    assert "  dt = 0.01   (default: not in the file)" in lines
    assert "from mine.toml" in lines[0]


def test_run_says_which_costly_fields_a_partial_file_leaves_out(tmp_path, capsys,
                                                                 monkeypatch):
    (tmp_path / "mine.toml").write_text("[particles]\nN0 = 500\n")
    monkeypatch.chdir(tmp_path)
    args = cli.build_parser().parse_args(["run", "mine.toml", "--set", "run.dt=0.05"])
    cli.note_defaults(args)
    out = capsys.readouterr().out
    # one line, the fields that set the cost first
    assert out.count("\n") == 1
    listed = out.split("marks them): ", 1)[1]
    assert listed.startswith("name = \"custom\", run.t_end = 500.0, run.realizations = 5, ")
    assert "particles.N0" not in out and "run.dt " not in out


def _subparsers():
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_option_of_every_subcommand_states_its_default(command):
    parser = _subparsers()[command]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"compare {command} {action.dest} has no help"
        if action.option_strings or action.nargs == "?":
            assert "default" in action.help, f"compare {command} {action.dest}: no default"
    parser.format_help()    # renders


def test_the_defaults_said_are_the_defaults():
    sub = _subparsers()
    by_dest = {c: {a.dest: a for a in p._actions} for c, p in sub.items()}
    assert by_dest["run"]["model"].default == "both"
    assert "(default: both)" in by_dest["run"]["model"].help
    # unset, so that a field sweep can refuse it; a paper sweep takes it as full
    assert by_dest["sweep"]["scale"].default is None
    assert "args.scale or \"full\"" in inspect.getsource(commands.cmd_sweep)
    assert "default: full" in by_dest["sweep"]["scale"].help
    assert by_dest["report"]["scale"].default == "reduced"
    assert "default: reduced" in by_dest["report"]["scale"].help


def test_sweep_help_explains_a_dask_cluster_step_by_step():
    text = _subparsers()["sweep"].format_help()
    for needle in ("dask scheduler", "dask worker", "tcp://HOST:8786", "pip install -e",
                   "filesystem", "--scheduler", "--nthreads 1", "points"):
        assert needle in text, needle


@pytest.mark.parametrize("args,needle", [
    (["sweep", "gamma", "--scale", "huge"], "--scale"),
    (["run", "quick", "--realizations", "0"], "--realizations"),
    (["run", "quick", "--realizations", "two"], "--realizations"),
    (["sweep", "gamma", "--workers", "-1"], "--workers"),
    (["sweep", "gamma", "--scheduler", "nowhere"], "--scheduler"),
    (["report", "paper", "--scheduler", "http//x"], "--scheduler"),
    (["run", "quick", "--model", "meanfield"], "--model"),
    (["report", "no_such_report"], "no_such_report"),
    (["report", "scene"], "needs a scene"),
    (["report", "benchmarks", "quick"], "takes no scene"),
    (["frobnicate"], "frobnicate"),
    (["sweep", "aggregates.gamma", "4", "-1"], "aggregates.gamma"),
    (["sweep", "aggregates.gama", "4"], "[aggregates] has df, gamma"),
    (["sweep", "viscosity"], "needs values"),
    (["sweep", "gamma", "4", "6", "--scale", "tiny"], "--scale belongs to the paper's"),
    (["sweep", "gamma", "--scene", "paper"], "take no --scene"),
    (["sweep", "aggregates.gamma", "4", "--model", "meanfield"], "--model"),
])
def test_bad_options_are_one_line_errors(args, needle, tmp_path, compare_inline,
                                        one_line_error):
    proc = compare_inline(args, tmp_path)
    assert proc.returncode == 2
    one_line_error(proc, needle)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args,needle", [(["run", "quick", "--realizations", "two"],
                                          "--realizations"),
                                         (["frobnicate"], "frobnicate")])
def test_a_fresh_process_refuses_bad_options_the_same_way(args, needle, tmp_path,
                                                          compare_cli, one_line_error):
    proc = compare_cli(args, tmp_path)
    assert proc.returncode == 2
    one_line_error(proc, needle)
    assert list(tmp_path.iterdir()) == []
