"""Every command that writes an output folder checks it first: exit 3, one line naming it."""

from __future__ import annotations

import pytest

from gatepose.cli.main import main
from tests.test_atomic import unwritable_out


@pytest.mark.parametrize("argv", [
    ["synth", "flight", "--out", "{out}"],
    ["demo", "--out", "{out}"],
    ["dataset", "build", "--out", "{out}"],
    ["bag", "export", "{tmp}", "--out", "{out}"],
    ["bag", "process", "{tmp}", "--model", "m.onnx", "--out", "{out}"],
    ["label", "project", "{tmp}", "--out", "{out}"],
], ids=lambda a: " ".join(a[:2]))
def test_unwritable_out_is_one_line_exit_3(argv, tmp_path, capsys):
    out = unwritable_out(tmp_path)
    try:
        code = main([a.format(out=out, tmp=tmp_path) for a in argv])
    finally:
        (tmp_path / "ro").chmod(0o700)
    err = capsys.readouterr().err
    assert code == 3, err
    assert err.count("\n") == 1 and str(out) in err and "--out" in err
