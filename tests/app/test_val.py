"""gatepose val on a .pt without the train extra: one line naming the extra, exit 4."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from gatepose.errors import MissingDependencyError

TINY_PT = Path(__file__).resolve().parents[1] / "data" / "tiny-pose.pt"


@pytest.fixture()
def no_torch(monkeypatch):
    """As on an install without the train extra: ``import torch`` fails, find_spec is None."""
    for name in ("torch", "ultralytics"):
        monkeypatch.setitem(sys.modules, name, None)


def test_pt_without_the_train_extra_is_missing_dependency(no_torch, tmp_path):
    from gatepose.app.val import validate_model

    with pytest.raises(MissingDependencyError, match=r"tiny-pose\.pt: .*gatepose\[train\].*torch, ultralytics"):
        validate_model(TINY_PT, tmp_path / "data.yaml")


def test_cli_exit_4_one_line(no_torch, tmp_path, capsys):
    from gatepose.cli.main import main

    assert main(["val", "--model", str(TINY_PT), "--data", str(tmp_path / "data.yaml")]) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'gatepose[train]'" in err
