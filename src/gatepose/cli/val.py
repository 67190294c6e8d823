"""``gatepose val``: OKS mAP50-95 / mAP50, box mAP, corner errors, per-flight breakdown."""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, add_pipeline_flags, emit, pipeline_config


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "val", help="evaluate a gate model: OKS mAP, corner errors, per-flight",
        description="OKS mAP50-95 and mAP50 (Ultralytics' definition, box area * 0.53), box mAP, "
                    "median/p90 corner error in pixels and a per-flight breakdown, with the pipeline's "
                    "corner refinement (default crop; --refine none: the network's own corners). .pt "
                    "models use Ultralytics' validator for the headline (without refinement); "
                    ".onnx/.xml use GateDetector. The score threshold is 0.001, as every mAP needs.")
    p.add_argument("--model", required=True, help=".pt, .onnx or .xml (OpenVINO) model")
    p.add_argument("--data", required=True, help="dataset YAML (gatepose dataset build)")
    p.add_argument("--sigmas", type=float, nargs="+", default=None,
                   help="OKS sigma(s): one or 4 (default: the YAML's kpt_oks_sigmas, else 0.025)")
    p.add_argument("--split", default="val", help="dataset split (default val)")
    add_pipeline_flags(p, skip=("conf", "kpt_conf", "mapper"))
    p.add_argument("--device", default=None, help="Ultralytics device for .pt models")
    p.add_argument("--out", default=None, help="folder for Ultralytics' validator output")
    add_output_flags(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    from gatepose.app.val import validate_model

    sigmas = None if args.sigmas is None else (args.sigmas[0] if len(args.sigmas) == 1 else args.sigmas)
    result = validate_model(args.model, args.data, pipeline_config(args), sigmas=sigmas, split=args.split,
                            device=args.device, out_dir=args.out)
    emit(result, args)
    return 0
