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


def int_at_least(minimum: int):
    """argparse ``type``: an int >= ``minimum``; argparse names the flag in the error
    ("argument --stride: must be an integer >= 1, got 0"), exit 3."""
    import argparse

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = f"int >= {minimum}"
    return parse


def input_size(text: str) -> int:
    """argparse ``type`` of a network input size: a multiple of 32, >= 32 (YOLO strides)."""
    import argparse

    value = int_at_least(32)(text)
    if value % 32:
        raise argparse.ArgumentTypeError(f"must be a multiple of 32 (>= 32), got {value}")
    return value


def fraction(text: str) -> float:
    """argparse ``type``: a float in [0, 1] (score and IoU thresholds)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text!r}") from None
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {value}")
    return value


#: ``args`` attribute -> dotted :class:`~gatepose.runtime.config.PipelineConfig` field of the
#: shared pipeline flags (:func:`add_pipeline_flags`).
PIPELINE_FLAGS = {"conf": "detector.conf", "iou": "detector.iou", "kpt_conf": "detector.kpt_conf",
                  "imgsz": "detector.imgsz", "backend": "detector.backend", "threads": "detector.threads",
                  "refine": "refine.mode", "crop_model": "refine.crop_model",
                  "crop_backend": "refine.crop_backend", "mapper": "mapper.kind", "int8": "detector.int8",
                  "crop_int8": "refine.crop_int8"}


def add_pipeline_flags(parser, *, skip: tuple = (), mapper_choices: tuple | None = None) -> None:
    """The pipeline settings of every command that runs the pipeline, as one argument group:
    ``-c/--config YAML`` (a :class:`~gatepose.runtime.config.PipelineConfig` file) and
    ``--conf --iou --kpt-conf --imgsz --backend --threads --int8 --refine --crop-model
    --crop-backend --crop-int8 --mapper`` on top of it (``skip``: flags the command defines its own way). Flags default
    to None, so the YAML file's value (else the dataclass default) holds unless given;
    :func:`pipeline_config` builds the config from the parsed arguments."""
    from gatepose.runtime.config import (BACKENDS, MAPPERS, REFINE_MODES, DetectorConfig, MapperConfig,
                                         RefinementConfig)
    from gatepose.runtime.quantize import INT8_MODES

    d, r = DetectorConfig, RefinementConfig
    g = parser.add_argument_group("pipeline settings (override -c/--config)")
    g.add_argument("-c", "--config", default=None, metavar="YAML",
                   help="pipeline config file (sections detector, refine, pnp, mapper) or a preset name: "
                        "'thesis' = the thesis' pipeline (--mapper paper --refine none)")
    flags = {
        "conf": dict(type=fraction, metavar="X", help=f"box score threshold (default {d.conf})"),
        "iou": dict(type=fraction, metavar="X", help=f"NMS IoU threshold (default {d.iou})"),
        "kpt_conf": dict(type=fraction, metavar="X",
                         help=f"corner confidence counted as visible for PnP (default {d.kpt_conf})"),
        "imgsz": dict(type=input_size, metavar="N", help="detector input size (default: the model's)"),
        "backend": dict(choices=BACKENDS, help="detector backend (default: by the model file, .onnx -> ort)"),
        "threads": dict(type=int_at_least(1), metavar="N", help=f"inference threads (default {d.threads})"),
        "int8": dict(choices=INT8_MODES,
                     help=f"run the detector's <stem>_int8.onnx (gatepose bench int8): on, auto = where it "
                          f"times faster on this machine and backend (default {d.int8})"),
        "refine": dict(choices=REFINE_MODES,
                       help=f"corner refinement on the full-resolution image (default {r.mode}): edge = line "
                            "fits, crop = the learned crop model, crop+edge = both"),
        "crop_model": dict(metavar="ONNX", help="crop model of the crop modes (default: the shipped one)"),
        "crop_backend": dict(choices=BACKENDS, help="backend of the crop model (default ort)"),
        "crop_int8": dict(choices=INT8_MODES, help=f"the crop model's <stem>_int8.onnx, as --int8 for the "
                                                   f"detector (default {r.crop_int8})"),
        "mapper": dict(choices=mapper_choices or MAPPERS,
                       help=f"paper = thesis Algorithms 1-2, track = SE(3) fusion (default {MapperConfig.kind})"),
    }
    for name, kw in flags.items():
        if name not in skip:
            g.add_argument("--" + name.replace("_", "-"), dest=name, default=None, **kw)
    parser.set_defaults(pipeline_flags=tuple(n for n in flags if n not in skip))


def pipeline_config(args, labels: bool = False, **extra):
    """The :class:`~gatepose.runtime.config.PipelineConfig` of ``-c/--config`` with the given
    pipeline flags (and ``extra`` dotted overrides) on top; ConfigError naming the field.
    ``labels``: the command maps labels (the Label baseline), which stay unrefined unless
    ``--refine`` or ``-c`` asks for a refinement."""
    from gatepose.runtime.config import MAPPERS, load_pipeline_config

    if labels and getattr(args, "refine", None) is None and getattr(args, "config", None) is None:
        extra = {"refine.mode": "none", **extra}
    given = getattr(args, "pipeline_flags", tuple(PIPELINE_FLAGS))  # a skipped flag's dest is the command's
    overrides = {PIPELINE_FLAGS[name]: getattr(args, name) for name in given
                 if getattr(args, name, None) is not None}
    if overrides.get("mapper.kind") not in (None, *MAPPERS):  # e.g. map's "both": not a config value
        del overrides["mapper.kind"]
    overrides.update(extra)
    return load_pipeline_config(getattr(args, "config", None), **overrides)


def add_count_flag(parser, name: str, help: str, *, default=None, aliases: tuple = ()) -> None:
    """One flag name per concept: ``--max-frames`` (frames of a flight, bag or benchmark run)
    or ``--max-images`` (images of a folder or dataset split), dest ``max_frames`` /
    ``max_images``. ``aliases``: old names, still accepted but hidden (deprecated, dropped
    after one release)."""
    import argparse

    if name not in ("--max-frames", "--max-images"):
        raise ValueError(f"count flags are --max-frames or --max-images, not {name}")
    dest = name[2:].replace("-", "_")
    parser.add_argument(name, type=int_at_least(1), default=default, metavar="N", help=help)
    for old in aliases:
        parser.add_argument(old, dest=dest, type=int_at_least(1), default=argparse.SUPPRESS, help=argparse.SUPPRESS)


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


def add_corner_source_flags(parser, labels_help: str = "use the flight's label TXTs",
                             model_help: str = "exported detector (.onnx or OpenVINO .xml)") -> None:
    """Where a flight's gate corners come from: ``--model M`` (the detector) or ``--labels``, one required."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", metavar="M", default=None, help=model_help)
    src.add_argument("--labels", action="store_true", help=labels_help)


def add_calibration_flag(parser) -> None:
    """``--calibration CALIB.json`` (``gatepose calibrate``'s file): camera, mount and time offset."""
    parser.add_argument("--calibration", metavar="CALIB.json", default=None,
                        help="a gatepose calibrate result: its camera, T_b_c and time offset replace the "
                             "built-in calibration, drone_to_camera.json and a zero offset")


def calibration_of(args, *clashing: str):
    """The :class:`~gatepose.calibration.result.Calibration` of ``--calibration`` (None without
    it); ConfigError when one of the ``clashing`` flags (dests) is given too."""
    if getattr(args, "calibration", None) is None:
        return None
    from gatepose.calibration.result import read_calibration
    from gatepose.errors import ConfigError

    given = [d for d in clashing if getattr(args, d, None) not in (None, 0, 0.0, False)]
    if given:
        raise ConfigError(f"--calibration sets camera, extrinsics and time offset: drop --{given[0].replace('_', '-')}")
    return read_calibration(args.calibration)
