"""Every sub-command the CLI registers, fed inputs that must fail before any work starts
(issue 15, item 8): a missing input file, 0 / -1 / "abc" for each numeric option, an
unknown flag.

The commands come from walking ``build_parser()``'s argparse tree, so a new command is
covered without editing this file. Each case asserts the documented exit code (2 bad
data, 3 bad option, 4 missing extra), no traceback, the error on one line (argparse's
``usage:`` lines and their continuations aside) and nothing written to ``--out``.

No case runs real work: a value argparse accepts (say ``--seed 0``) is only fed together
with a missing input file, and commands with no input file to leave out get only the
values argparse itself refuses.
"""

from __future__ import annotations

import argparse

import pytest

from gatepose.cli.main import build_parser, main

UNKNOWN_FLAG = "--zz-no-such-flag"
BAD_NUMBERS = ("0", "-1", "abc")

# Commands with no required input path: the optional input that is left missing instead.
MISSING_INPUT_OPTION = {
    "synth scenes": "--domain-config",
    "synth benchmark": "--config",
    "dataset build": "--flights",
    "train": "--data",
    "bench speed": "--model",
    "demo": "--flight",
    "synth flight": "--errors",
}
# Commands with no input file at all: only the inputs argparse refuses are fed.
NO_MISSING_INPUT: dict = {}


def _leaves(parser, path=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield " ".join(path), parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


COMMANDS = dict(_leaves(build_parser()))


def _is_path(a) -> bool:
    return a.type is None and a.choices is None and a.nargs not in (0,)


def _base(cmd, parser, tmp_path):
    """The command's required arguments, each input path pointing at nothing."""
    argv = cmd.split()
    missing = str(tmp_path / "does-not-exist")
    has_missing = False
    for a in parser._actions:
        if isinstance(a, argparse._HelpAction) or not (a.required or not a.option_strings):
            continue
        flag = a.option_strings[-1] if a.option_strings else None
        if a.dest == "out":
            value = str(tmp_path / "out")
        elif a.choices is not None:
            value = str(list(a.choices)[0])
        elif a.type is not None:
            value = "1"
        else:
            value, has_missing = missing, True
        argv += [flag, value] if flag else [value]
    for group in parser._mutually_exclusive_groups:  # map's --model | --labels
        if group.required:
            a = group._group_actions[0]
            argv += [a.option_strings[-1]] + ([] if a.nargs == 0 else [missing])
            has_missing = has_missing or (a.nargs != 0 and _is_path(a))
    extra = MISSING_INPUT_OPTION.get(cmd)
    if extra:
        argv += [extra, missing]
        has_missing = True
    out = next((a for a in parser._actions if a.dest == "out"), None)
    if out is not None and not out.required:
        argv += [out.option_strings[-1], str(tmp_path / "out")]
    return argv, has_missing


def _numeric(a) -> bool:
    if a.type is None or not a.option_strings or a.nargs == 0:
        return False
    try:
        a.type("abc")
        return False
    except Exception:
        pass
    for probe in ("1", "0.5", "640"):
        try:
            a.type(probe)
            return True
        except Exception:
            continue
    return False


def _refused(a, value) -> bool:
    """Whether argparse itself refuses ``value`` for action ``a``."""
    try:
        got = a.type(value)
    except Exception:
        return True
    return a.choices is not None and got not in a.choices


def _cases():
    for cmd, parser in COMMANDS.items():
        yield pytest.param(cmd, "missing input", None, id=f"{cmd} missing input")
        yield pytest.param(cmd, "unknown flag", None, id=f"{cmd} unknown flag")
        for a in parser._actions:
            if _numeric(a):
                for v in BAD_NUMBERS:
                    flag = a.option_strings[-1]
                    yield pytest.param(cmd, "number", (a, flag, v), id=f"{cmd} {flag}={v}")


def test_every_command_has_an_input_to_leave_out(tmp_path):
    for cmd, parser in COMMANDS.items():
        if cmd in NO_MISSING_INPUT:
            continue
        _, has_missing = _base(cmd, parser, tmp_path)
        assert has_missing, (f"{cmd!r}: no input path to leave missing; add it to "
                             "MISSING_INPUT_OPTION or NO_MISSING_INPUT (with a reason)")
    assert set(MISSING_INPUT_OPTION) | set(NO_MISSING_INPUT) <= set(COMMANDS)


@pytest.mark.parametrize("cmd, kind, number", list(_cases()))
def test_bad_input_fails_on_one_line_before_work(cmd, kind, number, tmp_path, capsys):
    parser = COMMANDS[cmd]
    argv, has_missing = _base(cmd, parser, tmp_path)
    expect = {2, 3, 4}
    if kind == "missing input":
        if not has_missing:
            pytest.skip(NO_MISSING_INPUT.get(cmd, "no input path"))
    elif kind == "unknown flag":
        argv.append(UNKNOWN_FLAG)
        expect = {3}
    else:
        a, flag, v = number
        if _refused(a, v):
            expect = {3}
        elif not has_missing:
            pytest.skip(f"{flag}={v} is a valid value and {NO_MISSING_INPUT[cmd]}")
        argv.append(f"{flag}={v}")
    try:
        got = main(argv)
    except SystemExit as e:  # argparse
        got = e.code
    err = capsys.readouterr().err
    assert got in expect, f"{argv}: exit {got}\n{err}"
    assert "Traceback" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln and not ln.startswith(("usage:", " "))]
    assert len(lines) == 1 and ": error: " in lines[0], f"{argv}\n{err}"
    if kind == "unknown flag":  # the sub-command's usage, not the top-level one
        assert err.startswith(f"usage: {parser.prog}"), err
        assert UNKNOWN_FLAG in lines[0]
    if kind == "number" and got == 3 and _refused(number[0], number[2]):
        assert number[1] in lines[0], f"the error does not name {number[1]}: {err}"
    assert not (tmp_path / "out").exists(), f"{argv} wrote to --out"
