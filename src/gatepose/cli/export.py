"""``gatepose export``: a trained pose ``.pt`` as ONNX / OpenVINO / TensorRT with its metadata.

``gatepose export --model M.pt --imgsz 224 --format onnx|openvino|engine [--half]
[--int8 --data D] [--out PATH] [--json]``
"""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, emit, input_size


def _run(args) -> int:
    from gatepose.train.export import export_model

    imgsz = args.imgsz[0] if len(args.imgsz) == 1 else tuple(args.imgsz)
    result = export_model(args.model, imgsz=imgsz, format=args.format, half=args.half,
                          int8=args.int8, data=args.data, out=args.out, opset=args.opset)
    emit(result, args)
    return 0


def register(subparsers) -> None:
    """Add the ``export`` command."""
    p = subparsers.add_parser(
        "export", help="export a trained .pt to ONNX / OpenVINO / TensorRT",
        description="Export an Ultralytics pose .pt (offline) to a fixed-shape, batch-1 model for "
                    "the torch-free GateDetector, with a metadata sidecar <model>.json (input size, "
                    "keypoint shape, class names, training OKS sigmas, source .pt SHA-256, export "
                    "time). Default output: <stem>_<imgsz>[_fp16|_int8].onnx, "
                    "<stem>_<imgsz>[...]_openvino_model/ or <stem>_<imgsz>[_fp16].engine next "
                    "to the .pt.")
    p.add_argument("--model", required=True, metavar="M.pt", help="trained weights (.pt)")
    p.add_argument("--imgsz", type=input_size, nargs="+", default=[224], metavar="N",
                   help="input size: N (square) or H W; multiple of 32 (default 224)")
    p.add_argument("--format", choices=("onnx", "openvino", "engine"), default="onnx",
                   help="onnx (ONNX Runtime), openvino (IR folder) or engine (TensorRT; needs "
                        "tensorrt and a CUDA GPU)")
    p.add_argument("--half", action="store_true", help="FP16 weights")
    p.add_argument("--int8", action="store_true", help="INT8 post-training quantisation (needs --data)")
    p.add_argument("--data", default=None, metavar="D", help="dataset YAML for INT8 calibration")
    p.add_argument("--out", default=None, metavar="PATH",
                   help="output file (or OpenVINO folder); default by the naming convention")
    p.add_argument("--opset", type=int, default=None, help="ONNX opset (default: Ultralytics' choice)")
    add_output_flags(p)
    p.set_defaults(func=_run)
