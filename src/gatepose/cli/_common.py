"""Shared CLI plumbing: --json output, result printing. Only the CLI configures logging."""

from __future__ import annotations

import json
import sys
from typing import Any

from gatepose.jsonio import to_jsonable  # noqa: F401  (re-exported for the commands)


#: Where ``--json`` output goes. With ``--json`` the CLI points ``sys.stdout`` at stderr
#: while a command runs (libraries such as Ultralytics log to stdout) and sets this to the
#: real stdout, so stdout carries nothing but the JSON document.
JSON_STREAM = None


def add_refine_flag(parser, default: str = "none", crop_model: bool = True) -> None:
    """``--refine`` (the modes of gatepose.runtime.refiners) and ``--crop-model``."""
    from gatepose.runtime.refiners import REFINE_MODES

    parser.add_argument("--refine", choices=REFINE_MODES, default=default,
                        help=f"corner refinement on the full-resolution image (default {default}): edge = line "
                             "fits, crop = the learned crop model, crop+edge = both")
    if crop_model:
        parser.add_argument("--crop-model", default=None, metavar="ONNX",
                            help="crop model of the crop modes (default models/gatepose-corner-crop.onnx)")


def add_output_flags(parser) -> None:
    """Add ``--json`` (print the result object as JSON) to a sub-command parser."""
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def emit(result: Any, args, text: str | None = None) -> None:
    """Print ``result`` as JSON when ``--json`` was given, else ``text`` (or a summary)."""
    if getattr(args, "json", False):
        print(json.dumps(to_jsonable(result), indent=2), file=JSON_STREAM or sys.stdout)
    elif text is not None:
        print(text)
    elif hasattr(result, "summary"):
        print(result.summary())
    else:
        print(json.dumps(to_jsonable(result), indent=2))
