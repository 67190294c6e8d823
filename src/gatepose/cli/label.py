"""``gatepose label``: make corner labels for a flight.

``gatepose label project FLIGHT_DIR``: project the MoCap gate poses into every frame
(one YOLO-pose TXT per frame plus a COCO keypoints JSON). Model-assisted labelling adds
its sub-commands from ``gatepose.cli.label_model`` when that module exists.
"""

from __future__ import annotations

import importlib

from gatepose.cli._common import add_calibration_flag, add_output_flags, calibration_of, emit
from gatepose.errors import ConfigError


def _project(args) -> int:
    from gatepose.gate import GateModel
    from gatepose.labelling.flight_labels import LabelConfig, label_flight
    from gatepose.labelling.projection import ProjectionConfig

    gm = GateModel()
    if args.inner_side is not None or args.outer_side is not None:
        base = GateModel()
        inner = args.inner_side if args.inner_side is not None else base.inner_side
        outer = args.outer_side if args.outer_side is not None else base.outer_side
        try:
            gm = GateModel(inner_side=inner, outer_side=outer)
        except ValueError as e:
            raise ConfigError(f"--inner-side/--outer-side: {e}") from None
    if args.extrinsics_key is not None and args.extrinsics_key not in ("ellipse", "lemniscate", "trackRATM", "piloted"):
        raise ConfigError(f"--extrinsics-key must be one of ellipse, lemniscate, trackRATM, piloted, "
                          f"got {args.extrinsics_key!r}")
    from pathlib import Path

    from gatepose.atomic import ensure_writable_dir

    if args.out is not None:
        ensure_writable_dir(args.out)
    elif Path(args.flight_dir).is_dir():  # labels go into the flight folder
        ensure_writable_dir(args.flight_dir, flag="FLIGHT_DIR")
    sm = args.mocap_smoothing_ms
    if sm is not None and not (sm == sm and 0 <= sm <= 1000):
        raise ConfigError(f"--mocap-smoothing-ms must be in [0, 1000], got {sm}")
    cal = calibration_of(args, "camera", "extrinsics", "extrinsics_key", "time_offset_ms")
    projection = ProjectionConfig(
        gate_model=gm, time_offset_s=cal.time_offset_s if cal else args.time_offset_ms / 1000.0,
        gate_source=args.gate_source, min_corners_in_image=args.min_corners, corner_order=args.corner_order,
        **({} if args.mocap_smoothing_ms is None else {"mocap_smoothing_ms": args.mocap_smoothing_ms}))
    config = LabelConfig(projection=projection, extrinsics_path=args.extrinsics, extrinsics_key=args.extrinsics_key,
                         write_coco=not args.no_coco)
    result = label_flight(args.flight_dir, out_dir=args.out, camera=cal.camera if cal else args.camera,
                          T_b_c=cal.T_b_c if cal else None, config=config, coco_path=args.coco,
                          overwrite=args.overwrite)
    emit(result, args)
    return 0


def register(subparsers) -> None:
    """Add ``label`` and its sub-commands to the top-level sub-parsers."""
    p = subparsers.add_parser("label", help="make corner labels for flights",
                              description="Make YOLO-pose corner labels for TII flights.")
    sub = p.add_subparsers(dest="label_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    q = sub.add_parser(
        "project", help="label a flight by projecting the MoCap gate poses",
        description="Project each gate's MoCap pose into every frame of a flight with "
                    "T_c_w = inv(T_w_b @ T_b_c): one YOLO-pose TXT per frame (same stem as the "
                    "JPEG) and a COCO keypoints JSON. Visibility: 0 outside the image / behind / "
                    "beyond the lens model, 1 occluded by a nearer solid (3D), 2 visible. MoCap "
                    "dropouts are counted and skipped.")
    q.add_argument("flight_dir", metavar="FLIGHT_DIR", help="a TII flight folder (e.g. .../flight-06a-ellipse)")
    q.add_argument("--out", metavar="DIR", default=None,
                   help="folder for the TXT labels (default: FLIGHT_DIR/label_<flight>, if it holds none yet)")
    q.add_argument("--overwrite", action="store_true",
                   help="without --out: replace the labels already in FLIGHT_DIR/label_<flight> "
                        "(all of them, dropout frames included)")
    q.add_argument("--coco", metavar="FILE", default=None,
                   help="COCO keypoints JSON path (default: next to the labels folder)")
    q.add_argument("--no-coco", action="store_true", help="do not write the COCO JSON")
    q.add_argument("--camera", metavar="FILE", default=None,
                   help="calibration JSON/NPZ (default: the built-in one matching the flight name)")
    q.add_argument("--extrinsics", metavar="FILE", default=None,
                   help="drone_to_camera.json (default: the built-in copy)")
    q.add_argument("--extrinsics-key", metavar="KEY", default=None,
                   help="rotation key: ellipse, lemniscate, trackRATM or piloted (default: from the flight name)")
    q.add_argument("--time-offset-ms", type=float, default=0.0, metavar="X",
                   help="label frame t with the MoCap pose at t + X ms (interpolated; default 0)")
    q.add_argument("--gate-source", choices=("rigid-body", "markers"), default="rigid-body",
                   help="gate poses from the MoCap rigid bodies or from their 4 markers")
    q.add_argument("--mocap-smoothing-ms", type=float, default=None, metavar="MS",
                   help="smooth the MoCap body poses in time over MS ms (a local quadratic) before "
                        "projecting, which removes most of the MoCap's per-sample noise; 0 = off "
                        "(default 90)")
    add_calibration_flag(q)
    q.add_argument("--inner-side", type=float, default=None, metavar="M",
                   help="inner opening side in metres (default 1.524)")
    q.add_argument("--outer-side", type=float, default=None, metavar="M",
                   help="outer frame side in metres (default 2.7)")
    q.add_argument("--corner-order", choices=("image", "upright"), default="image",
                   help="corner names: as they look in the image (default; a gate turned by more than "
                        "45 deg is named as it looks) or by the gate's own up (only the behind swap)")
    q.add_argument("--min-corners", type=int, default=1, metavar="N",
                   help="keep a gate with at least N corners in the image (1-4, default 1)")
    add_output_flags(q)
    q.set_defaults(func=_project)

    try:
        extra = importlib.import_module("gatepose.cli.label_model")
    except ModuleNotFoundError as e:
        if e.name != "gatepose.cli.label_model":
            raise
    else:
        extra.register_into(sub)
