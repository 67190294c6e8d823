"""``gatepose bag``: ROS 2 bags without ROS (rosbags).

``gatepose bag export FLIGHT_DIR --out BAG``: a TII flight as a standard ROS 2 bag.
``gatepose bag process BAG --model M --out OUT.mcap``: replay a bag through the
detector, PnP and mapper; write detections, gate poses and the map (definitions
embedded) to an MCAP file. ``gatepose bag info BAG``: the topics of a bag.
"""

from __future__ import annotations

import math

from gatepose.cli._common import (add_calibration_flag, add_count_flag, add_output_flags, add_pipeline_flags,
                                  calibration_of, emit, pipeline_config)
from gatepose.errors import ConfigError, InputError


def _camera(arg):
    """``--camera``: a preset name or a calibration file (None: automatic)."""
    if arg is None:
        return None
    from gatepose.camera import PRESETS, Camera, CameraError

    try:
        return Camera.preset(arg) if arg in PRESETS else Camera.from_file(arg)
    except CameraError as e:
        raise InputError(f"--camera: {e}") from None


def _export(args) -> int:
    from gatepose.atomic import ensure_writable_parent
    from gatepose.ros.bags import ExportConfig, export_bag

    ensure_writable_parent(args.out)  # an MCAP file or a bag folder
    cal = calibration_of(args, "camera", "extrinsics", "extrinsics_key")
    config = ExportConfig(storage=args.format, compressed=args.compressed, state_rate=args.state_rate,
                          camera=cal.camera if cal else _camera(args.camera), T_b_c=cal and cal.T_b_c,
                          extrinsics=args.extrinsics, extrinsics_key=args.extrinsics_key, distro=args.distro,
                          time_offset_s=cal.time_offset_s if cal else 0.0)
    result = export_bag(args.flight_dir, args.out, config, overwrite=args.overwrite, progress=not args.json)
    emit(result, args)
    return 0


def _process(args) -> int:
    from gatepose.atomic import ensure_writable_parent
    from gatepose.ros.bags import BagOptions, process_bag

    if args.gate_side is not None and not (math.isfinite(args.gate_side) and args.gate_side > 0):
        raise ConfigError(f"--gate-side must be a positive number of metres, got {args.gate_side}")
    ensure_writable_parent(args.out)
    from gatepose.ros.logic import SyncConfig

    cal = calibration_of(args, "camera", "extrinsics", "extrinsics_key")
    sync = SyncConfig(mode=args.sync, tolerance_s=args.sync_tolerance_ms / 1000.0,
                      time_offset_s=cal.time_offset_s if cal else 0.0)
    options = BagOptions(image_topic=args.image_topic, pose_topic=args.pose_topic, sync=sync, T_b_c=cal and cal.T_b_c,
                         msg_dirs=tuple(args.msg_dir or ()), distro=args.distro,
                         camera=cal.camera if cal else _camera(args.camera),
                         extrinsics=args.extrinsics, extrinsics_key=args.extrinsics_key,
                         gate_side_m=args.gate_side, copy_inputs=args.copy_inputs, overwrite=args.overwrite,
                         max_frames=args.max_frames)
    result = process_bag(args.bag, args.model, args.out, pipeline_config(args), options=options,
                         progress=not args.json)
    emit(result, args)
    return 0


def _info(args) -> int:
    from gatepose.ros.bags import bag_topics, open_bag

    with open_bag(args.bag, args.msg_dir or (), args.distro) as (reader, _):
        topics = bag_topics(reader)
    result = {"bag": args.bag, "topics": {t: {"type": typ, "messages": n} for t, (typ, n) in topics.items()}}
    text = "\n".join([f"{args.bag}:"] + [f"  {t:36s} {typ:40s} {n:7d}" for t, (typ, n) in topics.items()])
    emit(result, args, text)
    return 0


def _common(q) -> None:
    q.add_argument("--distro", default="humble", choices=("humble", "iron", "jazzy", "kilted"),
                   help="ROS 2 distro of the standard message definitions (default humble)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing output")


def register(subparsers) -> None:
    """Add ``bag`` and its sub-commands to the top-level sub-parsers."""
    p = subparsers.add_parser("bag", help="ROS 2 bags: export flights, replay bags through gatepose",
                              description="ROS 2 bags without a ROS install (rosbags).")
    sub = p.add_subparsers(dest="bag_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    e = sub.add_parser(
        "export", help="write a TII flight as a ROS 2 bag",
        description="A TII flight folder as a standard ROS 2 bag: sensor_msgs/Image (or "
                    "CompressedImage with the JPEG bytes unchanged) and CameraInfo, sensor_msgs/Imu "
                    "from the CSV's accel/gyro, geometry_msgs/PoseStamped for the drone "
                    "(/drone/pose) and each gate (/gates/gate{i}/pose), /tf (world->base_link, "
                    "base_link->camera) and /tf_static. Stamps: the CSV's µs timestamps.")
    e.add_argument("flight_dir", metavar="FLIGHT_DIR", help="a TII flight folder")
    e.add_argument("--out", required=True, metavar="BAG",
                   help="output bag: a directory, or a single .mcap / .db3 file")
    e.add_argument("--format", choices=("mcap", "sqlite3"), default="mcap",
                   help="storage of a bag directory (default mcap)")
    e.add_argument("--compressed", action="store_true",
                   help="images as sensor_msgs/CompressedImage (the JPEG files as they are)")
    e.add_argument("--state-rate", choices=("cam", "500hz"), default="cam",
                   help="IMU, poses and /tf from the camera-rate CSV (default) or the 500 Hz CSV")
    e.add_argument("--camera", metavar="FILE|PRESET", default=None,
                   help="calibration for CameraInfo (default: the flight's built-in one)")
    e.add_argument("--extrinsics", metavar="FILE", default=None, help="drone_to_camera.json")
    e.add_argument("--extrinsics-key", metavar="KEY", default=None,
                   help="ellipse, lemniscate, trackRATM or piloted (default: from the flight name)")
    add_calibration_flag(e)
    _common(e)
    add_output_flags(e)
    e.set_defaults(func=_export)

    q = sub.add_parser(
        "process", help="replay a bag through detector, PnP and mapper",
        description="Replay a ROS 2 bag's images and state estimate through the gatepose "
                    "detector, PnP and mapper, and write /gatepose/detections "
                    "(vision_msgs/Detection2DArray), /gatepose/gate_poses (gatepose_msgs/GatePoseList), "
                    "/gatepose/image_markers (visualization_msgs/ImageMarker), "
                    "/gatepose/map (geometry_msgs/PoseArray), /gatepose/gate_map (gatepose_msgs/GateMap) "
                    "and /gatepose/map_markers (visualization_msgs/MarkerArray) with their "
                    "message definitions embedded into an MCAP file.")
    q.add_argument("bag", metavar="BAG", help="input bag: directory, .mcap or .db3")
    q.add_argument("--model", required=True, metavar="M", help="detector model (.onnx or OpenVINO .xml)")
    q.add_argument("--out", required=True, metavar="OUT.mcap", help="output MCAP file (or bag directory)")
    q.add_argument("--image-topic", metavar="T", default=None,
                   help="sensor_msgs/Image or CompressedImage topic (default: /camera/image_raw[/compressed] "
                        "or the only image topic)")
    q.add_argument("--pose-topic", metavar="P", default=None,
                   help="state estimate T_w_b: PoseStamped, Odometry, TransformStamped or any message with "
                        "a 'pose' (default: /drone/pose or the only pose topic)")
    add_pipeline_flags(q)
    q.add_argument("--camera", metavar="FILE|PRESET", default=None,
                   help="calibration (default: the bag's /camera/camera_info, else from the bag's name)")
    q.add_argument("--extrinsics", metavar="FILE", default=None, help="drone_to_camera.json for T_b_c")
    q.add_argument("--extrinsics-key", metavar="KEY", default=None,
                   help="T_b_c rotation key (default: the bag's /tf_static base_link->camera, else the bag's name)")
    q.add_argument("--gate-side", type=float, default=None, metavar="M",
                   help="inner gate side in metres (default 1.524)")
    q.add_argument("--sync", choices=("interpolate", "nearest"), default="interpolate",
                   help="image <-> state matching (default interpolate)")
    q.add_argument("--sync-tolerance-ms", type=float, default=20.0,
                   help="largest image-state time difference (default 20 ms)")
    q.add_argument("--msg-dir", action="append", metavar="DIR",
                   help="folder of .msg files to register (e.g. drone_racing_msgs/msg); repeatable")
    q.add_argument("--copy-inputs", action="store_true",
                   help="also copy the image, pose, /tf, /tf_static and camera_info topics into the output")
    add_count_flag(q, "--max-frames", "stop after N images", aliases=("--max-images",))
    add_calibration_flag(q)
    _common(q)
    add_output_flags(q)
    q.set_defaults(func=_process)

    i = sub.add_parser("info", help="list a bag's topics, types and message counts",
                       description="List the topics of a ROS 2 bag (directory, .mcap or .db3).")
    i.add_argument("bag", metavar="BAG")
    i.add_argument("--msg-dir", action="append", metavar="DIR", help="folder of .msg files to register")
    i.add_argument("--distro", default="humble", choices=("humble", "iron", "jazzy", "kilted"))
    add_output_flags(i)
    i.set_defaults(func=_info)
