"""``gatepose localize FLIGHT_DIR --map MAP (--model M | --labels) --out DIR``: gate-based
localisation fused with the IMU, scored with evo against the MoCap."""

from __future__ import annotations

import argparse

from gatepose.cli._common import (add_calibration_flag, add_corner_source_flags, add_count_flag, add_output_flags,
                                  add_pipeline_flags, calibration_of, emit, pipeline_config)


def _delay_ms(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected milliseconds, got {text!r}") from None
    if not (abs(v) < 1000.0):
        raise argparse.ArgumentTypeError(f"must be a finite delay under 1000 ms, got {text!r}")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "localize", help="localise a flight on a known gate map (ESKF + IMU), score it with evo",
        description="Run the error-state Kalman filter (IMU propagation, per-corner gate updates, "
                    "detections matched by the prediction), the per-frame multi-gate resection and "
                    "IMU-only dead reckoning over a TII flight; score each against the MoCap with evo "
                    "(APE/RPE after SE(3) alignment) and plot them.")
    p.add_argument("flight_dir", metavar="FLIGHT_DIR", help="TII flight folder (500 Hz CSV for the IMU)")
    p.add_argument("--map", default="mocap", metavar="MAP.json",
                   help="gate map: a `gatepose map` result JSON, a track file, or 'mocap' (the flight's gates); "
                        "its gates join the filter's state with the map's sigmas as their prior (a `gatepose map` "
                        "result: 2 cm / 3 deg per axis unless it gives map_sigma_m / map_sigma_deg)")
    add_corner_source_flags(p)
    add_pipeline_flags(p, skip=("mapper",))
    p.add_argument("--camera-delay-ms", type=_delay_ms, default=None, metavar="MS",
                   help="exposure time before the image timestamp on the IMU clock (default 5; "
                        "with --calibration: minus its time offset)")
    add_calibration_flag(p)
    add_count_flag(p, "--max-frames", "process at most N images")
    p.add_argument("--out", default=None, metavar="DIR", help="write localize.json/.md, localize.png and map_localized.json "
                                                                  "(the filter's final gate estimates, a track file) here")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gatepose.app.localize import LocalizeOptions, localize_flight
    from gatepose.atomic import ensure_writable_dir
    from gatepose.localization.localizer import LocalizerConfig

    config = pipeline_config(args)
    cal = calibration_of(args, "camera_delay_ms")
    if args.out is not None:
        ensure_writable_dir(args.out)
    delay_ms = 5.0 if args.camera_delay_ms is None else args.camera_delay_ms
    options = LocalizeOptions(map=args.map, localizer=LocalizerConfig(camera_delay_s=delay_ms / 1e3),
                              max_frames=args.max_frames, out_dir=args.out, calibration=cal)
    emit(localize_flight(args.flight_dir, config, model=args.model, use_labels=args.labels, options=options,
                         progress=not args.json), args)
    return 0
