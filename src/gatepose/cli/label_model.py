"""``gatepose label model FLIGHT_DIR --model M [--refine edge] [--out DIR]``: model-assisted labels.

Registered into ``gatepose label`` by :mod:`gatepose.cli.label` (``register_into``).
"""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, add_refine_flag, emit


def _model(args) -> int:
    from gatepose.camera import Camera
    from gatepose.labelling.model_assisted import label_flight_with_model

    camera = Camera.from_file(args.camera) if args.camera else None
    result = label_flight_with_model(args.flight_dir, args.model, refine=args.refine, out_dir=args.out,
                                     conf=args.conf, kpt_conf=args.kpt_conf, imgsz=args.imgsz,
                                     overwrite=args.overwrite, camera=camera, progress=not args.json)
    emit(result, args)
    return 0


def register_into(label_subparsers) -> None:
    """Add ``model`` to the sub-parsers of ``gatepose label``."""
    q = label_subparsers.add_parser(
        "model", help="label a flight's images with the detector (+ edge refinement)",
        description="Run the exported detector over every image of a flight, refine each gate's "
                    "corners on the full-resolution image (--refine edge) and write one YOLO-pose "
                    "TXT per image. For real images without good labels. Existing label files are "
                    "kept unless --overwrite (resumable).")
    q.add_argument("flight_dir", metavar="FLIGHT_DIR", help="a TII flight folder")
    q.add_argument("--model", metavar="M", required=True, help="exported detector (.onnx or OpenVINO .xml)")
    add_refine_flag(q, default="edge", crop_model=False)
    q.add_argument("--out", metavar="DIR", default=None,
                   help="label folder (default: FLIGHT_DIR/labels_<flight>)")
    q.add_argument("--conf", type=float, default=0.25, help="detection score threshold (default 0.25)")
    q.add_argument("--kpt-conf", type=float, default=0.5,
                   help="corner confidence for visibility 2, else 1 (default 0.5)")
    q.add_argument("--imgsz", type=int, default=None, help="detector input size (default: the model's)")
    q.add_argument("--camera", metavar="FILE", default=None,
                   help="calibration JSON/NPZ (default: the built-in one matching the flight name)")
    q.add_argument("--overwrite", action="store_true", help="rewrite existing label files")
    add_output_flags(q)
    q.set_defaults(func=_model)
