"""``gatepose report --benchmark DIR``: thesis Tables 4.2/4.3 side by side (Markdown + JSON)."""

from __future__ import annotations

import argparse

from gatepose.cli._common import add_count_flag, add_output_flags, add_pipeline_flags, emit, int_at_least, pipeline_config


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="thesis Tables 4.2/4.3: label vs prediction map error, paper vs track mapper",
        description="Map the benchmark's test flights (06 and 09) with their labels and with every "
                    "exported model in --models-dir, with both mappers, and print the mean +- std "
                    "translation error (cm) next to the thesis' numbers.")
    p.add_argument("--benchmark", required=True, metavar="DIR", help="benchmark folder (e.g. data/benchmark)")
    p.add_argument("--models-dir", default="models", metavar="DIR", help="exported .onnx models (default: models/)")
    p.add_argument("--flights", nargs="+", default=["06", "09"], help="flight numbers (default: 06 09)")
    add_pipeline_flags(p, skip=("imgsz", "mapper"))
    add_count_flag(p, "--max-frames", "quick look: at most N images per flight")
    p.add_argument("--stride", type=int_at_least(1), default=1)
    p.add_argument("--localize", nargs="+", default=[], metavar="JSON",
                   help="gatepose localize results (localize.json or its folder): add their APE/RPE table")
    p.add_argument("--out", default=None, metavar="DIR", help="write report.md, report.json and map plots here")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gatepose.evaluation.report import ReportOptions, build_report

    res = build_report(args.benchmark, models_dir=args.models_dir, out_dir=args.out, flights=args.flights,
                       config=pipeline_config(args), progress=not args.json,
                       options=ReportOptions(max_frames=args.max_frames, stride=args.stride,
                                             localize_results=tuple(args.localize)))
    emit(res, args)
    return 0
