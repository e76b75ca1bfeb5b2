"""The shared command-line options: checked types and one-line errors naming the program."""

from __future__ import annotations

import argparse

import pytest

from compare.base.options import Parser, add_cluster, positive_float, positive_int


@pytest.mark.parametrize("prog, tool", [("compare run", "compare"),
                                        ("python -m reports.study fill", "reports.study")])
def test_an_error_is_one_line_naming_the_program(prog, tool, capsys):
    p = Parser(prog=prog)
    add_cluster(p, scheduler_help="s", workers_help="w")
    with pytest.raises(SystemExit) as info:
        p.parse_args(["--workers", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"{tool}: error: {prog}: argument --workers: '0' must be at least 1")
    assert err.rstrip().endswith(f"(see {prog} --help)")


@pytest.mark.parametrize("text", ["tcp://10.0.0.5:8786", "host:8786", "tls://a.b:1/"])
def test_scheduler_addresses_that_are_accepted(text):
    args = _cluster().parse_args(["--scheduler", text])
    assert args.scheduler == text


@pytest.mark.parametrize("text", ["http//x", "nowhere", "tcp://host", "host:port"])
def test_scheduler_addresses_that_are_refused(text):
    with pytest.raises(SystemExit):
        _cluster().parse_args(["--scheduler", text])


def _cluster():
    p = Parser(prog="compare sweep")
    add_cluster(p, scheduler_help="s")
    return p


def test_numbers():
    assert positive_int("3") == 3 and positive_float("0.5") == 0.5
    for bad in ("0", "-1", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            positive_int(bad)
    for bad in ("0", "-1e-3", "nan", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            positive_float(bad)
