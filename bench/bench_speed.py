"""Speed benchmark of the per-frame pipeline with defaults; writes runs/bench/speed.json (+ .png).

    .venv/bin/python bench/bench_speed.py                 # models/ at 192 224 448 640, ort + openvino
    .venv/bin/python bench/bench_speed.py --max-frames 100 --imgsz 224

Models come from ``models/`` by their metadata input size (``gatepose export`` names
them ``<stem>_<imgsz>.onnx``). Sizes without a model are exported, for timing only, from
``--export-from M.pt`` or, when no .pt is given or found in ``models/``, from an
untrained yolov8n-pose 4-corner network (latency does not depend on the weights; such
rows say ``untrained: true`` and PnP/map are timed on the synthetic frames' true corners).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    from gatepose.app.speed import SpeedModels, run_speed_benchmark
    from gatepose.evaluation.speed import SpeedConfig, find_models
    from gatepose.train.export import build_untrained_pose_pt, export_sizes

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model-dir", type=Path, default=ROOT / "models")
    p.add_argument("--imgsz", type=int, nargs="+", default=[192, 224, 448, 640])
    p.add_argument("--backend", nargs="+", default=["ort", "openvino"], choices=("ort", "openvino"))
    p.add_argument("--max-frames", type=int, default=300, help="timed frames per model")
    p.add_argument("--frames", dest="max_frames", type=int, default=argparse.SUPPRESS,
                   help=argparse.SUPPRESS)  # deprecated name of --max-frames
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--precision", default=None, help="OpenVINO hint (default: device default)")
    p.add_argument("--export-from", type=Path, default=None, help=".pt to export missing sizes from")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "bench")
    args = p.parse_args(argv)

    model_dir = args.model_dir if args.model_dir.is_dir() else None
    src = args.export_from
    missing = [1]
    if model_dir is not None:
        _, missing = find_models(model_dir, args.imgsz, args.backend)
    if missing and src is None:
        pts = sorted(model_dir.glob("*.pt")) if model_dir is not None else []
        src = pts[0] if pts else build_untrained_pose_pt(args.out / "models" / "untrained-yolov8n-pose.pt")
    if model_dir is None:
        model_dir = args.out / "models"
        model_dir.mkdir(parents=True, exist_ok=True)
    cfg = SpeedConfig(frames=args.max_frames, warmup=args.warmup, threads=args.threads,
                      precision=args.precision)
    extra = None
    if missing:
        _, missing = find_models(model_dir, args.imgsz, args.backend)
        formats = ("onnx", "openvino") if "openvino" in args.backend else ("onnx",)
        sizes = sorted({int(m.split("/")[0]) for m in missing})
        extra = export_sizes(src, sizes, formats, args.out / "models")
    models = SpeedModels(model_dir, imgsz=args.imgsz, backends=args.backend, extra_model_dir=extra)
    res = run_speed_benchmark(models, config=cfg, out_dir=args.out)
    print(res.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
