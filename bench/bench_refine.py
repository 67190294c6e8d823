"""Benchmark: sub-pixel corner refinement on the benchmark's test flights (issue 6 table).

For the test flights 06 (ellipse, low light) and 09 (lemniscate, high blur), per model
image size, without refinement and with each of ``--modes`` (``edge``, ``crop``,
``crop+edge``; default edge): OKS mAP50-95 at sigma 0.025 and 0.25,
corner error median / p90 (px) against the labels, the refinement's cost per gate (ms)
and the map error of both mappers (Label baseline, Prediction, Prediction + refinement).

Usage::

    .venv/bin/python bench/bench_refine.py --benchmark data/benchmark --model models/gatepose-yolov8n-pose_224.onnx \\
        [--model other.onnx] [--imgsz 192 --imgsz 224] [--modes edge crop crop+edge] [--crop-backend openvino] \\
        [--max-frames N] [--stride K] [--no-map]
    .venv/bin/python bench/bench_refine.py --benchmark DIR --noise-px 3   # no model yet: labels + noise
    .venv/bin/python bench/bench_refine.py --synthetic   # the unit-test scenes: accuracy and ms / gate

Prints a Markdown table and writes ``runs/bench/refine.json`` and ``runs/bench/refine.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--benchmark", default=str(ROOT / "data" / "benchmark"), help="benchmark root folder")
    ap.add_argument("--flights", nargs="+", default=["flight-06", "flight-09"],
                    help="flight name prefixes (default: the test flights 06 and 09)")
    ap.add_argument("--model", action="append", default=[], help="exported detector(s) (.onnx / .xml)")
    ap.add_argument("--imgsz", action="append", type=int, default=[], help="detector input size(s)")
    ap.add_argument("--noise-px", type=float, default=None,
                    help="no model: predictions = labels + noise of this median error (px)")
    ap.add_argument("--max-frames", type=int, default=None, help="at most N rows per flight")
    ap.add_argument("--max-images", dest="max_frames", type=int, default=argparse.SUPPRESS,
                    help=argparse.SUPPRESS)  # deprecated name of --max-frames
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--no-map", action="store_true", help="skip the map errors")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--modes", nargs="+", default=["edge"], help="refinement modes (edge crop crop+edge)")
    ap.add_argument("--crop-model", default=None, help="crop model .onnx of the crop modes (default: the committed one)")
    ap.add_argument("--crop-backend", default=None, choices=("ort", "openvino"), help="crop model backend for the table rows: ort | openvino")
    ap.add_argument("--synthetic", action="store_true",
                    help="instead: the ray-cast test scenes of tests/runtime/test_refine.py")
    ap.add_argument("--out", default=None, help="JSON path (default runs/bench/refine[-synthetic].json)")
    args = ap.parse_args(argv)
    from gatepose.evaluation.speed import machine_label

    machine = machine_label()  # read off this machine; say in the README whether it ran alone
    if args.out is None:
        args.out = str(ROOT / "runs" / "bench" / ("refine-synthetic.json" if args.synthetic else "refine.json"))
    if args.synthetic:
        return synthetic(args, machine)

    from gatepose.jsonio import to_jsonable
    from gatepose.evaluation.refine_report import RefineReportOptions, evaluate_refinement, find_test_flights
    from gatepose.runtime.config import PipelineConfig, RefinementConfig

    flights = find_test_flights(args.benchmark, args.flights)
    if not flights:
        print(f"no flights {args.flights} under {args.benchmark}", file=sys.stderr)
        return 2
    if not args.model and args.noise_px is None:
        print("give --model M (or --noise-px X for the labels + noise stand-in)", file=sys.stderr)
        return 2
    cmd = "python bench/bench_refine.py " + " ".join(argv if argv is not None else sys.argv[1:])
    config = PipelineConfig(refine=RefinementConfig(crop_model=args.crop_model, crop_backend=args.crop_backend))
    options = RefineReportOptions(imgsizes=tuple(args.imgsz or [None]), noise_px=args.noise_px, seed=args.seed,
                                  max_images=args.max_frames, stride=args.stride, map_errors=not args.no_map,
                                  modes=tuple(args.modes))
    rep = evaluate_refinement(flights, models=args.model, config=config, options=options, command=cmd)
    rep.machine = machine
    md = rep.to_markdown()
    print(md)
    print(f"\n{machine}; {rep.seconds:.0f} s; command: {cmd}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for path, text in ((out, json.dumps(to_jsonable(rep.to_dict()), indent=2)),
                       (out.with_suffix(".md"), md + f"\n\n{machine}; command: `{cmd}`\n")):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0


def synthetic(args, machine: str) -> int:
    """Corner error and cost per gate on the unit tests' ray-cast scenes (exact corners)."""
    import time

    import numpy as np

    import cv2

    from gatepose.runtime.refine import refine_corners
    from tests.runtime.test_refine import CAM, GATE, SCENES, perturb, render_gate, true_corners

    cv2.setNumThreads(1)  # CPU time of one thread: what one gate costs the per-frame loop

    rows = []
    for i, (name, T) in enumerate(SCENES.items()):
        gt = true_corners(T)
        errs, coarse_errs, times = [], [], []
        for noise_seed in range(2):
            img = render_gate(T, seed=10 * i + noise_seed)
            for k in range(10):
                c = perturb(gt, seed=1000 * noise_seed + k, max_px=4.0)
                t0 = time.process_time()
                ref, q = refine_corners(img, c, CAM, GATE)
                times.append(time.process_time() - t0)
                errs.append(np.linalg.norm(ref - gt, axis=1))
                coarse_errs.append(np.linalg.norm(c - gt, axis=1))
        e, e0 = np.concatenate(errs), np.concatenate(coarse_errs)
        rows.append(dict(scene=name, n_corners=int(e.size), coarse_median_px=float(np.median(e0)),
                         median_px=float(np.median(e)), p90_px=float(np.percentile(e, 90)),
                         max_px=float(e.max()), cpu_ms_per_gate=1e3 * float(np.median(times))))
    md = ["| scene | corners | coarse median (px) | refined median / p90 / max (px) | CPU ms / gate (median) |",
          "| --- | --- | --- | --- | --- |"]
    for r in rows:
        md.append(f"| {r['scene']} | {r['n_corners']} | {r['coarse_median_px']:.2f} | {r['median_px']:.3f} / "
                  f"{r['p90_px']:.3f} / {r['max_px']:.3f} | {r['cpu_ms_per_gate']:.2f} |")
    text = "\n".join(md)
    cmd = "python bench/bench_refine.py --synthetic"
    print(text)
    print(f"\n{machine}; command: {cmd}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for path, body in ((out, json.dumps({"rows": rows, "machine": machine, "command": cmd}, indent=2)),
                       (out.with_suffix(".md"), text + f"\n\n{machine}; command: `{cmd}`\n")):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(body)
        os.replace(tmp, path)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
