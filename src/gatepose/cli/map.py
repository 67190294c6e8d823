"""``gatepose map FLIGHT_DIR (--model M | --labels)``: map a flight and report the map error."""

from __future__ import annotations

import argparse

from gatepose.cli._common import (add_calibration_flag, add_corner_source_flags, add_count_flag, add_output_flags,
                                  add_pipeline_flags, calibration_of, emit, int_at_least, pipeline_config)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "map", help="map a flight (detector or labels -> PnP -> mapper) and report the map error",
        description="Run detection (--model) or take the flight's labels (--labels), PnP and the "
                    "mapper over a TII flight, match the map to the MoCap gates and report the "
                    "translation error (cm, mean +- std over the flight's updates, and the final "
                    "map's), rotation error modulo the gate symmetry, missed and spurious gates.")
    p.add_argument("flight_dir", metavar="FLIGHT_DIR", help="TII flight folder")
    add_corner_source_flags(p, "use the flight's label TXTs (Label baseline; unrefined unless --refine or -c says)")
    add_pipeline_flags(p, mapper_choices=("paper", "track", "both"))
    p.add_argument("--gate-source", choices=("rigid-body", "markers"), default="rigid-body",
                   help="MoCap gate poses from the rigid-body columns or the markers")
    add_count_flag(p, "--max-frames", "process at most N images")
    p.add_argument("--stride", type=int_at_least(1), default=1, help="process every k-th image")
    p.add_argument("--strip", type=int_at_least(0), default=8, metavar="N",
                   help="with --out: detections.jpg of N overlays, frames with gates in view, half of them the hardest "
                        "(default 8; 0: none)")
    p.add_argument("--out", default=None, metavar="DIR", help="write JSON, Markdown and the map plot here")
    add_calibration_flag(p)
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gatepose.evaluation.map_error import MapOptions, map_flight_all

    from gatepose.atomic import ensure_writable_dir

    config = pipeline_config(args, labels=args.labels)
    if args.out is not None:
        ensure_writable_dir(args.out)  # before the flight is processed, not after
    mappers = ("paper", "track") if args.mapper == "both" else None
    cal = calibration_of(args)
    options = MapOptions(max_frames=args.max_frames, stride=args.stride, gate_source=args.gate_source,
                         strip_frames=args.strip, out_dir=args.out, camera=cal and cal.camera,
                         T_b_c=cal and cal.T_b_c, time_offset_s=cal.time_offset_s if cal else 0.0)
    results = map_flight_all(args.flight_dir, config, model=args.model, use_labels=args.labels, mappers=mappers,
                             options=options, progress=not args.json)
    if len(results) == 1:
        emit(results[0], args)
    else:
        emit({"results": results}, args, text="\n\n".join(r.summary() for r in results))
    return 0
