"""The ``gatepose`` command: one sub-command (group) per job, each a thin wrapper.

Every group lives in its own module ``gatepose.cli.<group>`` exposing
``register(subparsers)``, which adds its parser(s) and sets ``func`` to a callable
``func(args) -> int``. The callable parses nothing itself: it calls one library
function and prints the result object (``--json`` for JSON).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from gatepose.errors import ConfigError, GateposeError

# Order of the groups in --help.
GROUPS = ("label", "calibrate", "synth", "dataset", "train", "val", "export", "map", "bench", "report",
          "bag", "demo", "localize")


class GateposeArgumentParser(argparse.ArgumentParser):
    """argparse with gatepose's exit codes: a bad option exits with ConfigError's code (3,
    not argparse's 2, which means "bad data" here), and an unknown flag on a sub-command
    shows that sub-command's usage, not the top-level one."""

    _PARSED_BY = "_gatepose_parser"  # the innermost parser that ran (set on the namespace)

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(ConfigError.exit_code, f"{self.prog}: error: {message}\n")

    def parse_known_args(self, args=None, namespace=None):
        ns, extras = super().parse_known_args(args, namespace)
        if not hasattr(ns, self._PARSED_BY):  # sub-parsers finish first: the innermost wins
            setattr(ns, self._PARSED_BY, self)
        return ns, extras

    def parse_args(self, args=None, namespace=None):
        ns, extras = self.parse_known_args(args, namespace)
        parser = vars(ns).pop(self._PARSED_BY, self)
        if extras:
            parser.error("unrecognized arguments: " + " ".join(extras))
        return ns


def build_parser() -> argparse.ArgumentParser:
    parser = GateposeArgumentParser(
        prog="gatepose",
        description="Racing-gate corners, PnP gate poses and track maps (TII dataset format).",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=GateposeArgumentParser)
    for group in GROUPS:
        importlib.import_module(f"gatepose.cli.{group}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(levelname)s %(name)s: %(message)s")
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    from gatepose.cli import _common

    json_mode = bool(getattr(args, "json", False))
    real_stdout = sys.stdout
    if json_mode:  # stdout carries only the JSON document (see _common.JSON_STREAM)
        _common.JSON_STREAM, sys.stdout = real_stdout, sys.stderr
    try:
        return int(args.func(args) or 0)
    except GateposeError as e:
        print(f"gatepose {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `gatepose val --json | head`: the reader left, no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), real_stdout.fileno())  # not stderr, which --json swaps in
        return 141
    finally:
        if json_mode:
            sys.stdout, _common.JSON_STREAM = real_stdout, None


if __name__ == "__main__":
    sys.exit(main())
