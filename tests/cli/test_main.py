"""The ``gatepose`` command itself: every listed group exists and registers its command."""

from __future__ import annotations

import importlib

import pytest

from gatepose.cli.main import GROUPS, build_parser, main


def test_every_group_has_a_module():
    for group in GROUPS:
        assert callable(importlib.import_module(f"gatepose.cli.{group}").register)


def test_help_lists_every_group(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert all(g in text for g in GROUPS)
    assert "refine" not in GROUPS  # no group without a module


def test_a_broken_group_module_is_an_error_not_a_missing_command(monkeypatch):
    monkeypatch.setattr("gatepose.cli.main.GROUPS", ("label", "nonexistent_group"))
    with pytest.raises(ModuleNotFoundError):
        build_parser()


@pytest.mark.parametrize("argv, usage", [
    (["map", "FLIGHT", "--labels", "--no-such-flag"], "usage: gatepose map "),
    (["bench", "speed", "--no-such-flag"], "usage: gatepose bench speed "),
    (["synth", "flight", "--out", "x", "--bogus", "1"], "usage: gatepose synth flight "),
    (["map", "FLIGHT", "--labels", "--mapper", "nope"], "usage: gatepose map "),  # bad choice
    (["map", "FLIGHT"], "usage: gatepose map "),  # a required option missing
    (["--no-such-flag"], "usage: gatepose "),
])
def test_a_bad_option_shows_the_subcommand_usage_and_exits_3(argv, usage, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 3  # ConfigError's "bad option", not argparse's 2 ("bad data" here)
    err = capsys.readouterr().err
    assert err.startswith(usage), err
    assert err.rstrip().splitlines()[-1].startswith(usage.split("usage: ")[1].strip() + ": error: ")
    if "--no-such-flag" in argv:
        assert "unrecognized arguments: --no-such-flag" in err


def test_good_arguments_parse_without_the_parser_bookkeeping():
    args = build_parser().parse_args(["map", "FLIGHT", "--labels"])
    assert args.flight_dir == "FLIGHT" and not hasattr(args, "_gatepose_parser")
