"""``gatepose bench``: measured benchmarks. ``gatepose bench speed``: per-stage pipeline latency.

``gatepose bench speed --model-dir models/ --imgsz 192 224 448 640 --backend ort openvino
[--max-frames N] [--refine crop] [--versus-ultralytics] [--out DIR] [--json]``
"""

from __future__ import annotations

from pathlib import Path

from gatepose.cli._common import add_count_flag, add_output_flags, add_pipeline_flags, emit, input_size, int_at_least, pipeline_config
from gatepose.errors import InputError


def _export_missing(args) -> str | None:
    """With ``--export-from``: export the sizes ``--model-dir`` lacks into ``<out>/models``."""
    if args.export_from is None or args.model:
        return None
    from pathlib import Path

    from gatepose.evaluation.speed import find_models
    from gatepose.train.export import export_sizes

    _, missing = find_models(args.model_dir, args.imgsz, args.backend)
    sizes = sorted({int(m.split("/")[0]) for m in missing})
    if not sizes:
        return None
    formats = ("onnx", "openvino") if "openvino" in args.backend else ("onnx",)
    cache = Path(args.out if args.out is not None else args.model_dir) / "models"
    return str(export_sizes(args.export_from, sizes, formats, cache))


def _speed(args) -> int:
    from gatepose.app.speed import SpeedModels, run_speed_benchmark
    from gatepose.evaluation.speed import SpeedConfig

    for model in args.model or ():
        if not Path(model).is_file():
            raise InputError(f"{model}: model file not found (--model)")
    pipe = pipeline_config(args)
    config = SpeedConfig(frames=args.max_frames, warmup=args.warmup, threads=pipe.detector.threads,
                         precision=args.precision, mapper=pipe.mapper.kind, refine=pipe.refine.mode,
                         crop_backend=pipe.refine.crop_backend, crop_model=pipe.refine.crop_model,
                         crop=pipe.refine.crop, overlap=not args.no_overlap,
                         conf=pipe.detector.conf, decode_reduce=args.decode_reduce,
                         versus_ultralytics=args.versus_ultralytics)
    if args.ultralytics_pt is not None and not Path(args.ultralytics_pt).is_file():
        raise InputError(f"{args.ultralytics_pt}: .pt not found (--ultralytics-pt)")
    models = SpeedModels(model_dir=args.model_dir, imgsz=args.imgsz, backends=args.backend, models=args.model,
                         extra_model_dir=_export_missing(args), ultralytics_pt=args.ultralytics_pt)
    result = run_speed_benchmark(models, config=config, images=args.images, out_dir=args.out,
                                 progress=not args.json)
    emit(result, args)
    return 0


def _precision(args) -> int:
    from gatepose.evaluation.precision import PrecisionConfig, precision_check

    for flag, path in (("--int8-model", args.int8_model), ("--int8-crop-model", args.int8_crop_model),
                       ("--crop-model", args.crop_model)):
        if path is not None and not Path(path).is_file():
            raise InputError(f"{path}: model file not found ({flag})")
    config = PrecisionConfig(sigmas=args.sigmas, max_images=args.max_images, threads=args.threads,
                             decode_reduce=args.decode_reduce, refine=args.refine, crop_model=args.crop_model,
                             int8_model=args.int8_model, int8_crop_model=args.int8_crop_model)
    result = precision_check(args.model, args.data, config, out_dir=args.out)
    emit(result, args)
    return 0


def _int8(args) -> int:
    from gatepose.app.int8 import quantize_and_pick

    for flag, path in (("--model", args.model), ("--crop-model", args.crop_model)):
        if path is not None and path != "none" and not Path(path).is_file():
            raise InputError(f"{path}: model file not found ({flag})")
    result = quantize_and_pick(args.data, args.out, detector=args.model, crop_model=args.crop_model,
                               n_images=args.max_images, threads=args.threads)
    emit(result, args)
    return 0


def register(subparsers) -> None:
    """Add ``bench`` and its sub-commands."""
    from gatepose.evaluation.speed import SpeedConfig

    p = subparsers.add_parser("bench", help="benchmarks (speed of the per-frame pipeline)",
                              description="Measured benchmarks; each prints a table and writes JSON.")
    sub = p.add_subparsers(dest="bench_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    s = sub.add_parser(
        "speed", help="per-stage latency and frames/s of decode -> detector -> PnP -> map",
        description="Time JPEG decode, preprocess, inference, postprocess, (refinement,) PnP and "
                    "map update per frame after a warm-up: median/p99 latency, frames/s "
                    "sequential and with decode overlapped on a background thread. Models per "
                    "size come from --model-dir by their metadata input size "
                    "(gatepose export names them <stem>_<imgsz>.onnx).")
    s.add_argument("--model-dir", default="models", metavar="DIR",
                   help="folder of exported models (default models/)")
    s.add_argument("--model", action="append", default=None, metavar="M",
                   help="explicit model file(s) instead of --model-dir (repeatable)")
    s.add_argument("--imgsz", type=input_size, nargs="+", default=[192, 224, 448, 640], metavar="N",
                   help="input sizes (default 192 224 448 640)")
    s.add_argument("--backend", nargs="+", default=["ort", "openvino"], choices=("ort", "openvino"), metavar="B",
                   help="ort and/or openvino (default both)")
    add_count_flag(s, "--max-frames", f"timed frames per model (default {SpeedConfig.frames})",
                   default=SpeedConfig.frames, aliases=("--frames",))
    s.add_argument("--warmup", type=int_at_least(0), default=30, help="untimed warm-up frames (default 30)")
    s.add_argument("--precision", default=None, metavar="P",
                   help="OpenVINO precision hint f32|bf16|f16 (default: device default, bf16 on AMX)")
    s.add_argument("--no-overlap", action="store_true", help="skip the overlapped-decode run")
    s.add_argument("--decode-reduce", type=int, default=1, choices=(0, 1, 2, 4, 8),
                   help="decode JPEGs at 1/N size (DCT scaling, ~3x faster; 0 = largest N that "
                        "does not upsample into the network; default 1 = Ultralytics' path)")
    s.add_argument("--images", nargs="+", default=None, metavar="JPG",
                   help="JPEG frames to use instead of the synthetic ones")
    s.add_argument("--versus-ultralytics", action="store_true",
                   help="also time Ultralytics' YOLO(...).predict on the same network (ONNX and "
                        "OpenVINO exports) and images, and print gatepose fps / Ultralytics fps")
    s.add_argument("--ultralytics-pt", default=None, metavar="M.pt",
                   help="the .pt Ultralytics predicts with (default: the shipped one)")
    s.add_argument("--export-from", default=None, metavar="M.pt",
                   help="export sizes missing from --model-dir from this .pt (speed only)")
    s.add_argument("--out", default="runs/bench", metavar="DIR",
                   help="where speed.json and speed.png go (default runs/bench)")
    # the pipeline settings the benchmark uses (sizes and backends are lists above)
    add_pipeline_flags(s, skip=("imgsz", "backend", "iou", "kpt_conf", "crop_model", "int8", "crop_int8"))  # --model names int8 files
    add_output_flags(s)
    s.set_defaults(func=_speed)

    _register_precision_and_int8(sub)


def _register_precision_and_int8(sub) -> None:
    """``bench precision`` and ``bench int8``."""
    q = sub.add_parser(
        "precision", help="pose mAP of ORT fp32 vs OpenVINO f32 vs OpenVINO default (bf16)",
        description="Accuracy cost of the faster precisions: pose OKS mAP50-95 on the val split "
                    "of a dataset YAML for ONNX Runtime fp32 (reference), OpenVINO f32 and "
                    "OpenVINO's device default (bf16 on AMX CPUs), and how far corners move.")
    q.add_argument("--model", required=True, metavar="M", help=".onnx model")
    q.add_argument("--data", required=True, metavar="D", help="dataset YAML (its val split)")
    q.add_argument("--sigmas", type=float, nargs="+", default=None,
                   help="OKS sigma(s) (default: the YAML's kpt_oks_sigmas, else 0.025)")
    add_count_flag(q, "--max-images", "first N val images (default 300)", default=300)
    q.add_argument("--threads", type=int_at_least(1), default=2)
    q.add_argument("--decode-reduce", type=int, default=1, choices=(1, 2, 4, 8),
                   help="also score OpenVINO on images decoded at 1/N size")
    q.add_argument("--refine", default="none", choices=("none", "edge", "crop", "crop+edge"),
                   help="refine every variant's corners before scoring (default none)")
    q.add_argument("--crop-model", default=None, metavar="C", help="fp32 crop model (default: the shipped one)")
    q.add_argument("--int8-model", default=None, metavar="M8",
                   help="an int8 detector (gatepose bench int8) scored on ort and openvino too")
    q.add_argument("--int8-crop-model", default=None, metavar="C8", help="the int8 crop model for those rows")
    q.add_argument("--out", default="runs/bench", metavar="DIR", help="precision.json goes here")
    add_output_flags(q)
    q.set_defaults(func=_precision)

    n = sub.add_parser(
        "int8", help="int8 detector and crop model (static quantisation), timed against fp32",
        description="Quantise the detector and the crop model to int8 (ONNX Runtime static "
                    "quantisation, QDQ, calibrated on a dataset YAML's train images), time each "
                    "against fp32 on ONNX Runtime and OpenVINO and name the faster per backend. "
                    "Score the int8 models with `gatepose bench precision --int8-model`.")
    n.add_argument("--data", required=True, metavar="D", help="dataset YAML (calibration: its train split)")
    n.add_argument("--model", default=None, metavar="M", help="fp32 detector .onnx (default: the shipped one)")
    n.add_argument("--crop-model", default=None, metavar="C",
                   help="fp32 crop model .onnx (default: the shipped one; 'none' skips it)")
    add_count_flag(n, "--max-images", "calibration images (default 64)", default=64)
    n.add_argument("--threads", type=int_at_least(1), default=2)
    n.add_argument("--out", default="runs/bench/int8", metavar="DIR", help="int8 models and int8.json go here")
    add_output_flags(n)
    n.set_defaults(func=_int8)
