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
