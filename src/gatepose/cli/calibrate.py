"""``gatepose calibrate FLIGHT_DIR (--labels | --model M) --out CALIB.json``: the camera
mount, the camera-MoCap time offset and intrinsic corrections of a flight, from its gate
corners (labels or the detector's refined corners) and its MoCap."""

from __future__ import annotations

from gatepose.cli._common import (add_corner_source_flags, add_output_flags, add_pipeline_flags, emit, int_at_least,
                                  pipeline_config)


def _run(args) -> int:
    from gatepose.atomic import ensure_writable_parent
    from gatepose.calibration import CalibrationConfig, CalibrationInputs, calibrate_flight, write_calibration

    config = CalibrationConfig(time_offset=not args.no_time_offset, focal=args.focal,
                               principal_point=not args.no_principal_point, bootstrap=args.bootstrap,
                               max_frames=args.max_frames, max_offset_ms=args.max_offset_ms,
                               gate_marker_mm=args.gate_marker_mm, gate_rigid_mm=args.gate_rigid_mm,
                               gate_rigid_deg=args.gate_rigid_deg)
    inputs = CalibrationInputs(camera=args.camera, extrinsics=args.extrinsics, extrinsics_key=args.extrinsics_key,
                               gate_source=args.gate_source)
    pipeline = pipeline_config(args) if args.model else None
    ensure_writable_parent(args.out)
    result = calibrate_flight(args.flight_dir, config, inputs=inputs, model=args.model, pipeline=pipeline,
                              stride=args.stride, progress=not args.json)
    write_calibration(args.out, result)
    emit(result, args, text=result.summary() + f"\n  -> {args.out}")
    return 0


def register(subparsers) -> None:
    """Add ``calibrate`` to the top-level sub-parsers."""
    from gatepose.calibration.flight import CalibrationInputs
    from gatepose.calibration.model import FOCAL_MODES
    from gatepose.calibration.solve import CalibrationConfig

    p = subparsers.add_parser(
        "calibrate", help="estimate camera mount, time offset and intrinsics from a flight's gate corners",
        description="Minimise the reprojection error of the MoCap gate corners against the image corners "
                    "(--labels: the flight's label TXTs; --model: the detector's refined corners) over the "
                    "whole flight: camera-to-body rotation and translation, the camera-MoCap time offset "
                    "(MoCap interpolated in time), focal scales and principal point. Robust loss, outlier "
                    "rejection, the gate's symmetries, a standard deviation per parameter. Writes one JSON "
                    "in the shapes of drone_to_camera.json and the camera calibration plus time_offset_s, "
                    "which label project, map and bag take as --calibration.")
    p.add_argument("flight_dir", metavar="FLIGHT_DIR", help="a TII flight folder")
    add_corner_source_flags(p, "calibrate from the flight's label TXTs",
                            "detector (.onnx / OpenVINO .xml): its corners")
    p.add_argument("--out", required=True, metavar="CALIB.json", help="the calibration file to write")
    p.add_argument("--camera", metavar="FILE", default=None,
                   help="nominal calibration JSON/NPZ (default: the built-in one matching the flight name)")
    p.add_argument("--extrinsics", metavar="FILE", default=None, help="nominal drone_to_camera.json")
    p.add_argument("--extrinsics-key", metavar="KEY", default=None,
                   choices=("ellipse", "lemniscate", "trackRATM", "piloted"),
                   help="nominal rotation key (default: from the flight name)")
    p.add_argument("--gate-source", choices=("markers", "rigid-body"), default=CalibrationInputs.gate_source,
                   help="MoCap gate poses from each gate's 4 markers (the rigid bodies where a flight has no "
                        "marker data, said in the notes) or from the rigid bodies (default: %(default)s)")
    d = CalibrationConfig()
    p.add_argument("--gate-marker-mm", type=float, default=d.gate_marker_mm, metavar="MM",
                   help="the gates' definition prior for marker gates: each marker coordinate's error, the "
                        "same in every frame, propagated into the std (default: %(default)s; 0: none)")
    p.add_argument("--gate-rigid-mm", type=float, default=d.gate_rigid_mm, metavar="MM",
                   help="the same for rigid-body gates: position error per axis (default: %(default)s)")
    p.add_argument("--gate-rigid-deg", type=float, default=d.gate_rigid_deg, metavar="DEG",
                   help="the same for rigid-body gates: rotation error per axis (default: %(default)s)")
    p.add_argument("--focal", choices=FOCAL_MODES, default="per-axis",
                   help="focal correction: none, common (one scale) or per-axis (default)")
    p.add_argument("--no-principal-point", action="store_true", help="keep the principal point fixed")
    p.add_argument("--no-time-offset", action="store_true", help="keep the time offset at 0")
    p.add_argument("--max-offset-ms", type=float, default=40.0, metavar="MS",
                   help="search the time offset within +-MS (default 40)")
    p.add_argument("--bootstrap", type=int_at_least(0), default=0, metavar="N",
                   help="also a block-bootstrap uncertainty from N resamples (default 0: Jacobian only)")
    p.add_argument("--max-frames", type=int_at_least(1), default=None, metavar="N",
                   help="use at most N labelled frames, evenly spread")
    p.add_argument("--stride", type=int_at_least(1), default=1, help="with --model: detect on every k-th image")
    add_pipeline_flags(p, skip=("mapper",))
    add_output_flags(p)
    p.set_defaults(func=_run)
