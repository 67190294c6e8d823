"""Out-of-range option values are refused by argparse naming the flag the user typed, exit 3."""

from __future__ import annotations

import argparse

import pytest

from gatepose.cli._common import fraction, input_size, int_at_least
from gatepose.cli.main import main


@pytest.mark.parametrize("argv, flag", [
    (["bench", "speed", "--imgsz", "0"], "--imgsz"),
    (["bench", "speed", "--imgsz", "224", "100"], "--imgsz"),  # not a multiple of 32
    (["bench", "speed", "--max-frames", "0"], "--max-frames"),
    (["bench", "speed", "--frames", "0"], "--frames"),  # the hidden alias names itself
    (["bench", "speed", "--warmup", "-1"], "--warmup"),
    (["bench", "speed", "--threads", "0"], "--threads"),
    (["map", "F", "--labels", "--stride", "0"], "--stride"),
    (["map", "F", "--labels", "--strip", "-1"], "--strip"),
    (["map", "F", "--labels", "--max-frames", "-3"], "--max-frames"),
    (["map", "F", "--labels", "--conf", "2"], "--conf"),
    (["map", "F", "--labels", "--iou", "nan"], "--iou"),
    (["map", "F", "--labels", "--imgsz", "0"], "--imgsz"),
    (["demo", "--stride", "0"], "--stride"),
    (["report", "--stride", "0"], "--stride"),
    (["dataset", "build", "--out", "x", "--val-stride", "0"], "--val-stride"),
    (["synth", "flight", "--out", "x", "--workers", "0"], "--workers"),
    (["synth", "scenes", "--out", "x", "--n", "0"], "--n"),
    (["export", "m.pt", "--imgsz", "33"], "--imgsz"),
    (["val", "m.onnx", "--imgsz", "-32"], "--imgsz"),
])
def test_bad_values_name_the_flag_and_exit_3(argv, flag, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 3
    last = capsys.readouterr().err.rstrip().splitlines()[-1]
    assert f"argument {flag}" in last and "must be" in last, last


def test_the_types_accept_what_they_should():
    assert int_at_least(1)("3") == 3 and int_at_least(0)("0") == 0
    assert input_size("224") == 224 and fraction("0") == 0.0 and fraction("1") == 1.0
    for parse, text in ((int_at_least(1), "0"), (int_at_least(1), "x"), (input_size, "16"),
                        (fraction, "1.5"), (fraction, "inf")):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)
