"""Benchmark: the crop model of a fine-tuning run, from scratch vs from the shipped one.

For a finished ``gatepose finetune`` run folder (its ``detector.onnx``) and its dataset,
trains the crop model twice on the real crops, from scratch (lr 2e-3) and from the
shipped synthetic crop model with frozen BatchNorms (lr 5e-4), 30 epochs each, and
scores both on the val split (sigma 0.025, ``gatepose.app.finetune.score_on_val``).
This is the measurement behind ``FinetuneConfig.crop_init``'s default (docs/results.md).

Usage: ``.venv/bin/python bench/bench_crop_init.py --run RUN --data DIR/data.yaml [--threads 1]``.
Prints a table and writes ``runs/bench/crop_init.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    from gatepose.app.finetune import score_on_val
    from gatepose.evaluation.speed import machine_label
    from gatepose.runtime.metadata import CROP_MODEL, shipped_model
    from gatepose.train.crop_model import CropTrainConfig, train_crop_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a finished gatepose finetune run folder")
    ap.add_argument("--data", required=True, help="its dataset YAML")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "crop_init.json"))
    args = ap.parse_args(argv)
    run, out = Path(args.run), Path(args.out)
    detector = run / "detector.onnx"
    base = replace(CropTrainConfig(), detector=str(detector), epochs=30, threads=args.threads, batch=64)
    variants = {"scratch": replace(base, init=None, lr=2e-3),
                "shipped": replace(base, init=str(shipped_model(CROP_MODEL)), lr=5e-4)}
    rows = {}
    for name, cfg in variants.items():
        onnx = out.parent / "crop_init" / f"{run.name}-{name}.onnx"
        onnx.parent.mkdir(parents=True, exist_ok=True)
        r = train_crop_model(args.data, onnx, cfg, progress=False)
        rows[name] = {"own_val_median_px": r.val_median_px, **score_on_val(detector, onnx, Path(args.data),
                                                                           args.threads)["crop"]}
    print(f"machine: {machine_label()}\n\n| crop model | mAP50-95 @0.025 | corner median / p90 (px) |\n|---|---|---|")
    for name, m in rows.items():
        print(f"| {name} | {100 * m['pose_map50_95']:.1f} | {m['corner_median_px']:.2f} / {m['corner_p90_px']:.2f} |")
    out.write_text(json.dumps({"machine": machine_label(), "run": str(run), "rows": rows}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
