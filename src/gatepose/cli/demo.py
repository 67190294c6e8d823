"""``gatepose demo``: simulate a short flight, detect, PnP, map with both mappers, report."""

from __future__ import annotations

import argparse

from gatepose.cli._common import (add_count_flag, add_output_flags, add_pipeline_flags, emit, int_at_least,
                                 pipeline_config)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="end-to-end demo: short simulated flight -> detector -> PnP -> both mappers -> report",
        description="With no arguments: simulate a short test flight, run the shipped default model "
                    "(models/*.onnx; without one, the flight's labels), PnP and both mappers, print "
                    "the error table and write runs/demo/ (map plot, detection strip, JSON).")
    p.add_argument("--flight", default=None, metavar="DIR", help="use this TII flight instead of simulating one")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--model", default=None, metavar="M", help="detector (.onnx / .xml); default: models/*.onnx")
    src.add_argument("--labels", action="store_true", help="use the flight's labels instead of a detector")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="simulated flight length (s)")
    p.add_argument("--seed", type=int, default=0)
    add_count_flag(p, "--max-frames", "process at most N images")
    p.add_argument("--stride", type=int_at_least(1), default=1, help="process every k-th image")
    p.add_argument("--strip", type=int_at_least(0), default=8, metavar="N", help="overlay images in the strip")
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="report folder (default: runs/demo)")
    add_pipeline_flags(p, skip=("mapper",))  # both mappers, always
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gatepose.app.demo import DemoOptions, run_demo
    from gatepose.atomic import ensure_writable_dir

    config = pipeline_config(args, labels=args.labels)
    ensure_writable_dir(args.out)
    options = DemoOptions(flight_dir=args.flight, model=args.model, use_labels=args.labels,
                          duration_s=args.duration, seed=args.seed, max_frames=args.max_frames,
                          stride=args.stride, strip_frames=args.strip)
    res = run_demo(args.out, config, options, progress=not args.json)
    emit(res, args)
    return 0
