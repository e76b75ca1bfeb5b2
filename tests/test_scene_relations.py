"""Fields that cannot work together are refused before anything runs, in one line that names
them: by the schema where no model could run the scene, by `check_runnable` (and so by
`compare run`, `compare quick`, `compare report scene`) where the models asked for cannot."""


import warnings

import pytest

from compare.analysis import runner, sweep
from compare.base import memory
from compare.base.scene import SceneError, check_runnable, load_scene, scene_names

TINY = {"particles.N0": 300, "particles.r1": 0.02, "run.dt": 0.05, "run.t_end": 2.0,
        "run.window": 1.0, "run.realizations": 1, "meanfield.max_size": 1000}

# refused by the schema itself: no model can run them
SCHEMA = [
    ({"particles.r1": 1.2}, ["particles.r1", "flow.L"]),
    ({"flow.L": 0.05}, ["particles.r1", "flow.L"]),
    ({"particles.r1": 0.5}, ["particles.N0", "particles.r1", "flow.L", "densest packing"]),
    ({"particles.N0": 10_000_000, "particles.r1": 0.09}, ["particles.N0", "particles.r1"]),
    ({"particles.a0": 600}, ["particles.a0", "particles.N0", "exceeds"]),
]

# refused for the models that cannot run them: (changes, models refused, needles)
RUNNABLE = [
    ({"run.t_end": 2.03}, ("particle",), ["run.t_end", "run.dt", "2.05"]),
    ({"run.dt": 0.3}, ("particle",), ["run.t_end", "run.dt"]),
    ({"run.output_interval": 0.07}, ("particle",), ["run.output_interval", "run.dt"]),
    ({"run.output_interval": 5.0}, ("particle", "smoluchowski"),
     ["run.output_interval", "run.t_end"]),
    ({"run.window": 10.0}, ("particle", "smoluchowski"), ["run.window", "run.t_end"]),
    ({"meanfield.kernel": "measured"}, ("smoluchowski",), ["meanfield.kernel"]),
    ({"meanfield.closure": "measured"}, ("smoluchowski",), ["meanfield.closure"]),
    ({"particles.a0": 3, "meanfield.max_size": 2}, ("smoluchowski",),
     ["particles.a0", "meanfield.max_size"]),
]


def _tiny():
    return load_scene("quick").updated(TINY)


@pytest.mark.parametrize("changes,needles", SCHEMA)
def test_the_schema_refuses_what_no_model_can_run(changes, needles):
    with pytest.raises(SceneError) as info:
        _tiny().updated(changes)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message


@pytest.mark.parametrize("changes,refused,needles", RUNNABLE)
def test_check_runnable_refuses_per_model(changes, refused, needles):
    scene = _tiny().updated(changes)      # a valid scene for the library
    for model in ("particle", "smoluchowski"):
        if model in refused:
            with pytest.raises(SceneError) as info:
                check_runnable(scene, model)
            assert "\n" not in str(info.value)
            for needle in needles:
                assert needle in str(info.value)
        else:
            check_runnable(scene, model)


def _toml(tmp_path, changes):
    """The tiny scene with `changes` as a TOML file (written field by field, so that a scene
    the schema refuses can be written too)."""
    from compare.base.scene import toml_value

    data = _tiny().to_dict()
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        data[section][key] = value
    lines = []
    for section in ("particles", "aggregates", "flow", "run", "meanfield"):
        lines.append(f"[{section}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in data[section].items() if v is not None]
    (tmp_path / "s.toml").write_text("\n".join(lines) + "\n")
    return "s.toml"


COMMANDS = {"run both": ["run", "{scene}", "--model", "both"],
            "run particle": ["run", "{scene}", "--model", "particle"],
            "report scene": ["report", "scene", "{scene}"],
            "quick": ["quick", "{scene}"]}


def _refusing_cases():
    """(command, case) pairs that must be refused: every schema case for every command;
    a runnability case for `run particle` only where the particle model cannot run it."""
    for command in sorted(COMMANDS):
        for case in range(len(RUNNABLE) + len(SCHEMA)):
            if (command == "run particle" and case < len(RUNNABLE)
                    and "particle" not in RUNNABLE[case][1]):
                continue
            yield command, case


def _refusal(tmp_path, command, case):
    """(arguments, needles) of one refusing case, its scene written into tmp_path."""
    if case < len(RUNNABLE):
        changes, refused, needles = RUNNABLE[case]
        sets = [x for k, v in changes.items() for x in ("--set", f"{k}={v}")]
        name = _toml(tmp_path, {})
    else:
        changes, needles = SCHEMA[case - len(RUNNABLE)]
        sets, name = [], _toml(tmp_path, changes)
    args = [a.format(scene=name) for a in COMMANDS[command]] + sets + ["--out", "o",
                                                                         "--quiet"]
    return args, needles


@pytest.mark.parametrize("command,case", list(_refusing_cases()))
def test_the_command_line_refuses_before_anything_runs(tmp_path, command, case,
                                                       compare_inline, one_line_error):
    args, needles = _refusal(tmp_path, command, case)
    proc = compare_inline(args, tmp_path)
    assert proc.returncode == 2, (args, proc.stderr)
    one_line_error(proc, *needles)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_fresh_process_refuses_the_same_way(tmp_path, command, compare_cli, one_line_error):
    """The first schema case of each command, in a fresh process."""
    args, needles = _refusal(tmp_path, command, len(RUNNABLE))
    proc = compare_cli(args, tmp_path)
    assert proc.returncode == 2, (args, proc.stderr)
    one_line_error(proc, *needles)
    assert not (tmp_path / "o").exists()


def test_existing_scenes_stay_valid_and_runnable():
    scenes = [load_scene(name) for name in scene_names()]
    for scale in sweep.SCALES:
        for name in sweep.SWEEP_PARAMETERS:
            scenes += [s for _, _, s in sweep.get_sweep(name, scale).scenes()]
        scenes += list(sweep.rule_scenes(scale).values())
    for scene in scenes:
        check_runnable(scene)


def test_a_mean_field_scene_may_stop_at_any_time():
    """The library solves the mean field to an arbitrary t_end (a benchmark stops at the
    reference's steady time): the particle-only step condition is not the schema's."""
    scene = load_scene("paper").updated({"run.t_end": 87.34215, "run.output_interval": 0.8734215})
    check_runnable(scene, "smoluchowski")
    with pytest.raises(SceneError, match="run.t_end"):
        check_runnable(scene, "particle")
    with pytest.raises(SceneError, match="run.t_end"):
        runner.run_models(scene, models="particle", out_dir="/nonexistent/never")


# a discrete grid of 10^8 sizes: 8 dense matrices of 10^16 float64 entries, 6e17 bytes,
# beyond the memory of any machine
HUGE = {"meanfield.grid": "discrete", "meanfield.max_size": 10**8}


def test_a_scene_is_runnable_whatever_the_machine_s_memory(monkeypatch):
    """Validity is the scene's own: a grid beyond this machine's memory is still a scene
    both models can run (elsewhere), refused by neither the schema nor check_runnable."""
    monkeypatch.setattr(memory, "physical_memory", lambda: 2.0 ** 30)
    scene = _tiny().updated(HUGE)
    assert memory.meanfield_memory(scene) > 1e17
    check_runnable(scene)
    check_runnable(scene, "smoluchowski")


@pytest.mark.parametrize("have,warned", [(2.0 ** 30, True), (2.0 ** 70, False),
                                         (None, False)], ids=["short", "enough", "unknown"])
def test_the_runner_warns_where_the_solve_needs_more_memory_than_the_machine(
        monkeypatch, have, warned):
    """The mean-field solve of the runner warns (and still runs) where its estimate exceeds
    this machine's memory; it says nothing where the memory suffices or is unknown."""
    import smoluchowski_model

    solved = []
    monkeypatch.setattr(memory, "physical_memory", lambda: have)
    monkeypatch.setattr(smoluchowski_model, "solve",
                        lambda scene, progress=False: solved.append(scene) or "result")
    scene = _tiny().updated({"meanfield.grid": "discrete", "meanfield.max_size": 20_000})
    assert memory.meanfield_memory(scene) == 8 * 8.0 * 20_000 ** 2     # 24 GiB
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert runner.run_smoluchowski(scene) == "result"
    shown = [w for w in caught if issubclass(w.category, memory.MemoryShortWarning)]
    assert solved == [scene]
    assert len(shown) == warned
    if warned:
        message = str(shown[0].message)
        for needle in ("meanfield.grid", "meanfield.max_size = 20000", "24 GiB", "1 GiB"):
            assert needle in message
