"""Fixtures shared by the test files: the command line in a fresh process or in this one,
and the check of its one-line errors; the property tests draw the same examples on every
run (a fixed seed, like every statistical test here)."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import pytest
from hypothesis import settings

from compare.base.threads import one_thread_env, set_wait_policy

settings.register_profile("fixed", derandomize=True)
settings.load_profile("fixed")


def pytest_configure(config):
    """The test suite is an entry point: it sets how idle OpenMP threads wait before a test
    module loads Numba."""
    set_wait_policy()


def pytest_collection_finish(session):
    """... and, where the collected tests loaded the mean field, its compilation cache."""
    if "smoluchowski_model" in sys.modules:
        sys.modules["smoluchowski_model"].enable_compilation_cache()


@pytest.fixture
def compare_cli():
    """compare_cli(args, cwd, timeout=300, **kw): `compare args` run in a fresh process in
    folder `cwd` with one thread, its output captured as text; the CompletedProcess."""
    def run(args, cwd, *, timeout: float = 300, env=None, **kw):
        return subprocess.run([sys.executable, "-m", "compare.cli", *args], cwd=cwd,
                              env=one_thread_env() if env is None else env,
                              capture_output=True, text=True, timeout=timeout, **kw)
    return run


@pytest.fixture
def compare_inline(monkeypatch, capsys):
    """compare_inline(args, cwd): `compare args` run in this process, in folder `cwd`, its
    exit status and output as `compare_cli` gives them (returncode, stdout, stderr). For the
    many cases of one refusal; `compare_cli` checks the same path in a fresh process."""
    from compare import cli

    def run(args, cwd):
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exc:           # argparse's own exit
            code = exc.code if isinstance(exc.code, int) else 1
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)
    return run


@pytest.fixture
def one_line_error():
    """one_line_error(proc, *needles): the command's stderr (warnings aside) is one line, an
    error or an interruption, with each needle in it and no traceback; returns the line."""
    def check(proc, *needles):
        lines = [line for line in proc.stderr.strip().splitlines()
                 if not line.startswith("compare: warning:")]
        assert len(lines) == 1, proc.stderr
        assert lines[0].startswith(("compare: error: ", "compare: inter")), lines[0]
        assert "Traceback" not in proc.stderr
        for needle in needles:
            assert needle in lines[0], lines[0]
        return lines[0]
    return check

