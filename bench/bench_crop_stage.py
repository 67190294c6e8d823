"""Benchmark: the crop refinement's time outside its network (issue 17 item 2), this checkout
against a baseline revision, and whether both give the same detections bit for bit.

Frames: the default detector's detections (``--threads``) on ``--images`` (JPEG files; the
frames with a detection). The baseline is ``src/gatepose/runtime/refine/crop.py`` of
``--baseline`` (a git revision, default ``main``), loaded from git beside this checkout's;
both refiners share one crop-model backend (``--backend``).

- identical: every refined detection (corners, corner quality, the rest) and every crop-model
  input of the two, bit for bit, on every frame;
- outside the model: ``CropRefiner.refine`` with the backend replaced by a replay of its
  recorded outputs (the same arrays in the same order), so only the code around the network
  is timed; both interleaved (``--rounds`` rounds, each the best of ``--repeat`` passes),
  median over rounds, ms per frame; and the real model run on the recorded inputs, for scale;
- OpenVINO only: the backend's input hand-over, ``infer({0: x})`` (a copy into the request's
  tensor) against ``infer({0: x}, share_inputs=True)``, on the recorded inputs.

Usage::

    .venv/bin/python bench/bench_crop_stage.py --images /work/scratch/17/jpegs/*.jpg --backend openvino \\
        [--baseline main] [--out runs/bench/crop-stage.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def load_baseline(rev: str):
    """Revision ``rev``'s ``gatepose/runtime/refine/crop.py`` as a module of its own."""
    from _revision import modules_at

    return modules_at(rev, {"crop": "runtime/refine/crop.py"})["crop"]


class Recorder:
    """A backend that runs the real one and keeps every input and output."""

    def __init__(self, backend):
        self.backend, self.inputs, self.outputs = backend, [], []

    def run(self, x):
        y = self.backend.run(x)
        self.inputs.append(np.array(x))
        self.outputs.append(np.array(y))
        return y


class Replay:
    """A backend that hands back recorded outputs in order (a fresh copy, as a backend does)."""

    def __init__(self, outputs):
        self.outputs, self.i = outputs, 0

    def run(self, x):
        y = self.outputs[self.i % len(self.outputs)]
        self.i += 1
        return np.array(y)


def _same_dets(a, b) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(p.corners_px, q.corners_px, equal_nan=True) and np.array_equal(p.corner_quality, q.corner_quality,
                                                                                     equal_nan=True)
        and np.array_equal(p.corner_conf, q.corner_conf) and np.array_equal(p.box_xyxy, q.box_xyxy)
        and p.score == q.score and p.class_id == q.class_id for p, q in zip(a, b))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", nargs="+", type=Path, required=True, help="JPEG files")
    ap.add_argument("--backend", default="openvino", help="the crop model's backend (ort, openvino)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--baseline", default="main", help="git revision of the baseline crop.py")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench" / "crop-stage.json")
    args = ap.parse_args(argv)
    from bench_frame_parts import time_variants
    from gatepose.evaluation.speed import machine_label
    from gatepose.runtime.config import DetectorConfig
    from gatepose.runtime.metadata import DETECTOR_MODEL, shipped_model
    from gatepose.runtime.refine.crop import CropRefiner
    from gatepose.runtime.stream import read_image

    load_before = os.getloadavg()
    det = DetectorConfig(threads=args.threads).make_detector(shipped_model(DETECTOR_MODEL))
    frames = [(im, d) for im in (read_image(p) for p in sorted(args.images)) if (d := det.detect(im))]
    impls = {"baseline": load_baseline(args.baseline).CropRefiner(threads=args.threads, backend=args.backend),
             "this checkout": CropRefiner(threads=args.threads, backend=args.backend)}
    real = impls["this checkout"].backend
    got, rec = {}, {}
    for name, ref in impls.items():
        ref.backend = rec[name] = Recorder(real)
        got[name] = [ref.refine(im, d) for im, d in frames]
    same_dets = all(_same_dets(a, b) for a, b in zip(got["baseline"], got["this checkout"]))
    ins = [r.inputs for r in rec.values()]
    same_inputs = len(ins[0]) == len(ins[1]) and all(np.array_equal(a, b) for a, b in zip(*ins))
    for name, ref in impls.items():
        ref.backend = Replay(rec[name].outputs)  # one call per frame with corners: in step pass after pass
    times = time_variants({name: (lambda f, ref=ref: ref.refine(*f)) for name, ref in impls.items()}, frames,
                          args.rounds, args.repeat)
    inputs = rec["baseline"].inputs
    times["crop model run"] = {k: v * len(inputs) / len(frames) if k == "ms" else v
                               for k, v in time_variants({"run": real.run}, inputs, args.rounds, args.repeat)["run"].items()}
    handover = {}
    if hasattr(real, "request"):  # OpenVINO: the input copied into the request or shared
        # one request each: a request that was handed a shared input keeps that tensor
        copying, sharing = real.compiled.create_infer_request(), real.compiled.create_infer_request()
        handover = {k: v["ms"] for k, v in time_variants({
            "copied": lambda x: copying.infer({0: x}),
            "shared": lambda x: sharing.infer({0: x}, share_inputs=True)}, inputs, args.rounds, args.repeat).items()}
    corners = sum(len(x) for x in rec["baseline"].inputs) / len(frames)
    result = {"machine": machine_label(), "load_before": load_before, "load_after": os.getloadavg(),
              "frames": len(frames), "corners_per_frame": corners, "backend": args.backend, "threads": args.threads,
              "baseline": args.baseline, "identical_detections": same_dets, "identical_model_inputs": same_inputs,
              "ms_per_frame": {k: v["ms"] for k, v in times.items()}, "rounds": times, "infer_ms_per_call": handover}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"{result['machine']}, load {load_before[0]:.2f} -> {result['load_after'][0]:.2f}; {len(frames)} frames, "
          f"{corners:.1f} corners each; crop model on {args.backend}, {args.threads} thread(s); baseline {args.baseline}")
    print(f"same detections bit for bit: {same_dets}; same crop-model inputs: {same_inputs}")
    print("| refine, ms / frame | baseline | this checkout | crop model run |\n| --- | --- | --- | --- |")
    ms = result["ms_per_frame"]
    print(f"| outside the model (replayed outputs) | {ms['baseline']:.3f} | {ms['this checkout']:.3f} "
          f"| {ms['crop model run']:.3f} |")
    if handover:
        print(f"OpenVINO infer per call: input copied {handover['copied']:.3f} ms, shared {handover['shared']:.3f} ms")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
