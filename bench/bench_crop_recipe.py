"""Benchmark: crop-model recipes on the real crops of a fine-tuning run.

For a finished ``gatepose finetune`` run folder (its ``detector.onnx``) and its dataset,
trains the crop model once per recipe on the real crops (30 epochs each) and scores each
on the val split (sigma 0.025, ``gatepose.app.finetune.score_on_val``). Recipes:
``scratch`` (lr 2e-3), ``shipped`` (from the shipped synthetic crop model, frozen
BatchNorms, lr 5e-4), and scratch plus the geometric augmentations of
:class:`gatepose.train.crop_model.CropTrainConfig` (``transpose``, ``blur``, ``affine``,
``all``, ``aspect`` (``aspect_jitter`` 0.3), ``transpose+aspect``, ``color``
(``color_jitter`` 0.3), ``epochs15`` (half the epochs), ``color+epochs60`` (twice); with ``--extra-data SIM.yaml`` also ``mixed`` and ``all+mixed``: simulated
corner crops join the real ones). The measurement behind ``FinetuneConfig``'s crop settings (docs/results.md).

Usage: ``.venv/bin/python bench/bench_crop_recipe.py --run RUN --data DIR/data.yaml
[--threads 1] [--variants scratch,all] [--seed 0]``. Prints a table and writes ``runs/bench/crop_recipe.json``.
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
    ap.add_argument("--variants", default="scratch,shipped,transpose,blur,affine,all")
    ap.add_argument("--seed", type=int, default=0, help="crop-model seed (another seed: the run-to-run noise)")
    ap.add_argument("--extra-data", help="a simulated dataset YAML for the 'mixed' and 'all+mixed' recipes")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "crop_recipe.json"))
    args = ap.parse_args(argv)
    run, out = Path(args.run), Path(args.out)
    detector = run / "detector.onnx"
    base = replace(CropTrainConfig(), detector=str(detector), epochs=30, threads=args.threads, batch=64,
                   seed=args.seed)
    scratch = replace(base, init=None, lr=2e-3)
    affine = {"scale_jitter": 0.2, "rotate_deg": 10.0}
    variants = {"scratch": scratch,
                "shipped": replace(base, init=str(shipped_model(CROP_MODEL)), lr=5e-4),
                "transpose": replace(scratch, transpose=True),
                "blur": replace(scratch, blur_sigma_px=1.5),
                "affine": replace(scratch, **affine),
                "all": replace(scratch, transpose=True, blur_sigma_px=1.5, **affine),
                "aspect": replace(scratch, aspect_jitter=0.3),
                "transpose+aspect": replace(scratch, transpose=True, aspect_jitter=0.3),
                "color": replace(scratch, color_jitter=0.3),
                "epochs15": replace(scratch, epochs=15),
                "color+epochs60": replace(scratch, color_jitter=0.3, epochs=60)}
    if args.extra_data:
        variants["mixed"] = replace(scratch, extra_data=args.extra_data)
        variants["all+mixed"] = replace(variants["all"], extra_data=args.extra_data)
        variants["color+mixed"] = replace(variants["color"], extra_data=args.extra_data)
    chosen = args.variants.split(",")
    unknown = [v for v in chosen if v not in variants]
    if unknown:
        ap.error(f"--variants: unknown {', '.join(unknown)} (known: {', '.join(variants)})")
    rows = {}
    for name in chosen:
        cfg = variants[name]
        onnx = out.parent / "crop_recipe" / f"{run.name}-{name}{'' if args.seed == 0 else f'-seed{args.seed}'}.onnx"
        onnx.parent.mkdir(parents=True, exist_ok=True)
        r = train_crop_model(args.data, onnx, cfg, progress=False)
        rows[name] = {"own_val_median_px": r.val_median_px, "seconds": r.seconds,
                      **score_on_val(detector, onnx, Path(args.data), args.threads)["crop"]}
        print(f"{name}: {100 * rows[name]['pose_map50_95']:.1f} mAP50-95 @0.025, "
              f"median {rows[name]['corner_median_px']:.2f} px ({r.seconds:.0f} s)", flush=True)
    print(f"machine: {machine_label()}\n\n| crop model | mAP50-95 @0.025 | corner median / p90 (px) |\n|---|---|---|")
    for name, m in rows.items():
        print(f"| {name} | {100 * m['pose_map50_95']:.1f} | {m['corner_median_px']:.2f} / {m['corner_p90_px']:.2f} |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine_label(), "run": str(run), "rows": rows}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
