"""Benchmark: fine-tuned detectors alone and as ensembles (issue 13), on a real fold.

For one case (a dataset import with a val split, e.g. one fold of
``../shared/data/real/washington-ob-race``, several detectors fine-tuned on its train split
with different seeds, and one crop model), every detector alone and every ensemble of two
or more of them (:func:`gatepose.train.detector_ensemble.export_detector_ensemble`, the
per-anchor mean of their outputs, as ``gatepose finetune`` writes with ``detector_seeds``)
is scored as ``gatepose val`` does, at OKS sigma 0.025 without and with crop refinement.
Each ensemble is compared with the mean score of its members: an ensemble pays its
second inference only where it beats that.

Usage::

    .venv/bin/python bench/bench_detector_ensemble.py --case NAME DATA.yaml CROP.onnx \\
        DET_A.onnx DET_B.onnx [DET_C.onnx ...] [--case ...] [--threads 1]

Prints a Markdown table per case and writes ``runs/bench/detector_ensemble.json``. A case
whose dataset is missing is skipped with a line.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def score(detector: Path, data: Path, crop: Path, threads: int, zoom_below_px: float) -> dict:
    """``{"none": ..., "crop": ...}``: sigma-0.025 mAP50-95, corner median, box mAP50, matched."""
    from gatepose.app.finetune import SCORE_KEYS
    from gatepose.evaluation.keypoint_val import validate
    from gatepose.runtime.config import load_pipeline_config

    out = {}
    for mode in ("none", "crop"):
        cfg = load_pipeline_config(**{"detector.threads": threads, "refine.mode": mode, "refine.crop_model": str(crop),
                                      "refine.crop.zoom_below_px": zoom_below_px})
        r = validate(detector, data, cfg, sigmas=0.025)
        out[mode] = {k: getattr(r, k) for k in SCORE_KEYS}
    return out


def run_case(name: str, data: Path, crop: Path, detectors: list[Path], threads: int,
             zoom_below_px: float = 0.0) -> dict:
    from gatepose.train.detector_ensemble import export_detector_ensemble

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(1, len(detectors) + 1):
            for combo in itertools.combinations(range(len(detectors)), k):
                if k == 1:
                    model = detectors[combo[0]]
                else:
                    model = Path(tmp) / f"ens{''.join(map(str, combo))}.onnx"
                    export_detector_ensemble([detectors[i] for i in combo], model)
                rows.append({"members": list(combo), **score(model, data, crop, threads, zoom_below_px)})
    singles = {r["members"][0]: r for r in rows if len(r["members"]) == 1}
    for r in rows:
        if len(r["members"]) > 1:
            for mode in ("none", "crop"):
                r[mode]["members_mean"] = float(np.mean([singles[i][mode]["pose_map50_95"] for i in r["members"]]))
    return {"name": name, "data": str(data), "crop_model": str(crop), "detectors": [str(d) for d in detectors],
            "rows": rows}


def print_case(c: dict) -> None:
    print(f"\n### {c['name']}\n")
    print("| detectors | mAP50-95 @0.025 none | crop | crop: members' mean | corner median crop (px) | box mAP50 "
          "| matched |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in c["rows"]:
        n, k = r["none"], r["crop"]
        mean = f"{100 * k['members_mean']:.1f}" if "members_mean" in k else ""
        print(f"| {' + '.join(f'seed {i}' for i in r['members'])} | {100 * n['pose_map50_95']:.1f} | "
              f"{100 * k['pose_map50_95']:.1f} | {mean} | {k['corner_median_px']:.2f} | {100 * k['box_map50']:.1f} | "
              f"{k['n_matched']}/{k['n_gt']} |")


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs="+", action="append", required=True,
                    metavar="NAME DATA CROP DETECTOR", help="NAME DATA.yaml CROP.onnx DETECTOR.onnx [DETECTOR ...]")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--zoom-below-px", type=float, default=0.0,
                    help="refine.crop.zoom_below_px for every row (default 0: off, whatever the crop model's "
                         "sidecar says; the table of docs/results.md 'Detector ensembles')")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "detector_ensemble.json"))
    args = ap.parse_args(argv)
    cases = []
    for case in args.case:
        if len(case) < 5:
            ap.error(f"--case {' '.join(case)}: NAME DATA CROP and at least two detectors are needed")
        name, data, crop, *dets = case
        if not Path(data).is_file():
            print(f"{name}: {data} not found (the shared real images are not here): skipped")
            continue
        cases.append(run_case(name, Path(data), Path(crop), [Path(d) for d in dets], args.threads, args.zoom_below_px))
        print_case(cases[-1])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from gatepose.atomic import atomic_write_text

    atomic_write_text(out, json.dumps({"machine": machine_label(), "zoom_below_px": args.zoom_below_px,
                                       "cases": cases}, indent=2))
    print(f"\nmachine: {machine_label()}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
